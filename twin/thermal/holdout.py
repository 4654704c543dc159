"""Predictions the Section-4 calibration did not see: the lower measurement position and the Fig. 16 transient.

``python -m twin.thermal.holdout RIG OUT.json [--posterior FILE]``

* **Lower position over the cycles** (paper Fig. 15, lower sensor): the rig's model from ambient, after
  the initial acceleration (150 s to 15,000 rpm), cycling at 3.5 A and 2.4 A (t30k = t15k = 2 s); the
  lower position at the cycle where the upper one reaches 94 C (the paper: 387 and 806 cycles) and
  where it first exceeds the IR sensors' 50 C floor (paper Section 4: "can only measure temperatures
  above 50 C").
* **Fig. 16 transient**: continuing the 2.4 A run from the upper position's 94.7 C, t30k = 1 s and
  t15k = 21 s, then t15k = 12 s and 11 s. The paper gives the start (94.7 C), the direction (falling
  at 21 s), the two steady states (about 91.5 and 92.5 C) and that the temperature "started to rise
  again" below 12 s; the model gives the steady states, the time constants (63 % of each step) and the
  temperature after each hour.
* With ``--posterior``: the same at the first 24 posterior samples (5-95 % band).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

UPPER_LIMIT_C = 94.0
SENSOR_FLOOR_C = 50.0
PAPER = {"cycles_to_94c": {3.5: 387, 2.4: 806}, "fig16_start_c": 94.7, "fig16_steady_12s_c": 91.5,
         "fig16_steady_11s_c": 92.5}


def _first(values, limit):
    idx = np.nonzero(np.asarray(values) >= limit)[0]
    return int(idx[0]) if idx.size else None


def predict(trig) -> dict:
    from twin.thermal import cycle as C
    from twin.thermal.losses import loss_model
    from twin.thermal.network import KELVIN, build_network
    net = build_network(trig)
    out = {"lower_position": {}, "fig16": {}}
    t_94 = None
    for i_b in (3.5, 2.4):
        model = loss_model(trig, i_b)
        cyc = C.CycleTimes.paper(2.0, 2.0)
        res = C.simulate(net, lambda b, m=model: m, cyc, 3000, prefix=((150.0, 0.0, cyc.low_rad_s, i_b),))
        k = C.cycles_to_limit(res.upper_c, UPPER_LIMIT_C)
        kk = None if k is None else int(math.ceil(k))
        k50 = _first(res.lower_c, SENSOR_FLOOR_C)
        row = {"cycles_to_94c_upper": k, "paper_cycles_to_94c_upper": PAPER["cycles_to_94c"][i_b],
               "lower_c_at_that_cycle": None if kk is None else float(res.lower_c[kk]),
               "upper_minus_lower_k_at_that_cycle": None if kk is None else float(res.upper_c[kk] - res.lower_c[kk]),
               "lower_c_at_paper_cycle": float(res.lower_c[PAPER["cycles_to_94c"][i_b]]),
               "cycle_lower_exceeds_50c": k50, "steady_lower_c": float(res.steady_c[net.lower]),
               "steady_upper_c": float(res.steady_c[net.upper]),
               "lower_c_every_100_cycles": res.lower_c[::100].tolist(),
               "upper_c_every_100_cycles": res.upper_c[::100].tolist(),
               "coil_c_at_that_cycle": {n: float(res.temps_c[kk, j]) for j, n in enumerate(net.names)
                                        if n.startswith(("coil", "stator"))} if kk is not None else None}
        out["lower_position"][str(i_b)] = row
        if i_b == 2.4:
            # the state where the upper position reaches 94.7 C (Fig. 16's start)
            k947 = C.cycles_to_limit(res.upper_c, PAPER["fig16_start_c"])
            if k947 is not None:
                t_94 = res.temps_c[int(math.floor(k947))] + KELVIN
            else:
                t_94 = res.temps_c[-1] + KELVIN
    model = loss_model(trig, 2.4)
    t = t_94
    steps_out = []
    for t15 in (21.0, 12.0, 11.0):
        cyc = C.CycleTimes.paper(1.0, t15)
        n = int(8 * 3600 / cyc.cycle_s)
        hist = [t.copy()]
        done = 0
        while done < n:
            m = model.at_temperatures(C.component_temps_c(net, t))
            steps = C.averaged_steps(net, C.cycle_mean_components(m, cyc), cyc, 4)
            h = C.integrate(net, t, steps, C.FEEDBACK_CYCLES)[0]
            hist += list(h[1:])
            t = h[-1]
            done += C.FEEDBACK_CYCLES
        hist = np.asarray(hist) - KELVIN
        up = hist[:, net.upper]
        steady = C.steady_upper_c(net, model, cyc)
        d0 = up[0] - steady
        frac = np.abs(up - steady) <= abs(d0) * math.exp(-1)
        k63 = int(np.argmax(frac)) if frac.any() else None
        per_h = int(round(3600 / cyc.cycle_s))
        steps_out.append({"t30k_s": 1.0, "t15k_s": t15, "cycle_s": cyc.cycle_s, "start_upper_c": float(up[0]),
                          "steady_upper_c": steady, "direction": "falls" if d0 > 0 else "rises",
                          "time_constant_h": None if k63 is None else k63 * cyc.cycle_s / 3600.0,
                          "upper_c_each_hour": up[::per_h][:9].tolist(),
                          "lower_c_each_hour": hist[::per_h, net.lower][:9].tolist()})
    out["fig16"] = {"steps": steps_out, "paper": {k: v for k, v in PAPER.items() if k.startswith("fig16")},
                    "steady_11s_minus_12s_k": steps_out[2]["steady_upper_c"] - steps_out[1]["steady_upper_c"],
                    "paper_steady_11s_minus_12s_k": PAPER["fig16_steady_11s_c"] - PAPER["fig16_steady_12s_c"]}
    return out


def main(argv=None) -> int:
    from twin.thermal.params import load_thermal_rig
    ap = argparse.ArgumentParser(prog="python -m twin.thermal.holdout", description=__doc__.split("\n")[0])
    ap.add_argument("rig")
    ap.add_argument("out")
    ap.add_argument("--posterior")
    ap.add_argument("--samples", type=int, default=24)
    a = ap.parse_args(argv)
    trig = load_thermal_rig(a.rig)
    res = predict(trig)
    if a.posterior:
        from twin.thermal.uncertainty import band, load_posterior, sample_rigs
        post = load_posterior(a.posterior, trig)
        sam = [predict(s) for s in sample_rigs(trig, post, a.samples)]
        res["bands"] = {"samples": len(sam), "level_percent": [5, 95]}
        for ib in ("3.5", "2.4"):
            res["bands"][f"lower_c_at_94c_upper_{ib}a"] = band([s["lower_position"][ib]["lower_c_at_that_cycle"]
                                                                for s in sam])
            res["bands"][f"cycles_to_94c_upper_{ib}a"] = band([s["lower_position"][ib]["cycles_to_94c_upper"]
                                                               for s in sam])
        for j, t15 in enumerate((21, 12, 11)):
            res["bands"][f"fig16_steady_{t15}s_c"] = band([s["fig16"]["steps"][j]["steady_upper_c"] for s in sam])
            res["bands"][f"fig16_time_constant_{t15}s_h"] = band([s["fig16"]["steps"][j]["time_constant_h"]
                                                                  for s in sam])
    for ib, r in res["lower_position"].items():
        print(f"I_B = {ib} A: upper reaches 94 C at cycle {r['cycles_to_94c_upper'] or float('nan'):.0f} "
              f"(paper {r['paper_cycles_to_94c_upper']}); lower then {r['lower_c_at_that_cycle'] or float('nan'):.1f} C "
              f"(at the paper's cycle {r['lower_c_at_paper_cycle']:.1f} C), above 50 C from cycle "
              f"{r['cycle_lower_exceeds_50c']}; steady lower {r['steady_lower_c']:.1f} C")
    for s in res["fig16"]["steps"]:
        print(f"Fig. 16, t15k = {s['t15k_s']:g} s: {s['start_upper_c']:.2f} C {s['direction']} to "
              f"{s['steady_upper_c']:.2f} C, time constant {s['time_constant_h'] or float('nan'):.2f} h; each hour "
              + " ".join(f"{v:.1f}" for v in s["upper_c_each_hour"]))
    if "bands" in res:
        for k, v in res["bands"].items():
            if isinstance(v, list):
                print(f"  band {k}: {v[0]:.4g} - {v[1]:.4g}")
    Path(a.out).write_text(json.dumps(res, indent=1))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
