"""The model's value of every target quantity, from the linear closed loop (no time simulation).

* ``sensitivity_peak_db``: peak over frequency of ``|S_ii(j w)|`` (paper Eq. 7,
  :mod:`twin.analysis.closedloop`) of one controller set at one speed, on a log grid
  1 Hz - 3 kHz refined around the maximum.
* 1x quantities: the steady-state forward unbalance response over speed
  (:mod:`twin.analysis.unbalance_response`) with the run-up's controller schedule,
  on a 20 rpm grid below the switch speed and 100 rpm above it.

  - ``peak_speed_rpm``: speed of the largest local maximum of a location's 1x
    amplitude in a speed range (the largest value if it has none), refined by a parabola through log amplitude at the three
    grid points around it (so that it varies smoothly with the tunables);
  - ``amplitude``: 1x amplitude at a speed (um for deflections, A for currents);
  - ``amplitude_ratio_at_peak``: ratio of two locations' 1x amplitudes at the
    peak of a third;
  - ``peak_prominence``: that peak over the higher of the lowest values
    between it and higher ground (or the range end) on either side; the run
    summary's critical-speed detection (:func:`twin.sim.runner.critical_speeds_from_sync`)
    counts a peak of prominence >= 1.5;
  - ``peak_share``: that peak over the location's largest 1x at any speed
    (the run summary ignores peaks below 5 % of it);
  - ``max_peak_prominence``: the largest prominence of any interior local
    maximum in a range, over all locations, outside an optional excluded
    band ("no critical speed in the range" apart from a stator mode).

Closed-loop stability is checked per set over the speeds it is used at (and
at 0 rpm for the high set, where the paper measures S_ii).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from twin.calibrate.model import Setup, get_value, is_phase
from twin.analysis.unbalance_response import CURRENTS, LOCATIONS, influence_coefficients, loop_at_bias

LOW_STEP_RPM = 20.0
HIGH_STEP_RPM = 100.0
MIN_SPEED_RPM = 200.0
_S_FREQS_HZ = np.logspace(0.0, math.log10(3000.0), 240)
#: tunables of one controller set (``low.position.lower.kd_a_s_per_m``): they change only that set's loop
_SET_PREFIXES = ("low.", "high.")


def speed_grid(setup: Setup, top_rpm: float) -> np.ndarray:
    """Evaluation speeds (rpm): fine below the switch speed, coarser above."""
    lo = np.arange(MIN_SPEED_RPM, setup.switch_rpm, LOW_STEP_RPM)
    hi = np.arange(setup.switch_rpm, top_rpm + 0.5 * HIGH_STEP_RPM, HIGH_STEP_RPM)
    return np.concatenate([lo, hi])


def _sensitivity_peak_db(loop, omega_rad_s: float, channel: int) -> float:
    """Peak of ``|S_ii|`` (dB) of one channel: noise ``n[i]`` -> measured ``y_meas[i]``."""
    cl = loop.cl0
    A = loop.A0 + omega_rad_s * loop.Ag
    b = cl.B[:, cl.input_labels.index(f"n[{channel}]")]
    row = cl.output_labels.index(f"y_meas[{channel}]")
    c, d = cl.C[row], cl.D[row, cl.input_labels.index(f"n[{channel}]")]
    Ab, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    bb, cb = b / sc, c * sc
    eye = np.eye(A.shape[0])

    def gain(freqs):
        return np.array([abs(cb @ np.linalg.solve(2j * np.pi * f * eye - Ab, bb) + d) for f in freqs])

    g = gain(_S_FREQS_HZ)
    k = int(np.argmax(g))
    fine = np.linspace(_S_FREQS_HZ[max(k - 1, 0)], _S_FREQS_HZ[min(k + 1, len(g) - 1)], 41)
    return float(20 * np.log10(max(g.max(), gain(fine).max())))


def _peak_index(a: np.ndarray, sel: np.ndarray) -> int:
    """Index of the largest interior local maximum of ``a`` where ``sel``; the largest value if there is none."""
    idx = np.flatnonzero(sel)
    inner = [k for k in idx[1:-1] if a[k] > a[k - 1] and a[k] >= a[k + 1]]
    if inner:
        return int(max(inner, key=lambda k: a[k]))
    return int(idx[np.argmax(a[idx])])


def _refine(speeds: np.ndarray, a: np.ndarray, k: int) -> float:
    """Vertex of the parabola through log a at k-1, k, k+1 (equal spacing), else the grid speed."""
    if k == 0 or k == len(a) - 1 or not np.all(a[k - 1:k + 2] > 0):
        return float(speeds[k])
    h = speeds[k + 1] - speeds[k]
    if not math.isclose(speeds[k] - speeds[k - 1], h):
        return float(speeds[k])
    y0, y1, y2 = np.log(a[k - 1:k + 2])
    den = y0 - 2 * y1 + y2
    if den >= 0:
        return float(speeds[k])
    return float(speeds[k] + np.clip(0.5 * h * (y0 - y2) / den, -h, h))


def prominence(a: np.ndarray, k: int, lo: int, hi: int) -> float:
    """Peak ``a[k]`` over the higher of the lowest values between it and higher ground in ``[lo, hi]``."""
    left, right = a[lo:k][::-1], a[k + 1:hi + 1]

    def low(side):
        if side.size == 0:
            return a[k]
        higher = np.flatnonzero(side > a[k])
        return side[:higher[0]].min() if higher.size and higher[0] > 0 else (a[k] if higher.size else side.min())

    return float(a[k] / max(low(left), low(right)))


@dataclass
class Response:
    """What one setup gives: stability, the 1x response over speed, and its sensitivity peaks."""
    speeds_rpm: np.ndarray
    amp: dict            # location -> (ns,) 1x amplitude, m or A
    max_real_pole: dict  # set name -> largest real part of the closed-loop poles (1/s)
    loops: dict


class Evaluator:
    """Computes target quantities; caches the closed loops per non-phase tunable values."""

    def __init__(self, targets, tunable_names, *, top_rpm: float | None = None):
        self.targets = tuple(targets)
        self.names = tuple(tunable_names)
        tops = [t.range_rpm[1] for t in self.targets if t.range_rpm[1] > 0] + [t.speed_rpm for t in self.targets]
        self.top_rpm = top_rpm or max(30000.0, *tops)
        self._cache: dict = {}
        self._set_cache: dict = {}

    def _loops(self, setup: Setup):
        # within one calibration only the tunables change the closed loop; the rotor's identity guards
        # against an evaluator reused for another rig
        key = (tuple(get_value(setup, n) for n in self.names if not is_phase(n)), id(setup.rig.rotor.elements))
        hit = self._cache.get(key)
        if hit is None:
            # each set's loop (and its stability) is kept per rig state and set values: a tunable of one
            # set (a finite-difference step of the fit) leaves the other set's loop as it was
            rig_key = (tuple(get_value(setup, n) for n in self.names
                             if not is_phase(n) and not n.startswith(_SET_PREFIXES)),
                       id(setup.rig.rotor.elements), setup.switch_rpm)
            w_sets = {"low": np.linspace(0.0, setup.switch_rpm, 4) * np.pi / 30,
                      "high": np.concatenate([[0.0], np.linspace(setup.switch_rpm, self.top_rpm, 6)]) * np.pi / 30}
            loops, poles, sens = {}, {}, {}
            for name, ps in (("low", setup.low), ("high", setup.high)):
                skey = (name, rig_key, ps)
                if skey not in self._set_cache:
                    if len(self._set_cache) > 64:
                        self._set_cache.clear()
                    loop = loop_at_bias(setup.rig, ps)
                    # (the loop, its stability, its sensitivity peaks per channel and speed)
                    self._set_cache[skey] = (loop, max(loop.max_real_pole(w) for w in w_sets[name]), {})
                loops[name], poles[name], sens[name] = self._set_cache[skey]
            speeds = speed_grid(setup, self.top_rpm)
            ic = influence_coefficients(loops, lambda s: "low" if s < setup.switch_rpm else "high", speeds)
            hit = (loops, ic, poles, sens)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = hit
        return hit

    def response(self, setup: Setup) -> Response:
        """Stability and the 1x response of a setup (with its unbalance phases)."""
        loops, ic, poles, _ = self._loops(setup)
        ub = setup.rig.rotor.unbalances
        a = ic.amplitude([u.unbalance_kg_m for u in ub], [u.phase_rad for u in ub])
        return Response(ic.speeds_rpm, {loc: a[i] for i, loc in enumerate(LOCATIONS)}, poles, loops)

    def metrics(self, setup: Setup) -> tuple[list[float], Response]:
        """The model value of every target (display units), and the response it came from.

        BLAS runs single-threaded here: the many small (~150 x 150) solves are
        10x slower with OpenBLAS threads on a loaded 2-core machine.
        """
        with threadpool_limits(1):
            return self._metrics(setup)

    def _metrics(self, setup: Setup):
        r = self.response(setup)
        sens = self._loops(setup)[3]
        out = []
        for t in self.targets:
            out.append(self._metric(t, r, sens))
        return out, r

    def _metric(self, t, r: Response, sens) -> float:
        sp = r.speeds_rpm
        if t.quantity == "sensitivity_peak_db":
            cache, k = sens[t.controller], (t.channel, t.speed_rpm)
            if k not in cache:
                ch = 0 if t.channel == "upper" else 2
                cache[k] = _sensitivity_peak_db(r.loops[t.controller], t.speed_rpm * np.pi / 30, ch)
            return cache[k]
        sel = (sp >= t.range_rpm[0]) & (sp <= t.range_rpm[1])

        def scaled(loc):
            return r.amp[loc] if loc in CURRENTS else r.amp[loc] * 1e6

        if t.quantity == "amplitude":
            return float(np.interp(t.speed_rpm, sp, scaled(t.location)))
        if t.quantity == "peak_speed_rpm":
            a = r.amp[t.location]
            return _refine(sp, a, _peak_index(a, sel))
        if t.quantity == "amplitude_ratio_at_peak":
            a = r.amp[t.peak_of]
            s = _refine(sp, a, _peak_index(a, sel))
            return float(np.interp(s, sp, r.amp[t.location]) / np.interp(s, sp, r.amp[t.over]))
        idx = np.flatnonzero(sel)
        lo, hi = int(idx[0]), int(idx[-1])
        if t.quantity == "peak_prominence":
            a = r.amp[t.location]
            return prominence(a, _peak_index(a, sel), lo, hi)
        if t.quantity == "peak_share":
            a = r.amp[t.location]
            return float(a[_peak_index(a, sel)] / a.max())
        if t.quantity == "max_peak_prominence":
            best = 1.0
            for loc in LOCATIONS:
                a = r.amp[loc]
                for k in range(lo + 1, hi):
                    if t.exclude_rpm and t.exclude_rpm[0] <= sp[k] <= t.exclude_rpm[1]:
                        continue
                    if a[k] > a[k - 1] and a[k] >= a[k + 1]:
                        best = max(best, prominence(a, k, lo, hi))
            return best
        raise KeyError(t.quantity)
