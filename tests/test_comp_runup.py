"""A whole 0-30,000 rpm run-up with the synchronous compensation on, at a bias the paper's design model finds
no permissible controller for: the 1.6 A upper / 3.0 A lower set designed with the force-free notch and that
dissimilar bias in its model (``scenarios/runup_opt_ff_ib_u1p6_l3p0.toml``, the lowest upper bias found
permissible), the notch on from 13,000 rpm (about 25 s of CPU). The other compensated run-ups
(``scenarios/runup_opt_ff_ib_2p4.toml``, ``runup_opt_ff_ib_u1p8_l2p8.toml``; results in ``docs/runups/``) pass the
same checks when added to ``RUNUPS``; the suite runs one: the dissimilar pair takes every path an equal-bias run
takes and the per-bearing bias besides."""
import dataclasses
from pathlib import Path

import pytest

from twin.inputs.scenario import load_scenario
from twin.sim.runner import simulate

ROOT = Path(__file__).resolve().parents[1]


#: scenario and (upper, lower) bias of each run-up
RUNUPS = {"runup_opt_ff_ib_u1p6_l3p0": (1.6, 3.0)}


@pytest.fixture(scope="module", params=sorted(RUNUPS))
def run(request):
    scn = dataclasses.replace(load_scenario(ROOT / "scenarios" / f"{request.param}.toml"), log="off")
    return simulate(scn, progress=False)


def test_compensated_runup_stays_within_every_limit(run):
    s = run.summary
    upper, lower = RUNUPS[s["scenario"]]
    assert s["sim_time_s"] == pytest.approx(300.0)
    assert s["within_limits"]
    assert all(v == 0 for v in s["touchdown_contacts"].values())
    assert all(v == 0 for v in s["current_limit_ticks"].values())
    ic = s["max_abs_control_current_a"]
    assert max(ic["upper_x"], ic["upper_y"]) < upper                # |I_c| <= I_B of its own bearing
    assert max(ic["lower_x"], ic["lower_y"]) < lower
    for key, v in s["max_abs_deflection_m"].items():
        assert v < 0.5 * s["limits_m"][key], key


def test_the_notch_takes_the_1x_out_of_both_bearings_above_its_switch_on(run):
    """Off below 13,000 rpm (the bearings' 1x force passes the critical), force-free above; there the 1x control
    current is what the current loop leaves of the back-EMF, tens of mA against the ~1 A at the critical."""
    x = run.summary["synchronous_1x"]
    lo, hi, comp = (x["speed_min_rpm"], x["speed_max_rpm"], x["compensation"])
    cur = list(zip(x["current_a"]["upper"], x["current_a"]["lower"]))
    above = [k for k in range(len(lo)) if lo[k] >= 14_500]
    below = [k for k in range(len(lo)) if hi[k] <= 13_000]
    assert above and below
    assert all(comp[k] == "force-free" for k in above)
    assert all(comp[k] == "off" for k in below)
    peak_off = max(max(cur[k]) for k in below)
    assert peak_off > 0.5                                   # A, at the critical (the notch is off there)
    for k in above:
        assert max(cur[k]) < 0.05 * peak_off, (lo[k], cur[k])
