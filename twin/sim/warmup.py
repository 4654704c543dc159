"""Compile the tick loop's callees on a second core while a first run builds its model and compiles the loop.

A first run after an install (or after an edit of the firmware or the kernel) compiles the tick loop
(:func:`twin.sim.kernel.run_ticks`) into numba's on-disk cache: 35-50 s of CPU on the 2-core development
machine, of which the functions it calls are more than half: the bit-exact firmware step
(:func:`firmware_model.kernel.fw_step`, compiled on its own as ``twin.sim.kernel._fw_step_call``), the AMB
network of both bearings, the contact forces and the float reference controller. :func:`start` begins
those in a second process (``python -m twin.sim.warmup RIG``) before the run builds its model, in the
order that keeps ahead of the run (the loop reaches the firmware first), then the AMB rotor-loss meter's
kernels (:mod:`twin.thermal.rotorloss`, needed after the first block). The run, on reaching one of them,
waits for its cache entry under :mod:`twin.jitcache`'s inter-process lock and loads it instead of
compiling it again; one the second process has not begun yet it compiles itself (the other then loads
it). With a warm cache, one core, or ``AMB_TWIN_WARMUP=0`` in the environment, nothing is started.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np


def fw_step_arguments() -> tuple:
    """Arrays of the types the tick loop passes to the firmware step: registers, state, counters, ADC
    codes, duty codes (as :func:`twin.sim.runner.make_data` allocates them)."""
    from firmware_model.kernel import make_counters, make_state
    from firmware_model.regmap import NREG
    return (np.zeros(NREG, np.int64), make_state(), make_counters(), np.zeros(8, np.int64), np.zeros(4, np.int64))


def fw_step_signature() -> tuple:
    """The numba signature of ``_fw_step_call`` in the tick loop."""
    from numba import typeof
    return tuple(typeof(a) for a in fw_step_arguments())


def callee_signatures() -> list[tuple[str, tuple]]:
    """``(name, numba signature)`` of the tick loop's compiled callees in ``twin.sim.kernel``, in the
    order the second process compiles them (the types :func:`twin.sim.kernel.run_ticks` passes)."""
    from numba import types
    a1 = types.Array(types.float64, 1, "C")
    a2 = types.Array(types.float64, 2, "C")
    f = types.float64
    return [("_fw_step_call", fw_step_signature()),
            ("_amb_force_pair_call", (a1,) + (f,) * 10),
            ("_contact_forces_call", (a2, a2, a2, a1, a1, a1, a1, a2, a1, a1, a1, a1) + (f,) * 5),
            ("_float_step_call", (a1, a1, types.Array(types.int64, 1, "C"), a1))]


def _cold() -> bool:
    """True unless numba's cache holds an index of the firmware step.

    Looked up by its file name (``kernel._fw_step_call-LINE.pyXY.nbi``, beside the sources or under
    ``NUMBA_CACHE_DIR``) rather than by asking numba: that would import the kernel first, the 4-5 s of
    imports the second process is there to overlap. A stale index after an edit of the kernel reads as
    warm (no second process; the run compiles everything itself, as without it).
    """
    pattern = "kernel._fw_step_call-*.nbi"
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if cache:
        return not any(Path(cache).rglob(pattern))
    return not any((Path(__file__).resolve().parent / "__pycache__").glob(pattern))


class Warmup:
    """The background compile (or nothing); :meth:`close` ends it if it still runs."""

    def __init__(self, proc: subprocess.Popen | None = None):
        self.proc = proc

    @property
    def started(self) -> bool:
        return self.proc is not None

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()  # numba writes its cache files by atomic renames: nothing is left half-written
            self.proc.wait()
        self.proc = None


def start(rig_path) -> Warmup:
    """Start the compile of the tick loop's callees and of ``rig_path``'s rotor-loss meter in a second
    process if the cache is cold and a second core exists."""
    if (os.cpu_count() or 1) < 2 or os.environ.get("AMB_TWIN_WARMUP", "1") == "0" \
            or os.environ.get("NUMBA_DISABLE_JIT", "0") != "0" or not _cold():
        return Warmup()
    proc = subprocess.Popen([sys.executable, "-m", "twin.sim.warmup", str(rig_path)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return Warmup(proc)


def meter_warmup(rig_path) -> None:
    """Compile the rotor-loss meter's kernels as a run does: one short block of samples at standstill."""
    from twin.inputs.rig import load_rig
    from twin.sim.state import METER_COLS
    from twin.thermal.rotorloss import DECIMATION, RotorLossMeter
    rig = load_rig(rig_path)
    meter = RotorLossMeter.for_rig(rig, 1.0 / rig.amplifier.main_cycle_hz)
    if meter is not None:
        rows = np.zeros((2, METER_COLS))
        rows[:, 9:11] = 1.0  # a bias current (A) in both bearings
        meter.samples(rows, 2 * DECIMATION)


def main(argv=None) -> int:
    from twin.sim import kernel as kn
    argv = sys.argv[1:] if argv is None else argv
    for name, sig in callee_signatures():
        getattr(kn, name).compile(sig)
    if argv:
        meter_warmup(argv[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
