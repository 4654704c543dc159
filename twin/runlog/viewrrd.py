"""Write a run's :class:`~twin.runlog.viewlayer.ViewData` as a Rerun recording (``.view.rrd``).

Entity layout and what each holds: see :mod:`twin.runlog.viewlayer`. Every
plotted entity has its ``SeriesLines`` (display name, color, ``MinMax``
aggregation for the envelopes) and an ``AnyValues`` ``unit``/``quantity``
logged as static data, so that the recording shows right without a blueprint
and a reader can check them; the layout comes from
:func:`twin.runlog.viewblueprint.view_blueprint`.
"""
from __future__ import annotations

import json

import numpy as np

from twin.runlog.blueprint import PALETTE, application_id
from twin.runlog.episodes import episode_lines
from twin.runlog.viewdata import (LOCATIONS, QUANTITIES, SHAPE_RATE_HZ, TIMELINE, ViewData, bias_lines,
                                  bias_transitions, current_limit_path)

#: bumped when the layout of the view layer changes; older layers are rebuilt by ``twin view``
VIEW_LAYER_VERSION = 11
LIMIT_COLOR = (230, 40, 40)
MARKER_COLOR = (60, 60, 60)
#: severity of each episode kind in the event log
EPISODE_LEVEL = {"voltage_limit": "WARN", "current_limit": "WARN", "fixed_point_overflow": "WARN",
                 "touchdown_contact": "ERROR"}


def _time(ticks, tick_s: float):
    import rerun as rr
    return rr.TimeColumn(TIMELINE, duration=np.asarray(ticks, np.int64) * tick_s)


