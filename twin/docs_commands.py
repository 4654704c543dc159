"""``docs/commands.md`` generated from the ``twin`` argument parser, so the page cannot drift from the code.

``python -m twin.docs_commands > docs/commands.md`` writes it; ``tests/test_docs.py`` checks that the
committed page equals :func:`render`.
"""
from __future__ import annotations

import argparse
import sys


def _subparsers(parser: argparse.ArgumentParser):
    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The action's help with ``%(default)s`` and the like expanded, as ``--help`` shows it."""
    if not action.help or action.help == argparse.SUPPRESS:
        return ""
    text = parser._get_formatter()._expand_help(action)
    return " ".join(text.split())


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _argument(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    if action.nargs == 0:
        return ", ".join(f"`{o}`" for o in action.option_strings)
    if action.choices is not None and action.metavar is None:
        value = "{" + ",".join(str(c) for c in action.choices) + "}"
    else:
        value = action.metavar or action.dest.upper()
    return ", ".join(f"`{o} {value}`" for o in action.option_strings)


def _default(action: argparse.Action) -> str:
    d = action.default
    if not action.option_strings or action.nargs == 0 or d is None or (isinstance(d, str) and d == argparse.SUPPRESS):
        return ""
    if hasattr(d, "__len__") and not isinstance(d, str):  # a list or an array (speeds)
        v = [float(x) for x in d]
        text = ",".join(f"{x:g}" for x in v) if len(v) <= 6 else f"{v[0]:g} .. {v[-1]:g} ({len(v)} values)"
        return f"`{text}`"
    return f"`{d}`"


def _section(parser: argparse.ArgumentParser, words: list[str], out: list[str]) -> None:
    subs = _subparsers(parser)
    level = "#" * min(len(words) + 1, 4)
    out.append(f"{level} `{' '.join(words)}`")
    out.append("")
    if parser.description and len(words) > 1:
        out.append(" ".join(parser.description.split()))
        out.append("")
    usage = " ".join(parser.format_usage().removeprefix("usage: ").split())
    out += ["```text", usage, "```", ""]
    rows = [a for a in parser._actions
            if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)) and a.help != argparse.SUPPRESS]
    if rows:
        out += ["| argument | default | meaning |", "| --- | --- | --- |"]
        out += [f"| {_cell(_argument(a))} | {_cell(_default(a))} | {_cell(_help(parser, a))} |" for a in rows]
        out.append("")
    if subs is not None:
        helps = {c.dest: c.help for c in subs._choices_actions}
        names: dict[int, list[str]] = {}  # an alias shares its parser with the name it stands for
        for n, sub in subs.choices.items():
            names.setdefault(id(sub), []).append(n)
        first = {id(sub): n for n, sub in reversed(list(subs.choices.items()))}
        out += ["| subcommand | what it does |", "| --- | --- |"]
        for n, sub in subs.choices.items():
            if first[id(sub)] != n or n not in helps:  # an unlisted name (not in --help) is left out here too
                continue
            also = [a for a in names[id(sub)] if a != n]
            text = " ".join((helps.get(n) or "").split()) + (f" (also: `{'`, `'.join(also)}`)" if also else "")
            out.append(f"| `{' '.join(words + [n])}` | {_cell(text)} |")
        out.append("")
        for n, sub in subs.choices.items():
            if first[id(sub)] == n and n in helps:
                _section(sub, words + [n], out)


def render() -> str:
    """The Markdown reference of every ``twin`` subcommand and option."""
    from twin.cli import build_parser
    parser = build_parser()
    out = ["# Command reference", "",
           "Every subcommand of `twin` and every option, generated from the command line's own parser "
           "(`python -m twin.docs_commands > docs/commands.md`; a test checks that this page matches it). "
           "`twin COMMAND --help` prints the same. Bad input of any kind ends in one line "
           "`error: FILE: KEY: problem and allowed range` and exit status 2, before anything is written.", ""]
    _section(parser, ["twin"], out)
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
