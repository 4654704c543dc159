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

A bias is one current for both radial bearings or a pair ``(upper, lower)`` (A; paper Section 5,
dissimilar ``I_B``): :func:`twin.thermal.losses.loss_model` puts each bearing's losses at its own bias,
the limit stays on the upper rotor position. A row's ``bias_current_a`` is the upper bearing's bias
and ``lower_bias_current_a`` the lower's (equal for a single bias), as in the design's records.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from twin.errors import InputError
from twin.thermal import cycle as C
from twin.thermal.losses import bias_pair, loss_model
from twin.thermal.network import KELVIN, build_network

MIN_HOLD_S = 1.0
MAX_HOLD_S = 3600.0


def lowest_reachable_c(net, model, cyc: C.CycleTimes) -> float:
    """Steady upper rotor temperature (deg C) for ``t_15k -> inf``: a continuous hold at the low speed."""
    hold = C.CycleTimes(cyc.low_rad_s, cyc.high_rad_s, 0.0, 0.0, 0.0, 1.0)
    return C.steady_upper_c(net, model, hold)


def bias_label(i_b) -> str:
    """``"2.4"`` for one bias (or an equal pair), ``"2.0/3.0"`` for upper 2 A, lower 3 A (at least one
    decimal in a pair, so that it does not read as a fraction)."""
    u, lo = bias_pair(i_b)
    if u == lo:
        return f"{u:g}"
    return "/".join(f"{v:.1f}" if round(v, 1) == v else f"{v:g}" for v in (u, lo))


def plan_bias(trig, i_b, *, max_c: float, cycles: int, t30k_s: float, net=None, source="command line",
              integrate: bool = True) -> dict:
    """The plan for one bias (A; one number or a pair ``(upper, lower)``); InputError if no hold time reaches
    the limit."""
    net = build_network(trig) if net is None else net
    model = loss_model(trig, i_b)
    i_up, i_lo = bias_pair(i_b)
    lab = bias_label(i_b)

    def cyc(t15):
        return C.CycleTimes.paper(t30k_s, t15)

    def excess(t15):
        return C.steady_upper_c(net, model, cyc(t15)) - max_c

    floor = lowest_reachable_c(net, model, cyc(1.0))
    if floor >= max_c:
        raise InputError(source, "--max-rotor-temp-c",
                         f"{max_c:g} C cannot be reached at I_B = {lab} A with t30k = {t30k_s:g} s by any hold "
                         f"time: the lowest reachable steady temperature is {floor:.1f} C (t15k -> infinity)")
    if excess(MIN_HOLD_S) <= 0:
        t15, binding = MIN_HOLD_S, False
    else:
        hi = 2 * MIN_HOLD_S
        while excess(hi) > 0:
            if hi >= MAX_HOLD_S:
                raise InputError(source, "--max-rotor-temp-c",
                                 f"{max_c:g} C needs t15k > {MAX_HOLD_S:g} s at I_B = {lab} A (lowest reachable "
                                 f"steady temperature {floor:.2f} C)")
            hi = min(2 * hi, MAX_HOLD_S)
        t_exact = brentq(excess, MIN_HOLD_S, hi, xtol=1e-3)
        t15, binding = math.ceil(t_exact * 10 - 1e-6) / 10, True
    c = cyc(t15)
    # the periodic steady state with the losses at its own temperatures (C.steady_upper_c's, both positions)
    t_ss, m_hot = C.steady_with_feedback(net, model, c)
    row = {"bias_current_a": i_up, "lower_bias_current_a": i_lo, "t15k_s": t15, "t30k_s": t30k_s, "cycle_s": c.cycle_s,
           "steady_rotor_upper_c": float(t_ss[net.upper] - KELVIN),
           "steady_rotor_lower_c": float(t_ss[net.lower] - KELVIN),
           # every rotor lump (the PMSM rotor's magnets, the AMB stacks): where a dissimilar bias moves the heat
           "steady_rotor_nodes_c": {r.name: float(t_ss[net.index(r.name)] - KELVIN) for r in trig.thermal.rotor_nodes},
           "test_days": cycles * c.cycle_s / 86400.0,
           "limit_binding": binding, "lowest_reachable_c": floor,
           "t15k_exact_s": t_exact if binding else None}
    # as the paper stepped it: whole seconds
    t_whole = float(math.ceil(t_exact - 1e-9)) if binding else MIN_HOLD_S
    row["t15k_whole_s"] = t_whole
    row["cycle_whole_s"] = cyc(t_whole).cycle_s
    row["test_days_whole_s"] = cycles * cyc(t_whole).cycle_s / 86400.0
    if integrate:
        # the losses at the periodic steady state's temperatures throughout (the hot end of the test)
        steps = C.averaged_steps(net, C.cycle_mean_components(m_hot, c), c, 1)
        hist = C.integrate(net, np.full(net.n, net.ambient_k), steps, cycles)[0]
        up = hist[:, net.upper] - KELVIN
        row["rotor_upper_max_c"] = float(up.max())
        row["rotor_upper_end_c"] = float(up[-1])
    return row


