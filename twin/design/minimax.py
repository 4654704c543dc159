"""Finite minimax by the epigraph form and SQP, with the active points re-selected as the peaks move.

Problem: ``min_x F(x) = max_k sigma_k(x)`` over a finite set of points ``k`` (Eq. 22 on
frequency grids: every grid point of every included system is one ``sigma_k``), ``x`` in
a box. ``F`` is nonsmooth where several ``sigma_k`` are equal, which is where its minimum
usually lies (several peaks equal at the optimum); smoothing the maximum (log-sum-exp)
and a quasi-Newton method then stall above the minimum. The epigraph form is smooth::

    min_{x, t}  t    subject to   sigma_k(x) <= t  for the active points k,   lo <= x <= hi

(Polak, *Optimization: Algorithms and Consistent Approximations*, 1997, Section 2.4; the
SQP method for minimax of Han, Math. Programming 20, 1981, and Conn & Li, SIAM J. Optim.
2(2), 1992). It is solved by ``scipy``'s SLSQP (Kraft, DFVLR-FB 88-28, 1988: a
sequential quadratic programming method with a BFGS Hessian of the Lagrangian and an
L1 merit line search) with the analytic Jacobian ``[-d sigma_k / dx, 1]``.

Only the points that can become the maximum enter the constraints (:func:`active_points`):
in each segment (one system's frequency grid, in frequency order) the local maxima above
``(1 - width) F`` with their two neighbours, so a peak can move along the grid. An outer
loop re-selects them: each SLSQP run is confined to a box of half-width ``step`` around
the outer iterate (the other points' behaviour is unknown beyond it); the result is judged
on all points, and if it did not lower ``F``, the step is halved up to three times (a
backtracking line search along the SQP step); a run that still did not lower ``F`` (a point
outside the set rose above the others, or a point was not admissible) is rejected, the points
that rose join the set and ``step`` is halved; two accepted runs in a row that reached the
box's edge double it again (up to its start value). The loop
stops when the best ``F`` (on the refreshed points) fell by less than ``ftol`` relatively in
``patience`` accepted runs in a row, when SLSQP converged without lowering ``F`` (by more than ``ftol``), when ``step`` falls below
``min_step``, or after ``max_outer`` runs.

A point that is not admissible (for Eq. 22: a controller that does not stabilise every
design speed, where the grid values mean nothing) returns ``None``; SLSQP then sees every
constraint violated by ``BIG`` times ``F`` and its line search backs off.

The oracle interface keeps this module free of the design's objects (tests use synthetic
problems with a closed-form minimax point).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import scipy.optimize as so

#: an inadmissible point's constraint violation, as a multiple of the current maximum
BIG = 10.0


class Oracle(Protocol):
    """What the minimax method needs from a problem."""

    def values(self, x: np.ndarray) -> np.ndarray | None:
        """``sigma_k(x)`` at every point (concatenated segments), None if ``x`` is not admissible."""

    def jacobian(self, x: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """``(sigma_k(x), d sigma_k/dx)`` for the points ``idx``: ``(m,)``, ``(m, n)``; None if not admissible."""

    def segments(self) -> list[np.ndarray]:
        """Index arrays of the segments (points along one frequency axis, in order)."""


@dataclass
class MinimaxResult:
    x: np.ndarray
    f: float
    outer: int = 0
    accepted: int = 0
    calls: int = 0
    history: list = field(default_factory=list)
    reason: str = ""


def active_points(sig: np.ndarray, segments: list[np.ndarray], *, width: float = 0.3,
                  extra: np.ndarray | None = None) -> np.ndarray:
    """Local maxima above ``(1 - width) max(sig)`` in each segment, with their neighbours, plus ``extra``."""
    f = np.max(sig)
    floor = f - width * abs(f)
    out = [] if extra is None else [np.asarray(extra, int)]
    for seg in segments:
        v = sig[seg]
        if len(v) == 0 or v.max() < floor:
            continue
        if len(v) == 1:
            out.append(seg)
            continue
        left = np.r_[-np.inf, v[:-1]]
        right = np.r_[v[1:], -np.inf]
        peak = np.nonzero((v >= left) & (v >= right) & (v >= floor))[0]
        near = np.unique(np.clip(np.concatenate([peak - 1, peak, peak + 1]), 0, len(v) - 1))
        out.append(seg[near])
    return np.unique(np.concatenate(out)) if out else np.zeros(0, int)


def epigraph_sqp(oracle: Oracle, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, *,
                 step: float = 0.5, min_step: float = 1e-4, max_outer: int = 30, inner_iter: int = 40,
                 ftol: float = 1e-5, patience: int = 2, width: float = 0.3, refresh: Callable | None = None,
                 deadline: Callable[[], bool] = lambda: False, log=None) -> MinimaxResult:
    """Minimise ``max_k sigma_k(x)`` from an admissible ``x0`` (see the module docstring).

    ``refresh(x)``: called at the start and after every accepted run (the problem may change its
    points, e.g. put grid points at the new iterate's resonances; the segments are asked for again,
    and ``F`` is taken anew on the new points).
    ``deadline()``: no new outer run begins once it is true.
    """
    x = np.clip(np.asarray(x0, float), lo, hi)
    if refresh is not None:
        refresh(x)
    sig = oracle.values(x)
    if sig is None:
        return MinimaxResult(x, np.inf, reason="start not admissible")
    f = float(sig.max())
    res = MinimaxResult(x, f)
    n = len(x)
    step0, slow, extra, best, held_runs = step, 0, np.zeros(0, int), f, 0
    calls = 0
    for outer in range(max_outer):
        if deadline():
            res.reason = "deadline"
            break
        res.outer = outer + 1
        idx = active_points(sig, oracle.segments(), width=width, extra=extra)
        box_lo, box_hi = np.maximum(lo, x - step), np.minimum(hi, x + step)
        memo = {}

        def point(z):
            key = z.tobytes()
            if key not in memo:
                nonlocal calls
                calls += 1
                memo.clear()
                memo[key] = oracle.jacobian(z[:n], idx)
            return memo[key]

        def cons(z):
            r = point(z)
            if r is None:
                return np.full(len(idx), z[n] - (1.0 + BIG) * abs(f))
            return z[n] - r[0]

        def cons_jac(z):
            r = point(z)
            J = np.zeros((len(idx), n + 1))
            J[:, n] = 1.0
            if r is not None:
                J[:, :n] = -r[1]
            return J

        e = np.zeros(n + 1)
        e[n] = 1.0
        z0 = np.r_[x, f]
        with np.errstate(all="ignore"):
            out = so.minimize(lambda z: z[n], z0, jac=lambda z: e, method="SLSQP",
                              bounds=list(zip(box_lo, box_hi)) + [(None, None)],
                              constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                              options={"maxiter": inner_iter, "ftol": 1e-12 * max(abs(f), 1.0)})
        xn = np.clip(out.x[:n], lo, hi)
        sn = oracle.values(xn)
        calls += 1
        fn = float(sn.max()) if sn is not None else np.inf
        alpha = 1.0
        while not fn < f and alpha > 0.1:       # backtrack along the SQP step before giving the run up
            alpha *= 0.5
            xt = x + alpha * (xn - x)
            st_ = oracle.values(xt)
            calls += 1
            ft = float(st_.max()) if st_ is not None else np.inf
            if ft < f:
                xn, sn, fn = xt, st_, ft
        res.history.append((outer + 1, f, fn, step, len(idx)))
        if log:
            log(f"    sqp run {outer + 1}: {len(idx)} active points, step {step:.3g}: {f:.6f} -> {fn:.6f}")
        if fn < f:
            x_prev = x
            x, f, sig = xn, fn, sn
            res.accepted += 1
            extra = np.zeros(0, int)
            held = alpha == 1.0 and np.max(np.abs(xn - x_prev)) >= 0.9 * step
            held_runs = held_runs + 1 if held else 0
            if held_runs >= 2:                  # the box held two runs in a row back: widen it
                step, held_runs = min(step0, 2 * step), 0
            if refresh is not None:             # the new iterate's own points (judged on them from now on)
                refresh(x)
                sig = oracle.values(x)
                f = float(sig.max())
            # progress is judged on the value on fresh points: a refresh may give back part of a gain
            slow = slow + 1 if f > best * (1 - ftol) else 0
            best = min(best, f)
            if slow >= patience:
                res.reason = f"converged (relative gain below {ftol:g} in {patience} runs)"
                break
        else:
            if out.success and fn <= f * (1 + ftol) + 1e-300:
                res.reason = "converged (SLSQP found no lower point)"
                break
            if sn is not None:                  # the points that rose above the set's maximum join it
                extra = np.nonzero(sn >= min(fn, f) - 1e-12)[0]
            step *= 0.5
            if step < min_step:
                res.reason = f"step below {min_step:g}"
                break
    else:
        res.reason = f"{max_outer} runs"
    res.x, res.f, res.calls = x, f, calls
    return res
