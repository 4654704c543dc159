"""The shipped optimised sets (firmware_model/params/opt_ib_*.toml): load, quantise, levitate the twin."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import build_registers, load_params
from twin.analysis.closedloop import closed_loop, max_real_pole
from twin.inputs.rig import load_rig

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ("opt_ib_2p4", "opt_ib_2p6", "opt_ib_3p0", "opt_ib_4p0", "opt_ib_4p3")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_set_loads_quantises_and_is_stable_on_the_linear_loop(name):
    path = ROOT / "firmware_model" / "params" / f"{name}.toml"
    ps = load_params(path)
    assert ps.bias_current_a == pytest.approx(float(name.split("_")[-1].replace("p", ".")))
    regs = build_registers(ps)
    assert max(abs(c.rel_error) for c in regs.coefficients.values()) < 1e-4
    rig = load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")
    for rpm in (0.0, 15_000.0, 31_000.0):
        assert max_real_pole(closed_loop(rig, ps, speed_rad_s=rpm * np.pi / 30)) < 0


def test_an_optimised_set_levitates_the_twin_with_the_fixed_point_controller(tmp_path):
    """The smoke scenario (0.3 s, levitation then 3,000 rpm) with opt_ib_2p4 in the bit-exact firmware."""
    from twin.inputs.scenario import load_scenario
    from twin.sim.runner import simulate
    scn = load_scenario(ROOT / "scenarios" / "smoke.toml")
    scn = dataclasses.replace(scn, controller=ROOT / "firmware_model" / "params" / "opt_ib_2p4.toml", log="off")
    res = simulate(scn, rig=load_rig(scn.rig_path), progress=False)
    s = res.summary
    assert s.get("aborted_at_s") is None
    for loc, v in s["max_abs_deflection_m"].items():
        assert v < 0.25 * s["limits_m"][loc], loc
    assert max(s["max_abs_control_current_a"].values()) < 2.4
    assert all(v == 0 for v in s["touchdown_contacts"].values())


def test_gamma_curve_agrees_with_exact_norms_of_the_state_space_loops():
    """``Gamma(Omega)``'s grid norms (twin/design/gamma.py) against SLICOT's exact norms of the LFTs.

    ``G_zw`` and each ``W_S S_ii`` are built as python-control ``StateSpace`` (Eq. 10 and
    Fig. 11A) and their H-infinity norms computed by AB13DD; the grid plus its local
    refinement may fall short of the exact peak by its spacing, never exceed it.
    """
    from twin.design import structure as S
    from twin.design.gamma import gamma_curve
    from twin.design.lft import hinf_norm, lft
    from twin.design.plant import N_W, N_Z, PlantModel, sensitivity_plant, weighted_plant
    ps = load_params(ROOT / "firmware_model" / "params" / "opt_ib_4p3.toml")
    theta, st = S.from_params(ps)
    pm = PlantModel(load_rig(ROOT / "scenarios" / "rigs" / "reference.toml"), ps.bias_current_a)
    speeds = [0.0, 18_000.0]
    curve = gamma_curve(pm, theta, st, speeds, refine=False)
    K = S.controller_ss(theta, st)
    for k, rpm in enumerate(speeds):
        om = rpm * np.pi / 30
        g_exact = hinf_norm(lft(weighted_plant(pm, om), K, N_W, N_Z))[0]
        assert g_exact * (1 - 5e-3) <= curve.G_norm[k] <= g_exact * (1 + 1e-6)
        WS = lft(sensitivity_plant(pm, om), K, 4, 4)
        for i in (0, 2):
            s_exact = hinf_norm(WS[i, i])[0]
            assert s_exact * (1 - 5e-3) <= curve.S_weighted_channels[k, i] <= s_exact * (1 + 1e-6)


@pytest.mark.parametrize("name", ("opt_ib_2p4", "opt_ib_4p3", "single_speed_22500rpm"))
def test_the_shipped_design_file_reports_what_twin_gamma_and_slicot_compute_for_its_set(name):
    """docs/design/NAME.design.json against its set (firmware_model/params/NAME.toml, or docs/design/NAME.toml
    for the single-speed example) on the reference rig.

    ``Gamma_max`` and ``Gamma_min`` are recomputed by ``twin gamma``'s function at the speeds where the
    file has them (its curve includes the refined speeds), ``gamma_exact`` by SLICOT's exact norm of the
    binding system: a file left behind by an older rig, controller or code fails here.
    """
    import json

    from twin.design import structure as S
    from twin.design.gamma import gamma_at
    from twin.design.lft import hinf_norm, lft
    from twin.design.plant import N_W, N_Z, PlantModel, sensitivity_plant, weighted_plant
    d = json.loads((ROOT / "docs" / "design" / f"{name}.design.json").read_text())
    shipped = ROOT / "firmware_model" / "params" / f"{name}.toml"
    ps = load_params(shipped if shipped.exists() else ROOT / "docs" / "design" / f"{name}.toml")
    theta, st = S.from_params(ps)
    pm = PlantModel(load_rig(ROOT / "scenarios" / "rigs" / "reference.toml"), ps.bias_current_a)
    gam = np.asarray(d["Gamma"])
    # permissible means Eq. 23 over the whole speed range, for a single-speed design too (Fig. 10B)
    assert d["feasible"] is bool(gam.max() <= 1.0)
    for k, want in ((int(np.argmax(gam)), d["Gamma_max"]), (int(np.argmin(gam)), d["Gamma_min"])):
        g, sii, _ = gamma_at(pm, theta, st, d["speeds_rpm"][k])
        # the single-speed set's W_S S (~70, not in its design) moves 2.4e-6 with the file's rounded parameters
        assert max(g, sii.max()) == pytest.approx(want, rel=1e-5 if name.startswith("single") else 1e-6)
    top = max(d["exact_norms"], key=lambda e: e["exact"])
    om = top["speed_rpm"] * np.pi / 30
    K = S.controller_ss(theta, st)
    sys = lft(weighted_plant(pm, om), K, N_W, N_Z) if top["kind"] == "G" else lft(sensitivity_plant(pm, om), K, 4, 4)
    assert hinf_norm(sys)[0] == pytest.approx(d["gamma_exact"], rel=1e-4)
