"""The minimum-bias sweep (paper Section 3.3, Fig. 12): one Dask task per design (:mod:`twin.cluster`).

A finished task's files are its cache: a rerun skips every design whose ``.design.json`` exists with
the same inputs (rig text, bias, starts, seed), so an interrupted sweep resumes.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path


def bias_tag(bias_a: float) -> str:
    """``2.4 -> "opt_ib_2p4"``, ``4.0 -> "opt_ib_4p0"``, ``2.45 -> "opt_ib_2p45"`` (a design's file stem)."""
    text = f"{bias_a:.2f}"
    if text.endswith("0"):
        text = text[:-1]
    return "opt_ib_" + text.replace(".", "p")


def _source_digest() -> bytes:
    h = hashlib.sha256()
    for src in sorted(Path(__file__).parent.glob("*.py")):
        h.update(src.read_bytes())
    return h.digest()


#: the design package's source as imported (a worker's key stays that of the code it runs)
SOURCE_DIGEST = _source_digest()


def design_key(rig_text: str, bias_a: float, starts: int, seed: int, max_minutes: float | None = None) -> str:
    """Cache key of one design task: its inputs and the source of the design package (a changed method reruns)."""
    h = hashlib.sha256(rig_text.encode())
    h.update(f"{bias_a:.6f}|{starts}|{seed}|{max_minutes}".encode())
    h.update(SOURCE_DIGEST)
    return h.hexdigest()[:16]


def design_task(rig_path: str, bias_a: float, out_dir: str, starts: int, seed: int,
                max_minutes: float | None = None) -> dict:
    """One design, written to ``out_dir``; returns the record (runs on a worker)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from twin.design.procedure import design
    from twin.design.report import write_design
    from twin.rig import load_rig
    rig = load_rig(rig_path)
    name = bias_tag(bias_a)
    with open(Path(out_dir, f"{name}.log"), "w") as fh:
        r = design(rig, bias_a, name=name, starts=starts, seed=seed,
                   time_budget_s=None if max_minutes is None else 60.0 * max_minutes, log=lambda *m: (fh.write(" ".join(str(v) for v in m) + "\n"), fh.flush()))
    write_design(r, Path(out_dir), rig_source=rig_path,
                 extra={"cache_key": design_key(rig.text, bias_a, starts, seed, max_minutes)})
    d = json.loads(Path(out_dir, f"{name}.design.json").read_text())
    return {k: d.get(k) for k in ("bias_current_a", "gamma", "gamma_exact", "feasible", "Gamma_max", "Gamma_min",
                                  "wall_time_s", "cache_key")}


def cached(out_dir: Path, bias_a: float, key: str | None) -> dict | None:
    """The finished record of a design, if its files exist with the same inputs (any inputs: ``key`` None)."""
    p = Path(out_dir, f"{bias_tag(bias_a)}.design.json")
    if not p.exists():
        return None
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    if key is not None and d.get("cache_key") != key:
        return None
    return {k: d.get(k) for k in ("bias_current_a", "gamma", "gamma_exact", "feasible", "Gamma_max", "Gamma_min",
                                  "wall_time_s", "cache_key")}
