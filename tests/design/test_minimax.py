"""The minimax methods reach closed-form minimax points where several peaks are equal at the optimum.

Both methods of :mod:`twin.design.minimax`: the epigraph SQP with a fresh SLSQP run per set of points
(:func:`epigraph_sqp`) and the trust-region SQP with a persistent BFGS Hessian (:func:`trust_sqp`).
"""
import numpy as np
import pytest
import scipy.optimize as so

from twin.design.minimax import _qp, active_points, epigraph_sqp, trust_sqp

METHODS = pytest.mark.parametrize("method", [epigraph_sqp, trust_sqp], ids=["epigraph", "trust"])


class Functions:
    """``max_i f_i(x)`` of a few smooth functions; each function is its own segment."""

    def __init__(self, fs, gs, admissible=lambda x: True):
        self.fs, self.gs, self.admissible = fs, gs, admissible

    def values(self, x):
        return np.array([f(x) for f in self.fs]) if self.admissible(x) else None

    def jacobian(self, x, idx, check=True):
        if check and not self.admissible(x):
            return None
        return np.array([self.fs[i](x) for i in idx]), np.array([self.gs[i](x) for i in idx])

    def segments(self):
        return [np.array([i]) for i in range(len(self.fs))]


BOX = (np.array([-5.0, -5.0]), np.array([5.0, 5.0]))


@METHODS
def test_charalambous_conn_cb2_reaches_its_minimax_point(method):
    """CB2 (Charalambous & Conn, SIAM J. Numer. Anal. 15, 1978; Luksan & Vlcek, TR 798, 2000, problem 2.1):
    the first two functions are equal at the optimum, F* = 1.95222449, x* = (1.13903765, 0.89955997)."""
    fs = [lambda x: x[0] ** 2 + x[1] ** 4, lambda x: (2 - x[0]) ** 2 + (2 - x[1]) ** 2,
          lambda x: 2 * np.exp(x[1] - x[0])]
    gs = [lambda x: np.array([2 * x[0], 4 * x[1] ** 3]), lambda x: np.array([-2 * (2 - x[0]), -2 * (2 - x[1])]),
          lambda x: 2 * np.exp(x[1] - x[0]) * np.array([-1.0, 1.0])]
    r = method(Functions(fs, gs), np.array([2.0, 2.0]), *BOX, step=2.0)
    assert r.f == pytest.approx(1.95222449, abs=1e-4)
    np.testing.assert_allclose(r.x, [1.13903765, 0.89955997], atol=1e-4)
    vals = [f(r.x) for f in fs]
    assert abs(vals[0] - vals[1]) < 1e-4 and vals[2] < 1.9              # two equal peaks, the third inactive


@METHODS
@pytest.mark.parametrize("x0", [[3.0, 2.0], [-4.0, -4.5], [0.0, 4.0]])
def test_smallest_enclosing_circle_of_an_acute_triangle(x0, method):
    """``max_i |x - p_i|^2``: the circumcentre (1/3, 0) with radius^2 25/9, all three vertices on the circle.

    The starts lie where a point is inadmissible nearby (x0 < -4.8), which the method must step around.
    """
    P = np.array([[2.0, 0.0], [-1.0, 1.0], [-1.0, -1.0]])
    fs = [lambda x, p=p: float(((x - p) ** 2).sum()) for p in P]
    gs = [lambda x, p=p: 2 * (x - p) for p in P]
    r = method(Functions(fs, gs, admissible=lambda x: x[0] > -4.8), np.array(x0), *BOX, step=2.0)
    assert r.f == pytest.approx(25 / 9, abs=1e-4)
    np.testing.assert_allclose(r.x, [1 / 3, 0.0], atol=1e-4)
    vals = [f(r.x) for f in fs]
    assert max(vals) - min(vals) < 1e-4                                  # three equal peaks


class Recording(Functions):
    """:class:`Functions` that records the points asked for without the admissibility test."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.unchecked = []

    def jacobian(self, x, idx, check=True):
        if not check:
            self.unchecked.append(np.array(x))
        return super().jacobian(x, idx, check)


@METHODS
@pytest.mark.parametrize("x0", [[3.0, 2.0], [4.0, -3.0]])
def test_an_inadmissible_minimax_point_is_never_the_result(x0, method):
    """The circle's centre (1/3, 0) made inadmissible (``x[0] <= 1``): the result is admissible, below the start
    and not below the minimum over the admissible half-plane (5 at (1, 0)). The epigraph method's SLSQP runs
    did propose inadmissible points, unchecked: its runs' results are judged by ``values``."""
    P = np.array([[2.0, 0.0], [-1.0, 1.0], [-1.0, -1.0]])
    fs = [lambda x, p=p: float(((x - p) ** 2).sum()) for p in P]
    gs = [lambda x, p=p: 2 * (x - p) for p in P]
    ok = lambda x: x[0] > 1.0
    o = Recording(fs, gs, admissible=ok)
    r = method(o, np.array(x0), *BOX, step=2.0)
    assert ok(r.x)
    assert 5.0 - 1e-9 <= r.f < max(f(np.array(x0)) for f in fs)
    assert r.f == pytest.approx(max(f(r.x) for f in fs), rel=1e-12)
    if method is epigraph_sqp:
        assert any(not ok(x) for x in o.unchecked)
    else:
        assert not o.unchecked                  # the trust method judges every trial itself


