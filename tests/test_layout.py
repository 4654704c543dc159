"""The house: no import circle in ``twin/`` and ``firmware_model/``; the layout table of docs/layout.md matches the tree."""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("twin", "firmware_model")


def _modules() -> dict[str, Path]:
    mods = {}
    for top in PACKAGES:
        for p in (ROOT / top).rglob("*.py"):
            name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = p
    return mods


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (at any depth of the file, lazy imports included)."""
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
        out = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                    base = ".".join(parts + ([node.module] if node.module else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            out |= {t for t in targets if t in mods and t != name}
        graph[name] = out
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as a list of modules (first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            # a package's __init__ is imported with each of its submodules: not an arrow back up
            if n.startswith(m + "."):
                continue
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                c = visit(m)
                if c:
                    return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            c = visit(n)
            if c:
                return c
    return None


def test_the_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"p": set(), "p.x": {"p"}}) is None  # a module importing its package's face


def test_no_import_circle():
    assert find_cycle(import_graph()) is None


def test_commands_live_in_their_packages():
    """Every ``register(subparsers)`` module is a package's ``cli.py``, and ``twin/cli.py`` lists exactly them."""
    text = (ROOT / "twin" / "cli.py").read_text()
    block = text[text.index("_REGISTRARS = ("):]
    listed = set(re.findall(r'"((?:twin|firmware_model)(?:\.\w+)+)"', block[:block.index(")")]))
    registrars = {name for name, p in _modules().items()
                  if "def register(" in p.read_text() and name != "twin.cli"}
    assert all(n.endswith(".cli") for n in registrars), registrars
    # a subpackage's commands may hang under its parent's (firmware_model.rtl.cli under `twin firmware`)
    graph = import_graph()
    nested = {m for n in listed for m in graph[n] if m.endswith(".cli") and m.startswith(n.removesuffix("cli"))}
    assert registrars == listed | nested
    assert not list((ROOT / "twin").glob("*_cli.py"))


def test_readme_layout_table_matches_the_tree():
    """Every path in the "What is here" table of docs/layout.md exists, and every module of ``twin/`` is named by it
    (or its package)."""
    layout = (ROOT / "docs" / "layout.md").read_text()
    table = layout[layout.index("## What is here"):]
    # the paths of the table's rows (the text above it names `twin/` itself, which would cover everything)
    rows = "\n".join(line for line in table.splitlines() if line.startswith("|"))
    paths = set(re.findall(r"`((?:twin|firmware_model|scenarios)/[\w/.]*)`", rows))
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, f"docs/layout.md names paths that do not exist: {missing}"
    unnamed = []
    for p in (ROOT / "twin").rglob("*.py"):
        rel = p.relative_to(ROOT).as_posix()
        if p.name == "__init__.py" or p.parent == ROOT / "twin":
            continue  # package faces, and the shared root modules the text above the table names
        if rel not in paths and not any(rel.startswith(d) for d in paths if d.endswith("/")):
            unnamed.append(rel)
    assert not unnamed, f"modules the layout table of docs/layout.md does not name: {sorted(unnamed)}"
