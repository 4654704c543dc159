"""The view layer (``LOG.view.rrd``), read back with Rerun's own loader (``rerun.chunk.RrdReader``).

Reference values come from the arrays given to the writer (not from our reader).
"""
from __future__ import annotations

import hashlib
from types import SimpleNamespace

import numpy as np
import pytest

from tests.runlog.conftest import concat, write_run
from twin.runlog.episodes import EpisodeTracker
from twin.runlog.viewdata import AXES, LOCATIONS
from twin.runlog.viewlayer import build_view_layer, view_path

rrc = pytest.importorskip("rerun.chunk")

AGGREGATION_MINMAX = 5  # rerun.components.AggregationPolicy.MinMax


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    """``(log path, given blocks, view layer path, {entity: {component: (times s, rows)}})``."""
    path = tmp_path_factory.mktemp("view") / "run.mcap"
    given = write_run(path, blocks=[1000] * 4 + [997, 43, 1960] + [1000] * 3)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    out = build_view_layer(path, progress=lambda _: None)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest  # the full-rate log is left as it was
    entities: dict[str, dict] = {}
    for chunk in rrc.RrdReader(str(out)).stream():
        rb = chunk.to_record_batch()
        t = rb.column("time").cast("int64").to_numpy() * 1e-9 if "time" in rb.schema.names else None
        comps = entities.setdefault(chunk.entity_path, {})
        for name in rb.schema.names:
            if name != "time":
                old_t, old_rows = comps.get(name, (np.zeros(0), []))
                comps[name] = (old_t if t is None else np.concatenate([old_t, t]),
                               old_rows + rb.column(name).to_pylist())
    return path, given, out, entities


def _scalars(entities, path):
    t, rows = entities[path]["Scalars:scalars"]
    order = np.argsort(t, kind="stable")
    return t[order], np.array([r[0] for r in rows])[order]


def test_written_beside_the_log(view):
    path, _, out, _ = view
    assert out == view_path(path) == path.with_name("run.view.rrd")
    reader = rrc.RrdReader(str(out))
    assert reader.recordings() and reader.blueprints()  # data and its layout in one file


def test_entities_names_units_aggregation(view):
    _, _, _, ent = view
    expect = {f"/plot/deflection/{key}": (label, "um") for key, label in LOCATIONS.values()}
    expect.update({f"/plot/current/{a}": (a.replace("_", " "), "A") for a in AXES})
    expect.update({f"/plot/voltage/{a}": (a.replace("_", " "), "V") for a in AXES})
    expect.update({f"/plot/position/{a}": (a.replace("_", " "), "um") for a in AXES})
    for path, (name, unit) in expect.items():
        comps = ent[path]
        assert comps["SeriesLines:names"][1][0] == [name], path
        assert comps["SeriesLines:aggregation_policy"][1][0] == [AGGREGATION_MINMAX], path
        assert comps["unit"][1][0] == [unit], path
    assert ent["/plot/speed"]["unit"][1][0] == ["rpm"]
    assert ent["/limits/deflection/n2_tdb_upper"]["Scalars:scalars"][1][0] == [200.0]  # um
    for side in ("upper", "lower"):
        assert "LineStrips2D:strips" in ent[f"/orbit/{side}/sensor"]
        assert "LineStrips2D:strips" in ent[f"/orbit/{side}/rotor"]
    for path in ("/events", "/milestones"):
        assert "TextLog:text" in ent[path]
    assert "TextDocument:text" in ent["/summary"]
    assert "EncodedImage:blob" in ent["/figures/over_speed"]


@pytest.mark.parametrize("node_index, key", list(enumerate(v[0] for v in LOCATIONS.values())))
def test_deflection_extremes_equal_the_full_rate_data(view, node_index, key):
    _, given, _, ent = view
    ticks, defl = concat(given, "deflection")
    radial = np.hypot(defl[:, 2 * node_index].astype(float), defl[:, 2 * node_index + 1].astype(float)) * 1e6
    t, v = _scalars(ent, f"/plot/deflection/{key}")
    assert v.max() == radial.max() and v.min() == radial.min()
    # every sample is a full-rate sample at its own tick, and each 40-tick window's max and min are there
    k = np.round(t / 25e-6).astype(int)
    np.testing.assert_array_equal(v, radial[k])
    w = 40
    n = len(radial) // w * w
    win_max = radial[:n].reshape(-1, w).max(axis=1)
    win_min = radial[:n].reshape(-1, w).min(axis=1)
    got_max = np.maximum.reduceat(v, np.searchsorted(k, np.arange(0, n, w)))[:len(win_max)]
    got_min = np.minimum.reduceat(v, np.searchsorted(k, np.arange(0, n, w)))[:len(win_min)]
    np.testing.assert_array_equal(got_max, win_max)
    np.testing.assert_array_equal(got_min, win_min)


