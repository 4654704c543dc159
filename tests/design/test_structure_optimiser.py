"""The Fig. 10A parameterisation against the firmware's structure, gradients, and the optimiser."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import build_registers, load_params
from twin.analysis.closedloop import controller, frequency_response
from twin.design import optimize as O
from twin.design import structure as S
from twin.design.objective import Problem, sigma_max, sigma_max_pruned, top_singular_vectors
from twin.design.plant import PlantModel
from twin.design.procedure import pid_start

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ps():
    p = load_params(ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml")
    return dataclasses.replace(
        p, cpl_upper_from_lower=dataclasses.replace(p.cpl_upper_from_lower, kp_a_per_m=3e3, kd_a_s_per_m=-2.0,
                                                    lowpass_hz=30.0),
        cur_upper=dataclasses.replace(p.cur_upper, lowpass_enabled=True, lowpass_hz=800.0))


def test_controller_response_equals_the_closed_loop_modules_controller(ps):
    theta, st = S.from_params(ps)
    f = np.array([0.5, 10.0, 100.0, 1000.0, 5000.0])
    K = S.controller_response(theta, st, 2j * np.pi * f)
    H = np.moveaxis(frequency_response(controller(ps), f, list(range(4)), list(range(8))), 2, 0)
    assert np.abs(K - H).max() / np.abs(H).max() < 1e-10
    A, B, C, D = S.controller_ss(theta, st)
    assert A.shape == (22, 22)                     # 24 states, one current low-pass off
    Hs = np.array([C @ np.linalg.solve(2j * np.pi * fk * np.eye(22) - A, B) + D for fk in f])
    assert np.abs(Hs - K).max() / np.abs(K).max() < 1e-10


def test_tustin_response_matches_the_firmware_float_reference_impulse(ps):
    """The discrete K(z) is the firmware's: its DC-free part at 100 Hz vs the continuous one (Tustin warp small)."""
    theta, st = S.from_params(ps)
    s = 2j * np.pi * np.array([100.0, 1000.0])
    Kc = S.controller_response(theta, st, s)
    Kd = S.controller_response(theta, st, s, dt_s=25e-6)
    rel = np.abs(Kd - Kc).max(axis=(1, 2)) / np.abs(Kc).max(axis=(1, 2))
    assert rel[0] < 5e-3 and 5e-3 < rel[1] < 0.1    # pre-warped sections: exact corners, warped between


@pytest.mark.parametrize("dt_s", [None, 25e-6], ids=["continuous", "tustin"])
def test_gradient_matches_finite_differences(ps, dt_s):
    theta, st = S.from_params(ps)
    s = 2j * np.pi * np.array([3.0, 80.0, 700.0, 4000.0])
    rng = np.random.default_rng(0)
    M = rng.normal(size=(4, 4, 8)) + 1j * rng.normal(size=(4, 4, 8))
    g = S.controller_gradient(theta, st, s, M, dt_s=dt_s)
    x = S.to_x(theta)
    for i in range(S.N_PARAMS):
        if not st.active()[i]:
            continue
        h = 1e-6
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        d = (S.controller_response(S.to_theta(xp), st, s, dt_s=dt_s)
             - S.controller_response(S.to_theta(xm), st, s, dt_s=dt_s)) / (2 * h)
        fd = np.real(np.sum(M * d, axis=(1, 2)))
        # the Tustin D term at 3 Hz is a difference of nearly equal numbers (1 - lp, z^-1 ~ 1):
        # both sides keep about 1e-8 of the largest element there
        np.testing.assert_allclose(g[i], fd, rtol=1e-5, atol=(1e-9 if dt_s is None else 1e-8) * np.abs(fd).max())


def test_bounds_fit_the_firmware_registers():
    st = S.Structure(4.3)
    for bound in (S.LOWER, S.UPPER):
        build_registers(S.to_params(bound, st, name="b"))   # raises if a coefficient does not fit
    assert np.all(S.LOWER[[3, 4, 8, 9, 12, 15, 18, 21]] == 10.0)
    assert S.LOWER[10] < 0 and S.LOWER[11] < 0 and S.LOWER[13] < 0 and S.LOWER[14] < 0


def _problem(pm):
    theta, _ = S.from_params(pid_start(4.3))
    st = S.Structure(4.3, (True, True))
    theta[[18, 21]] = 15000.0
    return Problem(pm, [22_500.0], [22_500.0], st, theta=theta), theta


