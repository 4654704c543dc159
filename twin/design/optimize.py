"""Structured H-infinity tuning: first stabilise, then minimise Eq. 22 (as ``hinfstruct`` does).

Method:

1. **Stabilise.** If a start does not stabilise every design speed, minimise the largest
   closed-loop spectral abscissa over the design speeds (L-BFGS-B with finite-difference
   gradients, bounded) until it is below :data:`twin.design.objective.STABILITY_MARGIN`;
   a start that cannot be stabilised is dropped and counted.
2. **Minimise** the largest singular value over the frequency grids of all included
   systems through a smoothed maximum, ``f_p = ln(sum exp(p sigma_k))/p`` (the
   log-sum-exp or "entropic" smoothing of a finite max; Polak, *Optimization:
   Algorithms and Consistent Approximations*, 1997, Section 2.9, and its use for
   H-infinity-type objectives in Apkarian & Noll, IEEE TAC 51(1), 2006, "Nonsmooth
   H-infinity synthesis", which is the method behind ``hinfstruct``), by a projected BFGS
   quasi-Newton method (:func:`bfgs`: box bounds by projection, steps of at most
   :data:`MAX_STEP` in ``x``, Armijo backtracking that also backs off from points that
   do not stabilise) with the analytic gradient of
   :meth:`twin.design.objective.Problem.smooth`. ``p`` is raised in steps (``p gamma`` = 20, 100, 500), so the
   smoothing error ``ln(N)/p`` falls below 1.6 % of gamma and each stage starts where the
   last one ended; each stage first adds grid points at the current closed-loop
   resonances (:meth:`twin.design.objective.Problem.refresh`), so the optimiser cannot
   hide a peak between grid points. Points that destabilise a design speed return ``inf``, so the line
   search backs off (the H-infinity norm is a barrier at the stability boundary);
   scipy's L-BFGS-B cannot be used for this, its line search gives up at the first
   infinite value.
3. **Several starts**: the given start (the PID) and ``n`` random ones (log-normal
   perturbations of the positive parameters, small couplings of either sign), all from
   one ``numpy`` generator seeded by the user, so a design is reproducible. Each gets a
   short pass and the best two are minimised in full (:func:`run_starts`; a multistart
   with early pruning: the full minimisation is 80 % of a start's cost).

4. ``method="sqp"`` (the default before the trust method): the screening pass and the
   first two stages of 2. as above, then the epigraph SQP method of
   :mod:`twin.design.minimax` on Eq. 22 itself (:func:`sqp_pass`, :class:`GridOracle`: every grid
   point one ``sigma_k``, its gradient from the singular vectors as in
   :meth:`twin.design.objective.Batch.point_gradients`); polishes after a change of the problem
   use the epigraph method alone. ``method="lse"`` is 2. alone (the earlier default).
5. **The default method** (``method="trust"``, :data:`DEFAULT_METHOD`): the screening pass and the
   two smooth stages, then the trust-region SQP of
   :func:`twin.design.minimax.trust_sqp` (:func:`trust_pass`: one QP per iteration with a BFGS
   Hessian kept over all iterations, every trial judged on a grid refreshed at the trial with one
   point at every refined peak, so its gamma is the continuous one), then the epigraph method of 4.
   from its result (a second method: it lowered gamma further in every case measured), then the
   trust method once more (it ends on the honest grid); polishes use :func:`trust_pass`.

The result's gamma on the grid is then confirmed by the exact norm in
:mod:`twin.design.procedure`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize as so

from twin.design import structure as S
from twin.design import switches
from twin.design.objective import STABILITY_MARGIN, Problem

P_SCHEDULE = (20.0, 100.0, 500.0)
#: the short pass every start gets before only the best ones are minimised in full (:func:`run_starts`)
SCREEN_SCHEDULE = (20.0, 100.0)
SCREEN_ITER = 15
#: the epigraph method's short pass and polish: outer runs (:func:`twin.design.minimax.epigraph_sqp`)
POLISH_OUTER = 10
#: the smooth stages the "sqp" method runs before the epigraph SQP (from a start, not in a polish)
SQP_LEAD_SCHEDULE = (20.0, 100.0)
#: the epigraph method stops when three accepted runs lowered gamma by less than 0.02 % in all
SQP_FTOL, SQP_PATIENCE = 2e-4, 3
#: every local maximum above (1 - SQP_WIDTH) gamma is an active point: a resonance far below gamma can
#: rise above it within one run when the controller moves its pole toward the axis
SQP_WIDTH = switches.value("TWIN_SQP_WIDTH")
#: put grid points at the refined local maxima on every refresh (Problem.refine_peaks)
SQP_PEAKS = switches.value("TWIN_SQP_PEAKS")
#: the trust-region SQP (:func:`trust_pass`): iterations, relative predicted decrease at convergence, peaks
TRUST_ITER = switches.value("TWIN_TRUST_ITER")
TRUST_FTOL = switches.value("TWIN_TRUST_FTOL")
#: a step below 1e-3 in x (0.1 % on a parameter) is within the grid's refresh noise (measured: a refresh
#: at a point 3e-6 away moved gamma by 0.06 %)
TRUST_MIN_STEP = 1e-3
#: the trust method ends with the epigraph method of :func:`sqp_pass` (a second method from its result:
#: measured at 4.3 A, 1.0039 -> 0.9959 in 805 evaluations)
TRUST_FINISH = switches.value("TWIN_TRUST_FINISH")
TRUST_PEAKS = switches.value("TWIN_TRUST_PEAKS")
#: fresh starts of the trust method's Hessian after a stall (:func:`twin.design.minimax.trust_sqp`)
TRUST_RESTARTS = 2
#: ... in the first pass of :func:`_trust_tail`, which the epigraph step follows: measured on the dense sets
#: at 4.3 A from the end speeds' best design, the whole sets' stage 30.9 s against 45.6 s, 1.0723295 against
#: 1.0723250 (the first pass 1.07472 in 14.8 s against 1.07355 in 31.3 s; the epigraph step made up the rest)
TAIL_LEAD_RESTARTS = 0
#: a polish starts from a converged design: the sharper stages only
POLISH_SCHEDULE = (100.0, 500.0)
#: largest step of the quasi-Newton method in x (0.5: a factor 1.65 on a positive parameter)
MAX_STEP = 0.5


@dataclass
class StartResult:
    """One start: where it began, where it ended, what it reached."""
    label: str
    x0: np.ndarray
    x: np.ndarray
    gamma_grid: float
    evaluations: int
    stabilised: bool
    gamma_screen: float = np.inf
    refined: bool = False
    skipped: bool = False
    #: with ``screen_problem``: what the start reached on that cheaper problem (not comparable with ``gamma_grid``)
    gamma_screen_problem: float = np.inf


class _Deadline(Exception):
    """Raised inside scipy's minimiser when the caller's ``deadline()`` has come (see :func:`stabilise`)."""


def stabilise(problem: Problem, x0: np.ndarray, *, max_iter: int = 40, max_fun: int = 600,
              deadline=lambda: False) -> np.ndarray | None:
    """A stabilising ``x`` near ``x0``, or None (after at most ``max_iter`` L-BFGS-B iterations).

    ``max_fun`` is scipy's ``maxfun``, which counts the function values of the iterations but not
    the finite-difference evaluations of each gradient (one per active variable): with scipy 1.17
    ``max_iter`` is the bound that holds, 1,196 abscissa evaluations for a start at 0.8 A that cannot
    be stabilised. Measured at 1.5 A: such a start used 5,359 evaluations (a fifth of that design's
    time) with neither bound. ``deadline()``: checked before every evaluation; once true the search
    stops at the lowest abscissa it has seen.
    """
    if problem.stable(S.to_theta(x0)):
        return x0
    target = 2.0 * STABILITY_MARGIN
    active = problem.st.active()
    best = [np.inf, x0[active].copy()]

    def fun(xa):
        if deadline():
            raise _Deadline
        x = x0.copy()
        x[active] = xa
        problem.evaluations += 1
        f = max(float(problem.abscissa(S.to_theta(x)).max()), target)
        if f < best[0]:
            best[:] = [f, np.array(xa, float)]
        return f

    bounds = [b for b, a in zip(S.x_bounds(), active) if a]
    x = x0.copy()
    try:
        res = so.minimize(fun, x0[active], method="L-BFGS-B", bounds=bounds,
                          options={"maxiter": max_iter, "maxfun": max_fun, "eps": 1e-4})
        x[active] = res.x
    except _Deadline:
        x[active] = best[1]
    return x if problem.stable(S.to_theta(x)) else None


def bfgs(fun, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, max_iter: int = 60,
         ftol: float = 1e-7, deadline=lambda: False) -> tuple[np.ndarray, float]:
    """Projected BFGS on ``fun(x) -> (f, g)`` within ``[lo, hi]``; ``f = inf`` is rejected.

    Inverse-Hessian update (Nocedal & Wright, *Numerical Optimization*, 2006, Eq. 6.17),
    skipped when ``s^T y <= 0``; a variable at a bound whose step points outward is held;
    stops after ``max_iter`` iterations or when three iterations in a row lower ``f`` by
    less than ``ftol`` relatively, or before an iteration once ``deadline()`` is true.
    """
    x = np.clip(x0, lo, hi)
    f, g = fun(x)
    n = len(x)
    H = np.eye(n) * (0.05 / max(np.abs(g).max(), 1e-30))
    slow = 0
    for _ in range(max_iter):
        if deadline():
            break
        d = -H @ g
        held = ((x <= lo) & (d < 0)) | ((x >= hi) & (d > 0))
        d[held] = 0.0
        if not np.any(d):
            break
        big = np.abs(d).max()
        if big > MAX_STEP:
            d *= MAX_STEP / big
        slope = g @ d
        if slope >= 0:                       # not a descent direction: restart from steepest descent
            H = np.eye(n) * (0.05 / max(np.abs(g).max(), 1e-30))
            continue
        t = 1.0
        for _ in range(30):
            xt = np.clip(x + t * d, lo, hi)
            ft, gt = fun(xt)
            if np.isfinite(ft) and ft <= f + 1e-4 * t * slope:
                break
            t *= 0.5
        else:
            break
        sv, yv = xt - x, gt - g
        sy = sv @ yv
        if sy > 1e-12:
            rho = 1.0 / sy
            V = np.eye(n) - rho * np.outer(sv, yv)
            H = V @ H @ V.T + rho * np.outer(sv, sv)
        slow = slow + 1 if f - ft < ftol * abs(f) else 0
        x, f, g = xt, ft, gt
        if slow >= 3:
            break
    return x, f


class GridOracle:
    """Eq. 22 on the problem's grids as the points of :func:`twin.design.minimax.epigraph_sqp`.

    Variables: the active entries of ``x``; every grid point of every included system is one
    point (``sigma_max`` there), each system's grid one segment. A controller that does not
    stabilise every design speed is not admissible. Every call counts as one evaluation.
    :meth:`values` gives ``-inf`` to the points certain to lie more than half the last value below
    the maximum (the bounds of :meth:`twin.design.objective.Batch.values`): they cannot be active
    points (``width`` < 0.5), and their eigenvalue problems were most of an evaluation.
    """

    def __init__(self, problem: Problem, x: np.ndarray):
        self.pr, self.xt, self.active = problem, x.copy(), problem.st.active()
        self.f_last = None
        self._index()

    def _index(self):
        self.batches = [b for b in self.pr.batches if not b.empty]
        sizes = [len(b.s) for b in self.batches]
        self.offsets = np.r_[0, np.cumsum(sizes)].astype(int)
        self._segments = [np.nonzero(b.owner == k)[0] + o for b, o in zip(self.batches, self.offsets)
                          for k in range(len(b.systems))]

    def theta(self, xa):
        xf = self.xt.copy()
        xf[self.active] = xa
        return S.to_theta(xf)

    def full(self, xa) -> np.ndarray:
        xf = self.xt.copy()
        xf[self.active] = xa
        return xf

    def segments(self):
        return self._segments

    def values(self, xa):
        self.pr.evaluations += 1
        theta = self.theta(xa)
        if not self.pr.stable(theta):
            return None
        below = None if self.f_last is None else 0.5 * self.f_last
        sig = np.concatenate([b.values(theta, self.pr.st, below=below)[0] for b in self.batches])
        if below is not None and sig.max() < self.f_last - below:     # the screen's premise failed: all points
            sig = np.concatenate([b.values(theta, self.pr.st)[0] for b in self.batches])
        self.f_last = float(sig.max())
        return sig

    def jacobian(self, xa, idx, check: bool = True):
        """``check`` False: without the stability test (an SLSQP run's inner point, see :mod:`twin.design.minimax`)."""
        self.pr.evaluations += 1
        theta = self.theta(xa)
        if check and not self.pr.stable(theta):
            return None
        sig, jac = [], []
        for b, o0, o1 in zip(self.batches, self.offsets[:-1], self.offsets[1:]):
            loc = idx[(idx >= o0) & (idx < o1)] - o0
            if len(loc) == 0:
                continue
            sub = b.take(loc)
            sg, cache = sub.values(theta, self.pr.st)
            sig.append(sg)
            jac.append(sub.point_gradients(theta, self.pr.st, sg, cache, np.arange(len(loc))).T)
        return np.concatenate(sig), np.concatenate(jac)[:, self.active]

    def refresh(self, xa):
        self.pr.refresh(self.theta(xa), peaks=SQP_PEAKS)
        self._index()


def sqp_pass(problem: Problem, x: np.ndarray, *, max_outer: int = 30, inner_iter: int = 40,
             deadline=lambda: False, log=None):
    """Eq. 22 by the epigraph SQP method (:func:`twin.design.minimax.epigraph_sqp`) from a stabilising ``x``.

    The grid is refreshed at the resonances of every accepted iterate (as :func:`schedule_pass` does
    per stage). Returns the full ``x`` and the method's record.
    """
    from twin.design.minimax import epigraph_sqp
    orc = GridOracle(problem, x)
    lo, hi = (v[orc.active] for v in np.array(S.x_bounds()).T)
    r = epigraph_sqp(orc, x[orc.active], lo, hi, step=MAX_STEP, max_outer=max_outer, inner_iter=inner_iter,
                     ftol=SQP_FTOL, patience=SQP_PATIENCE, width=SQP_WIDTH, refresh=orc.refresh, deadline=deadline,
                     log=log)
    return orc.full(r.x), r


def _trust_iter(max_iter: int) -> int:
    """The trust method's iterations for a ``max_iter`` of the other methods (40: :data:`TRUST_ITER`)."""
    return max(1, int(round(TRUST_ITER * max_iter / 40)))


def trust_pass(problem: Problem, x: np.ndarray, *, max_iter: int = TRUST_ITER, deadline=lambda: False,
               log=None, peaks: bool | None = None, ftol: float | None = None, restarts: int = TRUST_RESTARTS):
    """Eq. 22 by the trust-region SQP of :func:`twin.design.minimax.trust_sqp` from a stabilising ``x``.

    The grid is refreshed at every accepted iterate: closed-loop resonances and, with ``peaks``
    (default :data:`TRUST_PEAKS`), one point at every refined local maximum
    (:meth:`twin.design.objective.Problem.refine_peaks`), so the grid's gamma is the continuous one
    at convergence. ``restarts``: fresh starts of its Hessian after a stall. Returns the full ``x`` and
    the method's record.
    """
    from twin.design.minimax import trust_sqp
    orc = GridOracle(problem, x)
    use_peaks = TRUST_PEAKS if peaks is None else peaks

    grids = {}                              # the grids of the last two refreshed points (a rejected trial goes back)

    def refresh(xa):
        key = np.asarray(xa, float).tobytes()
        if key in grids:
            grids[key] = grids.pop(key)     # the newest: the iterate a rejected trial returned to
            problem.restore_grid(grids[key])
        else:
            problem.refresh(orc.theta(xa), peaks=use_peaks)
            for old in list(grids)[:-1]:
                del grids[old]
            grids[key] = problem.grid_state()
        orc._index()
    lo, hi = (v[orc.active] for v in np.array(S.x_bounds()).T)
    r = trust_sqp(orc, x[orc.active], lo, hi, step=MAX_STEP, min_step=TRUST_MIN_STEP, max_iter=max_iter,
                  ftol=TRUST_FTOL if ftol is None else ftol, width=SQP_WIDTH, restarts=restarts,
                  refresh=refresh, deadline=deadline, log=log)
    return orc.full(r.x), r


#: passes of the trust method at most in :func:`trust_converged`
TRUST_PASSES = 5


def trust_converged(problem: Problem, x: np.ndarray, *, passes: int = TRUST_PASSES, max_iter: int = TRUST_ITER,
                    deadline=lambda: False, ftol: float | None = None) -> np.ndarray:
    """:func:`trust_pass` again from its result (a fresh Hessian) while it stopped at its iteration cap.

    Measured at 4.3 A, G_zw at 0 rpm, from the shipped 4.3 A set: 0.3786 after one pass of 300
    iterations (a KKT residual of only 1e-3: a slow valley, not an optimum), 0.3541 after the second,
    0.3225 after the third, which stopped on its step; a fourth did not move.
    """
    for _ in range(passes):
        x, r = trust_pass(problem, x, max_iter=max_iter, deadline=deadline, ftol=ftol)
        if r.reason != f"{max_iter} iterations" or deadline():
            break
    return x


#: the optimisers of Eq. 22 (``twin design --method``): the epigraph SQP and the smoothed BFGS
METHODS = ("sqp", "lse", "trust")
DEFAULT_METHOD = "trust"


def minimise(problem: Problem, x0: np.ndarray, *, max_iter: int = 40, cycles: int = 2,
             method: str | None = None, deadline=lambda: False) -> np.ndarray:
    """Minimise Eq. 22 from a stabilising ``x0`` (see the module docstring).

    ``method`` "trust" (default: smooth stages, :func:`trust_pass`, :func:`sqp_pass`), "sqp" (smooth
    stages, :func:`sqp_pass`) or "lse". ``max_iter``: per smooth stage and SLSQP run; the trust
    method's iterations scale with it (:func:`_trust_iter`). For "lse" the ``p`` schedule is run
    again from its start while a cycle still lowers gamma by more
    than 1 % (a fresh, smoother stage lets the method leave a kink it was stuck in:
    measured on the 22,500 rpm design, 1.27 after one cycle, 0.36 after two).
    """
    method = method or DEFAULT_METHOD
    if method == "sqp":
        x = schedule_pass(problem, x0, max_iter, SQP_LEAD_SCHEDULE, deadline=deadline)
        return sqp_pass(problem, x, inner_iter=max_iter, deadline=deadline)[0]
    if method == "trust":
        x = schedule_pass(problem, x0, max_iter, SQP_LEAD_SCHEDULE, deadline=deadline)
        return _trust_tail(problem, x, max_iter, deadline)
    x = x0.copy()
    for _ in range(cycles):
        if deadline():
            break
        before = problem.value(S.to_theta(x))
        x = schedule_pass(problem, x, max_iter, deadline=deadline)
        if problem.value(S.to_theta(x)) > 0.99 * before:
            break
    return x


def _trust_tail(problem: Problem, x: np.ndarray, max_iter: int, deadline=lambda: False) -> np.ndarray:
    """The trust method after its smooth stages: :func:`trust_pass`, then (:data:`TRUST_FINISH`) the
    epigraph method of :func:`sqp_pass` from its result and the trust method once more.

    With the finish, the first pass stops at its first stall (:data:`TAIL_LEAD_RESTARTS`): the epigraph
    step after it is the fresh start its Hessian's restarts would be."""
    iters = _trust_iter(max_iter)
    if not TRUST_FINISH:
        return trust_pass(problem, x, max_iter=iters, deadline=deadline)[0]
    x = trust_pass(problem, x, max_iter=iters, deadline=deadline, restarts=TAIL_LEAD_RESTARTS)[0]
    x = sqp_pass(problem, x, inner_iter=max_iter, deadline=deadline)[0]
    # and the trust method again: the epigraph runs stop loosely on a grid without the refined peaks
    # (measured, 4.3 A, G_zw at 0 rpm: a design that ended with them, 0.3057; a trust pass from it 0.3019)
    return trust_pass(problem, x, max_iter=iters, deadline=deadline)[0]


#: the methods whose :func:`minimise_warm` needs no repeated minimisation after it (the trust method's
#: ends with both methods, unless its epigraph finish is switched off)
WARM_IS_FINAL = ("trust",) if TRUST_FINISH else ()


def minimise_warm(problem: Problem, x: np.ndarray, max_iter: int, method: str | None = None,
                  deadline=lambda: False) -> np.ndarray:
    """Minimise Eq. 22 from the converged design of a nearby, cheaper problem (:func:`run_starts`' screen).

    The trust method (:data:`WARM_IS_FINAL`) runs :func:`_trust_tail`: its minimisation without the
    smooth lead stages, so both methods from the result. The design then does not repeat the
    minimisation (``procedure._continue``): the epigraph step gives what a repeat from the smooth stages
    did. Measured on the dense speed sets from the end speeds' best start, against the trust method
    alone followed by the repeat (before SLSQP's inner points went unchecked and the tail's first pass lost
    its restarts): 4.3 A 1.0772083 against 1.0772073 (3,824 against 4,143 evaluations;
    750 against about 1,330 on the whole sets before the Tustin polish), 3.0 A 0.9799884 against
    0.9799886, 2.4 A 1.0054803 against 1.0054763 (9,617 against 10,649; there the trust method alone stopped at 1.0306, the epigraph step and the
    repeat both reached 1.0079). The other methods are polished (:func:`polish`) and repeated, as before.
    """
    method = method or DEFAULT_METHOD
    if method in WARM_IS_FINAL:
        return _trust_tail(problem, x, max_iter, deadline)
    return polish(problem, x, max_iter, method, deadline=deadline)


def schedule_pass(problem: Problem, x: np.ndarray, max_iter: int, schedule=P_SCHEDULE,
                  deadline=lambda: False) -> np.ndarray:
    """One pass of a ``p`` schedule (:data:`P_SCHEDULE`, or a shorter one for a short pass or a polish);
    no new stage or BFGS iteration begins once ``deadline()`` is true."""
    active = problem.st.active()
    lo, hi = (v[active] for v in np.array(S.x_bounds()).T)
    gamma = problem.value(S.to_theta(x))
    for c in schedule:
        if deadline():
            break
        problem.refresh(S.to_theta(x))
        gamma = problem.value(S.to_theta(x))
        p = c / gamma

        def fun(xa, p=p):
            xf = x.copy()
            xf[active] = xa
            f, g = problem.smooth(xf, p)
            return f, g[active]

        xa, _ = bfgs(fun, x[active], lo, hi, max_iter=max_iter, deadline=deadline)
        xn = x.copy()
        xn[active] = xa
        problem.refresh(S.to_theta(xn))          # the result's own resonances: no peak hidden between points
        gn = problem.value(S.to_theta(xn))
        if gn <= gamma:
            x, gamma = xn, gn
    return x


def random_start(x_ref: np.ndarray, rng: np.random.Generator, *, spread: float = 0.7) -> np.ndarray:
    """A random start around ``x_ref``: log-normal factors on positive parameters, couplings of either sign."""
    x = x_ref.copy()
    is_log = np.array([p[1] == "log" for p in S.PARAMETERS])
    x[is_log] += rng.normal(0.0, spread, is_log.sum())
    x[~is_log] = rng.uniform(-0.3, 0.3, (~is_log).sum())
    lo, hi = np.array(S.x_bounds()).T
    return np.clip(x, lo, hi)


def short_pass(problem: Problem, x: np.ndarray, method: str | None = None, deadline=lambda: False) -> np.ndarray:
    """The screening pass of a start (:func:`run_starts`): the smooth stages of the ``p`` schedule, both methods.

    Far from an optimum the smoothed maximum is the better guide (measured at 4.3 A: the epigraph
    method's 3-run short pass left the random starts at gamma 8.7-34, its full run from the PID
    stopped at 1.99 after 2,835 evaluations).
    """
    return schedule_pass(problem, x, SCREEN_ITER, SCREEN_SCHEDULE, deadline=deadline)


def polish(problem: Problem, x: np.ndarray, max_iter: int, method: str | None = None,
           deadline=lambda: False, ftol: float | None = None) -> np.ndarray:
    """Minimise again from a converged design after its problem changed (grid points, Tustin loops).

    ``deadline()``: the trust method's passes stop at the next iteration once it is true. ``ftol``: the trust
    method's relative tolerance (default :data:`TRUST_FTOL`; the sweep's chains use a looser one).
    """
    method = method or DEFAULT_METHOD
    if method == "sqp":
        return sqp_pass(problem, x, max_outer=POLISH_OUTER, inner_iter=max_iter, deadline=deadline)[0]
    if method == "trust":
        return trust_converged(problem, x, max_iter=_trust_iter(max_iter), deadline=deadline, ftol=ftol)
    return schedule_pass(problem, x, max_iter, POLISH_SCHEDULE, deadline=deadline)


def run_starts(problem: Problem, starts: list[tuple[str, np.ndarray]], *, progress=None,
               max_iter: int = 40, keep: int = 2, over_budget=lambda: False,
               method: str | None = None, screen_problem: Problem | None = None) -> list[StartResult]:
    """Stabilise every start and minimise the best ``keep`` of them; results in the starts' order.

    With more than ``keep`` starts, every stabilised start first gets a short pass
    (:data:`SCREEN_SCHEDULE`, :data:`SCREEN_ITER` iterations per stage, about a fifth of a
    full minimisation) and only the ``keep`` lowest continue: a multistart with early
    pruning. Once ``over_budget()``, the remaining starts are skipped (``skipped``), only the
    best one is minimised, and every stabilisation and minimisation under way stops at its next
    iteration (a budget is a cap). ``progress(done, total, result)`` after every pass.

    ``screen_problem``: a cheaper problem of the same controller (fewer design speeds, e.g. the end
    speeds of ``problem``'s sets) on which the starts are screened and the best ``keep`` minimised in
    full; only the best of those is then stabilised on ``problem`` and minimised there warm
    (:func:`minimise_warm`: both methods, without the smooth stages). An
    evaluation at the 15 speeds of the dense speed sets costs about 5 of one at {0, 31,000}.
    """
    screen = len(starts) > keep
    cheap = screen_problem or problem
    total = len(starts) + (min(keep, len(starts)) if screen else 0) + (screen_problem is not None)
    out, done = [], 0
    for label, x0 in starts:
        if out and over_budget():
            out.append(StartResult(label, x0, x0, np.inf, 0, False, skipped=True))
            continue
        e0 = cheap.evaluations
        xs = stabilise(cheap, x0, deadline=over_budget)
        if xs is None:
            out.append(StartResult(label, x0, x0, np.inf, cheap.evaluations - e0, False))
        else:
            x = (short_pass(cheap, xs, method, deadline=over_budget) if screen
                 else minimise(cheap, xs, max_iter=max_iter, method=method, deadline=over_budget))
            g = cheap.value(S.to_theta(x))
            out.append(StartResult(label, x0, x, g, cheap.evaluations - e0, True, g, not screen))
        done += 1
        if progress:
            progress(done, total, out[-1])
    if screen:
        ranked = sorted((r for r in out if r.stabilised), key=lambda r: r.gamma_grid)
        for k, r in enumerate(ranked[:keep]):
            if k and over_budget():
                break
            e0 = cheap.evaluations
            r.x = minimise(cheap, r.x, max_iter=max_iter, method=method, deadline=over_budget)
            r.gamma_grid = cheap.value(S.to_theta(r.x))
            r.evaluations += cheap.evaluations - e0
            r.refined = True
            done += 1
            if progress:
                progress(done, total, r)
    if screen_problem is not None:
        for r in out:
            r.gamma_screen_problem = r.gamma_grid
        for r in sorted((r for r in out if r.stabilised), key=lambda r: r.gamma_grid):
            e0 = problem.evaluations
            xs = stabilise(problem, r.x, deadline=over_budget)
            if xs is None:
                r.evaluations += problem.evaluations - e0
                continue
            r.x = minimise_warm(problem, xs, max_iter, method, deadline=over_budget)
            r.gamma_grid = problem.value(S.to_theta(r.x))
            r.evaluations += problem.evaluations - e0
            r.refined = True
            for q in out:               # the others' values are of the cheap problem: not comparable
                if q is not r:
                    q.gamma_grid = np.inf
            done += 1
            if progress:
                progress(done, total, r)
            break
        else:                           # none stabilises every design speed of the problem itself
            for r in out:
                r.stabilised, r.gamma_grid = False, np.inf
    return out
