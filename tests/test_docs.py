"""The user documents work as written: README.md and docs/*.md.

- every fenced ``python`` block runs (the blocks of one page in order, in one interpreter, like a
  notebook), and every ``bash`` / ``sh`` block marked ``<!-- runnable -->`` on the line before its
  fence runs, each in a fresh temporary folder that holds links to the repository's ``scenarios/``,
  ``firmware_model/``, ``docs/`` and ``.venv/`` (so the documents' relative paths work and nothing is
  written into the repository);
- ``docs/commands.md`` is what ``python -m twin.docs_commands`` writes from the parser today;
- every relative link of the documents points at a file that exists;
- no tracked file refers to files outside the repository, and no user-facing text (the documents,
  the help texts and the strings of ``twin/`` and ``firmware_model/``) speaks of how the project was
  developed (issue numbers, sessions, rehearsals, ...);
- the README stays one page, and its test command is the one ``.ci/run`` runs.
"""
from __future__ import annotations

import fnmatch
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
RUNNABLE = "<!-- runnable -->"
FENCE = re.compile(r"^```(\w*)\s*$")


def blocks(path: Path) -> list[dict]:
    """The fenced code blocks of a Markdown file: ``lang``, ``code``, ``line`` (1-based) and ``runnable``."""
    out, lines, i = [], path.read_text().splitlines(), 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if m and m.group(1):
            start, code = i, []
            i += 1
            while i < len(lines) and lines[i].rstrip() != "```":
                code.append(lines[i])
                i += 1
            marked = any(lines[k].strip() == RUNNABLE for k in range(max(0, start - 2), start))
            out.append({"lang": m.group(1), "code": "\n".join(code) + "\n", "line": start + 1,
                        "runnable": marked})
        i += 1
    return out


def _workdir(tmp_path: Path) -> Path:
    """A folder where the documents' relative paths resolve to the repository's files."""
    for name in ("scenarios", "firmware_model", "docs", ".venv"):
        if (ROOT / name).exists():
            (tmp_path / name).symlink_to(ROOT / name, target_is_directory=True)
    return tmp_path


def _env() -> dict:
    env = dict(os.environ)
    # the working folder is not put on sys.path: the linked firmware_model/ must not shadow the
    # installed package (it would be imported twice under two names and compiled again)
    env["PYTHONSAFEPATH"] = "1"
    env.setdefault("MPLBACKEND", "Agg")
    return env


PY_DOCS = [p for p in DOCS if any(b["lang"] == "python" for b in blocks(p))]
SHELL_BLOCKS = [(p, b) for p in DOCS for b in blocks(p) if b["lang"] in ("bash", "sh") and b["runnable"]]

_DRIVER = r'''
import json, sys, traceback
spec = json.load(open(sys.argv[1]))
ns = {"__name__": "__main__"}
for b in spec["blocks"]:
    try:
        exec(compile(b["code"], f"{spec['file']}:{b['line']}", "exec"), ns)
    except BaseException:
        print(f"block at {spec['file']} line {b['line']} failed:", file=sys.stderr)
        traceback.print_exc()
        sys.exit(1)
'''


def test_the_documents_have_runnable_blocks():
    """The runner finds what it should (a parser that found nothing would pass every test below)."""
    assert any(p.name == "README.md" for p in PY_DOCS)
    assert sum(1 for p, _ in SHELL_BLOCKS if p.name == "README.md") >= 3


