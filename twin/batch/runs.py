"""Batches of twin runs as Dask tasks (``twin batch``), e.g. the paper's four Fig. 14 run-ups side by side.

Each scenario is one task that runs ``twin run SCENARIO --out DIR --log off --quiet`` on
a worker (the same validation, files and summary as a single run). A scenario whose
``.summary.json`` already exists in the output folder is not run again, so an
interrupted batch resumes where it stopped.
"""
from __future__ import annotations

import json
from pathlib import Path


def summary_path(out_dir: Path, name: str, seed: int | None) -> Path:
    """Where ``twin run`` writes a scenario's summary."""
    stem = name if seed is None else f"{name}.seed{seed}"
    return Path(out_dir) / f"{stem}.summary.json"


def run_task(scenario_path: str, out_dir: str, seed: int | None, log: str) -> dict:
    """One run on a worker; returns the headline of its summary."""
    import contextlib
    import io

    from twin.cli import main
    argv = ["run", scenario_path, "--out", out_dir, "--log", log, "--quiet"]
    if seed is not None:
        argv += ["--seed", str(seed)]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        code = main(argv)
    if code != 0:
        raise RuntimeError(f"twin run {scenario_path} failed: {buf.getvalue().strip().splitlines()[-1:]}")
    from twin.inputs.scenario import load_scenario
    return headline(summary_path(Path(out_dir), load_scenario(scenario_path).name, seed))


def headline(path: Path) -> dict:
    """The figures a batch table shows, from a summary file."""
    s = json.loads(Path(path).read_text())
    return {"scenario": s["scenario"], "max_abs_deflection_m": s["max_abs_deflection_m"],
            "max_abs_control_current_a": s["max_abs_control_current_a"],
            "critical_speeds_rpm": s.get("critical_speeds_rpm", []), "wall_time_s": s.get("wall_time_s"),
            "summary": str(path)}