@pytest.mark.parametrize("channel, key, scale", [("control_current", "current", 1.0),
                                                 ("coil_voltage", "voltage", 1.0),
                                                 ("sensor_position", "position", 1e6)])
def test_signed_extremes_equal_the_full_rate_data(view, channel, key, scale):
    _, given, _, ent = view
    _, ref = concat(given, channel)
    for j, axis in enumerate(AXES):
        _, v = _scalars(ent, f"/plot/{key}/{axis}")
        x = ref[:, j].astype(float) * scale
        assert v.max() == x.max() and v.min() == x.min(), axis


def test_milestones_and_episode_lines(view):
    _, _, _, ent = view
    text = ent["/milestones"]["TextLog:text"][1]
    flat = [r[0] for r in text]
    assert any(s.startswith("controller switch: ramp to 3000 rpm") for s in flat)
    assert any(s.startswith("first touchdown: node 2 touches down") for s in flat)
    doc = ent["/summary"]["TextDocument:text"][1][0][0]
    assert "| TDB upper |" in doc and "Milestones" in doc


def test_episodes_merge_short_gaps_across_blocks():
    tr = EpisodeTracker("current_limit", ["upper x"], hold_ticks=15)
    on = np.zeros((200, 1), bool)
    on[10:21] = True   # 10..20
    on[30] = True      # 9 ticks later: the same episode
    on[100:106] = True  # 69 ticks later: a new one
    val = np.arange(200.0)[:, None]
    tr.add(0, on[:60], val[:60])   # block boundaries inside the gaps and episodes
    tr.add(60, on[60:103], val[60:103])
    tr.add(103, on[103:], val[103:])
    eps = tr.finish()
    assert [(e.start_tick, e.end_tick, e.ticks_on, e.peak) for e in eps] == [(10, 31, 12, 30.0), (100, 106, 6, 105.0)]


def test_view_session_with_full_rate_window(view):
    from twin.runlog.viewer import open_view, web_address

    path, given, _, _ = view
    s = open_view(path, sink="web", t_from=0.1, t_to=0.15, grpc_port=0)
    try:
        assert s.grpc_uri.startswith("rerun+http://")
        assert s.tab_names() == ["run", "orbits", "over speed", "summary", "signals", "full rate 0.1-0.15 s"]
        s.show_tab(5)
    finally:
        s.rec.disconnect()
    assert web_address(9090, s.grpc_uri).startswith("http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2F")


def test_a_bias_slew_is_one_milestone_with_from_to_and_duration():
    """The bias amplifier's 1.5 ms slew changes I_B every tick: one milestone and one lane change, not 60."""
    from twin.runlog.viewdata import ViewData, bias_transitions
    from twin.runlog.viewlayer import _milestones

    d = ViewData(tick_s=25e-6, window_ticks=40, node_ids=(2, 3, 6, 8, 9))
    slew = np.linspace(7.6, 4.3, 61)[1:]
    d.bias_ticks = [0] + list(range(1000, 1060)) + [90_000]
    d.bias_a = [7.6] + list(slew) + [7.6]
    d.speed_ticks, d.speed_rpm = np.array([0, 100_000]), np.array([0.0, 10_000.0])
    assert bias_transitions(d) == [(1000, 1059, 7.6, slew[-1]), (90_000, 90_000, slew[-1], 7.6)]
    info = SimpleNamespace(metadata={}, attachments={})
    ms = [m for m in _milestones(d, [], info, None) if m.kind == "bias change"]
    assert len(ms) == 2
    assert ms[0].tick == 1000 and "I_B 7.6 A -> 4.3 A in 1.50 ms" in ms[0].text


def test_coil_voltage_plot_keeps_the_legend_headroom_small():
    """A coil voltage at its 47 V limit with a five-row legend: the axis ends near the limit, not at 130 V."""
    from twin.runlog.viewdata import ViewData
    from twin.runlog.viewrrd import LEGEND_MAX_SHARE, plot_ranges

    d = ViewData(tick_s=25e-6, window_ticks=40, node_ids=(2, 3, 6, 8, 9))
    v = np.full((100, 2, 4), 47.24)
    v[:, 1] = -47.24
    d.env_values["voltage"] = v
    lo, hi = plot_ranges(d, {"voltage": 5}, {"voltage": [47.25, -47.25]})["voltage"]
    assert hi <= lo + (47.25 - lo) / (1 - LEGEND_MAX_SHARE) + 1e-9
    assert 47.25 < hi < 75.0 and lo < -47.25