@pytest.fixture(scope="module")
def plant_43(reference_rig):
    return PlantModel(reference_rig, 4.3)


@pytest.fixture()
def problem(plant_43):
    return _problem(plant_43)


@pytest.mark.parametrize("firmware", [False, True], ids=["continuous", "with-tustin-loops"])
def test_objective_gradient_matches_finite_differences(problem, firmware):
    pr, theta = problem
    if firmware:
        pr.include_firmware_controller(25e-6)
        assert {s.dt_s for s in pr.systems} == {None, 25e-6}
        assert all(s.freqs_hz.max() < 20e3 for s in pr.systems if s.dt_s)
    x = S.to_x(theta)
    f, g = pr.smooth(x, 30.0)
    for i in (0, 2, 7, 11, 16, 19):
        h = 1e-6
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        assert g[i] == pytest.approx((pr.smooth(xp, 30.0)[0] - pr.smooth(xm, 30.0)[0]) / (2 * h), rel=1e-4, abs=1e-6)


def test_largest_singular_value_and_vectors_equal_numpys_svd():
    rng = np.random.default_rng(3)
    H = rng.normal(size=(40, 18, 20)) + 1j * rng.normal(size=(40, 18, 20))
    H[:5, :, :] = 0.0
    for k in range(5):             # a double largest singular value, as x/y symmetry gives at standstill
        U, _ = np.linalg.qr(rng.normal(size=(18, 18)) + 1j * rng.normal(size=(18, 18)))
        V, _ = np.linalg.qr(rng.normal(size=(20, 20)) + 1j * rng.normal(size=(20, 20)))
        H[k] = (U[:, :18] * np.r_[3.0, 3.0, np.linspace(2, 0.1, 16)]) @ V[:, :18].conj().T
    sv = np.linalg.svd(H, compute_uv=False)
    sig = sigma_max(H)
    np.testing.assert_allclose(sig, sv[:, 0], rtol=1e-12)
    np.testing.assert_allclose(sigma_max(H.conj().transpose(0, 2, 1)), sv[:, 0], rtol=1e-12)
    u, v = top_singular_vectors(H, sig)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=1e-9)
    np.testing.assert_allclose(np.einsum("kzw,kw->kz", H, v), sig[:, None] * u, atol=1e-9 * sig.max())


def test_pruned_sigma_max_computes_every_point_that_can_reach_the_threshold():
    """Random matrices with a spread of norms: every point at or above the threshold has its unpruned value
    (bit for bit), the rest are -inf or their value, per group and with a scale; the maxima are unchanged."""
    rng = np.random.default_rng(5)
    H = rng.normal(size=(300, 18, 20)) + 1j * rng.normal(size=(300, 18, 20))
    H *= rng.uniform(0.1, 1.0, 300)[:, None, None]
    H[7] *= 0.0                                     # a zero matrix among them
    scale = rng.uniform(0.5, 2.0, 300)
    owner = np.repeat(np.arange(6), 50)
    exact = sigma_max(H) * scale
    for within, groups in ((0.0, None), (0.0, owner), (0.3, None), (0.3, owner)):
        sig = sigma_max_pruned(H, within=within, owner=groups, scale=scale)
        for g in np.unique(owner if groups is not None else np.zeros(300, int)):
            at = np.nonzero((owner if groups is not None else np.zeros(300, int)) == g)[0]
            floor = (1 - within) * exact[at].max()
            need = at[exact[at] >= floor]
            assert np.array_equal(sig[need], exact[need])
            assert np.all((sig[at] == exact[at]) | (sig[at] == -np.inf))
            assert sig[at].max() == exact[at].max() and np.argmax(sig[at]) == np.argmax(exact[at])
        if within == 0.0:                           # a maximum alone leaves most points out
            assert np.isfinite(sig).sum() < 150