@pytest.mark.parametrize("path", PY_DOCS, ids=[p.relative_to(ROOT).as_posix() for p in PY_DOCS])
def test_python_blocks_run(path, tmp_path):
    """Every ``python`` block of the page runs, the page's blocks in order in one interpreter."""
    work = _workdir(tmp_path)
    spec = work / "blocks.json"
    rel = path.relative_to(ROOT).as_posix()
    spec.write_text(json.dumps({"file": rel, "blocks": [b for b in blocks(path) if b["lang"] == "python"]}))
    driver = work / "run_blocks.py"
    driver.write_text(_DRIVER)
    r = subprocess.run([sys.executable, str(driver), str(spec)], cwd=work, env=_env(), capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, f"{rel}: a python block failed\n{r.stdout[-3000:]}\n{r.stderr[-6000:]}"


@pytest.mark.parametrize("path,block", SHELL_BLOCKS,
                         ids=[f"{p.relative_to(ROOT).as_posix()}:{b['line']}" for p, b in SHELL_BLOCKS])
def test_runnable_shell_blocks_run(path, block, tmp_path):
    """Every ``bash`` block marked runnable exits 0 (``set -e``: every line of it)."""
    if not (ROOT / ".venv" / "bin" / "twin").exists():
        pytest.skip("the documents' commands call .venv/bin/twin; no .venv in this checkout")
    work = _workdir(tmp_path)
    r = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block["code"]], cwd=work, env=_env(),
                       capture_output=True, text=True, timeout=900)
    rel = path.relative_to(ROOT).as_posix()
    assert r.returncode == 0, f"{rel}:{block['line']} failed\n{block['code']}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"


def test_block_parser_sees_markers_and_languages(tmp_path):
    """The parser itself: languages, the runnable marker (only right above a fence), line numbers."""
    md = tmp_path / "x.md"
    md.write_text("text\n<!-- runnable -->\n```bash\necho a\n```\n\n```bash\necho b\n```\n```python\nx = 1\n```\n")
    got = blocks(md)
    assert [(b["lang"], b["runnable"], b["line"]) for b in got] == [("bash", True, 3), ("bash", False, 7),
                                                                    ("python", False, 10)]
    assert got[0]["code"] == "echo a\n"


def test_commands_page_matches_the_parser():
    """docs/commands.md is the parser's current reference (regenerate: python -m twin.docs_commands)."""
    from twin.docs_commands import render
    committed = (ROOT / "docs" / "commands.md").read_text()
    assert committed == render(), ("docs/commands.md is out of date: run "
                                   "`.venv/bin/python -m twin.docs_commands > docs/commands.md`")


def test_commands_page_lists_every_subcommand():
    """Independent of the renderer: every subcommand ``twin --help`` lists has its own section."""
    from twin.cli import build_parser
    page = (ROOT / "docs" / "commands.md").read_text()
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for action in sub._choices_actions:
        assert f"`twin {action.dest}`" in page, action.dest


LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def test_relative_links_resolve():
    """Every relative link and image of README.md and docs/*.md names a file of the repository."""
    broken = []
    for p in DOCS:
        for target in LINK.findall(p.read_text()):
            if re.match(r"^[a-z]+:", target) or target.startswith("#"):
                continue
            if not (p.parent / target.split("#")[0]).exists():
                broken.append(f"{p.relative_to(ROOT)}: {target}")
    assert not broken, broken


def _tracked_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
        files = [ROOT / f for f in out.decode().split("\0") if f]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout
        files = [p for p in ROOT.rglob("*") if p.is_file() and not {".git", ".venv"} & set(p.parts)]
    return [p for p in files if p.is_file()]


def _text(p: Path) -> str | None:
    data = p.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode()
    except UnicodeDecodeError:
        return None


# written in two parts so that this file does not match itself
OUTSIDE = [re.compile(re.escape(s)) for s in ("../" + "shared", "/work/" + "shared", "PHYSICS" + ".md",
                                              "paper" + ".md")]


def test_no_file_refers_outside_the_repository():
    """No tracked text file names a file a clone does not have (the documents state such values with
    their sources instead)."""
    found = []
    for p in _tracked_files():
        text = _text(p)
        if text is None or p.resolve() == Path(__file__).resolve():
            continue
        for k, line in enumerate(text.splitlines(), 1):
            if any(rx.search(line) for rx in OUTSIDE):
                found.append(f"{p.relative_to(ROOT)}:{k}: {line.strip()[:100]}")
    assert not found, "references outside the repository:\n" + "\n".join(found[:40])


