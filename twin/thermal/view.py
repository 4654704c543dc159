"""A thermal run in Rerun, like a run-up's view layer: ``<name>.thermal.rrd``, opened by ``twin view``.

Entities (timelines ``time``, the duration since the start of the run, and ``cycle``):

* ``/plot/temperature/<node>``: every node's temperature (C) at the end of each cycle; the upper and lower
  measurement positions as ``rotor_upper`` / ``rotor_lower``; ``/plot/temperature/steady_upper`` the
  periodic steady state; ``/limits/temperature/94C``, ``92C``;
* ``/plot/loss/<component>``: the cycle-mean loss of every component (W; constant over the cycles,
  the losses do not depend on temperature);
* ``/bars/loss_low``, ``/bars/loss_high``: the loss split at the low and the high hold speed;
* ``/summary`` (Markdown), ``/figures/thermal`` (the Fig. 15-like PNG).

Tabs: temperatures, losses, summary.
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

TIMELINE = "time"
LIMITS_C = (94.0, 92.0)


def _plt_png(res: dict) -> bytes:
    from twin.thermal.figures import thermal_figure
    buf = io.BytesIO()
    thermal_figure([res], buf)      # matplotlib's savefig takes a file object as well as a path
    return buf.getvalue()


def _bias_text(res: dict) -> str:
    """The result's bias: one number, or ``upper/lower`` for a set with a lower bearing's own bias."""
    from twin.thermal.planner import bias_label
    return bias_label((res["bias_current_a"], res.get("lower_bias_current_a", res["bias_current_a"])))


def summary_markdown(res: dict) -> str:
    c = res["cycle"]
    n = res["cycles_to_limit"]
    lines = [f"# {res['name']}: rotor temperature over fatigue cycles", "",
             f"I_B **{_bias_text(res)} A**, cycle {c['low_rpm']:.0f} -> {c['high_rpm']:.0f} rpm in "
             f"{c['ramp_up_s']:g} s, hold t30k {c['t30k_s']:g} s, back in {c['ramp_down_s']:g} s, hold t15k "
             f"{c['t15k_s']:g} s ({c['cycle_s']:g} s); {len(res['cycles']) - 1} cycles after "
             f"{res['initial_acceleration_s']:g} s of initial acceleration", "",
             f"- upper rotor reaches {res['until_c']:g} C: " + (f"in cycle {n} ({res['hours_to_limit']:.2f} h)"
                                                               if n is not None else "not in this run"),
             f"- periodic steady state: upper {res['steady_rotor_upper_c']:.1f} C, lower "
             f"{res['steady_rotor_lower_c']:.1f} C", "",
             "| loss | where | at low speed (W) | at high speed (W) | cycle mean (W) |", "|---|---|---:|---:|---:|"]
    for k, v in res["loss_split"].items():
        lines.append(f"| {k} | {'rotor' if v['on_rotor'] else 'stator'} | {v['at_low_speed_w']:.1f} | "
                     f"{v['at_high_speed_w']:.1f} | {v['cycle_mean_w']:.1f} |")
    lines += ["", "| node | steady state (C) |", "|---|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in res["steady_c"].items()]
    return "\n".join(lines) + "\n"


def _series(rec, path, t_s, values, *, name, unit, color, width=2.0, cycles=None):
    import rerun as rr
    rec.log(path, rr.SeriesLines(names=[name], colors=[color], widths=[width]), rr.AnyValues(unit=unit), static=True)
    idx = [rr.TimeColumn(TIMELINE, duration=np.asarray(t_s, float))]
    if cycles is not None:
        idx.append(rr.TimeColumn("cycle", sequence=np.asarray(cycles, np.int64)))
    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


def blueprint(active_tab: int = 0):
    """The recording's layout: temperatures, losses, summary."""
    import rerun.blueprint as rrb
    temps = rrb.TimeSeriesView(name="rotor and stator temperature [C]", origin="/",
                               contents=["/plot/temperature/**", "/limits/temperature/**"],
                               plot_legend=rrb.PlotLegend(corner="RightBottom"))
    losses = rrb.Horizontal(
        rrb.TimeSeriesView(name="cycle-mean losses [W]", origin="/plot/loss"),
        rrb.Vertical(rrb.BarChartView(name="losses at the low hold speed [W]", origin="/bars/loss_low"),
                     rrb.BarChartView(name="losses at the high hold speed [W]", origin="/bars/loss_high")),
        name="losses")
    summary = rrb.Horizontal(rrb.TextDocumentView(name="summary", origin="/summary"),
                             rrb.Spatial2DView(name="figure", origin="/figures/thermal"), name="summary")
    return rrb.Blueprint(rrb.Tabs(rrb.Vertical(temps, name="temperatures"), losses, summary, active_tab=active_tab),
                         rrb.TimePanel(timeline=TIMELINE, state="collapsed"))


