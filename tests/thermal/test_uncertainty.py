"""The calibration's posterior and the plan's bands (paper Section 4: 17 s at 2.6 A is the hold-out)."""
import json
from pathlib import Path

import numpy as np
import pytest

from twin.cli import main
from twin.errors import InputError
from twin.thermal import calibration as K
from twin.thermal.params import load_thermal_rig
from twin.thermal.uncertainty import laplace_posterior, load_posterior, plan_bands

ROOT = Path(__file__).resolve().parents[2]
REF = ROOT / "scenarios" / "rigs" / "reference.toml"
TARGETS = ROOT / "scenarios" / "calibration" / "thermal_targets.toml"
POST = ROOT / "scenarios" / "calibration" / "thermal_section4.posterior.json"


def test_the_laplace_posterior_of_a_linear_model():
    """For residuals linear in the values the Gauss-Newton covariance is exact: (J^T J + P^-1)^-1, here a
    two-target, two-tunable case worked by hand; the samples' covariance approaches it."""
    cal = K.load_calibration(TARGETS)
    cal = cal.__class__(cal.name, cal.source, 0.0, 1.0, cal.tunables[:2], cal.targets[:2])
    jac = np.array([[2.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])   # targets, then priors (ignored)

    class Fit:
        after = [0.5 * (cal.tunables[0].lo + cal.tunables[0].hi), 0.5 * (cal.tunables[1].lo + cal.tunables[1].hi)]
        jac_values = jac
    post = laplace_posterior(cal, Fit, samples=4000, seed=3)
    sig = np.array([t.prior_sigma for t in cal.tunables])
    want = np.linalg.inv(jac[:2].T @ jac[:2] + np.diag(1 / sig ** 2))
    assert np.allclose(post["cov"], want, rtol=1e-12)
    s = np.asarray(post["samples"])
    assert np.all(s >= [t.lo for t in cal.tunables]) and np.all(s <= [t.hi for t in cal.tunables])


def test_the_shipped_posterior_and_the_band_at_2p6a():
    """The shipped posterior: its tunables are the calibration's, every sample inside the bounds; the plan's
    5-95 % band of the whole-second hold at 2.6 A contains the paper's 17 s."""
    trig = load_thermal_rig(REF)
    post = load_posterior(POST, trig)
    cal = K.load_calibration(TARGETS)
    assert post["tunables"] == [t.name for t in cal.tunables]
    full = json.loads(POST.read_text())
    for v in post["samples"]:
        assert all(t.lo <= x <= t.hi for t, x in zip(cal.tunables, v))
    # the targets at the samples spread about as the reading uncertainty (not far more)
    for name, c in full["target_check"].items():
        t = next(t for t in cal.targets if t.name == name)
        if t.compare == "equal":
            assert c["samples_sd"] < 3.0 * t.tolerance, name
    b = plan_bands(trig, post, [2.6], max_c=92.0, cycles=200000, t30k_s=1.0, k=20)[2.6]
    assert b["t15k_whole_s"][0] <= 17.0 <= b["t15k_whole_s"][1]
    assert b["t15k_exact_s"][0] < b["t15k_exact_s"][1]
    assert b["cycle_s"][0] == pytest.approx(21.0 + b["t15k_s"][0], abs=0.05)


def test_plan_writes_and_prints_the_bands(tmp_path, capsys):
    out = tmp_path / "plan"
    rc = main(["plan", "fatigue", str(REF), "--bias-a", "2.6", "--max-rotor-temp-c", "92", "--cycles", "1000",
               "--posterior", str(POST), "--posterior-samples", "12", "--out", str(out)])
    assert rc in (0, None)
    d = json.loads((out / "plan.json").read_text())
    band = d["biases"][0]["band"]
    assert band["samples"] == 12 and len(band["test_days"]) == 2 and d["posterior"]["samples"] == 12
    assert "5-95 % bands" in capsys.readouterr().out


def test_a_bad_posterior_file(tmp_path):
    p = tmp_path / "post.json"
    p.write_text(json.dumps({"tunables": ["losses.nope"], "samples": [[1.0]] * 20}))
    with pytest.raises(InputError) as e:
        load_posterior(p, load_thermal_rig(REF))
    assert str(p) in str(e.value)
    p.write_text("{}")
    with pytest.raises(InputError):
        load_posterior(p, load_thermal_rig(REF))
    with pytest.raises(InputError):
        load_posterior(tmp_path / "missing.json", load_thermal_rig(REF))