def test_pruned_problem_evaluations_equal_the_unpruned_ones(problem, monkeypatch):
    """The per-system peaks, the refined peak frequencies and the value come out as without pruning."""
    pr, theta = problem
    peaks = pr.peaks(theta)
    full = []
    for b in pr.batches:
        sig = b.values(theta, pr.st)[0]
        full += [(float(sig[b.owner == k].max()), float(sys.freqs_hz[np.argmax(sig[b.owner == k])]))
                 for k, sys in enumerate(b.systems)]
    assert peaks == full
    import twin.design.objective as obj
    pruned = pr.refine_peaks(theta)
    orig = obj.Batch.values
    with monkeypatch.context() as m:                # the same search with every point computed
        m.setattr(obj.Batch, "values", lambda self, th, st, **kw: orig(self, th, st))
        unpruned = pr.refine_peaks(theta)
    assert pruned == unpruned and len(pruned) > 0


def test_screened_smooth_maximum_equals_the_full_log_sum_exp(problem):
    """Points left out by the bounds change the smoothed maximum by < 3e-4 relatively."""
    pr, theta = problem
    x = S.to_x(theta)
    for c in (20.0, 500.0):
        p = c / pr.value(theta)
        f, _ = pr.smooth(x, p)
        sig = np.concatenate([b.values(theta, pr.st)[0] for b in pr.batches])
        m = sig.max()
        full = m + np.log(np.exp(p * (sig - m)).sum()) / p
        assert f == pytest.approx(full, rel=3e-4)
        assert f >= m


def test_optimiser_lowers_gamma_honours_bounds_and_is_deterministic(problem, plant_43):
    pr, theta = problem
    x0 = S.to_x(theta)
    g0 = pr.value(theta)
    res = O.run_starts(pr, [("pid", x0)], max_iter=8, method="lse")
    assert res[0].stabilised and res[0].gamma_grid < 0.5 * g0
    lo, hi = np.array(S.x_bounds()).T
    assert np.all(res[0].x >= lo - 1e-12) and np.all(res[0].x <= hi + 1e-12)
    assert pr.stable(S.to_theta(res[0].x))
    pr2, _ = _problem(plant_43)              # the same inputs give the same design (the grid refreshes with x)
    again = O.run_starts(pr2, [("pid", x0)], max_iter=8, method="lse")
    np.testing.assert_array_equal(res[0].x, again[0].x)


def test_random_starts_are_seeded_and_inside_the_bounds():
    x0 = S.to_x(S.from_params(pid_start(4.3))[0])
    a = [O.random_start(x0, np.random.default_rng(1)) for _ in range(2)]
    b = O.random_start(x0, np.random.default_rng(2))
    np.testing.assert_array_equal(a[0], a[1])
    assert not np.allclose(a[0], b)
    lo, hi = np.array(S.x_bounds()).T
    assert np.all(a[0] >= lo) and np.all(a[0] <= hi)


def test_grid_oracle_jacobian_matches_finite_differences_of_its_values(problem):
    """The per-point gradients of the epigraph method (at the largest points) against central differences."""
    pr, theta = problem
    orc = O.GridOracle(pr, S.to_x(theta))
    xa = S.to_x(theta)[orc.active]
    sig = orc.values(xa)
    idx = np.sort(np.argsort(sig)[-5:])
    v, J = orc.jacobian(xa, idx)
    np.testing.assert_allclose(v, sig[idx], rtol=1e-12)
    for i in (0, 2, 11, 16):
        h = 1e-6
        xp, xm = xa.copy(), xa.copy()
        xp[i] += h
        xm[i] -= h
        fd = (orc.values(xp)[idx] - orc.values(xm)[idx]) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-4, atol=1e-6 * np.abs(sig).max())


def test_epigraph_method_lowers_gamma_honours_the_bounds_and_is_deterministic(problem, plant_43):
    pr2, theta = problem
    x0 = S.to_x(theta)
    x_sqp, r = O.sqp_pass(pr2, x0, max_outer=6, inner_iter=8)
    assert r.accepted >= 1 and pr2.stable(S.to_theta(x_sqp))
    lo, hi = np.array(S.x_bounds()).T
    assert np.all(x_sqp >= lo - 1e-12) and np.all(x_sqp <= hi + 1e-12)
    assert pr2.value(S.to_theta(x_sqp)) < 0.5 * pr2.value(theta)
    pr3, _ = _problem(plant_43)
    np.testing.assert_array_equal(O.sqp_pass(pr3, x0, max_outer=6, inner_iter=8)[0], x_sqp)


