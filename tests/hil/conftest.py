"""Shared pieces of the HIL tests: a reference controller in its own process, reference runs in process."""
from __future__ import annotations

import contextlib
import dataclasses
import itertools
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCN = ROOT / "scenarios"
PARAMS = ROOT / "firmware_model" / "params"
_names = itertools.count()


def shm_url() -> str:
    return f"shm://pytest-{os.getpid()}-{next(_names)}"


def udp_url() -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"udp://127.0.0.1:{s.getsockname()[1]}"


@contextlib.contextmanager
def controller(url: str, params: Path, *extra: str, rtl: bool = False):
    """``twin hil-controller`` in its own process; yields the process (its report: ``.report``)."""
    cmd = [sys.executable, "-m", "twin.cli", "hil-controller", "--listen", url, "--rtl" if rtl else "--firmware",
           str(params), "--accept-timeout-s", "300", "--idle-timeout-s", "30", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        line = proc.stdout.readline()
        assert "listening at" in line, line + proc.stdout.read()
        yield proc
        proc.report = proc.stdout.read()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


class Collector:
    """A log writer for simulate/run_hil that keeps the duty codes of every tick."""

    def __init__(self):
        self.duty, self.extra, self.trace = [], {}, []

    def __call__(self, out, first, n, model):
        self.duty.append(out.log_duty[:n].copy())
        if "hil_trace" in self.extra:    # the HIL runner's per-tick trace of this block
            self.trace.append(self.extra["hil_trace"].copy())

    @property
    def flags(self) -> np.ndarray:
        return np.concatenate(self.trace)[:, 0]

    @property
    def codes(self) -> np.ndarray:
        return np.concatenate(self.duty) if self.duty else np.zeros((0, 4), np.int64)


def load(name: str):
    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario
    scn = dataclasses.replace(load_scenario(SCN / name), log="full")
    return scn, load_rig(scn.rig_path)


@pytest.fixture(scope="session")
def reference_runs():
    """In-process runs (the built-in firmware) of the scenarios the HIL tests replay, cached per session."""
    cache = {}

    def get(name: str, ticks: int):
        if (name, ticks) not in cache:
            from twin.sim.runner import simulate
            scn, rig = load(name)
            col = Collector()
            res = simulate(scn, rig=rig, log_writer=col, progress=False, max_ticks=ticks)
            cache[name, ticks] = (col.codes, res.summary["fixed_point_counters"], res)
        return cache[name, ticks]
    return get


def run_hil(name: str, url: str, ticks: int, **settings):
    """``twin.hil.runner.run_hil`` on a scenario with the duty codes collected."""
    from twin.hil.port import PortSettings
    from twin.hil.runner import run_hil as _run
    from twin.hil.url import parse_url
    scn, rig = load(name)
    col = Collector()
    res = _run(scn, rig, parse_url(url), PortSettings(**{"connect_s": 120.0, **settings}), log_writer=col,
               progress=False, max_ticks=ticks)
    res.collector = col
    return col.codes, res
