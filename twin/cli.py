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
    "twin.campbell_cli",
    "twin.sensitivity_cli",
    "twin.sim_cli",
    "firmware_model.cli",
    "twin.logview_cli",
    "twin.measure_cli",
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
    """Entry point of the ``twin`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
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