def test_a_lower_bearings_own_bias_sets_its_current_limit_episodes(tmp_path):
    """A log with ``lower_bias_current`` (a dissimilar set): each axis is held against its own bearing's bias;
    a lower-axis current between the upper (1.8 A) and the lower bias (2.8 A) is no current-limit episode,
    one above 2.8 A is; a log without the channel holds every axis against ``bias_current``."""
    from twin.runlog import RunLogWriter, standard_channels, standard_limits
    from twin.runlog.channels import lower_bias_channel
    from twin.runlog.synthetic import runup_block
    from twin.runlog.viewlayer import collect
    n = 4000
    out = {}
    for own in (True, False):
        path = tmp_path / f"own{own}.mcap"
        chans = standard_channels() + ((lower_bias_channel(),) if own else ())
        with RunLogWriter(path, channels=chans, limits=standard_limits(), metadata={"seed": "1"}) as w:
            b = runup_block(0, n, duration_s=0.1, top_rpm=1000.0)
            b["bias_current"] = np.full(n, 1.8, np.float32)
            cur = np.zeros((n, 4), np.float32)
            cur[1000:1100, 2] = 2.2            # lower x: above 1.8, below 2.8
            cur[2000:2100, 3] = 3.0            # lower y: above both
            b["control_current"] = cur
            if own:
                b["lower_bias_current"] = np.full((n, 1), 2.8, np.float32)
            w.append(0, b)
        d = collect(path, progress=lambda m: None)
        out[own] = sorted(ep.where for ep in d.episodes if ep.kind == "current_limit")
        assert d.lower_bias_a == ([pytest.approx(2.8)] if own else [])
    assert out[True] == ["lower y"]
    assert out[False] == ["lower x", "lower y"]


def test_a_lower_bearings_own_bias_is_its_own_line_in_the_bias_plot(tmp_path):
    """The lower bearing's bias (``lower_bias_current``) is kept where it changes, as the upper's is, and the view
    layer plots it as a line of its own (``/plot/bias/lower``) beside the upper bearing's (``/plot/bias``)."""
    rrc = pytest.importorskip("rerun.chunk")
    from twin.runlog import RunLogWriter, standard_channels, standard_limits
    from twin.runlog.channels import lower_bias_channel
    from twin.runlog.synthetic import runup_block
    from twin.runlog.viewlayer import collect
    n = 4000
    path = tmp_path / "own.mcap"
    with RunLogWriter(path, channels=standard_channels() + (lower_bias_channel(),), limits=standard_limits(),
                      metadata={"seed": "1"}) as w:
        for first in (0, n):                     # two blocks: the change points carry across a block's edge
            b = runup_block(first, n, duration_s=0.2, top_rpm=1000.0)
            b["bias_current"] = np.full(n, 1.8, np.float32)
            low = np.full((n, 1), 2.8, np.float32)
            if first:
                low[1500:] = 3.0                 # a step of the lower bias in the second block only
            b["lower_bias_current"] = low
            w.append(first, b)
    d = collect(path, progress=lambda m: None)
    assert d.bias_ticks == [0] and d.bias_a == [pytest.approx(1.8)]
    assert d.lower_bias_ticks == [0, n + 1500] and d.lower_bias_a == [pytest.approx(2.8), pytest.approx(3.0)]
    out = build_view_layer(path, tmp_path / "own.view.rrd", summary={}, progress=lambda m: None)
    values = {}
    for c in rrc.RrdReader(out).stream():
        if c.entity_path in ("/plot/bias", "/plot/bias/lower"):
            rb = c.to_record_batch()
            if "Scalars:scalars" in rb.schema.names:
                values.setdefault(c.entity_path, []).extend(v[0] for v in rb.column("Scalars:scalars").to_pylist())
    assert values["/plot/bias"] == [pytest.approx(1.8)] * 2
    assert values["/plot/bias/lower"] == [pytest.approx(2.8), pytest.approx(3.0), pytest.approx(3.0)]
    # its change is a milestone and a state lane of its own, named for the bearing
    assert [m.text.split(" in ")[0] for m in d.milestones if m.kind == "bias change"] == ["I_B lower 2.8 A -> 3 A"]
    assert "/states/bias_lower" in {c.entity_path for c in rrc.RrdReader(out).stream()}
    # the current plot's +-I_B limits: a pair of lines per bearing, each following its own bias
    limits = {}
    for c in rrc.RrdReader(out).stream():
        if c.entity_path.startswith("/limits/current/"):
            rb = c.to_record_batch()
            if "Scalars:scalars" in rb.schema.names:     # (Rerun escapes the "+" of a path: "\\+I_B")
                limits.setdefault(c.entity_path.replace("\\", ""), []).extend(
                    v[0] for v in rb.column("Scalars:scalars").to_pylist())
    assert sorted(limits) == ["/limits/current/+I_B", "/limits/current/+I_B_lower", "/limits/current/-I_B",
                              "/limits/current/-I_B_lower"]
    assert limits["/limits/current/-I_B"] == [pytest.approx(-1.8)] * 2
    assert limits["/limits/current/+I_B_lower"] == [pytest.approx(2.8), pytest.approx(3.0), pytest.approx(3.0)]
