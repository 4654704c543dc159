"""The running twin's AMB rotor losses from its own pole fluxes against the loss map."""
import dataclasses
import math

import numpy as np
import pytest

from twin.magnetics.spec import compile_amb
from twin.thermal import losses as L
from twin.thermal.params import load_thermal_rig
from twin.thermal.rotorloss import RotorLossMeter

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
RIG = ROOT / "scenarios" / "rigs" / "reference.toml"


@pytest.mark.parametrize("rpm,i_b,ic", [(15000, 2.4, (0, 0, 0, 0)), (30000, 3.5, (0.3, -0.2, 0.1, 0.0))])
def test_the_time_domain_loss_is_the_map_for_constant_currents(rpm, i_b, ic):
    """Constant currents, held speed: the material points' walk gives the waveform loss of the map
    (measured: 0.02 % at 15,000 rpm, I_c = 0; 0.14 % at 30,000 rpm with static control currents, where the
    walk's half-cycle counting and the map's rainflow count the unequal poles' loops a little differently)."""
    trig = load_thermal_rig(RIG)
    lp = trig.losses
    amb = compile_amb(trig.rig.amb)
    mu, ml = (L.lamination_mass_kg(trig.rig, s, lp.amb_stack_length_m) for s in ("amb_upper", "amb_lower"))
    meter = RotorLossMeter(amb, lp, mu, ml, 25e-6)
    n = 40000
    w = rpm * math.pi / 30
    out = np.zeros((n, 2))
    meter.block(np.tile(ic, (n, 1)).astype(float), np.zeros((n, 4)), np.full(n, w), np.full(n, i_b), out)
    for b in range(2):
        d = L.amb_rotor_density_per_hz(amb, i_b, lp, ic[2 * b], ic[2 * b + 1])
        ref = L.amb_rotor_loss_w(d, w / (2 * math.pi), (mu, ml)[b], lp.amb_rotor_loss_factor)
        assert out[100:, b].mean() == pytest.approx(ref, rel=2e-3)
    s = meter.summary()
    assert s["speeds_rpm"] == [float(rpm)]
    assert s["upper"]["mean"][0] == pytest.approx(out[:, 0].mean(), rel=1e-9)


def test_the_twins_logged_rotor_loss_at_a_held_speed(tmp_path):
    """0.5 s held at 15,000 rpm on the twin (2.4 A): the loss the run logs agrees with the map at I_c = 0
    within the control flux's second-order share, (I_c,rms / I_B)^2 (measured: +2.6 % / +4.2 % with
    0.36 / 0.50 A rms, against 2.3 % / 4.4 %), to 0.5 % of the map."""
    from twin.inputs.scenario import load_scenario
    from twin.sim import state
    from twin.sim.runner import simulate
    p = tmp_path / "held.toml"
    p.write_text(f"""[scenario]
name = "held_15k"
rig = "{RIG}"
controller = "{ROOT / 'firmware_model' / 'params' / 'pid_ib_2p4.toml'}"
initial_speed_rpm = 15000.0
[[speed]]
kind = "hold"
duration_s = 0.5
[simulation]
log = "full"
""")
    rows = []
    res = simulate(load_scenario(p), progress=False,
                   log_writer=lambda out, first, n, m: rows.append((out.log_rloss[:n].copy(),
                                                                    out.log_f[:n, state.LF_IC].copy())))
    loss = np.vstack([a for a, _ in rows])[4000:]      # after the first 0.1 s of lift-off
    ic = np.vstack([b for _, b in rows])[4000:]
    trig = load_thermal_rig(RIG)
    # the meter follows the pole-face waveform over the stack with its own factor (the flux-depth model's
    # equivalent, twin.thermal.losses.meter_factor, once the meter reads it): the map with that factor
    from twin.thermal.rotorloss import RotorLossMeter
    meter = RotorLossMeter.for_rig(trig.rig, 25e-6)
    m = L.loss_model(trig, 2.4)
    f15 = 250.0
    ref = [L.amb_rotor_loss_w(m.amb_upper_1hz, f15, m.lam_mass_upper_kg, meter.coef[4] / m.lam_mass_upper_kg),
           L.amb_rotor_loss_w(m.amb_lower_1hz, f15, m.lam_mass_lower_kg, meter.coef[5] / m.lam_mass_lower_kg)]
    rms = np.sqrt((ic ** 2).mean(axis=0))
    for b in range(2):
        second_order = (np.sqrt(0.5 * (rms[2 * b] ** 2 + rms[2 * b + 1] ** 2)) / 2.4) ** 2
        assert loss[:, b].mean() / ref[b] - 1 == pytest.approx(second_order, abs=5e-3)
    s = res.summary["amb_rotor_loss_w"]
    assert s["speeds_rpm"] == [15000.0]
    assert s["upper"]["mean"][0] == pytest.approx(ref[0], rel=0.05)
    assert s["lower"]["max"][0] >= s["lower"]["mean"][0]


def test_the_kernels_meter_samples_are_the_log_rows_every_eighth_tick():
    """The meter's sample rows that the kernel writes (no full-rate log needed) hold exactly what the full-rate
    log rows hold at block ticks 0, 8, 16, ...: the control currents, the AMB deflections, the speed and the bias;
    a run with the log off reports the same rotor losses as the same run logged."""
    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario
    from twin.sim import kernel as kn
    from twin.sim import model as mdl
    from twin.sim import state
    from twin.sim.runner import make_block, make_data, simulate
    scn = load_scenario(ROOT / "scenarios" / "hold_15k.toml")
    rig = load_rig(scn.rig_path)
    m = mdl.compile_model(rig, scn)
    d = make_data(m, scn.seed)
    n = 1003                                       # a block that does not end on a sample
    out = make_block(m, n, log_on=True, shapes_per_block=1, meter=True)
    kn.run_ticks(m, d, n, True, out)
    idx = np.arange(0, n, state.METER_EVERY)
    assert out.meter.shape == (idx.size, state.METER_COLS)
    np.testing.assert_array_equal(out.meter[:, 0:4], out.log_f[idx, state.LF_IC])
    np.testing.assert_array_equal(out.meter[:, 4:8], out.log_defl[idx, 2:6])
    np.testing.assert_array_equal(out.meter[:, 8:11], out.log_speed[idx])
    assert np.all(out.meter[:, 8] > 1500.0) and np.all(out.meter[:, 9] > 0.0)   # 15,000 rpm, a bias
    logged = []
    runs = [simulate(scn, rig=rig, model=m, progress=False, max_ticks=6000),
            simulate(dataclasses.replace(scn, log="full"), rig=rig, model=m, progress=False, max_ticks=6000,
                     log_writer=lambda o, first, k, mm: logged.append(o.log_rloss[:k].copy()))]
    a, b = (r.summary["amb_rotor_loss_w"] for r in runs)
    assert a == b
    per_tick = np.vstack(logged)
    assert per_tick.shape == (6000, 2)
    assert per_tick[4000:, 0].mean() == pytest.approx(a["upper"]["mean"][0], rel=0.05)
