"""The thermal calibration recovers known parameters from synthetic targets."""
from dataclasses import replace

import pytest

from twin.thermal import calibration as K
from twin.thermal.params import load_thermal_rig

RIG = "scenarios/rigs/reference.toml"
TARGETS = "scenarios/calibration/thermal_targets.toml"


def test_calibration_recovers_known_parameters_from_synthetic_targets():
    trig = load_thermal_rig(RIG)
    cal = K.load_calibration(TARGETS)
    truth = {"losses.amb_rotor_loss_factor": 1.85, "losses.thrust_disk_loss_30k_w": 22.0,
             "thermal.rotor_emissivity": 0.3}
    tunables = tuple(t for t in cal.tunables if t.name in truth)
    true_rig = trig
    for n, v in truth.items():
        true_rig = K.set_value(true_rig, n, v)
    # the paper's kinds of target (one heating time, steady states at both biases and both cycles), with the
    # values the true rig gives; equal targets only
    base = {t.name: t for t in cal.targets}
    targets = (replace(base["cycles_to_94c_at_3p5a"], compare="equal"),
               replace(base["steady_above_100c_at_2p4a"], compare="equal"),
               replace(base["steady_above_100c_at_2p4a"], name="steady_3p5a", bias_current_a=3.5, compare="equal"),
               replace(base["steady_2p4a_t15k_12s"], compare="equal"))
    values = K.evaluate(true_rig, replace(cal, targets=targets))
    targets = tuple(replace(t, value=v, tolerance=max(1e-3 * abs(v), 1e-3)) for t, v in zip(targets, values))
    synth = replace(cal, tunables=tunables, targets=targets, prior_weight=0.0)
    fit = K.calibrate(trig, synth, max_evals=60)
    for t, v in zip(tunables, fit.after):
        assert v == pytest.approx(truth[t.name], rel=0.01), t.name
    assert all(t.met(m) for t, m in zip(targets, fit.metrics_after))
    # and the start was far away
    assert any(abs(b / truth[t.name] - 1) > 0.3 for t, b in zip(tunables, fit.before))


def test_the_shipped_calibration_meets_the_papers_section_4_facts():
    trig = load_thermal_rig(RIG)
    cal = K.load_calibration(TARGETS)
    assert not any("2.6" in t.source or t.bias_current_a == 2.6 for t in cal.targets)   # the hold-out
    for t, m in zip(cal.targets, K.evaluate(trig, cal)):
        assert t.met(m), (t.name, m)