def plan(trig, biases, *, max_c: float, cycles: int, t30k_s: float, integrate: bool = True) -> dict:
    """Plans for all ``biases`` (A; each one number or a pair ``(upper, lower)``): JSON-ready (``plan.json``)."""
    net = build_network(trig)
    if max_c <= trig.thermal.ambient_c:
        raise InputError("command line", "--max-rotor-temp-c",
                         f"{max_c:g} C is not above the ambient {trig.thermal.ambient_c:g} C of the rig's [thermal]")
    rows = [plan_bias(trig, b, max_c=max_c, cycles=cycles, t30k_s=t30k_s, net=net, integrate=integrate)
            for b in biases]
    return {"rig": trig.rig.source, "max_rotor_temp_c": max_c, "cycles": cycles, "t30k_s": t30k_s,
            "min_t15k_s": MIN_HOLD_S, "biases": rows}


def sweep_permissible(path, biases) -> tuple[list, list[dict]]:
    """The biases a design sweep (``twin design sweep``'s ``sweep.json``) or a dissimilar-bias map (``twin design
    map``'s ``map.json``: ``upper_bias_a``, ``lower_bias_a``, ``feasible[upper][lower]``) found permissible.

    Returns ``(kept, excluded rows)``. InputError for a bias the file did not design, and for a pair
    ``(upper, lower)`` of different currents checked against a sweep (it designs equal biases only).
    """
    from twin.checks import read_json
    d = read_json(path, "--sweep")
    if isinstance(d, dict) and "upper_bias_a" in d:
        return _map_permissible(path, d, biases)
    try:
        grid = [float(b) for b in d["bias_current_a"]]
        feas = [bool(f) for f in d["feasible"]]
        gam = d.get("gamma") or [None] * len(grid)
    except (KeyError, TypeError, ValueError):
        raise InputError(str(path), "bias_current_a", "not a design sweep (needs bias_current_a and feasible lists) "
                         "nor a dissimilar-bias map (upper_bias_a, lower_bias_a, feasible)") from None
    kept, out = [], []
    for entry in biases:
        b, lo = bias_pair(entry)
        if b != lo:
            raise InputError(str(path), "--bias-a", f"{bias_label(entry)} A is a dissimilar pair (upper/lower); a "
                             "design sweep designs equal biases only: give the map.json of twin design map")
        k = next((i for i, g in enumerate(grid) if abs(g - b) < 1e-9), None)
        if k is None:
            raise InputError(str(path), "--bias-a", f"{b:g} A is outside the sweep; it designed "
                                                     f"{grid[0]:g}-{grid[-1]:g} A in {len(grid)} steps "
                                                     f"({', '.join(f'{g:g}' for g in grid[:6])}, ...)")
        if feas[k]:
            kept.append(entry)
        else:
            out.append({"bias_current_a": b, "lower_bias_current_a": b, "permissible": False, "gamma": gam[k],
                        "reason": "no permissible controller in the sweep (gamma > 1)"})
    return kept, out


def _map_permissible(path, d: dict, biases) -> tuple[list, list[dict]]:
    """:func:`sweep_permissible` for a ``map.json``: each entry looked up at its (upper, lower) grid point (a
    single bias on the diagonal)."""
    try:
        up = [float(b) for b in d["upper_bias_a"]]
        lo = [float(b) for b in d["lower_bias_a"]]
        feas = [[bool(f) for f in row] for row in d["feasible"]]
        gam = d.get("gamma") or [[None] * len(lo) for _ in up]
        if len(feas) != len(up) or any(len(row) != len(lo) for row in feas):
            raise ValueError
    except (KeyError, TypeError, ValueError):
        raise InputError(str(path), "feasible", "not a dissimilar-bias map (needs upper_bias_a and lower_bias_a "
                         "lists and feasible as a list per upper bias of one value per lower bias)") from None
    kept, out = [], []
    for entry in biases:
        u, v = bias_pair(entry)
        i = next((k for k, g in enumerate(up) if abs(g - u) < 1e-9), None)
        j = next((k for k, g in enumerate(lo) if abs(g - v) < 1e-9), None)
        if i is None or j is None:
            raise InputError(str(path), "--bias-a", f"{bias_label(entry)} A (upper/lower) is not a point of the map; "
                             f"it designed upper {', '.join(f'{g:g}' for g in up)} A x lower "
                             f"{', '.join(f'{g:g}' for g in lo)} A")
        if feas[i][j]:
            kept.append(entry)
        else:
            out.append({"bias_current_a": u, "lower_bias_current_a": v, "permissible": False, "gamma": gam[i][j],
                        "reason": "no permissible controller in the map (gamma > 1)"})
    return kept, out
