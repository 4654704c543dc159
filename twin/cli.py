"""The ``twin`` command line: one subcommand per concern.

Each concern owns its subcommands in its own module through a
``register(subparsers)`` function that adds parsers and sets
``func=callable(args) -> int`` as the parser default. This module only
collects them, so the CLI never imports what a subcommand does not need.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# modules that contribute subcommands, in the order `twin --help` lists them
_REGISTRARS = (
    "twin.analysis.cli",
    "twin.calibrate.cli",
    "twin.sim.cli",
    "firmware_model.cli",
    "twin.runlog.cli",
    "twin.design.cli",
    "twin.batch.cli",
    "twin.measure.cli",
    "twin.thermal.cli",
)


def build_parser() -> argparse.ArgumentParser:
    """Return the ``twin`` argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(prog="twin", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _REGISTRARS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a concern not built yet
            if exc.name != name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``twin`` console script; returns the exit code.

    The one place where user errors become exit status 2: a bad option
    value (argparse, with the ``type=`` functions of :mod:`twin.checks`)
    and every :class:`twin.errors.InputError` a command raises, printed as
    one line ``error: <file>: <key>: <problem>`` without a traceback.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed usage and the error (or the help)
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from twin.errors import InputError

    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