def test_diagonal_s_objective_values_and_gradient(plant_43):
    """``--s-objective diagonal``: the largest |W_S S_ii| and sigma_max(W_S S)/bound, with exact gradients."""
    theta, _ = S.from_params(pid_start(4.3))
    st = S.Structure(4.3, (True, True))
    theta[[18, 21]] = 15000.0
    pr = Problem(plant_43, [], [22_500.0], st, theta=theta, s_objective="diagonal", s_bound=1.6)
    full = Problem(plant_43, [], [22_500.0], st, theta=theta)
    assert sorted(s.mode for s in pr.systems) == ["bound", "diagonal"]
    peaks = dict(zip([s.mode for s in pr.systems], pr.peaks(theta)))
    sig_full = full.peaks(theta)[0][0]
    assert peaks["bound"][0] == pytest.approx(sig_full / 1.6, rel=1e-12)
    assert peaks["diagonal"][0] <= sig_full * (1 + 1e-12)
    # the diagonal element itself, from the frequency response of W_S S
    bd = [b for b in pr.batches if b.diagonal][0]
    H = bd.values(theta, st)[1][3]
    assert peaks["diagonal"][0] == pytest.approx(np.abs(np.einsum("kii->ki", H)).max(), rel=1e-12)
    x = S.to_x(theta)
    f, g = pr.smooth(x, 30.0)
    for i in (0, 7, 16):
        h = 1e-6
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        assert g[i] == pytest.approx((pr.smooth(xp, 30.0)[0] - pr.smooth(xm, 30.0)[0]) / (2 * h), rel=1e-4, abs=1e-6)


def test_refined_peaks_put_the_grid_value_at_the_exact_norm(plant_43):
    """With one point at every refined peak, the grid's largest value equals SLICOT's H-infinity norm.

    The shipped 4.3 A set at 0 rpm, both systems: the plain grid (base, unbalance band, resonances)
    against the grid with the refined peaks, both against ``hinf_norm`` (AB13DD).
    """
    from twin.design.procedure import exact_norms
    theta, st = S.from_params(load_params(ROOT / "firmware_model" / "params" / "opt_ib_4p3.toml"))
    pr = Problem(plant_43, [0.0], [0.0], st, theta=theta)
    pr.refresh(theta, peaks=True)
    ex = exact_norms(plant_43, pr, theta, st)
    for e in ex:
        # the refined grid reaches the exact peak (the plain grid was 4.6e-3 below on the set of issue 16's start)
        assert e["grid"] >= e["exact"] * (1 - 1e-6), e
        if e["kind"] == "G":                            # grid points are points of the curve: never above it
            assert e["grid"] <= e["exact"] * (1 + 1e-6), e
    # W_S S at 0 rpm peaks at 0.03-0.05 Hz, next to the integrators and W_S's 1 mHz pole, where AB13DD
    # (tolerance 1e-7) came out 5e-4 below the frequency response at the grid's peak on the shipped set


def test_a_restored_grid_is_the_grid_a_refresh_at_the_same_controller_puts(problem):
    """``grid_state`` / ``restore_grid`` (the trust method's return after a rejected trial): after a refresh at
    another controller, restoring the snapshot gives the same points and values as refreshing again; a snapshot
    taken before the problem's extra points changed is refused."""
    pr, theta = problem
    other = theta.copy()
    other[[18, 21]] = 9000.0
    pr.refresh(theta, peaks=True)
    snap = pr.grid_state()
    ref = [(s.freqs_hz.copy(), b.values(theta, pr.st)[0]) for b in pr.batches for s in b.systems[:1]]
    pr.refresh(other, peaks=True)
    moved = [s.freqs_hz for b in pr.batches for s in b.systems[:1]]
    assert any(len(a) != len(f) or not np.array_equal(a, f) for (f, _), a in zip(ref, moved))
    pr.restore_grid(snap)
    got = [(s.freqs_hz, b.values(theta, pr.st)[0]) for b in pr.batches for s in b.systems[:1]]
    for (f0, v0), (f1, v1) in zip(ref, got):
        assert np.array_equal(f0, f1) and np.array_equal(v0, v1)
    pr.refresh(other, peaks=True)
    pr.refresh(theta, peaks=True)                   # the premise: a grid is a function of the controller alone
    again = [(s.freqs_hz, b.values(theta, pr.st)[0]) for b in pr.batches for s in b.systems[:1]]
    for (f0, v0), (f1, v1) in zip(ref, again):
        assert np.array_equal(f0, f1) and np.allclose(v0, v1, rtol=1e-12, atol=0)
    pr.add_frequencies("G", 22_500.0, [123.0])
    with pytest.raises(ValueError, match="extra points"):
        pr.restore_grid(snap)


