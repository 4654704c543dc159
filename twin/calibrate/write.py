"""Write calibrated values back into the hand-written rig and parameter files, comments kept.

Only the lines of changed values are rewritten: ``key = new  # calibrated for
<targets> (was <old>); <the line's old comment>``. Every file is written to a
temporary name, read back through its own validating loader, and renamed only
when all of them passed, so a failure leaves nothing half-written.
"""
from __future__ import annotations

import math
import os
import re
from pathlib import Path

from firmware_model.params import load_params
from twin.inputs.rig import load_rig

_HEADER = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")


def format_value(name: str, value: float) -> str:
    """A tunable's value as it is written (the precision the file keeps)."""
    if name.endswith("gap_m"):
        return f"{value * 1e3:.4f}e-3"
    if name.endswith("phase_deg"):
        return f"{value:.1f}"
    if "modal_damping" in name:
        return f"{value:.4f}"
    return f"{value:.4g}" if abs(value) < 1e3 else f"{value:.4e}".replace("e+0", "e").replace("e+", "e")


def rounded(name: str, value: float) -> float:
    """The value as it will read back from the file."""
    return float(format_value(name, value))


def _section_lines(lines: list[str], table: str, occurrence: int) -> tuple[int, int]:
    """``[start, end)`` line range of the ``occurrence``-th section headed ``[table]`` or ``[[table]]``."""
    seen, start = -1, None
    for i, ln in enumerate(lines):
        m = _HEADER.match(ln)
        if not m:
            continue
        if start is not None:
            return start, i
        if m.group(1) == table:
            seen += 1
            if seen == occurrence:
                start = i + 1
    if start is None:
        raise KeyError(f"[{table}] #{occurrence}")
    return start, len(lines)


def edit_line(text: str, table: str, key: str, value_text: str, note: str, occurrence: int = 0) -> str:
    """Replace ``key``'s value in a section; ``note`` goes in front of the line's old comment."""
    lines = text.splitlines(keepends=True)
    a, b = _section_lines(lines, table, occurrence)
    pat = re.compile(rf"^([ \t]*{re.escape(key)}[ \t]*=[ \t]*)([^#\n]*?)([ \t]*)(#.*)?(\n?)$")
    for i in range(a, b):
        m = pat.match(lines[i])
        if m:
            old_comment = (m.group(4) or "").lstrip("# ").strip()
            comment = f"# {note}" + (f"; {old_comment}" if old_comment else "")
            lines[i] = f"{m.group(1)}{value_text}   {comment}{m.group(5)}"
            return "".join(lines)
    raise KeyError(f"{table}.{key}")


def _old_value(text: str, table: str, key: str, occurrence: int = 0) -> str:
    lines = text.splitlines()
    a, b = _section_lines([ln + "\n" for ln in lines], table, occurrence)
    for ln in lines[a:b]:
        m = re.match(rf"^\s*{re.escape(key)}\s*=\s*([^#]*)", ln)
        if m:
            return m.group(1).strip()
    raise KeyError(f"{table}.{key}")


def rig_text(text: str, changes: dict, serves: dict) -> str:
    """The rig file's text with calibrated rig tunables (``name -> value``, file units)."""
    ratios = {}
    for name, v in changes.items():
        note = _note(name, serves)
        if m := re.fullmatch(r"rotor\.modal_damping_ratios\[(\d+)\]", name):
            ratios[int(m.group(1))] = (v, note)
        elif name == "amb.air_gap_m":
            text = edit_line(text, "amb", "air_gap_m", format_value(name, v),
                             f"{note} (was {_old_value(text, 'amb', 'air_gap_m')})")
        elif name == "pmsm.magnetic_gap_m":
            text = edit_line(text, "pmsm", "magnetic_gap_m", format_value(name, v),
                             f"{note} (was {_old_value(text, 'pmsm', 'magnetic_gap_m')})")
        elif m := re.fullmatch(r"rotor\.unbalances\[(\d+)\]\.phase_deg", name):
            k = int(m.group(1))
            text = edit_line(text, "rotor.unbalances", "phase_deg", format_value(name, v),
                             f"{note} (was {_old_value(text, 'rotor.unbalances', 'phase_deg', k)})", k)
        else:
            raise KeyError(name)
    if ratios:
        old = _old_value(text, "rotor", "modal_damping_ratios")
        vals = [float(x) for x in old.strip("[] ").split(",") if x.strip()]
        for i in sorted(ratios):
            while len(vals) <= i:
                vals.append(math.nan)
            vals[i] = ratios[i][0]
        which = "; ".join(f"[{i}] {ratios[i][1].removeprefix('calibrated ')}" for i in sorted(ratios))
        new = "[" + ", ".join(format_value("modal_damping", v) if i in ratios else f"{v:g}"
                              for i, v in enumerate(vals)) + "]"
        text = edit_line(text, "rotor", "modal_damping_ratios", new, f"calibrated {which} (was {old})")
    return text


def params_text(text: str, changes: dict, serves: dict, which: str) -> str:
    """A parameter file's text with its calibrated gains (``which``: ``low`` or ``high``)."""
    for name, v in changes.items():
        m = re.fullmatch(r"(low|high)\.position\.(upper|lower|both)\.(\w+)", name)
        if not m or m.group(1) != which:
            continue
        for side in (("upper", "lower") if m.group(2) == "both" else (m.group(2),)):
            table = f"position.{side}"
            old = _old_value(text, table, m.group(3))
            text = edit_line(text, table, m.group(3), format_value(name, v), f"{_note(name, serves)} (was {old})")
    return text


def tied_kd_text(text: str, kd_by_side: dict, kd_ratio: float) -> str:
    """The high set's Kd lines: the low set's Kd x ``kd_ratio`` (paper: -36 %)."""
    for side, v in kd_by_side.items():
        table = f"position.{side}"
        old = _old_value(text, table, "kd_a_s_per_m")
        text = edit_line(text, table, "kd_a_s_per_m", f"{v:.10g}",
                         f"calibrated: low-speed Kd x {kd_ratio:g} (paper: -36 %) (was {old})")
    return text


def _note(name: str, serves: dict) -> str:
    targets = serves.get(name) or []
    return "calibrated" + (f" for {', '.join(targets)}" if targets else "")


def write_all(files: dict) -> None:
    """Write ``path -> (text, kind)`` atomically as a group; ``kind`` is ``rig`` or ``params``.

    Each text is written to ``path.part``, validated by its loader, and the
    group is renamed into place only when every file passed.
    """
    parts = []
    try:
        for path, (text, kind) in files.items():
            path = Path(path)
            part = path.with_name(path.name + ".part")
            part.write_text(text)
            parts.append((part, path))
            # the loaders know the files by suffix-free content; read the part file itself
            (load_rig if kind == "rig" else load_params)(part)
        for part, path in parts:
            os.replace(part, path)
    finally:
        for part, _ in parts:
            if part.exists():
                part.unlink()
