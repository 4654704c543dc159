"""The command line documents itself: every option and positional of every subcommand (nested ones too) has a
help text, no help text speaks of how the project was developed, and ``twin --version`` prints the version."""
from __future__ import annotations

import argparse
import re
from importlib.metadata import version

import pytest

from twin.cli import build_parser, main


def _parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ("twin",)):
    """``(path, parser)`` for the parser and every subparser below it, depth first."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, path + (name,))


def _arguments(parser):
    """The parser's own options and positionals (not ``-h`` and not the subcommand selector)."""
    return [a for a in parser._actions
            if not isinstance(a, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction))]


PARSERS = list(_parsers(build_parser()))


def test_the_walk_reaches_the_nested_subcommands():
    paths = {" ".join(p) for p, _ in PARSERS}
    for want in ("twin design single", "twin design sweep", "twin design explain", "twin design bench",
                 "twin firmware vectors", "twin measure campbell", "twin plan fatigue", "twin batch", "twin gamma"):
        assert want in paths
    # twin design single has its 18 options as real arguments, not one REMAINDER positional
    single = dict((" ".join(p), q) for p, q in PARSERS)["twin design single"]
    assert len(_arguments(single)) >= 18
    assert not any(a.nargs == argparse.REMAINDER for _, q in PARSERS for a in _arguments(q))


@pytest.mark.parametrize("path, parser", PARSERS, ids=[" ".join(p) for p, _ in PARSERS])
def test_every_argument_has_a_help_text(path, parser):
    missing = [a.option_strings[0] if a.option_strings else a.dest for a in _arguments(parser)
               if not a.help or a.help is argparse.SUPPRESS or not str(a.help).strip()]
    assert not missing, f"{' '.join(path)}: no help text for {', '.join(missing)}"
    assert len(path) == 1 or parser.description or path[-1] == "sweep" and path[-2] == "twin", \
        f"{' '.join(path)} has no description"


#: words that speak of the project's development, not of the tool
PROCESS = re.compile(r"\bissues?\b|\bthis session\b|\bhelpers?\b|\brehears|\bprevious (designer|pass|run)|"
                     r"\bwe\b|\bTODO\b|\bfor now\b", re.I)


def _texts():
    for path, parser in PARSERS:
        yield " ".join(path), "description", parser.description or ""
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for c in a._choices_actions:
                    yield " ".join(path), c.dest, c.help or ""
            elif a.help and a.help is not argparse.SUPPRESS:
                yield " ".join(path), a.dest, a.help


def test_no_help_text_speaks_of_the_development():
    bad = [f"{p} {d}: {h}" for p, d, h in _texts() if PROCESS.search(h)]
    assert not bad, "\n".join(bad)


def test_help_texts_write_units_properly():
    # micrometres as µm and degrees Celsius as °C, not "um" or a bare "C"
    bad = [f"{p} {d}: {h}" for p, d, h in _texts() if re.search(r"\bum\b|\(C\b|\d C\b", h)]
    assert not bad, "\n".join(bad)


def test_version_prints_the_package_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"twin {version('amb-twin')}"


@pytest.mark.parametrize("argv", [["design", "--help"], ["design", "single", "--help"], ["design", "sweep", "--help"],
                                  ["batch", "--help"], ["gamma", "--help"]])
def test_help_prints(argv, capsys):
    assert main(argv) == 0
    assert "usage: twin" in capsys.readouterr().out


def test_design_without_a_subcommand_is_a_single_design(monkeypatch):
    # `twin design RIG ...` stays the short form of `twin design single RIG ...`
    from twin.design import cli_single
    seen = {}
    monkeypatch.setattr(cli_single, "run", lambda a: seen.setdefault("single", a) and 0)
    parser = build_parser()
    from twin.cli import _implicit_subcommand
    argv = _implicit_subcommand(parser, ["design", "rig.toml", "--bias-a", "4.3", "--out", "o"])
    assert argv[:2] == ["design", "single"]
    a = parser.parse_args(argv)
    assert a.rig == "rig.toml" and a.bias_a == "4.3" and a.design_command == "single"
    for sub in ("sweep", "explain", "bench", "single", "--help"):
        assert _implicit_subcommand(parser, ["design", sub])[1] == sub


def test_the_batch_of_runs_is_not_named_like_the_design_sweep(capsys):
    # the old name still parses, but twin --help lists only `batch`
    parser = build_parser()
    assert parser.parse_args(["sweep", "a.toml"]).func is parser.parse_args(["batch", "a.toml"]).func
    listed = parser.format_help()
    assert re.search(r"^\s+batch\s", listed, re.M) and not re.search(r"^\s+sweep\s", listed, re.M)
