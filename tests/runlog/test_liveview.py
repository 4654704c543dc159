"""The view layer collected while a run is logged (``twin.runlog.liveview``) against reading the log back.

The reference is :func:`twin.runlog.viewlayer.collect` of the written log, an independent pass over the
stored bytes (the MCAP reader, the chunk decompression, the block decoding): every array of the
:class:`ViewData` must be equal to the bit, and so must the episodes, milestones, bias lists and shapes.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario
from twin.runlog.liveview import LiveView, write_live_view_layer
from twin.runlog.reader import log_info, read_shapes
from twin.runlog.viewdata import ViewData
from twin.runlog.viewlayer import collect
from twin.sim.cli import live_view
from twin.sim.logio import BlockLogger, open_log
from twin.sim.runner import limits_m, simulate

ROOT = Path(__file__).resolve().parents[2]
rrc = pytest.importorskip("rerun.chunk")


def _trip():
    """controller_off at 15,000 rpm after 0.05 s, the restart 0.1 s later; 0.25 s in all (touchdowns, a fault,
    bias changes: events and milestones of every kind the simulator logs)."""
    scn = load_scenario(ROOT / "scenarios" / "faults" / "controller_off.toml")
    return dataclasses.replace(scn, segments=(dataclasses.replace(scn.segments[0], duration_s=0.25),),
                               faults=(dataclasses.replace(scn.faults[0], at_time_s=0.05, duration_s=0.1),))


def _logged_run(scn, path: Path, *, max_ticks=None, planned=None):
    """A logged run as ``twin run`` makes it, with the live view tapping the logger."""
    rig = load_rig(scn.rig_path)
    writer = open_log(path, scn, rig, overwrite=True)
    live = live_view(writer, scn, rig, planned)
    res = simulate(scn, rig=rig, log_writer=BlockLogger(writer, tap=live), progress=False, max_ticks=max_ticks)
    writer.close()
    return res, live


def _assert_same(a, b, name=""):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), name
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert np.array_equal(a, b), name
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), name
        for k in a:
            _assert_same(a[k], b[k], f"{name}[{k}]")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), name
        for k, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{name}[{k}]")
    else:
        assert type(a) is type(b) and a == b, name


@pytest.fixture(scope="module", params=["smoke", "trip"])
def run(request, tmp_path_factory):
    scn = load_scenario(ROOT / "scenarios" / "smoke.toml") if request.param == "smoke" else _trip()
    path = tmp_path_factory.mktemp("live") / f"{request.param}.mcap"
    res, live = _logged_run(scn, path)
    return request.param, path, res, live


def test_live_view_data_equals_the_read_back_field_by_field(run):
    name, path, res, live = run
    d_live = live.view_data(log_info(path), res.summary)
    assert d_live is not None, live.error
    d_read = collect(path, summary=res.summary, progress=lambda _: None)
    for f in dataclasses.fields(ViewData):
        _assert_same(getattr(d_live, f.name), getattr(d_read, f.name), f.name)
    assert d_live.end_tick == int(round(0.3 / 25e-6 if name == "smoke" else 0.25 / 25e-6))
    assert len(d_live.env_ticks["deflection"]) > 200 and len(d_live.orbit_ticks) >= 1
    _assert_same(live.shapes(), read_shapes(path), "shapes")
    if name == "trip":   # the run has what the milestones and episodes are made of
        kinds = {m.kind for m in d_live.milestones}
        assert {"fault start", "first touchdown", "bias change"} <= kinds, kinds
        assert any(e.kind == "touchdown_contact" for e in d_live.episodes)
        assert any(e["kind"] == "touchdown_contact" for e in live.events)


def test_batching_blocks_does_not_change_the_view_data(run, monkeypatch):
    """The collector gathers blocks into batches of ``BATCH_TICKS``; processing every block on its own
    (a batch of 1 tick) gives the same data to the bit."""
    from twin.runlog import viewlayer
    _, path, res, _ = run
    batched = collect(path, summary=res.summary, progress=lambda _: None)
    monkeypatch.setattr(viewlayer, "BATCH_TICKS", 1)
    one = collect(path, summary=res.summary, progress=lambda _: None)
    for f in dataclasses.fields(ViewData):
        _assert_same(getattr(batched, f.name), getattr(one, f.name), f.name)


def test_view_layer_written_from_the_live_data(run, tmp_path):
    _, path, res, live = run
    said = []
    out = write_live_view_layer(live, path, tmp_path / "live.view.rrd", summary=res.summary, progress=said.append)
    assert out.stat().st_size > 0 and rrc.RrdReader(str(out)).recordings()
    assert not any("built from the log" in s for s in said), said


def test_a_run_that_stops_early_is_built_from_the_log(tmp_path):
    """The run logs 4,000 of the scenario's 12,000 ticks (as a run stopped at a clearance would): the live
    data is not used, the layer is built by reading the log back."""
    scn = load_scenario(ROOT / "scenarios" / "smoke.toml")
    path = tmp_path / "short.mcap"
    res, live = _logged_run(scn, path, max_ticks=4000)
    assert live.view_data(log_info(path), res.summary) is None
    assert "4000 of the 12000 planned ticks" in live.error
    said = []
    out = write_live_view_layer(live, path, tmp_path / "short.view.rrd", summary=res.summary, progress=said.append)
    assert out.stat().st_size > 0
    assert any("built from the log" in s for s in said), said


def test_mismatches_are_refused(tmp_path):
    """A gap between blocks, other clearances and an incomplete log each send the build to the log."""
    from twin.runlog import standard_channels
    from twin.runlog.synthetic import runup_block
    rig = load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")
    live = LiveView(standard_channels(), 25_000, 2000, limits_m(rig))
    b = runup_block(0, 1000, duration_s=0.05, top_rpm=3000.0)
    live.block(0, b)
    live.block(1001, runup_block(1001, 1000, duration_s=0.05, top_rpm=3000.0))
    assert "does not continue" in live.error
    live.close()
    live = LiveView(standard_channels(), 25_000, 1000, limits_m(rig))
    live.block(0, b)
    info = type("Info", (), {})()
    info.complete, info.tick_ns = True, 25_000
    info.metadata = {"twin.run.end": {"first_tick": "0", "end_tick": "1000", "ticks": "1000"}}
    info.channels = {c.name: {} for c in standard_channels()}
    live.close()
    assert live.mismatch(info, {"limits_m": limits_m(rig)}) is None
    other = {k: v * 2 for k, v in limits_m(rig).items()}
    assert "clearances" in live.mismatch(info, {"limits_m": other})
    info.complete = False
    assert "not complete" in live.mismatch(info, {"limits_m": limits_m(rig)})


def rrd_content(path) -> dict:
    """Every entity's chunks of a Rerun file as sorted JSON rows, without the recording's start time and the
    row ids (unique per write)."""
    import json
    out: dict[str, list] = {}
    for chunk in rrc.RrdReader(str(path)).stream():
        if chunk.entity_path == "/__properties":
            continue
        rb = chunk.to_record_batch()
        out.setdefault(chunk.entity_path, []).append(
            json.dumps({n: rb.column(n).to_pylist() for n in rb.schema.names
                        if not n.startswith("rerun.controls")}, sort_keys=True, default=str))
    return {k: sorted(v) for k, v in out.items()}


def test_twin_run_writes_the_layer_twin_view_would_build(tmp_path, capsys):
    """``twin run`` (live path) against ``build_view_layer`` of the same log (what ``twin view --rebuild``
    writes): the same entities with the same rows."""
    from twin.cli import main
    from twin.runlog.viewlayer import build_view_layer
    out = tmp_path / "out"
    assert main(["run", str(ROOT / "scenarios" / "smoke.toml"), "--out", str(out)]) == 0
    assert "built from the log" not in capsys.readouterr().err
    ref = build_view_layer(out / "smoke.mcap", tmp_path / "ref.view.rrd", progress=lambda _: None)
    live, read = rrd_content(out / "smoke.view.rrd"), rrd_content(ref)
    assert len(live) > 40 and live == read


def test_an_interrupted_twin_run_writes_no_view_layer_and_stops_the_collector(tmp_path, monkeypatch):
    """Interrupted after two blocks: the log is kept, marked incomplete, no view layer is written (as before
    the live path) and the collector's thread has ended."""
    import threading

    from twin.cli import main
    from twin.sim import runner
    real = runner.simulate

    def interrupted(*args, log_writer=None, **kw):
        calls = []

        def logger(out, first, n, m):
            log_writer(out, first, n, m)
            calls.append(first)
            if len(calls) == 2:
                raise KeyboardInterrupt
        return real(*args, log_writer=logger, **kw)

    monkeypatch.setattr(runner, "simulate", interrupted)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        main(["run", str(ROOT / "scenarios" / "smoke.toml"), "--out", str(out), "--quiet"])
    assert not log_info(out / "smoke.mcap").complete
    assert not (out / "smoke.view.rrd").exists()
    assert not any(t.name == "twin-view" and t.is_alive() for t in threading.enumerate())
