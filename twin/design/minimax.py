"""Finite minimax by the epigraph form and SQP (two methods), with the active points re-selected as the peaks move.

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
design speed, where the grid values mean nothing) returns ``None``. SLSQP's own trial points
inside a run are asked for without that test (``jacobian(..., check=False)``): a run only
proposes a point, and its result and the backtracking along it are judged by ``values``,
which tests it, so an inadmissible point is never accepted. Where an oracle refuses an
inner point anyway (``None``), SLSQP sees every constraint violated by ``BIG`` times ``F``
and its line search backs off. For Eq. 22 the test is a closed-loop eigenvalue problem
per design speed, and at SLSQP's inner points it was most of the run's cost (measured on
the dense speed sets at 4.3 A: 4,860 of the 6,024 eigenvalue problems of the whole sets'
stage). Where no inner point is inadmissible the runs are the same as with the test; where
one is, SLSQP no longer backs off from it and the path differs (12-38 % less wall time measured side by side).

:func:`trust_sqp` is the second method on the same epigraph form: one QP per iteration with a
quasi-Newton Hessian of the Lagrangian kept over all iterations (a trust-region SQP), each trial
judged on the points refreshed at the trial itself; see its docstring.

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

    def jacobian(self, x: np.ndarray, idx: np.ndarray, check: bool = True) -> tuple[np.ndarray, np.ndarray] | None:
        """``(sigma_k(x), d sigma_k/dx)`` for the points ``idx``: ``(m,)``, ``(m, n)``; None if not admissible.

        ``check`` False: an SLSQP run's inner point, whose admissibility need not be tested (see the module)."""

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


def _start(oracle, x0, lo, hi, refresh):
    """The start clipped to the box, refreshed, and its values: ``(x, sig or None, result so far)``."""
    x = np.clip(np.asarray(x0, float), lo, hi)
    if refresh is not None:
        refresh(x)
    sig = oracle.values(x)
    if sig is None:
        return x, None, MinimaxResult(x, np.inf, reason="start not admissible")
    return x, sig, MinimaxResult(x, float(sig.max()))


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
    x, sig, res = _start(oracle, x0, lo, hi, refresh)
    if sig is None:
        return res
    f = res.f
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
                r = oracle.jacobian(z[:n], idx, check=False)    # a proposal: values() judges it
                if r is not None and not (np.all(np.isfinite(r[0])) and np.all(np.isfinite(r[1]))):
                    r = None                    # e.g. a loop unstable on the grid's axis: treated as refused
                memo[key] = r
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


#: the scale of the epigraph variable in :func:`_qp` (``t = TAU tau``; measured on a random QP of 20
#: variables and 80 points: 4 SLSQP iterations with 1, 13 with 1e3)
TAU = 1.0


def _qp(sig: np.ndarray, G: np.ndarray, B: np.ndarray, dlo: np.ndarray, dhi: np.ndarray):
    """``min_{d,t} t + d^T B d / 2`` s.t. ``sig_k + G_k d <= t``, ``dlo <= d <= dhi``: ``(d, model, lambda)``.

    Solved by SLSQP in the variables ``e = L^T d`` (``B = L L^T``, Cholesky), in which the objective's
    Hessian is the identity SLSQP starts from, so its first least-squares subproblem (Lawson & Hanson's
    LSEI, Kraft 1988) is the QP itself. ``model`` is ``max_k (sig_k + G_k d) + d^T B d / 2``;
    ``lambda`` the multipliers of the ``sig_k`` constraints (they sum to 1 at the solution).
    """
    n, m = G.shape[1], len(sig)
    L = np.linalg.cholesky(B)                        # B is kept positive definite (:func:`_bfgs`)
    M = np.linalg.solve(L.T, np.eye(n))              # d = M e
    GM = G @ M
    A = np.zeros((m + 2 * n, n + 1))
    A[:m, :n], A[:m, n] = -GM, TAU                   # TAU tau - sig - G M e >= 0 (t = TAU tau)
    A[m:m + n, :n], A[m + n:, :n] = M, -M            # M e - dlo >= 0, dhi - M e >= 0
    b = np.r_[sig, dlo, -dhi]
    t0 = float(sig.max())
    with np.errstate(all="ignore"):
        out = so.minimize(lambda z: TAU * z[n] + 0.5 * z[:n] @ z[:n], np.r_[np.zeros(n), t0 / TAU],
                          jac=lambda z: np.r_[z[:n], TAU], method="SLSQP",
                          constraints=[{"type": "ineq", "fun": lambda z: A @ z - b, "jac": lambda z: A}],
                          options={"maxiter": 100, "ftol": 1e-14 * max(abs(t0), 1.0)})
    d = np.clip(M @ out.x[:n], dlo, dhi)
    lam = np.asarray(out.get("multipliers", np.zeros(m + 2 * n)))[:m] if out.get("multipliers") is not None \
        else np.zeros(m)
    lam = np.maximum(lam, 0.0)
    if lam.sum() > 0:
        lam = lam / lam.sum()
    model = float(np.max(sig + G @ d) + 0.5 * d @ B @ d)
    return d, model, lam, bool(out.success)