#: development-history words, for every user-facing text (code strings and comments included)
PROCESS = re.compile(r"\bissue\s*#?\d+|\b(the|this|that) issue('s)?\b|previous designer|\brehearsals\b"
                     r"|\bthis (pass|round|session)('s)?\b|\b(previous|earlier) (session|round)s?\b"
                     r"|\blead's\b|\bfresh[- ]clone rehearsal", re.IGNORECASE)
#: and, in the documents only, words that name the project's own workflow
PROCESS_DOCS = re.compile(r"\b(this|last|previous|earlier|later|next|one|a) sessions?\b|\bsessions? (before|ago|later)\b"
                          r"|\bsession's start\b|\bhelpers?\b|\bagents?\b", re.IGNORECASE)


def _user_facing() -> list[tuple[Path, bool]]:
    out = [(p, True) for p in DOCS]
    if (ROOT / "CHANGELOG.md").exists():
        out.append((ROOT / "CHANGELOG.md", True))
    for top, exts in (("twin", (".py", ".md")), ("firmware_model", (".py", ".md", ".toml")),
                      ("scenarios", (".toml", ".md"))):
        out += [(p, False) for p in sorted((ROOT / top).rglob("*")) if p.suffix in exts and p.is_file()]
    return out


def test_no_development_history_in_user_facing_text():
    """The documents, help texts and module strings say what the twin does, not how it came to be."""
    found = []
    for p, is_doc in _user_facing():
        for k, line in enumerate(p.read_text().splitlines(), 1):
            m = PROCESS.search(line) or (PROCESS_DOCS.search(line) if is_doc else None)
            if m:
                found.append(f"{p.relative_to(ROOT)}:{k}: {m.group(0)!r} in {line.strip()[:90]}")
    assert not found, "process words in user-facing text:\n" + "\n".join(found[:40])


def test_process_word_patterns_catch_what_they_should():
    """The patterns match the phrases they are for and leave the technical uses alone."""
    for s in ("issue 16's rule", "as the issue asks", "the last six rehearsals", "the previous designer",
              "after this round's changes", "in the previous session"):
        assert PROCESS.search(s), s
    for s in ("a product issued in step s", "the multiplier issue slot", "every round of the iteration",
              "the last round (--max-rounds) is done", "refine passes", "a real-time rehearsal on a host"):
        assert not PROCESS.search(s), s
    assert PROCESS_DOCS.search("the session's start") and PROCESS_DOCS.search("a session later")
    assert PROCESS_DOCS.search("measured in the last session") and PROCESS_DOCS.search("other agents")
    assert not PROCESS_DOCS.search("the possession") and not PROCESS_DOCS.search("end the session when idle")


def test_readme_is_one_page():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250, len(lines)


def test_readme_test_command_is_the_one_ci_runs():
    """``.ci/run`` runs the README's set-up and test commands (install options aside)."""
    readme = (ROOT / "README.md").read_text()
    setup = next(b for b in blocks(ROOT / "README.md") if b["lang"] == "bash")["code"].splitlines()
    test_cmd = next(line for line in setup if "pytest" in line).strip()
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_cmd in ci, f"README's test command {test_cmd!r} is not what .ci/run runs"
    assert "pip install" in readme and "'.[test]'" in ci


def test_input_reference_lists_every_key_the_readers_read():
    """Every key the rig, scenario and controller readers read from the shipped files is on
    docs/rig-and-scenarios.md (regenerate: python -m twin.docs_inputs)."""
    from twin.docs_inputs import collect
    page = (ROOT / "docs" / "rig-and-scenarios.md").read_text()
    missing = sorted({key for (_, key) in collect() if f"| `{key}` |" not in page})
    assert not missing, ("docs/rig-and-scenarios.md lacks keys the readers read (run "
                         f"`.venv/bin/python -m twin.docs_inputs > docs/rig-and-scenarios.md`): {missing}")