def test_poles_of_the_last_two_controllers_are_kept_and_equal_a_fresh_eigenvalue_problem(problem, monkeypatch):
    """The trust method returns to its iterate after a rejected trial: the iterate's and the trial's poles are
    both kept (no eigenvalue problem again), a third controller drops the oldest, and kept poles are those a
    fresh problem computes."""
    from twin.design import objective as obj
    pr, theta = problem
    a, b, c = theta.copy(), theta.copy(), theta.copy()
    a[18] *= 1.003                                            # controllers no other test evaluated
    b[18] *= 1.01
    c[18] *= 1.02
    calls = []
    real = obj.eigenvalues
    monkeypatch.setattr(obj, "eigenvalues", lambda A: calls.append(1) or real(A))
    n = len(pr.stability_speeds_rpm)
    pa = pr.poles(a)
    pr.poles(b)
    assert len(calls) == 2 * n
    assert pr.poles(a) is pa and len(calls) == 2 * n          # the iterate after its trial: kept
    pr.poles(c)                                               # drops b, the least recently used
    pr.poles(a)
    assert len(calls) == 3 * n
    pr.poles(b)
    assert len(calls) == 4 * n
    fresh = Problem(pr.pm, pr.speeds["G"], pr.speeds["S"], pr.st)
    for kept, new in zip(pr.poles(a), fresh.poles(a)):
        assert np.array_equal(np.sort_complex(kept), np.sort_complex(new))


@pytest.mark.parametrize("method, warm_stage", [("trust", "tail"), ("lse", "polish"), ("sqp", "polish")])
def test_a_screened_start_ends_on_the_full_problem_with_both_methods_of_the_trust_method(plant_43, monkeypatch,
                                                                                         method, warm_stage):
    """``run_starts(screen_problem=...)``: the chosen start's minimisation on the problem itself is the trust
    method's without its smooth stages (trust, epigraph, trust: :func:`O.minimise_warm`); the other methods are
    polished as before; the tail's first trust pass stops at its first stall (no restarts of its Hessian: the
    epigraph step follows), its last one restarts as a trust pass alone does. Stand-ins for the passes record
    which ran, on which problem."""
    theta, _ = S.from_params(pid_start(4.3))
    st = S.Structure(4.3, (True, True))
    theta[[18, 21]] = 15000.0
    full = Problem(plant_43, [20_000.0, 22_500.0], [], st, theta=theta)
    cheap = Problem(plant_43, [22_500.0], [], st, theta=theta)
    calls, restarts = [], []

    def stand_in(name):
        def run(problem, x, *a, **k):
            calls.append((name, "full" if problem is full else "cheap"))
            if name == "trust":
                restarts.append(k.get("restarts", O.TRUST_RESTARTS))
            return (x, None) if name in ("trust", "sqp") else x
        return run
    for name, fn in [("short", "short_pass"), ("minimise", "minimise"), ("polish", "polish"),
                     ("trust", "trust_pass"), ("sqp", "sqp_pass")]:
        monkeypatch.setattr(O, fn, stand_in(name))
    x0 = S.to_x(theta)
    starts = [("pid", x0), ("r1", O.random_start(x0, np.random.default_rng(1)))]
    O.run_starts(full, starts, max_iter=2, keep=1, method=method, screen_problem=cheap)
    on_full = [c for c, where in calls if where == "full"]
    assert ("minimise", "cheap") in calls and ("minimise", "full") not in calls
    assert on_full == (["trust", "sqp", "trust"] if warm_stage == "tail" else ["polish"])
    if warm_stage == "tail":
        assert restarts == [O.TAIL_LEAD_RESTARTS, O.TRUST_RESTARTS] == [0, 2]


