"""Calibration tables: target / paper / before / after / residual, as text, markdown and JSON."""
from __future__ import annotations

import json
from pathlib import Path

from twin.calibrate.targets import QUANTITIES, Calibration


def _unit(t) -> str:
    u = QUANTITIES[t.quantity][1]
    if u == "um|A":
        return "A" if t.location.startswith("current") else "um"
    return u


def rows(cal: Calibration, before: list[float], after: list[float] | None) -> list[dict]:
    """One dict per target: name, source, unit, paper value, before/after, residual, met."""
    out = []
    for i, t in enumerate(cal.targets):
        row = {"target": t.name, "source": t.source, "unit": _unit(t), "paper": t.wanted(),
               "compare": t.compare, "value": t.value, "tolerance": t.tolerance,
               "before": before[i], "residual_before": t.residual(before[i]), "met_before": t.met(before[i])}
        if after is not None:
            row.update(after=after[i], residual_after=t.residual(after[i]), met_after=t.met(after[i]))
        out.append(row)
    return out


def tunable_rows(cal: Calibration, before: list[float], after: list[float], serves: dict) -> list[dict]:
    """One dict per tunable: name, bounds, before/after, the targets it serves most."""
    return [{"tunable": u.name, "lo": u.lo, "hi": u.hi, "before": b, "after": a, "serves": serves.get(u.name, []),
             "reason": u.reason} for u, b, a in zip(cal.tunables, before, after)]


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def text_table(target_rows: list[dict], tun_rows: list[dict] | None = None) -> str:
    """Terminal table."""
    has_after = "after" in target_rows[0]
    head = f"{'target':44s} {'unit':>4s} {'paper':>16s} {'before':>10s}" + (
        f" {'after':>10s} {'residual':>9s} met" if has_after else f" {'residual':>9s} met")
    lines = [head, "-" * len(head)]
    for r in target_rows:
        if has_after:
            lines.append(f"{r['target']:44s} {r['unit']:>4s} {r['paper']:>16s} {_fmt(r['before']):>10s} "
                         f"{_fmt(r['after']):>10s} {r['residual_after']:9.2f} {'yes' if r['met_after'] else 'NO'}")
        else:
            lines.append(f"{r['target']:44s} {r['unit']:>4s} {r['paper']:>16s} {_fmt(r['before']):>10s} "
                         f"{r['residual_before']:9.2f} {'yes' if r['met_before'] else 'NO'}")
    if tun_rows:
        lines += ["", f"{'tunable':40s} {'bounds':>22s} {'before':>10s} {'after':>10s}  serves most", "-" * 100]
        for r in tun_rows:
            lines.append(f"{r['tunable']:40s} {'[' + _fmt(r['lo']) + ', ' + _fmt(r['hi']) + ']':>22s} "
                         f"{_fmt(r['before']):>10s} {_fmt(r['after']):>10s}  {', '.join(r['serves'])}")
    return "\n".join(lines)


def markdown(cal: Calibration, target_rows: list[dict], tun_rows: list[dict] | None, notes: list[str]) -> str:
    """Markdown report: targets with their sources, tunables, notes."""
    md = [f"# Calibration `{cal.name}`", "", f"Calibration file: `{cal.source}`", ""]
    has_after = "after" in target_rows[0]
    md += ["| target | paper | unit | before | " + ("after | residual | met |" if has_after else "residual | met |"),
           "| --- | --- | --- | --- | " + ("--- | --- | --- |" if has_after else "--- | --- |")]
    for r in target_rows:
        if has_after:
            md.append(f"| {r['target']} | {r['paper']} | {r['unit']} | {_fmt(r['before'])} | {_fmt(r['after'])} | "
                      f"{r['residual_after']:.2f} | {'yes' if r['met_after'] else '**no**'} |")
        else:
            md.append(f"| {r['target']} | {r['paper']} | {r['unit']} | {_fmt(r['before'])} | "
                      f"{r['residual_before']:.2f} | {'yes' if r['met_before'] else '**no**'} |")
    md += ["", "Sources:", ""] + [f"- `{r['target']}`: {r['source']}" for r in target_rows]
    if tun_rows:
        md += ["", "| tunable | bounds | before | after | serves most | why tunable |", "| --- | --- | --- | --- | --- | --- |"]
        for r in tun_rows:
            md.append(f"| `{r['tunable']}` | [{_fmt(r['lo'])}, {_fmt(r['hi'])}] | {_fmt(r['before'])} | "
                      f"{_fmt(r['after'])} | {', '.join(r['serves'])} | {r['reason']} |")
    if notes:
        md += [""] + [f"- {n}" for n in notes]
    return "\n".join(md) + "\n"


def write_reports(directory: Path, cal: Calibration, target_rows, tun_rows, extra: dict, notes: list[str]) -> list[Path]:
    """``DIR/<name>.calibration.json`` and ``.md``; returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    js = directory / f"{cal.name}.calibration.json"
    md = directory / f"{cal.name}.calibration.md"
    js.write_text(json.dumps({"calibration": cal.name, "source": cal.source, "targets": target_rows,
                              "tunables": tun_rows or [], **extra}, indent=1))
    md.write_text(markdown(cal, target_rows, tun_rows, notes))
    return [js, md]
