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
    "twin.hil.cli",
    "twin.comp.cli",
)


def _version() -> str:
    """The installed package's version (importlib.metadata), or "unknown" when it is not installed."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("amb-twin")
    except PackageNotFoundError:
        return "unknown"


def _implicit_subcommand(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """``argv`` with a command group's default subcommand inserted where none is named.

    A group that sets ``implicit_subcommand`` (e.g. ``twin design``, where ``twin design RIG ...``
    means ``twin design single RIG ...``) gets it inserted after the group's name unless the next
    word is one of its subcommands or asks for help.
    """
    top = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    if top is None or len(argv) < 2 or argv[0] not in top.choices:
        return argv
    group = top.choices[argv[0]]
    default = group.get_default("implicit_subcommand")
    subs = next((a for a in group._actions if isinstance(a, argparse._SubParsersAction)), None)
    if default is None or subs is None or argv[1] in subs.choices or argv[1] in ("-h", "--help"):
        return argv
    return [argv[0], default, *argv[1:]]


def build_parser() -> argparse.ArgumentParser:
    """Return the ``twin`` argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(prog="twin", description="amb-twin: a digital twin of an active magnetic "
                                     "bearing spindle for fatigue tests, run at the firmware's 40 kHz.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}",
                        help="print the package version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _REGISTRARS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a concern not built yet
            if exc.name != name:
                raise
            continue
        module.register(sub)
    _describe(parser)
    return parser


def _describe(parser: argparse.ArgumentParser) -> None:
    """Give every subcommand without a description its one-line help as description (shown by ``--help``)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {c.dest: c.help for c in action._choices_actions}
            for name, sub in action.choices.items():
                if not sub.description and helps.get(name):
                    sub.description = helps[name][0].upper() + helps[name][1:] + "."
                _describe(sub)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``twin`` console script; returns the exit code.

    The one place where user errors become exit status 2: a bad option
    value (argparse, with the ``type=`` functions of :mod:`twin.checks`)
    and every :class:`twin.errors.InputError` a command raises, printed as
    one line ``error: <file>: <key>: <problem>`` without a traceback.
    """
    parser = build_parser()
    argv = _implicit_subcommand(parser, list(sys.argv[1:] if argv is None else argv))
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