def _series(rec, path: str, ticks, values, *, name: str, unit: str, quantity: str, color, envelope: bool,
            tick_s: float, width: float = 1.0, step: bool = False) -> None:
    import rerun as rr

    style = rr.SeriesLines(names=[name], colors=[color], widths=[width],
                           aggregation_policy="MinMax" if envelope else None,
                           interpolation_mode="StepAfter" if step else None)
    rec.log(path, style, rr.AnyValues(unit=unit, quantity=quantity), static=True)
    rec.send_columns(path, indexes=[_time(ticks, tick_s)],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


#: a legend row's height as a share of a time plot's height (plots are about 230 px tall at 1600 x 1000)
LEGEND_ROW = 0.085
#: at most this share of a plot's height is kept free above the data for the legend: a five-row
#: legend over a coil voltage at its 47 V limit would otherwise stretch the axis to 130 V and
#: squeeze the data into the lower half; above the cap the legend may cover the last samples
LEGEND_MAX_SHARE = 0.2


def plot_ranges(d: ViewData, legend_rows: dict[str, int], shown_limits: dict[str, list[float]]):
    """y range of every time plot, from the data (and the limit lines shown): ``{plot: (low, high)}``.

    The legend sits in the top-right corner; the range leaves it room above the
    data of the last fifth of the run, at most ``LEGEND_MAX_SHARE`` of the plot.
    """
    out = {}

    def rng(plot, key, cols, *, zero=False):
        v = d.env_values[key][..., cols]
        extra = shown_limits.get(plot, [])
        lo, hi = min([float(np.min(v))] + extra), max([float(np.max(v))] + extra)
        tail = v[int(0.8 * len(v)):]
        hi_right = max([float(np.max(tail)) if tail.size else hi] + extra)
        if zero:
            lo = 0.0
        else:
            m = max(abs(lo), abs(hi))
            lo, hi, hi_right = -m, m, max(hi_right, -float(np.min(tail)) if tail.size else m)
        span = (hi - lo) or 1.0
        free = 1.0 - min(LEGEND_MAX_SHARE, LEGEND_ROW * (legend_rows.get(plot, 0) + 0.5))
        top = max(hi + 0.08 * span, lo + (hi_right - lo) / free)
        return lo - (0.0 if zero else 0.04 * span), top

    if "deflection" in d.env_values:
        out["bearings"] = rng("bearings", "deflection", [0, 1, 2, 3], zero=True)
        out["specimen"] = rng("specimen", "deflection", [4], zero=True)
    for key in ("position", "current", "voltage", "ripple", "duty"):
        if key in d.env_values:
            out[key] = rng(key, key, [0, 1, 2, 3], zero=key == "ripple")
    if "rotor_loss" in d.env_values:
        out["rotor_loss"] = rng("rotor_loss", "rotor_loss", [0, 1], zero=True)
    if d.speed_rpm is not None and len(d.speed_rpm):
        hi = float(np.max(d.speed_rpm)) or 1.0
        out["speed"] = (-0.04 * hi, 1.1 * hi)
    return out


def limit_visible(limit: float, data_peak: float) -> bool:
    """A limit line is shown by default when it is within 3x the data's peak (the plot stays readable)."""
    return abs(limit) < 3 * max(abs(data_peak), 1e-12)


def write_rrd(out, log_path, info, d: ViewData, shapes, summary: dict | None) -> None:
    """Write the view layer of ``log_path`` to ``out``."""
    import rerun as rr

    from twin.runlog.viewblueprint import view_blueprint
    from twin.runlog.viewpanels import figure_campbell, figure_one_x, figure_over_speed, summary_markdown

    rec = rr.RecordingStream(application_id(log_path), recording_id=f"{log_path.stem}-view")
    rec.save(str(out))
    gaps = dict(zip(d.node_ids, d.gaps_m))
    visible, ranges = _write_plots(rec, d, gaps, summary)
    visible.update(_write_orbits(rec, d, gaps))
    has_shapes = _write_shapes(rec, shapes, d.tick_s)
    _write_events(rec, d, ranges)
    _states(rec, d, d.tick_s)
    rec.log("/summary", rr.TextDocument(summary_markdown(info, d, summary), media_type="text/markdown"), static=True)
    rec.log("/figures/over_speed", rr.EncodedImage(contents=figure_over_speed(d, summary), media_type="image/png"),
            static=True)
    camp = figure_campbell(d)
    if camp is not None:
        rec.log("/figures/campbell", rr.EncodedImage(contents=camp, media_type="image/png"), static=True)
    one_x = figure_one_x(summary)
    if one_x is not None:
        rec.log("/figures/one_x", rr.EncodedImage(contents=one_x, media_type="image/png"), static=True)
    params = {"version": VIEW_LAYER_VERSION, "end_s": d.end_tick * d.tick_s, "ranges": ranges, "visible": visible,
              "has_shapes": has_shapes, "has_campbell": camp is not None, "has_one_x": one_x is not None}
    rec.log("/meta/view", rr.AnyValues(blueprint_params=json.dumps(params)), static=True)
    rec.send_blueprint(view_blueprint(params))
    rec.flush()
    rec.disconnect()


def _write_plots(rec, d: ViewData, gaps: dict, summary: dict | None):
    """Envelopes, limit lines (air gaps, +-I_B, +-U_max), speed and bias; return (limit visibility, y ranges)."""
    ts, end = d.tick_s, d.end_tick
    visible: dict[str, bool] = {}
    shown: dict[str, list[float]] = {}
    for q in QUANTITIES:
        if q.key not in d.env_ticks:
            continue
        t, v = d.env_ticks[q.key], d.env_values[q.key]
        for j, (name, label) in enumerate(zip(q.names, q.labels)):
            _series(rec, f"/plot/{q.key}/{name}", t[:, :, j].ravel(), v[:, :, j].ravel(), name=label, unit=q.unit,
                    quantity=q.title, color=PALETTE[j % len(PALETTE)], envelope=True, tick_s=ts)
    for j, n in enumerate(d.node_ids):
        key, label = LOCATIONS[n]
        g_um = gaps[n] * 1e6
        _series(rec, f"/limits/deflection/{key}", [0, end], [g_um, g_um], name=f"{label} clearance", unit="um",
                quantity="radial clearance", color=PALETTE[j % len(PALETTE)], envelope=False, tick_s=ts, width=1.5)
        visible[f"/limits/deflection/{key}"] = limit_visible(g_um, float(np.max(d.env_values["deflection"][..., j])))
        if visible[f"/limits/deflection/{key}"]:
            shown.setdefault("specimen" if n == 9 else "bearings", []).append(g_um)
    limit_lines = 0
    if d.bias_ticks:
        # the limit of the current commands, +-I_B: a pair of lines per bearing where the lower has its own bias
        for lower, name, ticks, values in bias_lines(d):
            if not ticks:
                continue
            bt, ba = list(ticks) + [end], list(values) + [values[-1]]
            for sign, pm in ((1, "+"), (-1, "-")):
                _series(rec, current_limit_path(pm, lower), bt, np.array(ba) * sign, name=pm + name, unit="A",
                        quantity="bias current of the lower AMB (limit of its current commands)" if lower else
                        "bias current (limit of the current command)", color=LIMIT_COLOR, envelope=False,
                        tick_s=ts, width=1.5, step=True)
            limit_lines += 2
        top = max(d.bias_a + d.lower_bias_a)       # with a lower bearing's own bias: the larger of the two
        visible["/limits/current"] = limit_visible(top, float(np.max(np.abs(d.env_values["current"]))))
        if visible["/limits/current"]:
            shown["current"] = [top, -top]
        for lower, name, ticks, values in bias_lines(d):     # a line per bearing where the lower has its own
            if ticks:
                _series(rec, "/plot/bias/lower" if lower else "/plot/bias", list(ticks) + [end],
                        list(values) + [values[-1]], name=name, unit="A",
                        quantity="bias current of the lower AMB" if lower else "bias current",
                        color=PALETTE[int(lower)], envelope=False, tick_s=ts, step=True)
    u_max = _voltage_limit(summary)
    if u_max:
        for sign, nm in ((1, "+U_max"), (-1, "-U_max")):
            _series(rec, f"/limits/voltage/{nm}", [0, end], [sign * u_max] * 2, name=nm, unit="V",
                    quantity="coil voltage at the duty limit", color=LIMIT_COLOR, envelope=False, tick_s=ts,
                    width=1.5)
        # shown only if the voltage stays clear of it; at the limit the lines would just retrace the data
        peak = float(np.max(np.abs(d.env_values["voltage"])))
        visible["/limits/voltage"] = limit_visible(u_max, peak) and peak < 0.98 * u_max
        if visible["/limits/voltage"]:
            shown["voltage"] = [u_max, -u_max]
    if d.speed_ticks is not None:
        _series(rec, "/plot/speed", d.speed_ticks, d.speed_rpm, name="speed", unit="rpm", quantity="spin speed",
                color=PALETTE[0], envelope=False, tick_s=ts)
    marker = 1 if d.milestones else 0
    shown_gaps = {n: visible[f"/limits/deflection/{LOCATIONS[n][0]}"] for n in d.node_ids}
    legend_rows = {"bearings": 4 + marker + sum(v for n, v in shown_gaps.items() if n != 9),
                   "specimen": 1 + marker + shown_gaps.get(9, False),
                   "current": 4 + marker + limit_lines * visible.get("/limits/current", False),
                   "voltage": 4 + marker + 2 * visible.get("/limits/voltage", False),
                   "position": 4 + marker, "ripple": 4 + marker, "duty": 4 + marker, "rotor_loss": 2 + marker}
    return visible, plot_ranges(d, legend_rows, shown)


def _write_orbits(rec, d: ViewData, gaps: dict) -> dict[str, bool]:
    """Sensor and rotor orbits (um) and the AMB air gap rings; return the rings' default visibility."""
    import rerun as rr

    ts = d.tick_s
    visible = {}
    gap_amb = {"upper": gaps.get(3, 0.4e-3), "lower": gaps.get(6, 0.4e-3)}
    for side in ("upper", "lower"):
        peak = 0.0
        for part, key, color in (("sensor", side, PALETTE[0]), ("rotor", f"{side}_rotor", PALETTE[1])):
            strips = [o * 1e6 for o in d.orbits[key]]
            if not strips:
                continue
            rec.send_columns(f"/orbit/{side}/{part}", indexes=[_time(d.orbit_ticks, ts)],
                             columns=rr.LineStrips2D.columns(strips=[[s] for s in strips],
                                                             colors=[color] * len(strips))
                             .partition([1] * len(strips)))
            rec.log(f"/orbit/{side}/{part}", rr.AnyValues(unit="um"), static=True)
            peak = max([peak] + [float(np.max(np.abs(s))) for s in strips if len(s)])
        a = np.linspace(0, 2 * np.pi, 181)
        g = gap_amb[side] * 1e6
        rec.log(f"/orbit/{side}/air_gap", rr.LineStrips2D([np.stack([g * np.cos(a), g * np.sin(a)], 1)],
                                                          colors=[LIMIT_COLOR], labels=[f"air gap {g:.0f} um"]),
                static=True)
        visible[f"/orbit/{side}/air_gap"] = limit_visible(g, peak)
    return visible


def _write_shapes(rec, shapes, ts: float) -> bool:
    """Rotor deflection shapes at ``SHAPE_RATE_HZ`` as 3D strips (x, y exaggerated); False if there are none."""
    import rerun as rr

    st, z, x, y = shapes
    if not len(st):
        return False
    every = max(1, int(round(len(st) / max(1.0, (st[-1] - st[0]) * ts * SHAPE_RATE_HZ)))) if len(st) > 1 else 1
    st, z, x, y = st[::every], z[::every], x[::every], y[::every]
    length = float(np.ptp(z[0])) or 1.0
    peak = float(np.max(np.hypot(x, y))) or 1.0
    k = 0.1 * length / peak
    pts = np.stack([x * k, y * k, z], axis=2)
    rec.send_columns("/shape/rotor", indexes=[_time(st, ts)],
                     columns=rr.LineStrips3D.columns(strips=[[p] for p in pts]).partition([1] * len(st)))
    rec.log("/shape/axis", rr.LineStrips3D([[[0, 0, float(z[0].min())], [0, 0, float(z[0].max())]]],
                                           colors=[(128, 128, 128)]), static=True)
    rec.log("/shape/rotor", rr.AnyValues(exaggeration=k, unit="m (x, y exaggerated)"), static=True)
    return True


def _write_events(rec, d: ViewData, ranges: dict) -> None:
    """Episodes (a line at the start and one at the end), milestones, and a marker per milestone on every plot."""
    import rerun as rr

    ts = d.tick_s
    rows = []
    for ep in d.episodes:
        s, e = episode_lines(ep, ts)
        lvl = EPISODE_LEVEL[ep.kind]
        rows += [(ep.start_tick, s, lvl), (ep.end_tick, e, lvl)]
    for m in d.milestones:
        rows.append((m.tick, f"{m.kind}: {m.text}", "INFO"))
    rows.sort(key=lambda r: r[0])
    if rows:
        rec.send_columns("/events", indexes=[_time([r[0] for r in rows], ts)],
                         columns=rr.TextLog.columns(text=[r[1] for r in rows], level=[r[2] for r in rows]))
    if not d.milestones:
        return
    mt = [m.tick for m in d.milestones]
    rec.send_columns("/milestones", indexes=[_time(mt, ts)],
                     columns=rr.TextLog.columns(text=[f"{m.kind}: {m.text}" for m in d.milestones],
                                                level=["INFO"] * len(mt)))
    for plot, (lo, hi) in ranges.items():
        rec.log(f"/markers/{plot}", rr.SeriesPoints(names=["milestone"], colors=[MARKER_COLOR], markers=["down"],
                                                    marker_sizes=[7.0]), static=True)
        rec.send_columns(f"/markers/{plot}", indexes=[_time(mt, ts)],
                         columns=rr.Scalars.columns(scalars=np.full(len(mt), lo + (hi - lo) * 0.9)))


def _states(rec, d: ViewData, ts: float) -> None:
    """State lanes: controller set and I_B, and one lane per episode kind and place."""
    import rerun as rr

    lanes: dict[str, list[tuple[int, str]]] = {}
    for lower, name, ticks, values in bias_lines(d):      # a lane per bearing where the lower has its own
        lane = "/states/bias_lower" if lower else "/states/bias"
        if ticks:
            lanes[lane] = [(ticks[0], f"{name} {values[0]:.4g} A")]
            for t0, t1, b0, b1 in bias_transitions(d, lower):
                lanes[lane] += [(t0, f"{name} {b0:.4g} -> {b1:.4g} A"), (t1 + 1, f"{name} {b1:.4g} A")]
    for ep in d.episodes:
        key = f"/states/{ep.kind}/{ep.where.replace(' ', '_')}"
        lanes.setdefault(key, [])
        lanes[key] += [(ep.start_tick, ep.kind.replace("_", " ")), (ep.end_tick, "")]
    for m in d.milestones:
        if m.kind.startswith("fault"):
            lanes.setdefault("/states/fault", []).append((m.tick, m.text if m.kind == "fault start" else ""))
    for path, items in lanes.items():
        items.sort(key=lambda r: r[0])
        rec.send_columns(path, indexes=[_time([t for t, _ in items], ts)],
                         columns=rr.StateChange.columns(state=[s for _, s in items]))


def _voltage_limit(summary: dict | None) -> float | None:
    """``U_max`` (V), the coil voltage at the duty limit: the summary's peak voltage over its voltage use."""
    if not summary:
        return None
    for ch, use in summary.get("voltage_use", {}).items():
        if use and use > 0:
            return float(summary["max_abs_voltage_v"][ch]) / float(use)
    return None



#: display names of the full-rate fields (channel fields -> what they are)
def _field_label(channel: str, f: str) -> str:
    from twin.runlog.viewdata import LOCATIONS as locs
    if channel == "deflection" and f.startswith("n"):
        node, axis = f[1:].split("_")
        return f"{locs[int(node)][1]} {axis}" if int(node) in locs else f
    return f.replace("pos_", "position ").replace("cur_", "current ").replace("_", " ")


#: view unit and scale of the full-rate channels (SI -> unit shown)
FULL_UNITS = {"m": ("um", 1e6), "rad/s": ("rpm", 60 / (2 * np.pi)), "1": ("counts", 1.0)}


def send_full_window(rec, log_path, info, t_from: float | None, t_to: float | None):
    """Send every full-rate channel of ``[t_from, t_to)`` to ``/full/<channel>``; return the tab showing them."""
    import rerun as rr
    import rerun.blueprint as rrb

    from twin.runlog.reader import read_log

    ts = info.tick_ns * 1e-9
    views = []
    for c in info.channel_objects():
        ticks, v = read_log(log_path, c.name, t_from, t_to)
        if not len(ticks):
            continue
        unit, scale = FULL_UNITS.get(c.unit, (c.unit, 1.0))
        names = [_field_label(c.name, f) for f in c.fields]
        path = f"/full/{c.name}"
        rec.log(path, rr.SeriesLines(names=names, colors=[PALETTE[k % len(PALETTE)] for k in range(len(names))],
                                     aggregation_policy="MinMax"),
                rr.AnyValues(unit=unit, quantity=c.name), static=True)
        rec.send_columns(path, indexes=[_time(ticks, ts)],
                         columns=rr.Scalars.columns(scalars=v.astype(np.float64) * scale))
        views.append(rrb.TimeSeriesView(name=f"{c.name.replace('_', ' ')} [{unit}]", origin=path,
                                        plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True)))
    lo = 0.0 if t_from is None else t_from
    hi = "end" if t_to is None else f"{t_to:g}"
    return rrb.Grid(*views, name=f"full rate {lo:g}-{hi} s")


def stored_blueprint_params(rrd_path) -> dict | None:
    """The blueprint parameters stored in a view layer (``/meta/view``), None if it has none of this version."""
    import rerun.chunk as rrc

    for chunk in rrc.RrdReader(str(rrd_path)).stream():
        if chunk.entity_path == "/meta/view":
            rb = chunk.to_record_batch()
            col = next(n for n in rb.schema.names if n.endswith("blueprint_params"))
            params = json.loads(rb.column(col).flatten()[0].as_py())
            return params if params.get("version") == VIEW_LAYER_VERSION else None
    return None
