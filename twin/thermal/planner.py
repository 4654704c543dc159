"""The operator's test planner (paper Section 4): per bias, the shortest ``t_15k`` that keeps the rotor cool.

For a bias ``I_B`` and a hold ``t_30k``, the periodic steady state of the upper
rotor position falls monotonically with ``t_15k`` (more time at 15,000 rpm, where
the losses are smaller) towards the steady state of a continuous 15,000 rpm hold;
the planner finds the ``t_15k`` at which it equals the limit (Brent's method on
the steady state with the cycle-mean losses, to 1e-3 s), rounds it up to 0.1 s,
and integrates the whole test (``cycles`` cycles from ambient) at that point to
report the hottest cycle. ``t_15k`` is at least :data:`MIN_HOLD_S` (the paper's
shortest hold, which lets the speed settle). ``t15k_whole_s`` is the same in whole seconds, as the paper
stepped it (Fig. 16). Cycle time ``t_up + t_30k + t_down +
t_15k``; test time ``cycles x cycle / 86400`` days.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from twin.errors import InputError
from twin.thermal import cycle as C
from twin.thermal.losses import loss_model
from twin.thermal.network import KELVIN, build_network

MIN_HOLD_S = 1.0
MAX_HOLD_S = 3600.0


def lowest_reachable_c(net, model, cyc: C.CycleTimes) -> float:
    """Steady upper rotor temperature (deg C) for ``t_15k -> inf``: a continuous hold at the low speed."""
    hold = C.CycleTimes(cyc.low_rad_s, cyc.high_rad_s, 0.0, 0.0, 0.0, 1.0)
    return C.steady_upper_c(net, model, hold)


def plan_bias(trig, i_b: float, *, max_c: float, cycles: int, t30k_s: float, net=None, source="command line",
              integrate: bool = True) -> dict:
    """The plan for one bias; InputError if no hold time reaches the limit."""
    net = build_network(trig) if net is None else net
    model = loss_model(trig, i_b)

    def cyc(t15):
        return C.CycleTimes.paper(t30k_s, t15)

    def excess(t15):
        return C.steady_upper_c(net, model, cyc(t15)) - max_c

    floor = lowest_reachable_c(net, model, cyc(1.0))
    if floor >= max_c:
        raise InputError(source, "--max-rotor-temp-c",
                         f"{max_c:g} C cannot be reached at I_B = {i_b:g} A with t30k = {t30k_s:g} s by any hold "
                         f"time: the lowest reachable steady temperature is {floor:.1f} C (t15k -> infinity)")
    if excess(MIN_HOLD_S) <= 0:
        t15, binding = MIN_HOLD_S, False
    else:
        hi = 2 * MIN_HOLD_S
        while excess(hi) > 0:
            if hi >= MAX_HOLD_S:
                raise InputError(source, "--max-rotor-temp-c",
                                 f"{max_c:g} C needs t15k > {MAX_HOLD_S:g} s at I_B = {i_b:g} A (lowest reachable "
                                 f"steady temperature {floor:.2f} C)")
            hi = min(2 * hi, MAX_HOLD_S)
        t_exact = brentq(excess, MIN_HOLD_S, hi, xtol=1e-3)
        t15, binding = math.ceil(t_exact * 10 - 1e-6) / 10, True
    c = cyc(t15)
    row = {"bias_current_a": i_b, "t15k_s": t15, "t30k_s": t30k_s, "cycle_s": c.cycle_s,
           "steady_rotor_upper_c": C.steady_upper_c(net, model, c), "test_days": cycles * c.cycle_s / 86400.0,
           "limit_binding": binding, "lowest_reachable_c": floor,
           "t15k_exact_s": t_exact if binding else None}
    # as the paper stepped it: whole seconds
    t_whole = float(math.ceil(t_exact - 1e-9)) if binding else MIN_HOLD_S
    row["t15k_whole_s"] = t_whole
    row["cycle_whole_s"] = cyc(t_whole).cycle_s
    row["test_days_whole_s"] = cycles * cyc(t_whole).cycle_s / 86400.0
    if integrate:
        # the losses at the periodic steady state's temperatures throughout (the hot end of the test)
        _, m_hot = C.steady_with_feedback(net, model, c)
        steps = C.averaged_steps(net, C.cycle_mean_components(m_hot, c), c, 1)
        hist = C.integrate(net, np.full(net.n, net.ambient_k), steps, cycles)[0]
        up = hist[:, net.upper] - KELVIN
        row["rotor_upper_max_c"] = float(up.max())
        row["rotor_upper_end_c"] = float(up[-1])
    return row


def plan(trig, biases, *, max_c: float, cycles: int, t30k_s: float, integrate: bool = True) -> dict:
    """Plans for all ``biases`` (A): JSON-ready (``plan.json``)."""
    net = build_network(trig)
    if max_c <= trig.thermal.ambient_c:
        raise InputError("command line", "--max-rotor-temp-c",
                         f"{max_c:g} C is not above the ambient {trig.thermal.ambient_c:g} C of the rig's [thermal]")
    rows = [plan_bias(trig, b, max_c=max_c, cycles=cycles, t30k_s=t30k_s, net=net, integrate=integrate)
            for b in biases]
    return {"rig": trig.rig.source, "max_rotor_temp_c": max_c, "cycles": cycles, "t30k_s": t30k_s,
            "min_t15k_s": MIN_HOLD_S, "biases": rows}


def sweep_permissible(path, biases) -> tuple[list[float], list[dict]]:
    """The biases a design sweep (``twin design sweep``'s ``sweep.json``) found permissible.

    Returns ``(kept, excluded rows)``. InputError for a bias the sweep did not design.
    """
    from twin.checks import read_json
    d = read_json(path, "--sweep")
    try:
        grid = [float(b) for b in d["bias_current_a"]]
        feas = [bool(f) for f in d["feasible"]]
        gam = d.get("gamma") or [None] * len(grid)
    except (KeyError, TypeError, ValueError):
        raise InputError(str(path), "bias_current_a", "not a design sweep (needs bias_current_a and feasible lists)") \
            from None
    kept, out = [], []
    for b in biases:
        k = next((i for i, g in enumerate(grid) if abs(g - b) < 1e-9), None)
        if k is None:
            raise InputError(str(path), "--bias-a", f"{b:g} A is outside the sweep; it designed "
                                                     f"{grid[0]:g}-{grid[-1]:g} A in {len(grid)} steps "
                                                     f"({', '.join(f'{g:g}' for g in grid[:6])}, ...)")
        if feas[k]:
            kept.append(b)
        else:
            out.append({"bias_current_a": b, "permissible": False, "gamma": gam[k],
                        "reason": "no permissible controller in the sweep (gamma > 1)"})
    return kept, out
