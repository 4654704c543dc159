"""Check a calibration on the nonlinear, fixed-point twin: a simulated run-up's 1x against the linear prediction.

The simulator demodulates the forward 1x orbit at the upper and lower
sensors and the specimen per 50 rpm bin (:func:`twin.sim.runner.synchronous_response`);
the linear prediction is the closed loop's steady-state unbalance response
(:mod:`twin.analysis.unbalance_response`) with the scenario's controller schedule
(:func:`~twin.analysis.unbalance_response.scenario_schedule`). They differ by what the
linear model leaves out: the ramp (a 300 s run-up passes a damped critical
quasi-statically, but not exactly), the fixed-point controller and PWM, the
nonlinear AMB force, noise and runout, and the static residual vectors of the
reduction.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.analysis.unbalance_response import scenario_schedule, unbalance_response

#: the simulator's 1x signals, in its order
SIM_LOCATIONS = ("upper_sensor", "lower_sensor", "specimen")


def _peak(speeds, a, lo, hi):
    sel = np.flatnonzero((speeds >= lo) & (speeds <= hi))
    k = sel[np.argmax(a[sel])]
    return float(speeds[k]), float(a[k])


def compare(scenario_path: str | Path, *, rig=None, controllers: dict | None = None,
            bands_rpm=((500.0, 4000.0), (8000.0, 15000.0)), progress: bool = True) -> dict:
    """Run a scenario and compare its 1x peaks per location and speed band with the linear prediction.

    ``rig`` replaces the scenario's rig; ``controllers`` maps controller file
    names (``pid_runup_low_speed.toml``) to the files to use instead.

    Returns
    -------
    dict
        ``speeds_rpm`` (bins), ``simulated_m`` and ``linear_m`` (location -> list),
        ``peaks``: per location and band ``{"band_rpm", "simulated_rpm", "simulated_um",
        "linear_rpm", "linear_um"}``, and ``summary`` (the run summary).
    """
    import dataclasses as dc

    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario
    from twin.sim.runner import simulate

    scn = load_scenario(scenario_path)
    rig = rig or load_rig(scn.rig_path)
    swap = controllers or {}

    def use(p: Path) -> Path:
        return Path(swap.get(Path(p).name, p))

    scn = dc.replace(scn, log="off", controller=use(scn.controller),
                     switches=tuple(dc.replace(sw, controller=use(sw.controller)) for sw in scn.switches))
    res = simulate(scn, rig=rig, progress=progress)
    speeds = res.sync_rpm
    lin = unbalance_response(rig, scenario_schedule(scn), speeds)
    out = {"scenario": str(scenario_path), "speeds_rpm": speeds.tolist(), "simulated_m": {}, "linear_m": {},
           "peaks": [], "summary": res.summary}
    for i, loc in enumerate(SIM_LOCATIONS):
        out["simulated_m"][loc] = res.sync_amp_m[i].tolist()
        out["linear_m"][loc] = lin[loc]["amplitude_m"].tolist()
        for lo, hi in bands_rpm:
            s_rpm, s_a = _peak(speeds, res.sync_amp_m[i], lo, hi)
            l_rpm, l_a = _peak(speeds, lin[loc]["amplitude_m"], lo, hi)
            out["peaks"].append({"location": loc, "band_rpm": [lo, hi], "simulated_rpm": s_rpm,
                                 "simulated_um": s_a * 1e6, "linear_rpm": l_rpm, "linear_um": l_a * 1e6})
    return out


def plot(cmp: dict, path: Path, *, title: str) -> None:
    """1x amplitude over speed per location: simulated run-up (solid) and linear prediction (dashed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sp = np.asarray(cmp["speeds_rpm"])
    fig, ax = plt.subplots(figsize=(10, 4.8), dpi=110)
    for loc, color in zip(SIM_LOCATIONS, ("C0", "C1", "C2")):
        ax.plot(sp, np.asarray(cmp["simulated_m"][loc]) * 1e6, color=color, lw=1.0, label=f"{loc}: run-up")
        ax.plot(sp, np.asarray(cmp["linear_m"][loc]) * 1e6, color=color, lw=1.0, ls="--",
                label=f"{loc}: linear steady state")
    ax.set_xlabel("speed (rpm)")
    ax.set_ylabel("forward 1x amplitude (µm)")
    ax.set_yscale("log")
    ax.set_ylim(bottom=0.05)  # below: noise and runout of the first revolutions, not unbalance response
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
