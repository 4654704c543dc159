"""Design residue: an evaluation budget is a cap, and the Gamma figure's title states the verdict.

The budget is checked on a cheap stand-in of Eq. 22 (a quadratic in the optimiser's variables with the
interface of :class:`twin.design.objective.Problem`), so that the multistart, stabilisation and smooth
stages run in milliseconds; the real problem counts its evaluations the same way (``smooth`` and the
stabilisation's abscissa each count one).
"""
from __future__ import annotations

import numpy as np

from twin.design import optimize as O
from twin.design import structure as S


class QuadraticProblem:
    """Stand-in of Eq. 22: ``gamma(x) = 1 + |x - x_opt|^2``; stable where ``x[0] >= x_opt[0] - 1``."""

    def __init__(self, x_opt):
        self.st = S.Structure(4.3, (True, True))
        self.x_opt = np.asarray(x_opt, float)
        self.evaluations = 0

    def refresh(self, theta, **_):
        pass

    def abscissa(self, theta, st=None):
        return np.array([(self.x_opt[0] - 1.0) - S.to_x(theta)[0]])

    def stable(self, theta, st=None):
        return bool(self.abscissa(theta).max() < -O.STABILITY_MARGIN)

    def value(self, theta, st=None):
        x = S.to_x(theta)
        return 1.0 + float(np.sum((x - self.x_opt) ** 2)) if self.stable(theta) else np.inf

    def smooth(self, x, p):
        self.evaluations += 1
        if not self.stable(S.to_theta(x)):
            return np.inf, np.zeros_like(x)
        d = x - self.x_opt
        g = 2.0 * d
        g[~self.st.active()] = 0.0
        return 1.0 + float(d @ d), g


def _starts(problem, n):
    lo, hi = np.array(S.x_bounds()).T
    x_opt = problem.x_opt
    rng = np.random.default_rng(3)
    out = [("pid", np.clip(x_opt + 0.5, lo, hi))]
    out += [(f"random{k}", O.random_start(out[0][1], rng)) for k in range(1, n)]
    return out


def _x_opt():
    lo, hi = np.array(S.x_bounds()).T
    return 0.5 * (lo + hi)


#: the most one step of the optimiser may spend after the budget is used: one BFGS iteration
#: (its backtracking line search, at most 30 trial points) and the stage's first evaluation
ONE_BATCH = 31


def test_an_evaluation_budget_caps_the_multistart():
    # the smooth-stage method ("lse"): the stand-in has no frequency grid for the epigraph methods, whose
    # passes check the budget before every iteration (twin.design.minimax)
    method = "lse"
    free = QuadraticProblem(_x_opt())
    O.run_starts(free, _starts(free, 5), method=method)
    assert free.evaluations > 4 * ONE_BATCH                  # unbudgeted, the multistart spends far more
    for budget in (1, 12, 30):
        p = QuadraticProblem(_x_opt())
        O.run_starts(p, _starts(p, 5), method=method, over_budget=lambda p=p: p.evaluations >= budget)
        assert p.evaluations <= budget + ONE_BATCH, (budget, p.evaluations)


def test_the_stabilisation_stops_at_the_budget():
    p = QuadraticProblem(_x_opt())
    lo, hi = np.array(S.x_bounds()).T
    x0 = np.clip(p.x_opt - 3.0, lo, hi)                     # unstable: the search has to move x[0] up
    free = QuadraticProblem(_x_opt())
    assert O.stabilise(free, x0) is not None and free.evaluations > 10
    assert O.stabilise(p, x0, deadline=lambda: p.evaluations >= 5) is None or p.evaluations <= 5
    assert p.evaluations <= 5
