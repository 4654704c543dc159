"""Rerun blueprint (``RUN.rbl``) for a run log opened directly in Rerun.

When Rerun opens ``RUN.mcap`` it names the recording's application id after the
file stem (``RUN``, dots replaced by ``_``); a blueprint saved for that id is
applied when it is opened alongside (``rerun RUN.mcap RUN.rbl``). Rerun's MCAP
importer turns every JointState view topic into the entity
``<topic>/position`` holding ``Scalars`` with one named line per value.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

#: channels shown on the first tab, in this order; the others go to a second tab
MAIN_CHANNELS = ("deflection", "control_current", "coil_voltage", "speed")
LIMIT_COLOR = (230, 40, 40)
TIMELINE = "message_log_time"


def application_id(log_path) -> str:
    """Application id Rerun gives a recording opened from ``log_path``."""
    return Path(log_path).stem.replace(".", "_")


#: one color per field of a view (its max and min lines share it)
PALETTE = ((31, 119, 220), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194),
           (127, 127, 127), (188, 189, 34))
COLOR_NAMES = ("blue", "orange", "green", "purple", "brown", "pink", "grey", "olive")


def _views(channel, limits: Mapping[str, object]):
    import rerun as rr
    import rerun.blueprint as rrb

    unit = channel.view_unit or channel.unit
    out = []
    for group, gfields in channel.view_groups():
        topic = channel.view_topic(group)
        key = f"{channel.name}/{group}" if group else channel.name
        contents = [f"{topic}/position"]
        per_field = 2 if channel.envelope else 1
        colors = [PALETTE[k % len(PALETTE)] for k in range(len(gfields)) for _ in range(per_field)]
        overrides = {f"{topic}/position": rr.SeriesLines(colors=colors)}
        if key in limits or channel.name in limits:
            lim = "/view/limits/" + topic[len("/view/"):] + "/position"
            contents.append(lim)
            overrides[lim] = rr.SeriesLines(colors=[LIMIT_COLOR, LIMIT_COLOR], widths=[1.5, 1.5])
        if len(gfields) <= 2 and channel.envelope:
            # small plots: a color key in the title instead of a legend over the data
            short = [f[len(group) + 1:] if group and f.startswith(group + "_") else f for f in gfields]
            key_text = ", ".join(f"{f} {COLOR_NAMES[k]}" for k, f in enumerate(short))
            title = f"{group or channel.name} [{unit}] {key_text}, limit red"
            legend = rrb.PlotLegend(visible=False)
        else:
            title = f"{channel.name} {group}".strip() + f" [{unit}]"
            legend = rrb.PlotLegend(corner="LeftTop", visible=True)
        out.append(rrb.TimeSeriesView(name=title, origin="/", contents=contents, overrides=overrides,
                                      plot_legend=legend))
    return out


def log_tabs(channels: Sequence, limits: Mapping[str, object] | None = None) -> list:
    """Return the blueprint tabs of a log's view streams: ``run`` and ``signals``."""
    import rerun.blueprint as rrb

    limits = dict(limits or {})
    by_name = {c.name: c for c in channels}
    deflection = _views(by_name["deflection"], limits) if "deflection" in by_name else []
    others = [v for n in MAIN_CHANNELS[1:] if n in by_name for v in _views(by_name[n], limits)]
    rest = [v for c in channels if c.name not in MAIN_CHANNELS for v in _views(c, limits)]
    rows, shares = [], []
    if deflection:
        rows.append(rrb.Horizontal(*deflection, name="deflection"))
        shares.append(3)
    if others:
        rows.append(rrb.Horizontal(*others, name="actuators"))
        shares.append(3)
    rows.append(rrb.TextLogView(name="events", origin="/log"))
    shares.append(1)
    tabs = [rrb.Vertical(*rows, row_shares=shares, name="run")]
    if rest:
        tabs.append(rrb.Grid(*rest, name="signals"))
    return tabs


def make_blueprint(channels: Sequence, limits: Mapping[str, object] | None = None, extra_tabs: Sequence = (),
                   active_tab: str | None = None):
    """Return the ``rerun.blueprint.Blueprint`` for a log with ``channels`` (plus ``extra_tabs``).

    ``active_tab`` names one of ``extra_tabs`` to show first.
    """
    import rerun.blueprint as rrb

    tabs = [*log_tabs(channels, limits), *extra_tabs]
    index = None if active_tab is None else len(tabs) - len(extra_tabs) + [t.name for t in extra_tabs].index(active_tab)
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=index),
                         rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)


def write_blueprint(log_path, channels: Sequence, limits: Mapping[str, object] | None = None) -> Path:
    """Write ``<stem>.rbl`` beside ``log_path``; return its path."""
    out = Path(log_path).with_suffix(".rbl")
    make_blueprint(channels, limits).save(application_id(log_path), str(out))
    return out
