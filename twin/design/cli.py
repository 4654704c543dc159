"""``twin design`` (``single``, ``sweep``, ``map``, ``explain``, ``bench``) and ``twin gamma``: controller design
(paper Section 3).

This module only wires the commands: each lives in its own module (``cli_single``, ``cli_sweep``, ``cli_map``,
``cli_explain``, ``cli_bench``, ``cli_gamma``) as ``HELP``, ``DESCRIPTION``, ``add_arguments(parser)`` and
``run(args) -> int``; the options they share and their parsing into the design's keywords are
:mod:`twin.design.cli_options`.
"""
from __future__ import annotations

import argparse

from twin.design import cli_bench, cli_explain, cli_gamma, cli_map, cli_single, cli_sweep, switches

#: the subcommand that ``twin design RIG ...`` stands for (see :func:`twin.cli.main`)
DEFAULT_DESIGN_SUBCOMMAND = "single"

#: the subcommands of ``twin design``, in the order ``twin design --help`` lists them
SUBCOMMANDS = (("single", cli_single), ("sweep", cli_sweep), ("map", cli_map), ("explain", cli_explain),
               ("bench", cli_bench))


def _checked(cmd):
    """``cmd`` after checking the developer switches (a bad one stops here, before anything is written)."""
    def run(args) -> int:
        switches.active()
        return cmd(args)
    return run


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``design`` (with ``single``, ``sweep``, ``map``, ``explain`` and ``bench``) and ``gamma``."""
    d = sub.add_parser("design", help="structured multi-speed H-infinity controller design (paper Section 3)",
                       description="Design Fig. 10A controllers by Eq. 22. `twin design RIG ...` is short for "
                       "`twin design single RIG ...`.")
    dsub = d.add_subparsers(dest="design_command", metavar="SUBCOMMAND", required=True)
    d.set_defaults(implicit_subcommand=DEFAULT_DESIGN_SUBCOMMAND)
    for name, command in SUBCOMMANDS:
        p = dsub.add_parser(name, help=command.HELP, description=command.DESCRIPTION)
        command.add_arguments(p)
        p.set_defaults(func=_checked(command.run))
    g = sub.add_parser("gamma", help=cli_gamma.HELP, description=cli_gamma.DESCRIPTION)
    cli_gamma.add_arguments(g)
    g.set_defaults(func=cli_gamma.run)