def test_input_reference_units_follow_the_key_suffixes():
    """The unit column comes from the key name's suffix: spot checks against the file format's rule."""
    from twin.docs_inputs import unit_of
    assert unit_of("rotor.elements[].length_m") == "m"
    assert unit_of("amb.pole_area_m2") == "m^2"
    assert unit_of("supports[].stiffness_n_per_m") == "N/m"
    assert unit_of("position.upper.kd_a_s_per_m") == "A s/m"
    assert unit_of("thermal.ambient_c") == "°C"
    assert unit_of("rotor.unbalances[].unbalance_g_mm") == "g mm"
    assert unit_of("amb.force_derating") == ""


def test_readme_results_are_the_shipped_results():
    """The README's "Results at a glance" quotes the shipped result files, not numbers typed once."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Results at a glance"):text.index("## Where to read on")]
    load = lambda rel: json.loads((ROOT / rel).read_text())  # noqa: E731
    runup = load("docs/runups/runup_0_30k.summary.json")
    first, third = runup["critical_speeds_rpm"][0], runup["critical_speeds_rpm"][-1]
    defl = runup["max_abs_deflection_m"]
    sweep, diag = load("docs/design/sweep.json"), load("docs/design/diagonal/sweep.json")
    gmax = np.array([np.inf if v is None else v for v in sweep["Gamma_max"]])
    dmax = np.array([np.inf if v is None else v for v in diag["Gamma_max"]])
    plan = {b["bias_current_a"]: b for b in load("docs/thermal/plan.json")["biases"]}
    expected = [
        f"{first:,.0f} rpm", f"(critical {third:,.0f} rpm)",
        f"largest {1e6 * defl['node8_touchdown_lower']:.0f} um of 200 um",
        f"{gmax.min():.3f} at {sweep['bias_current_a'][int(gmax.argmin())]:g} A",
        f"{diag['min_feasible_bias_a']:g}-{diag['max_feasible_bias_a']:g} A",
        f"{dmax.min():.3f} at {diag['bias_current_a'][int(dmax.argmin())]:g} A",
        f"| {plan[2.6]['t15k_whole_s']:.0f} s (predicted) |",
    ]
    missing = [e for e in expected if e not in section]
    assert not missing, f"README results differ from the shipped files: {missing}"


def test_readme_results_campbell_matches_the_model():
    """The Fig. 3 row: the reference rig's standstill frequencies and critical speeds, recomputed."""
    from twin.analysis.campbell import run_campbell
    from twin.inputs.rig import load_rig
    text = (ROOT / "README.md").read_text()
    res = run_campbell(load_rig(ROOT / "scenarios" / "rigs" / "reference.toml"), np.linspace(0.0, 30_000.0, 31))
    f0 = sorted({round(m.frequency_hz, 1) for m in res.modes[0]})[:4]
    assert ", ".join(f"{f:.1f}" for f in f0) + " Hz" in text, f0
    crit = ", ".join(f"{c:,.0f}" for c in res.critical_speeds_rpm)
    assert f"({crit} rpm below it)" in text, crit


def test_every_shipped_scenario_is_listed():
    """docs/simulator.md's table names every scenario file shipped in scenarios/ (a glob like
    ``runup_opt_ib_*.toml`` counts for the files it covers)."""
    page = (ROOT / "docs" / "simulator.md").read_text()
    names = re.findall(r"`(?:scenarios/)?([\w*./-]+\.toml)`", page)
    unlisted = []
    for p in sorted((ROOT / "scenarios").glob("*.toml")) + sorted((ROOT / "scenarios" / "faults").glob("*.toml")):
        rel = p.relative_to(ROOT / "scenarios").as_posix()
        if not any(fnmatch.fnmatch(rel, n) or fnmatch.fnmatch(p.name, n) for n in names):
            unlisted.append(rel)
    assert not unlisted, f"scenarios docs/simulator.md does not list: {unlisted}"