def _bfgs(B: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Powell's damped BFGS update of ``B`` (Nocedal & Wright, 2006, Procedure 18.2), kept positive definite.

    Where rounding made the update indefinite (its Cholesky factorisation fails), ``B`` is kept.
    """
    Bs = B @ s
    sBs, sy = s @ Bs, s @ y
    if not sBs > 0:
        return B
    th = 1.0 if sy >= 0.2 * sBs else 0.8 * sBs / (sBs - sy)
    r = th * y + (1 - th) * Bs
    Bn = B + np.outer(r, r) / (s @ r) - np.outer(Bs, Bs) / sBs
    Bn = 0.5 * (Bn + Bn.T)
    try:
        np.linalg.cholesky(Bn)
    except np.linalg.LinAlgError:
        return B
    return Bn


def trust_sqp(oracle: Oracle, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, *,
              step: float = 0.5, min_step: float = 1e-6, max_iter: int = 300, ftol: float = 1e-6, patience: int = 5, restarts: int = 2,
              width: float = 0.3, refresh: Callable | None = None, deadline: Callable[[], bool] = lambda: False,
              log=None) -> MinimaxResult:
    """Minimise ``max_k sigma_k(x)`` by a trust-region SQP whose BFGS Hessian lives across all iterations.

    Each iteration linearises the active points (:func:`active_points`) at ``x`` and solves the QP of
    the epigraph form (:func:`_qp`) with the quasi-Newton Hessian ``B`` of the Lagrangian
    ``sum_k lambda_k sigma_k`` inside the trust box ``|d|_inf <= step`` (Fletcher, *Practical Methods
    of Optimization*, 1987, Section 14.5, and Han, Math. Programming 20, 1981: SQP for minimax).
    The trial point is judged on all points, refreshed at the trial itself (``refresh(x_trial)``, so
    that ``F`` is a function of ``x`` alone and a peak cannot hide between the points of the last
    iterate; a rejected trial refreshes back): with ``rho`` = actual over predicted decrease of
    ``F`` (the model ``max_k (sigma_k + g_k d) + d^T B d / 2``), it is accepted for ``rho > 0.1``, the
    box doubled for ``rho > 0.75`` at its edge and shrunk to half the step for ``rho < 0.25``; an
    inadmissible point (``values`` None) is rejected (Nocedal & Wright, *Numerical Optimization*,
    2006, Algorithm 4.1). ``B`` gets Powell's damped BFGS update (Powell, LNM 630, 1978) with
    ``y = sum_k lambda_k (g_k(x+) - g_k(x))`` over the QP's multipliers, so unlike a fresh SLSQP run per
    set of points (:func:`epigraph_sqp`) the curvature learnt is kept when the active points change.
    Without ``refresh``, the points of a rejected trial that rose above the model join the next QP.

    Stops when the predicted decrease is below ``ftol F`` (converged to that relative accuracy), when
    ``patience`` accepted steps in a row lowered the best ``F`` on refreshed points by less than
    ``ftol patience F`` each (a refresh that refines the peaks gives such gains back), when
    the box falls below ``min_step`` for the ``restarts + 1``-th time (before, ``B`` and the box start
    afresh: measured on Eq. 22 at 4.3 A, the method stalled at 1.050 with the curvature it had
    learnt, and fresh starts from there reached 1.025, 1.008, 1.004), after ``max_iter`` iterations, or at the ``deadline``.
    ``refresh(x)``: the problem puts its points for ``x`` (see above); the segments are asked for anew.
    """
    x, sig, res = _start(oracle, x0, lo, hi, refresh)
    if sig is None:
        return res
    f = res.f
    n = len(x)
    calls, extra, B, best, slow, step0, restarts_left = 1, np.zeros(0, int), None, f, 0, step, restarts
    res.reason = f"{max_iter} iterations"
    for it in range(max_iter):
        if deadline():
            res.reason = "deadline"
            break
        res.outer = it + 1
        idx = active_points(sig, oracle.segments(), width=width, extra=extra)
        r = oracle.jacobian(x, idx)
        calls += 1
        sk, G = r
        B0 = np.eye(n) * max(np.abs(G).max(), 1e-12) / step0   # a first step of about ``step`` (steepest descent)
        if B is None:
            B = B0
        dlo, dhi = np.maximum(lo - x, -step), np.minimum(hi - x, step)
        d, model, lam, ok = _qp(sk, G, B, dlo, dhi)
        if not ok:                              # an ill-conditioned B: start its curvature afresh
            B = B0
            d, model, lam, ok = _qp(sk, G, B, dlo, dhi)
            if not ok:
                res.reason = "the QP could not be solved"
                break
        pred = f - model
        if pred <= ftol * abs(f):
            res.reason = f"converged (predicted decrease below {ftol:g} F)"
            break
        xn = np.clip(x + d, lo, hi)
        supp = np.nonzero(lam > 1e-10)[0]
        rn = oracle.jacobian(xn, idx[supp]) if len(supp) else None     # before a refresh renumbers the points
        calls += 1
        if refresh is not None:                 # judged on its own refreshed points: no peak between points
            refresh(xn)
        sn = oracle.values(xn)
        calls += 1
        fn = float(sn.max()) if sn is not None else np.inf
        rho = (f - fn) / pred
        res.history.append((it + 1, f, fn, step, len(idx)))
        if log:
            log(f"    trust sqp {it + 1}: {len(idx)} points, step {step:.3g}: {f:.6f} -> {fn:.6f} (rho {rho:.2f})")
        dn = float(np.max(np.abs(d)))
        if rho > 0.1:
            if rn is not None:                  # the Lagrangian's gradient change on the QP's own points
                B = _bfgs(B, xn - x, lam[supp] @ (rn[1] - G[supp]))
            x, f, sig = xn, fn, sn
            res.accepted += 1
            extra = np.zeros(0, int)
            if rho > 0.75 and dn >= 0.9 * step:
                step = min(2 * step, 4.0)
            elif rho < 0.25:
                step = 0.5 * dn
            slow = slow + 1 if f > best * (1 - ftol * patience) else 0
            best = min(best, f)
            if slow >= patience:
                res.reason = f"converged (gain below {ftol * patience:g} F in {patience} steps)"
                break
        else:
            if refresh is not None:             # back to the iterate's own points
                refresh(x)
                sig = oracle.values(x)
                calls += 1
                extra = np.zeros(0, int)
            elif sn is not None:
                extra = np.nonzero(sn > np.max(sk + G @ d))[0]
            step = 0.5 * dn
        if step < min_step:
            if restarts_left:                   # stalled: the curvature learnt may be another region's
                restarts_left -= 1
                B, step, slow = None, step0, 0
                continue
            res.reason = f"step below {min_step:g} ({restarts} restarts of the Hessian)"
            break
    res.x, res.f, res.calls = x, f, calls
    return res
