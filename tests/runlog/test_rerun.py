"""Rerun's own MCAP loader sees the same values, times and text the writer was given."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from tests.runlog.conftest import concat
from twin.runlog import read_view

rrc = pytest.importorskip("rerun.chunk")


def _chunks(path, *, timeline_type="duration_ns", topics=None, recover=False):
    reader = rrc.McapReader(str(path), timeline_type=timeline_type, include_topic_regex=topics, recover=recover)
    return list(reader.stream())


def _column(chunks, entity, component):
    """``(times ns, rows as python lists)`` of one component over all chunks of an entity."""
    times, rows = [], []
    for c in chunks:
        if c.entity_path != entity:
            continue
        rb = c.to_record_batch()
        if component not in rb.schema.names:
            continue
        times.append(rb.column("message_log_time").cast("int64").to_numpy())
        rows.extend(rb.column(component).to_pylist())
    return np.concatenate(times), rows


def test_view_scalars_through_rerun(run_log):
    path, _ = run_log
    chunks = _chunks(path, topics=["^/view/deflection/n8$", "^/view/limits/deflection/n8$"])
    t, rows = _column(chunks, "/view/deflection/n8/position", "Scalars:scalars")
    _, names = _column(chunks, "/view/deflection/n8/position", "SeriesLines:names")
    t_ref, names_ref, v_ref = read_view(path, "/view/deflection/n8")
    order = np.argsort(t, kind="stable")
    np.testing.assert_array_equal(t[order], t_ref)  # log time = window tick * 25,000 ns, as a duration
    np.testing.assert_array_equal(np.array(rows)[order], v_ref)  # float64, bit for bit
    assert tuple(names[0]) == names_ref == ("x max", "x min", "y max", "y min")
    t, lim = _column(chunks, "/view/limits/deflection/n8/position", "Scalars:scalars")
    assert lim[0] == [0.2, -0.2]  # mm


def test_full_rate_block_through_rerun(run_log):
    path, given_blocks = run_log
    chunks = _chunks(path, topics=["^/full/deflection$"])
    t, rows = _column(chunks, "/full/deflection", "twin.runlog.Block:message")
    blocks = sorted((r[0] for r in rows), key=lambda b: b["first_tick"])
    ticks = np.concatenate([b["first_tick"] + np.arange(b["tick_count"]) for b in blocks])
    vals = np.concatenate([np.frombuffer(bytes(b["data"]), b["dtype"]).reshape(b["tick_count"], b["field_count"])
                           for b in blocks])
    ref_ticks, ref = concat(given_blocks, "deflection")
    np.testing.assert_array_equal(ticks, ref_ticks)
    np.testing.assert_array_equal(vals, ref)  # float32 exact
    np.testing.assert_array_equal(np.sort(t), [b["first_tick"] * 25_000 for b in blocks])


def test_events_become_a_text_log(run_log):
    path, _ = run_log
    chunks = _chunks(path, topics=["^/log$"])
    t, text = _column(chunks, "/log", "TextLog:text")
    _, level = _column(chunks, "/log", "TextLog:level")
    assert sorted(t.tolist()) == [1234 * 25_000, 5000 * 25_000, 6001 * 25_000]
    assert any("ramp to 3000 rpm" in x[0] for x in text)
    assert {x[0] for x in level} == {"INFO", "WARN", "ERROR"}


def test_rerun_cli_convert(run_log, tmp_path):
    path, _ = run_log
    out = tmp_path / "run.rrd"
    from twin.runlog import rerun_cli
    r = subprocess.run([rerun_cli(), "mcap", "convert", str(path), "--timeline-type", "duration", "-o", str(out),
                        "-n", "^/full/"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    entities = {c.entity_path for c in rrc.RrdReader(out).stream()}
    assert "/view/deflection/n2/position" in entities and "/log" in entities
