"""Blueprint of a run's view layer: tabs that show a run without configuration.

* **run**: radial deflection at the bearings and at the specimen (um), control
  currents (A, +-I_B), coil voltages (V), speed (rpm), each with its y range
  from the data and room at the top for the legend, milestones marked on every
  plot; state lanes of the limit episodes and the event log below.
* **orbits**: XY orbits at the upper and lower sensors (um, with rulers, the
  air gap ring shown when the orbit comes within a third of it), the rotor
  deflection shape and the speed.
* **over speed**: peaks over speed, the Campbell map and the 1x control current and displacement per AMB
  (images with axes; ``twin view --compare`` adds another run's 1x).
* **summary**: the run's Markdown summary, milestones and events.
* **signals**: sensor positions, current ripple, duty codes, bias current.

Limit series are separate entities: shown by default when within 3x of the
data's peak, otherwise hidden (one click in the view's entity list shows them).
"""
from __future__ import annotations

from twin.runlog.viewdata import LOCATIONS, TIMELINE, current_limit_path

BEARINGS = tuple(LOCATIONS[n][0] for n in (2, 3, 6, 8))
SPECIMEN = LOCATIONS[9][0]
AXES = ("upper_x", "upper_y", "lower_x", "lower_y")


def _whole_run(end_s: float):
    """x axis over the whole run.

    Each plot has its own (``Independent``): a plot linked to the global range
    follows the time cursor (the last 60 s of a streamed recording), not the run.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    return rrb.TimeAxis(link="Independent", view_range=rr.TimeRange(
        start=rr.TimeRangeBoundary.absolute(seconds=0.0), end=rr.TimeRangeBoundary.absolute(seconds=end_s)))


def _plot(name: str, entities, limits, key: str | None, ranges, visible, *, legend: bool = True):
    """A time plot over the whole run; ``key`` names its y range and its milestone markers (``/markers/<key>``)."""
    import rerun.blueprint as rrb

    contents = list(entities) + list(limits) + ([f"/markers/{key}"] if key else [])
    overrides = {p: rrb.EntityBehavior(visible=False) for p in limits
                 if not visible.get(p, visible.get(p.rsplit("/", 1)[0], False))}
    axis = rrb.ScalarAxis(range=ranges[key]) if key in ranges else None
    return rrb.TimeSeriesView(name=name, origin="/", contents=contents, overrides=overrides or None, axis_y=axis,
                              axis_x=_whole_run(ranges["end_s"]),
                              plot_legend=rrb.PlotLegend(corner="RightTop", visible=legend))


def _log_view(name: str, origin: str):
    """A text log without the entity-path column (every row of a stream has the same)."""
    import rerun.blueprint as rrb
    from rerun.blueprint.encodings import TextLogColumn

    cols = rrb.TextLogColumns(text_log_columns=[TextLogColumn("EntityPath", visible=False), TextLogColumn("LogLevel"),
                                                TextLogColumn("Body")])
    return rrb.TextLogView(name=name, origin=origin, columns=cols)


def run_tab(ranges, visible):
    """The ``run`` tab."""
    import rerun.blueprint as rrb

    defl = _plot("radial deflection at the bearings [um]", [f"/plot/deflection/{b}" for b in BEARINGS],
                 [f"/limits/deflection/{b}" for b in BEARINGS], "bearings", ranges, visible)
    spec = _plot("radial deflection, specimen [um]", [f"/plot/deflection/{SPECIMEN}"],
                 [f"/limits/deflection/{SPECIMEN}"],
                 "specimen", ranges, visible)
    cur = _plot("control current [A], limit +-I_B", [f"/plot/current/{a}" for a in AXES],
                [current_limit_path(pm, lower) for lower in (False, True) for pm in "+-"], "current", ranges,
                visible)
    volt = _plot("coil voltage [V], limit +-U_max", [f"/plot/voltage/{a}" for a in AXES],
                 ["/limits/voltage/+U_max", "/limits/voltage/-U_max"], "voltage", ranges, visible)
    speed = _plot("speed [rpm]", ["/plot/speed"], [], "speed", ranges, visible, legend=False)
    lanes = rrb.StateTimelineView(name="limit episodes and bias", origin="/states",
                                  time_view=_whole_run(ranges["end_s"]))
    events = _log_view("events (episodes: start and end; milestones)", "/events")
    return rrb.Vertical(rrb.Horizontal(defl, spec, column_shares=[3, 2]),
                        rrb.Horizontal(cur, volt, speed, column_shares=[2, 2, 1]),
                        rrb.Horizontal(lanes, events, column_shares=[1, 1]),
                        row_shares=[3, 3, 2], name="run")


def orbit_tab(ranges, visible, *, has_shapes: bool):
    """The ``orbits`` tab."""
    import rerun.blueprint as rrb

    views = []
    for side in ("upper", "lower"):
        hidden = {} if visible.get(f"/orbit/{side}/air_gap") else {f"/orbit/{side}/air_gap":
                                                                   rrb.EntityBehavior(visible=False)}
        views.append(rrb.Spatial2DView(name=f"{side} orbit [um]: sensor blue, rotor at the AMB orange; y down",
                                       origin=f"/orbit/{side}", overrides=hidden or None,
                                       rulers=rrb.Rulers(True, name_x="x [um]", name_y="y [um]")))
    right = []
    if has_shapes:
        right.append(rrb.Spatial3DView(name="deflection shape (x, y exaggerated)", origin="/shape"))
    right.append(_plot("speed [rpm]", ["/plot/speed"], [], "speed", ranges, visible, legend=False))
    return rrb.Horizontal(*views, rrb.Vertical(*right), column_shares=[2, 2, 1.5], name="orbits")


TAB_NAMES = ("run", "orbits", "over speed", "summary", "signals")


def view_blueprint(params: dict, extra_tabs=(), active_tab: int = 0):
    """Blueprint of a view layer (``extra_tabs``, e.g. a full-rate window, go last).

    ``params``: ``ranges`` (y range per plot), ``visible`` (limit entities shown by
    default), ``has_shapes``, ``has_campbell``, ``has_one_x``; stored in the view layer (``/meta/view``)
    so that ``twin view`` can add tabs to the same layout.
    """
    import rerun.blueprint as rrb

    ranges = {k: tuple(v) for k, v in params["ranges"].items()}
    ranges["end_s"] = params["end_s"]
    visible = params["visible"]

    figs = [rrb.Spatial2DView(name="peaks over speed", origin="/figures/over_speed")]
    if params["has_campbell"]:
        figs.append(rrb.Spatial2DView(name="Campbell map", origin="/figures/campbell"))
    if params.get("has_one_x"):
        figs.append(rrb.Spatial2DView(name="1x per AMB (compensated: filled)", origin="/figures/one_x"))
    summary = rrb.Horizontal(
        rrb.TextDocumentView(name="summary", origin="/summary"),
        rrb.Vertical(_log_view("milestones", "/milestones"), _log_view("events", "/events")), name="summary")
    signals = rrb.Grid(
        _plot("sensor position [um]", [f"/plot/position/{a}" for a in AXES], [], "position", ranges, visible),
        _plot("current ripple, peak-to-peak in a cycle [A]", [f"/plot/ripple/{a}" for a in AXES], [], "ripple",
              ranges, visible),
        _plot("duty code [counts]", [f"/plot/duty/{a}" for a in AXES], [], "duty", ranges, visible),
        _plot("bias current I_B [A]", ["/plot/bias/**"], [], None, ranges, visible, legend=False),
        *([_plot("AMB rotor loss [W]", ["/plot/rotor_loss/upper", "/plot/rotor_loss/lower"], [], "rotor_loss",
                 ranges, visible)] if "rotor_loss" in ranges else []),
        name="signals")
    tabs = [run_tab(ranges, visible), orbit_tab(ranges, visible, has_shapes=params["has_shapes"]),
            rrb.Horizontal(*figs, name="over speed"), summary, signals, *extra_tabs]
    assert [t.name for t in tabs[:len(TAB_NAMES)]] == list(TAB_NAMES)
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=active_tab), rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))
