"""twin design explain: every perturbation scales exactly its parameter; its sensitivity is that of two designs.

Earlier (old rig, cold designs from the PID and random starts, n_q +20 %): the two designs gave
d gamma/d ln n_q 0.0644 against explain's 0.0559; the cold designs landed in different local optima.
Warm designs (``design(warm=True)``) from one set, at +-5 %, follow one optimum (the test below).
"""
import numpy as np
import pytest

from firmware_model.params import PARAMS_DIR, load_params
from twin.design import explain as E
from twin.design import structure as S
from twin.design.procedure import design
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


def test_explain_sensitivity_equals_a_finite_difference_of_two_full_designs(reference_rig):
    """The issue's check: d gamma*/d ln n_q from the multipliers against two whole designs at n_q x 1.05^-+1.

    G_zw at 0 rpm at 4.3 A (one system, so the designs take seconds), every design warm from the
    shipped 4.3 A set with its own exact-norm and firmware checks. Measured: explain 0.0678 (11 binding
    peaks, KKT residual 1e-3), the designs 0.37530 / 0.38207, 0.0694: 2.3 % apart.
    """
    ps = load_params(PARAMS_DIR / "opt_ib_4p3.toml")
    theta0, st = S.from_params(ps)
    st = S.Structure(4.3, st.current_lowpass)
    res = E.explain(reference_rig, 4.3, theta0, st, {"G": [0.0], "S": []}, tick_s=None, names=["noise_q"],
                    log=lambda *m: None)
    assert res["kkt_residual"] < 0.01
    sens = res["sensitivities"][0]["d_gamma_d_ln_p"]
    p = next(q for q in E.PERTURBATIONS if q.name == "noise_q")
    f = 1.05
    g = []
    for fac in (1 / f, f):
        rig_p, spec_p = p.apply(reference_rig, DesignSpec(), fac)
        r = design(rig_p, 4.3, name="fd", starts=0, start_params=ps, single_speed_rpm=0.0, warm=True, spec=spec_p,
                   gamma_speeds_rpm=[0.0], max_rounds=1, log=lambda *m: None)
        assert r.gamma_exact == pytest.approx(r.gamma, rel=1e-3)
        g.append(r.gamma)
    assert g[0] < res["gamma"] < g[1]
    assert sens == pytest.approx((g[1] - g[0]) / (2 * np.log(f)), rel=0.08)