def test_a_design_repeats_the_minimisation_unless_a_screened_start_ended_with_both_methods(reference_rig,
                                                                                         monkeypatch):
    """``design`` with starts and a set of three speeds (so the starts are screened at the end speeds): the
    trust method's result is not minimised again (``_continue``), the smoothed method's is. Stand-ins for the
    starts (the shipped 4.3 A set, stabilising) and for the repeat."""
    from twin.design import procedure as P
    ps = load_params(ROOT / "firmware_model" / "params" / "opt_ib_4p3.toml")
    repeats = []

    def run_starts(problem, start_list, **kw):
        assert kw["screen_problem"] is not None and kw["screen_problem"].speeds["G"] == [0.0, 31_000.0]
        return [O.StartResult("given", start_list[0][1], start_list[0][1], problem.value(S.to_theta(
            start_list[0][1])), 1, True, refined=True)]

    def repeat(problem, x, max_iter, log, **kw):
        repeats.append(kw.get("method"))
        return x
    monkeypatch.setattr(P.O, "run_starts", run_starts)
    monkeypatch.setattr(P, "_continue", repeat)
    monkeypatch.setattr(P, "_finish", lambda pm, problem, x, *a, **k: (x, [], True, {}))
    monkeypatch.setattr(P.O, "polish", lambda problem, x, *a, **k: x)
    for method in ("trust", "lse"):
        r = P.design(reference_rig, 4.3, name="w", starts=2, start_params=ps, max_rounds=1, method=method,
                     design_speeds={"G": [0.0, 15_000.0, 31_000.0], "S": [0.0, 31_000.0]}, exact_speeds=True,
                     gamma_speeds_rpm=[0.0], log=lambda *a: None)
        assert np.isfinite(r.gamma)
    assert repeats == ["lse"]


def test_without_the_epigraph_finish_a_screened_start_is_repeated_again():
    """``TWIN_TRUST_FINISH=0`` (a developer switch, read at import): the trust method then runs one method
    only, so its screened start is no longer final (a fresh interpreter, so the switch is read)."""
    import os
    import subprocess
    import sys
    code = "from twin.design import optimize as O; print(O.TRUST_FINISH, O.WARM_IS_FINAL)"
    out = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={**os.environ, "TWIN_TRUST_FINISH": v}).stdout.split() for v in ("0", "1")]
    assert out == [["False", "()"], ["True", "('trust',)"]]


def test_starts_screened_on_a_cheaper_problem_end_minimised_on_the_full_one(plant_43, monkeypatch):
    """``run_starts(screen_problem=...)``: screening and the full minimisations on the cheap problem,
    then the best result stabilised and minimised on the problem itself; only its value is reported.

    Short passes of 5 iterations per stage instead of 15 (what is checked is which start goes on and where;
    measured: the starts end the screen at 1.54 and 3.62 on the cheap problem, the chosen one at 1.52 on the
    full one, against 1.48 with 15 iterations, at less than half the CPU)."""
    monkeypatch.setattr(O, "SCREEN_ITER", 5)
    theta, _ = S.from_params(pid_start(4.3))
    st = S.Structure(4.3, (True, True))
    theta[[18, 21]] = 15000.0
    full = Problem(plant_43, [20_000.0, 22_500.0], [], st, theta=theta)
    cheap = Problem(plant_43, [22_500.0], [], st, theta=theta)
    x0 = S.to_x(theta)
    starts = [("pid", x0), ("r1", O.random_start(x0, np.random.default_rng(1)))]
    res = O.run_starts(full, starts, max_iter=2, keep=1, method="lse", screen_problem=cheap)
    assert cheap.evaluations > 0 and full.evaluations > 0
    best = [r for r in res if np.isfinite(r.gamma_grid)]
    assert len(best) == 1 and best[0].refined
    assert best[0].gamma_grid == pytest.approx(full.value(S.to_theta(best[0].x)), rel=1e-12)
    assert full.stable(S.to_theta(best[0].x))
    assert best[0].gamma_grid < 0.5 * full.value(theta)
    # every stabilised start keeps what it reached on the cheap problem, the chosen one the lowest there
    cheap_values = [r.gamma_screen_problem for r in res if r.stabilised]
    assert all(np.isfinite(cheap_values)) and best[0].gamma_screen_problem == min(cheap_values)
    again = O.run_starts(Problem(plant_43, [20_000.0, 22_500.0], [], st, theta=theta), starts,
                         max_iter=2, keep=1, method="lse",
                         screen_problem=Problem(plant_43, [22_500.0], [], st, theta=theta))
    np.testing.assert_array_equal([r.x for r in res], [r.x for r in again])