def write_thermal_rrd(res: dict, out: Path, png: bytes | None = None) -> None:
    """Write a thermal run (the ``<name>.thermal.json`` content) as a Rerun recording."""
    import rerun as rr

    from twin.runlog.blueprint import PALETTE
    rec = rr.RecordingStream("amb-twin thermal", recording_id=f"{res['name']}-thermal")
    rec.save(str(out))
    t = np.asarray(res["time_h"]) * 3600.0
    cyc = np.asarray(res["cycles"])
    nodes = {"rotor_upper": res["rotor_upper_c"], "rotor_lower": res["rotor_lower_c"], **res["stator_c"],
             "water": res["water_c"]}
    for j, (k, v) in enumerate(nodes.items()):
        _series(rec, f"/plot/temperature/{k}", t, v, name=k.replace("_", " "), unit="C",
                color=PALETTE[j % len(PALETTE)], width=2.5 if k.startswith("rotor") else 1.2, cycles=cyc)
    ends = [t[0], t[-1]]
    _series(rec, "/plot/temperature/steady_upper", ends, [res["steady_rotor_upper_c"]] * 2,
            name="upper: periodic steady state", unit="C", color=PALETTE[0], width=1.0, cycles=[cyc[0], cyc[-1]])
    for lim in LIMITS_C:
        _series(rec, f"/limits/temperature/{lim:g}C", ends, [lim, lim], name=f"{lim:g} C", unit="C",
                color=(230, 40, 40), width=1.0, cycles=[cyc[0], cyc[-1]])
    split = res["loss_split"]
    for j, (k, v) in enumerate(split.items()):
        _series(rec, f"/plot/loss/{k}", ends, [v["cycle_mean_w"]] * 2, name=k.replace("_", " "), unit="W",
                color=PALETTE[j % len(PALETTE)], cycles=[cyc[0], cyc[-1]])
    rec.log("/bars/loss_low", rr.BarChart([v["at_low_speed_w"] for v in split.values()]), static=True)
    rec.log("/bars/loss_high", rr.BarChart([v["at_high_speed_w"] for v in split.values()]), static=True)
    rec.log("/bars/components", rr.TextDocument(", ".join(split)), static=True)
    rec.log("/summary", rr.TextDocument(summary_markdown(res), media_type="text/markdown"), static=True)
    rec.log("/figures/thermal", rr.EncodedImage(contents=png if png is not None else _plt_png(res),
                                                media_type="image/png"), static=True)
    rec.log("/meta/thermal", rr.AnyValues(result=json.dumps({k: res[k] for k in ("name", "bias_current_a",
                                                                                 "cycles_to_limit")})), static=True)
    rec.send_blueprint(blueprint())
    rec.flush()
    rec.disconnect()


def open_thermal(rrd: Path, *, sink, grpc_port: int | None = None):
    """Send a ``.thermal.rrd`` to a viewer (``sink``: ``"web"`` or ``"spawn"``); returns ``(stream, grpc uri)``."""
    import rerun as rr
    import rerun.chunk as rrc

    from twin.runlog.viewer import start_relay
    rec = rr.RecordingStream("amb-twin thermal", recording_id=f"{Path(rrd).name.removesuffix('.thermal.rrd')}-thermal")
    uri = None
    if sink == "web":
        uri = start_relay(rec, grpc_port=grpc_port, memory_limit="1GiB")
    else:
        rec.spawn(memory_limit="25%")
    rec.send_chunks(rrc.RrdReader(str(rrd)).stream())
    rec.send_blueprint(blueprint())
    rec.flush()
    return rec, uri
