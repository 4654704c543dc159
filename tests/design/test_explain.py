"""twin design explain: the sensitivity of the optimal gamma against a finite difference of two full designs."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import load_params
from twin.design import explain as E
from twin.design import structure as S
from twin.design.procedure import design
from twin.design.weights import DesignSpec

ROOT = Path(__file__).resolve().parents[2]


def test_sensitivity_equals_the_finite_difference_of_two_designs(reference_rig):
    """Position-noise scaling at 4.3 A, G_zw at standstill only (one system: small and quick).

    Two full designs (``twin.design.procedure.design``: optimiser, exact norms, Gamma) from the same
    start, with the nominal and the perturbed noise, against explain's warm re-optimisation.
    """
    ps = load_params(ROOT / "firmware_model" / "params" / "opt_ib_4p3.toml")
    theta, st = S.from_params(ps)
    sets = {"G": [0.0], "S": []}
    res = E.explain(reference_rig, 4.3, theta, st, sets, tick_s=None, names=["noise_q"], max_outer=6,
                    log=lambda *a: None)
    row = res["sensitivities"][0]
    assert row["gamma_fixed_controller"] >= row["gamma"] - 1e-12         # re-optimising never does worse
    start = S.to_params(np.array([res["parameters"][n] for n in S.NAMES]), st, name="nominal")
    g = []
    for f in (1.0, 1.0 + row["step"]):
        r = design(reference_rig, 4.3, name="fd", starts=0, start_params=start, max_rounds=1, max_polish=0,
                   design_speeds=sets, exact_speeds=True, gamma_speeds_rpm=[0.0],
                   spec=dataclasses.replace(DesignSpec(), n_q_max_m=DesignSpec().n_q_max_m * f), log=lambda *a: None)
        g.append(r.gamma)
    fd = (g[1] - g[0]) / np.log(1.0 + row["step"])
    assert g[0] == pytest.approx(res["gamma"], rel=2e-3)
    assert row["d_gamma_d_ln_p"] == pytest.approx(fd, rel=0.1, abs=2e-3)
