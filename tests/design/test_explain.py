"""twin design explain: every perturbation scales exactly its parameter; the multipliers' closed form.

The issue's check against a finite difference of two designs is not in the suite (measured in a
script, 4.3 A, G_zw at 0 rpm): explain minimised from the shipped set to its optimum (0.3225, three
trust passes, KKT residual 1.5e-3), both perturbed problems minimised warm from it, AMB gap x1.02^-+1:
-0.1004 from the two optima against explain's -0.0984 (2 %); n_q: 0.0466 against 0.0486 (4 %); whole
warm ``design()`` runs gave the same values. Not a suite test because the optimum this problem ends in
is not reproducible across processes: run under pytest the same calls ended at 0.3247, and the +2 %
problem's minimisation went on to another optimum (0.3788); the long trust runs (900 iterations)
amplify round-off differences. Before the optimum ran to convergence (one pass at its iteration cap,
0.3786) the difference was -0.50 against 0.068.
"""
import numpy as np
import pytest

from twin.design import explain as E
from twin.design.weights import DesignSpec


@pytest.mark.parametrize("p", E.PERTURBATIONS, ids=[p.name for p in E.PERTURBATIONS])
def test_each_perturbation_scales_its_parameter_and_nothing_else(reference_rig, p):
    spec = DesignSpec()
    rig2, spec2 = p.apply(reference_rig, spec, 1.1)
    assert p.plausible[0] <= 1.0 <= p.plausible[1] and p.plausible[0] < p.plausible[1] and p.source and 0 < p.step <= 0.2

    def flat(r, s):
        import dataclasses
        out = {}

        def walk(prefix, v):
            if dataclasses.is_dataclass(v):
                for f in dataclasses.fields(v):
                    walk(f"{prefix}.{f.name}", getattr(v, f.name))
            elif isinstance(v, (tuple, list)):
                for k, w in enumerate(v):
                    walk(f"{prefix}[{k}]", w)
            elif isinstance(v, (int, float)) and not isinstance(v, bool):
                out[prefix] = float(v)
        walk("rig", r)
        walk("spec", s)
        return out
    a, b = flat(reference_rig, spec), flat(rig2, spec2)
    a.update({k: 1.0 for k in b if k not in a and ".modal_frequency_factors[" in k})   # () means factors 1
    changed = {k: b[k] / a[k] for k in a if a[k] != b.get(k, 1.0)}
    assert changed, p.name
    if p.name == "amp_delay":
        assert list(changed) == ["rig.amplifier.compute_s"]
        assert rig2.amplifier.delay_s == pytest.approx(1.1 * reference_rig.amplifier.delay_s, rel=1e-12)
    else:
        np.testing.assert_allclose(list(changed.values()), 1.1, rtol=1e-12)
    expect = {**{f"zeta_{j}": 1 for j in range(1, 7)}, **{f"freq_{j}": 1 for j in range(1, 7)}, "lid_damping": 2,
              "amb_gap": 1, "pmsm_gap": 1, "lid_tilt": 1,
              "base_springs": 2, "sensor_delay": 1, "antialias": 1, "digital_lp": 1, "amp_delay": 1,
              "unbalance": 4, "noise_q": 1, "noise_i": 1}
    if p.name in expect:
        assert len(changed) == expect[p.name], sorted(changed)


def test_multipliers_give_the_derivative_of_a_closed_form_minimax_value():
    """min_x max(x^2 + p, (x - 2)^2): x* = 1 - p/4, gamma* = (1 + p/4)^2, d gamma*/dp = (1 + p/4)/2.

    The envelope theorem with the multipliers of :func:`explain.multipliers` on the two peaks'
    gradients (2x, 2(x - 2)) and their p-derivatives (1, 0) must give the closed form.
    """
    for p in (0.0, 0.4, -0.8):
        x = 1.0 - p / 4.0
        lam, res = E.multipliers(np.array([[2.0 * x], [2.0 * (x - 2.0)]]))
        assert res < 1e-9 and lam.min() >= 0 and abs(lam.sum() - 1) < 1e-12
        assert lam @ np.array([1.0, 0.0]) == pytest.approx((1.0 + p / 4.0) / 2.0, rel=1e-6)
    # away from the minimax point no convex combination vanishes: the residual says so
    lam, res = E.multipliers(np.array([[2.0], [1.0]]))
    assert res > 0.4



def test_non_unique_multipliers_give_the_one_sided_derivatives_of_a_kinked_optimal_value():
    """min_x max(x + a p, -x, x): two peaks with the same gradient, multipliers not unique.

    Closed form (a > 0): gamma*(p) = a p / 2 for p >= 0 and 0 for p <= 0, so the rate up is a / 2 and
    the rate down 0; the multiplier set is lambda_2 = 1/2, lambda_1 + lambda_3 = 1/2. A single multiplier
    vector gives one number in between; :func:`explain.derivative_range` must give both ends.
    """
    a = 0.8
    grads, dsig = np.array([[1.0], [-1.0], [1.0]]), np.array([a, 0.0, 0.0])
    lam, res = E.multipliers(grads)
    assert res < 1e-9
    down, up = E.derivative_range(grads, dsig, lam)
    assert down == pytest.approx(0.0, abs=1e-8) and up == pytest.approx(a / 2.0, rel=1e-6)

    def gamma_star(p):                 # the closed form checked by a dense scan in x
        x = np.linspace(-2.0, 2.0, 400_001)
        return np.max([x + a * p, -x, x], axis=0).min()
    h = 1e-3
    assert (gamma_star(h) - gamma_star(0.0)) / h == pytest.approx(up, abs=2e-3)
    assert (gamma_star(0.0) - gamma_star(-h)) / h == pytest.approx(down, abs=2e-3)
    # unique multipliers (the two-peak closed form above): both ends equal the single estimate
    x = 1.0
    g2, d2 = np.array([[2.0 * x], [2.0 * (x - 2.0)]]), np.array([1.0, 0.0])
    lam2, _ = E.multipliers(g2)
    assert E.derivative_range(g2, d2, lam2) == pytest.approx((lam2 @ d2, lam2 @ d2), rel=1e-6)


def test_explain_reports_one_sided_rates_consistent_with_its_range_ends(reference_rig):
    """explain() end to end on a small problem (4.3 A shipped set, G_zw at 0 rpm, two parameters, no polish)."""
    from pathlib import Path

    from firmware_model.params import load_params
    from twin.design import structure as S
    ps = load_params(Path(__file__).resolve().parents[2] / "firmware_model" / "params" / "opt_ib_4p3.toml")
    theta, st = S.from_params(ps)
    res = E.explain(reference_rig, 4.3, theta, st, {"G": [0.0], "S": []}, tick_s=None,
                    names=["amb_gap", "noise_q"], polish=False, log=lambda *_: None)
    assert [r["name"] for r in res["sensitivities"]] == ["amb_gap", "noise_q"]
    for r in res["sensitivities"]:
        down, up = r["d_gamma_d_ln_p_down"], r["d_gamma_d_ln_p_up"]
        assert down <= up + 1e-12
        lo, hi = r["plausible"]
        assert r["gamma_at_plausible_ends"] == pytest.approx([res["gamma"] + down * np.log(lo),
                                                              res["gamma"] + up * np.log(hi)])
    # together at their favourable ends: no worse than the better single end of any of them
    best_single = min(min(r["gamma_at_plausible_ends"]) for r in res["sensitivities"])
    assert res["gamma_all_favourable_first_order"] <= min(best_single, res["gamma"]) + 1e-9