class TwoBlocks:
    """``max(||1/(s^2 + 2 zeta s + 1)||_inf, ||k zeta/(s + 1)||_inf)`` over ``zeta`` on a frequency grid.

    The first peak is at ``w_r = sqrt(1 - 2 zeta^2)`` and moves with ``zeta``; ``refresh`` puts fine
    points around every local maximum (as the design grid gets points at the closed-loop resonances).
    """

    def __init__(self, k):
        self.k = k
        self.w0 = np.r_[0.0, np.geomspace(1e-2, 1e2, 121)]
        self.w = self.w0

    def _blocks(self, z):
        D = 1 - self.w ** 2 + 2j * z * self.w
        h1 = 1 / np.abs(D)
        h2 = self.k * z / np.sqrt(1 + self.w ** 2)
        g1 = -4 * z * self.w ** 2 / np.abs(D) ** 3
        g2 = self.k / np.sqrt(1 + self.w ** 2)
        return np.r_[h1, h2], np.r_[g1, g2]

    def values(self, x):
        return self._blocks(x[0])[0] if x[0] > 0 else None

    def jacobian(self, x, idx, check=True):
        if x[0] <= 0:                       # not defined there: refused even where not checked
            return None
        v, g = self._blocks(x[0])
        return v[idx], g[idx][:, None]

    def segments(self):
        n = len(self.w)
        return [np.arange(n), np.arange(n, 2 * n)]

    def refresh(self, x):
        v = self.values(x)[: len(self.w)]
        j = int(np.argmax(v))
        fine = self.w[j] * (1 + 1e-4 * np.arange(-40, 41))
        self.w = np.unique(np.r_[self.w0, fine])


@METHODS
def test_small_hinf_problem_with_a_known_optimal_norm(method):
    """Equal peaks ``1/(2 z sqrt(1 - z^2)) = k z``: with ``u = z^2``, ``4 k^2 u^2 (1 - u) = 1`` (a cubic)."""
    k = 4.0
    roots = np.roots([-4 * k ** 2, 4 * k ** 2, 0.0, -1.0])
    u = min(r.real for r in roots if abs(r.imag) < 1e-12 and 0 < r.real < 0.5)
    z_opt, gamma_opt = np.sqrt(u), k * np.sqrt(u)
    pr = TwoBlocks(k)
    r = method(pr, np.array([0.1]), np.array([1e-3]), np.array([0.7]), step=0.2, refresh=pr.refresh)
    assert r.f == pytest.approx(gamma_opt, rel=1e-4)
    assert r.x[0] == pytest.approx(z_opt, rel=1e-4)
    assert r.accepted >= 2                                  # the resonance moved and the grid followed it


def test_active_points_are_local_maxima_with_their_neighbours():
    sig = np.array([0.1, 0.9, 0.2, 0.5, 1.0, 0.95, 0.3, 0.75])
    idx = active_points(sig, [np.arange(4), np.arange(4, 8)], width=0.3)
    # segment 1: peak 0.9 at 1 (neighbours 0, 2); 0.5 at 3 is below 0.7. Segment 2: peak 1.0 at 4, 0.75 at 7
    np.testing.assert_array_equal(idx, [0, 1, 2, 4, 5, 6, 7])


def test_trust_region_qp_equals_scipys_trust_constr_on_a_random_qp():
    """The QP of :func:`trust_sqp` (``min t + d^T B d / 2``, ``sig + G d <= t``, a box) against scipy's
    interior-point ``trust-constr`` with the exact Hessian: the same optimal value, multipliers on the simplex."""
    rng = np.random.default_rng(3)
    n, m = 8, 30
    G, sig = rng.normal(size=(m, n)), 1.0 + 0.05 * rng.random(m)
    A = rng.normal(size=(n, n))
    B = A @ A.T + 0.1 * np.eye(n)
    lo, hi = -0.3 * np.ones(n), 0.2 * np.ones(n)
    d, model, lam, ok = _qp(sig, G, B, lo, hi)
    ref = so.minimize(lambda z: z[n] + 0.5 * z[:n] @ B @ z[:n], np.r_[np.zeros(n), sig.max()],
                      jac=lambda z: np.r_[B @ z[:n], 1.0],
                      hess=lambda z: np.block([[B, np.zeros((n, 1))], [np.zeros((1, n + 1))]]), method="trust-constr",
                      constraints=[so.LinearConstraint(np.hstack([G, -np.ones((m, 1))]), -np.inf, -sig)],
                      bounds=so.Bounds(np.r_[lo, -np.inf], np.r_[hi, np.inf]),
                      options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})
    # ``model`` is the objective at a feasible ``d``, so never below the optimum; the interior-point value
    # is within its tolerance above it (measured 1.9e-6)
    assert ok and ref.fun - 1e-5 <= model <= ref.fun + 1e-9
    assert np.all(d >= lo - 1e-12) and np.all(d <= hi + 1e-12)
    assert lam.min() >= 0 and lam.sum() == pytest.approx(1.0, abs=1e-9)
