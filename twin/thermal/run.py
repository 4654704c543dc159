"""A thermal run of a fatigue scenario: its ``[cycle]``, its bias, its rig's ``[losses]``/``[thermal]``.

The scenario's speed steps before the cycling (the initial acceleration) are
integrated with the time-resolved losses at the bias of the controller set in
force; the cycles with the cycle-mean losses at the bias of the set in force
when cycling starts (a switch during the cycling is refused).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.errors import InputError
from twin.thermal import cycle as C
from twin.thermal.losses import ROTOR_COMPONENTS, bias_pair, loss_model
from twin.thermal.network import build_network

DEFAULT_UNTIL_C = 94.0        # paper Section 4: the heating runs went to about 94 C


@dataclass(frozen=True)
class ThermalCase:
    """What a thermal run needs, validated."""
    name: str
    source: str
    trig: object
    cycle: C.CycleTimes
    cycles: int
    bias_a: float | tuple    # one bias for both bearings, or (upper, lower) of a set with lower_bias_current_a
    prefix: tuple          # (duration, w0, w1, bias) of the speed steps before cycling


def check_hold(source: str, key: str, value_s: float) -> None:
    """A hold time must be > 0 s (the paper's holds let the speed settle)."""
    if not value_s > 0:
        raise InputError(source, key, f"{value_s:g} s; a hold time must be > 0 s (the paper: 1-21 s)")


def load_case(scenario_path) -> ThermalCase:
    """Read a fatigue scenario and its rig for ``twin thermal``; InputError for anything it cannot run."""
    from firmware_model.params import load_params
    from twin.inputs.scenario import load_scenario
    from twin.thermal.params import load_thermal_rig
    scn = load_scenario(scenario_path)
    src = str(scenario_path)
    cyc = scn.cycle
    if cyc is None:
        raise InputError(src, "[cycle]", "missing: twin thermal integrates a fatigue scenario's [cycle]")
    check_hold(src, "cycle.hold_high_s", cyc.hold_high_s)
    check_hold(src, "cycle.hold_low_s", cyc.hold_low_s)
    trig = load_thermal_rig(scn.rig_path)
    fired = sorted((t, sw.controller) for sw in scn.switches if (t := scn.switch_time_s(sw)) is not None)
    if any(t > cyc.t0_s for t, _ in fired):
        raise InputError(src, "switch", "a controller switch during the cycling would change the bias; "
                                        "twin thermal needs one set from the start of [cycle] on")

    def bias_at(t_s: float) -> float:
        ctrl = scn.controller
        for t, c in fired:
            if t <= t_s:
                ctrl = c
        return load_params(ctrl).plant_bias       # a dissimilar set's (upper, lower) pair

    prefix = tuple((s.duration_s, s.omega0_rad_s, s.omega1_rad_s, bias_at(s.t0_s + 0.5 * s.duration_s))
                   for s in scn.segments if s.t0_s < cyc.t0_s - 1e-9)
    times = C.CycleTimes(cyc.low_rad_s, cyc.high_rad_s, cyc.ramp_up_s, cyc.hold_high_s, cyc.ramp_down_s,
                         cyc.hold_low_s)
    return ThermalCase(scn.name, src, trig, times, cyc.cycles, bias_at(cyc.t0_s), prefix)


def loss_split(model, cyc: C.CycleTimes) -> dict:
    """Loss per component (W): cycle mean, at the low and the high hold speed."""
    mean = C.cycle_mean_components(model, cyc)
    lo = model.components_w(cyc.low_rad_s, 0.0)
    hi = model.components_w(cyc.high_rad_s, 0.0)
    out = {}
    for k, name in enumerate(model.names):
        on_rotor = name in ROTOR_COMPONENTS or (name.startswith("windage_") and not name.endswith("_wall"))
        out[name] = {"cycle_mean_w": float(mean[k]), "at_low_speed_w": float(lo[k]),
                     "at_high_speed_w": float(hi[k]), "on_rotor": on_rotor}
    return out


def run_case(case: ThermalCase, *, until_c: float = DEFAULT_UNTIL_C, trig=None, progress=None) -> dict:
    """Integrate the case; the JSON-ready result (``twin thermal``'s ``<name>.thermal.json``)."""
    trig = case.trig if trig is None else trig
    net = build_network(trig)
    models = {}

    def model_at(i_b):
        i_b = case.bias_a if i_b is None else i_b
        if i_b not in models:
            models[i_b] = loss_model(trig, i_b)
        return models[i_b]

    res = C.simulate(net, model_at, case.cycle, case.cycles, prefix=case.prefix)
    n_lim = C.cycles_to_limit(res.upper_c, until_c)
    cyc = case.cycle
    stators = {name: res.temps_c[:, k].tolist() for k, name in enumerate(net.names)
               if name.startswith(("stator", "coil"))}
    return {
        "name": case.name, "scenario": case.source, "rig": trig.rig.source,
        "bias_current_a": bias_pair(case.bias_a)[0],
        **({"lower_bias_current_a": bias_pair(case.bias_a)[1]} if isinstance(case.bias_a, tuple) else {}),
        "cycle": {"low_rpm": cyc.low_rad_s * 30 / math.pi, "high_rpm": cyc.high_rad_s * 30 / math.pi,
                  "ramp_up_s": cyc.ramp_up_s, "t30k_s": cyc.hold_high_s, "ramp_down_s": cyc.ramp_down_s,
                  "t15k_s": cyc.hold_low_s, "cycle_s": cyc.cycle_s},
        "initial_acceleration_s": res.prefix_s,
        "cycles": res.cycles.tolist(),
        "time_h": (res.time_s / 3600.0).tolist(),
        "rotor_upper_c": res.upper_c.tolist(),
        "rotor_lower_c": res.lower_c.tolist(),
        "stator_c": stators,
        "water_c": res.temps_c[:, net.index("water")].tolist(),
        "until_c": until_c,
        "cycles_to_limit": None if n_lim is None else int(math.ceil(n_lim - 1e-9)),
        "cycles_to_limit_fractional": n_lim,
        "hours_to_limit": None if n_lim is None else (res.prefix_s + n_lim * cyc.cycle_s) / 3600.0,
        "steady_rotor_upper_c": float(res.steady_c[net.upper]),
        "steady_rotor_lower_c": float(res.steady_c[net.lower]),
        "steady_c": {name: float(res.steady_c[k]) for k, name in enumerate(net.names)},
        "loss_split": loss_split(model_at(None).at_temperatures(C.component_temps_c(net, res.steady_c + C.KELVIN)),
                                 cyc),
        "rotor_loss_cycle_mean_w": float(sum(res.comp_mean_w[k] for k, c in enumerate(model_at(None).names)
                                             if c in ROTOR_COMPONENTS
                                             or (c.startswith("windage_") and not c.endswith("_wall")))),
        "energy_balance": {"in_j": float(np.sum(res.e_in_j)), "out_j": float(np.sum(res.e_out_j)),
                           "stored_j": float(net.capacity_j_per_k @ (res.temps_c[-1] - res.temps_c[0]))},
    }
