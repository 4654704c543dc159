"""Least-squares calibration of a setup's tunables against a calibration file's targets.

Minimises ``sum r_i^2`` (``scipy.optimize.least_squares``, trust-region
reflective, bounds from the file) over the tunables scaled to ``[0, 1]``
between their bounds, with the residuals

* per target, ``weight (model - value)/tolerance`` (one-sided for the bounds:
  zero when met), :meth:`twin.calibrate.targets.Target.residual`;
* per controller set, a stability penalty ``10 max(0, p + 0.5)/0.5`` on the
  largest real part ``p`` (1/s) of the closed-loop poles over its speeds;
* per tunable, a prior ``prior_weight (v - v_start)/prior_sigma`` that keeps
  values the targets do not determine where they started (Tikhonov
  regularisation; it also keeps the AMB air gap near the paper's nominal).

The Jacobian is by forward differences of 1 % of each tunable's range.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from twin.calibrate.evaluate import Evaluator
from twin.calibrate.model import Setup, get_value, is_phase, set_value, tie_kd
from twin.calibrate.targets import Calibration

_STABILITY_MARGIN = 0.5


@dataclass
class Fit:
    """A calibration's outcome."""
    before: Setup
    after: Setup
    values_before: list[float]
    values_after: list[float]
    metrics_before: list[float]
    metrics_after: list[float]
    poles_before: dict
    poles_after: dict
    serves: dict           # tunable name -> names of the targets it moves most
    cost_before: float
    cost_after: float
    nfev: int
    message: str


def apply(setup: Setup, cal: Calibration, values) -> Setup:
    """The setup with these tunable values (file units), the Kd tie applied."""
    for u, v in zip(cal.tunables, values):
        setup = set_value(setup, u.name, float(v))
    return tie_kd(setup, cal.kd_high_over_low)


def residuals(ev: Evaluator, cal: Calibration, setup: Setup, values, start_values) -> tuple[np.ndarray, list, dict]:
    """Residual vector, the target metrics and the closed-loop pole maxima."""
    s = apply(setup, cal, values)
    m, r = ev.metrics(s)
    res = [t.residual(v) for t, v in zip(cal.targets, m)]
    res += [10.0 * max(0.0, p + _STABILITY_MARGIN) / _STABILITY_MARGIN for p in r.max_real_pole.values()]
    res += [cal.prior_weight * (v - v0) / u.prior_sigma for u, v, v0 in zip(cal.tunables, values, start_values)]
    return np.asarray(res, float), m, r.max_real_pole


def calibrate(setup: Setup, cal: Calibration, *, max_evals: int = 400, progress: bool = True,
              evaluator: Evaluator | None = None, phase_starts: int = 8, seed: int = 0) -> Fit:
    """Fit the tunables of ``cal`` on ``setup`` (start: the setup's own values, clipped to the bounds).

    Two stages: the unbalance phases alone from ``phase_starts`` starting
    points (the given phases and random ones; cheap, the closed loop does not
    change), then all tunables from the best of them. ``max_evals`` limits
    the model evaluations of the second stage, Jacobian columns included.
    """
    ev = evaluator or Evaluator(cal.targets, [u.name for u in cal.tunables])
    lo = np.array([u.lo for u in cal.tunables])
    hi = np.array([u.hi for u in cal.tunables])
    v0 = np.clip([get_value(setup, u.name) for u in cal.tunables], lo, hi)
    span = hi - lo
    t0 = time.perf_counter()
    calls = [0]
    best = [np.inf, None]

    def fun_full(x):
        calls[0] += 1
        res, _, _ = residuals(ev, cal, setup, lo + x * span, v0)
        cost = 0.5 * float(res @ res)
        if cost < best[0]:
            best[:] = [cost, x.copy()]
        if progress and calls[0] % 10 == 0:
            print(f"\r  evaluation {calls[0]:4d}  cost {cost:10.4g}  best {best[0]:10.4g}  "
                  f"{time.perf_counter() - t0:6.1f} s", end="", file=sys.stderr, flush=True)
        return res

    x0 = (v0 - lo) / span
    phases = np.array([is_phase(u.name) for u in cal.tunables])
    if phases.any() and phase_starts > 0:
        rng = np.random.default_rng(seed)
        starts = [x0[phases]] + [rng.uniform(0, 1, phases.sum()) for _ in range(phase_starts - 1)]

        def fun_phases(xp):
            x = x0.copy()
            x[phases] = xp
            return fun_full(x)

        for xs in starts:
            least_squares(fun_phases, xs, bounds=(0.0, 1.0), method="trf", diff_step=1e-2, max_nfev=30)
        x0 = best[1].copy()
    n_iter = max(1, max_evals // (len(cal.tunables) + 1))
    sol = least_squares(fun_full, x0, bounds=(0.0, 1.0), method="trf", diff_step=1e-2, x_scale=1.0,
                        max_nfev=n_iter, xtol=1e-6, ftol=1e-8)
    if progress:
        print(file=sys.stderr)
    x1 = sol.x if 0.5 * float(sol.fun @ sol.fun) <= best[0] else best[1]
    return summarise(setup, cal, v0, lo + x1 * span, ev, jac=np.asarray(sol.jac), nfev=calls[0],
                     message=str(sol.message))


def summarise(setup: Setup, cal: Calibration, v0, v1, ev: Evaluator, *, jac=None, nfev: int = 0,
              message: str = "") -> Fit:
    """The :class:`Fit` of moving the tunables from ``v0`` to ``v1`` (file units).

    ``serves``: for each tunable the (at most two) targets whose residuals it
    moves most, from the Jacobian in the scaled coordinates (forward
    differences of 1 % of the range at ``v1`` unless ``jac`` is given).
    """
    lo = np.array([u.lo for u in cal.tunables])
    span = np.array([u.hi for u in cal.tunables]) - lo
    v0, v1 = np.asarray(v0, float), np.asarray(v1, float)
    r0, m0, p0 = residuals(ev, cal, setup, v0, v0)
    r1, m1, p1 = residuals(ev, cal, setup, v1, v0)
    n_t = len(cal.targets)
    if jac is None:
        jac = np.zeros((len(r1), len(v1)))
        for j in range(len(v1)):
            v = v1.copy()
            h = 1e-2 * span[j] * (1 if v1[j] + 1e-2 * span[j] <= lo[j] + span[j] else -1)
            v[j] += h
            jac[:, j] = (residuals(ev, cal, setup, v, v0)[0] - r1) / (h / span[j])
    jac = np.abs(np.asarray(jac)[:n_t])
    serves = {}
    for j, u in enumerate(cal.tunables):
        col = jac[:, j]
        order = [i for i in np.argsort(-col) if col[i] > 0.05 * max(col.max(), 1e-12)]
        serves[u.name] = [cal.targets[i].name for i in order[:2]]
    return Fit(setup, apply(setup, cal, v1), [float(v) for v in v0], [float(v) for v in v1], m0, m1, p0, p1,
               serves, 0.5 * float(r0 @ r0), 0.5 * float(r1 @ r1), nfev, message)
