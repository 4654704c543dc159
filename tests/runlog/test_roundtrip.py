"""A log read back through the mcap library gives exactly what the writer was given."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from tests.runlog.conftest import concat, write_run
from twin.runlog import (AIR_GAP_M, RunLogWriter, log_info, read_events, read_log, read_shapes, read_view,
                         standard_channels)
from twin.runlog import schemas
from twin.runlog.synthetic import runup_block, shape_sample

TICK_NS = 25_000


@pytest.mark.parametrize("channel", [c.name for c in standard_channels()])
def test_full_rate_channels_are_exact(run_log, channel):
    path, given_blocks = run_log
    ticks, vals = read_log(path, channel)
    ref_ticks, ref = concat(given_blocks, channel)
    dtype = next(c.dtype for c in standard_channels() if c.name == channel)
    assert vals.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(ticks, ref_ticks)
    np.testing.assert_array_equal(vals, ref.astype(dtype))  # exact: ints and float32 bit for bit


def test_time_window(run_log):
    path, given_blocks = run_log
    ticks, vals = read_log(path, "deflection", t_from=0.05, t_to=0.1)
    assert ticks[0] == 2000 and ticks[-1] == 3999  # 0.05 s / 25 us, end exclusive
    ref_ticks, ref = concat(given_blocks, "deflection")
    np.testing.assert_array_equal(vals, ref[2000:4000])


def test_log_time_is_tick_times_25000_ns(run_log):
    path, _ = run_log
    seen = set()
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages():
            seen.add(ch.topic.split("/")[1])
            if ch.topic.startswith("/full/"):
                assert msg.log_time == schemas.Block.FromString(msg.data).first_tick * TICK_NS
            elif ch.topic.startswith("/view/"):
                stamp, _, _ = schemas.decode_jointstate(msg.data)
                assert msg.log_time == stamp and msg.log_time % (40 * TICK_NS) == 0
            elif ch.topic == "/shape":
                assert msg.log_time == schemas.Shape.FromString(msg.data).tick * TICK_NS
            elif ch.topic == "/events":
                assert msg.log_time == schemas.Event.FromString(msg.data).tick * TICK_NS
    assert {"full", "view", "shape", "events", "log"} <= seen


def test_view_envelope_keeps_true_peaks(run_log):
    path, given_blocks = run_log
    t, names, v = read_view(path, "/view/deflection/n2")
    assert names == ("x max", "x min", "y max", "y min")
    _, ref = concat(given_blocks, "deflection")
    n = len(ref) // 40 * 40
    win = ref[:n, :2].astype(np.float64).reshape(-1, 40, 2)
    np.testing.assert_array_equal(v[:n // 40, 0], win[:, :, 0].max(axis=1) * 1e3)
    np.testing.assert_array_equal(v[:n // 40, 3], win[:, :, 1].min(axis=1) * 1e3)
    # the last, shorter window is kept too
    assert len(t) == -(-len(ref) // 40)
    assert v[:, 0].max() == float(ref[:, 0].max()) * 1e3
    # limit lines: the air gap of node 2, in mm
    _, lnames, lim = read_view(path, "/view/limits/deflection/n2")
    assert lnames == ("+limit", "-limit")
    np.testing.assert_array_equal(lim[0], [AIR_GAP_M[2] * 1e3, -AIR_GAP_M[2] * 1e3])
    # current limits follow the bias current
    _, _, ilim = read_view(path, "/view/limits/control_current")
    _, bias = concat(given_blocks, "bias_current")
    assert ilim[0, 0] == float(bias[39, 0]) and ilim[0, 1] == -float(bias[39, 0])


def test_metadata_attachments_units(run_log):
    path, _ = run_log
    info = log_info(path)
    assert info.complete and info.indexed
    assert info.attachments == {"scenario.toml": b"[[step]]\nkind = \"ramp\"\n", "rig.toml": b"name = \"rig\"\n"}
    run = info.metadata["twin.run"]
    assert run["seed"] == "7" and run["tick_ns"] == "25000"
    for key in ("numpy", "numba", "twin", "git_revision"):
        assert run[key]
    assert info.metadata["twin.units"]["deflection.n9_y"] == "m"
    assert info.metadata["twin.units"]["control_current.lower_x"] == "A"
    assert info.metadata["twin.run.end"]["ticks"] == str(sum(len(b["speed"]) for _, b in run_log[1]))
    assert [c.name for c in info.channel_objects()] == [c.name for c in standard_channels()]


def test_events_and_shapes(run_log):
    path, given_blocks = run_log
    ev = read_events(path)
    assert [(e["tick"], e["kind"]) for e in ev] == [(1234, "scenario_step"), (5000, "current_limit"),
                                                    (6001, "touchdown_contact")]
    assert ev[0]["value"] == 314.159 and np.isnan(ev[2]["value"])
    ticks, z, x, y = read_shapes(path)
    np.testing.assert_array_equal(ticks, [t for t, _ in given_blocks])
    z0, x0, y0 = shape_sample(int(ticks[3]), duration_s=0.5)
    np.testing.assert_array_equal(z[3], z0)
    assert x[3].tolist() == list(x0) and y[3].tolist() == list(y0)


def test_blueprint_written(run_log):
    path, _ = run_log
    rbl = path.with_suffix(".rbl")
    import rerun.chunk as rrc
    reader = rrc.RrdReader(rbl)
    (store,) = reader.blueprints()
    assert store.application_id == path.stem  # what Rerun names a recording opened from run.mcap
    text = " ".join(c.format(width=4000, redact=False) for c in reader.stream(store=store))
    for node in (2, 3, 6, 8, 9):
        assert f"/view/deflection/n{node}/position" in text
        assert f"/view/limits/deflection/n{node}/position" in text
    for topic in ("/view/control_current/position", "/view/limits/control_current/position",
                  "/view/coil_voltage/position", "/view/speed/position"):
        assert topic in text


def test_existing_log_is_not_overwritten(tmp_path):
    path = tmp_path / "a.mcap"
    write_run(path, blocks=[200], events=False)
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        RunLogWriter(path, channels=standard_channels())
    assert path.read_bytes() == before
    write_run_ok = RunLogWriter(path, channels=standard_channels(), overwrite=True, blueprint=False)
    write_run_ok.close()
    assert path.read_bytes() != before


def test_append_rejects_gaps_and_bad_shapes(tmp_path):
    with RunLogWriter(tmp_path / "b.mcap", channels=standard_channels(), blueprint=False) as w:
        w.append(0, runup_block(0, 100))
        with pytest.raises(ValueError, match="does not continue"):
            w.append(101, runup_block(101, 100))
        bad = runup_block(100, 100)
        bad["deflection"] = bad["deflection"][:, :9]
        with pytest.raises(ValueError, match="deflection has shape"):
            w.append(100, bad)
        missing = runup_block(100, 100)
        del missing["speed"]
        with pytest.raises(ValueError, match="missing channels"):
            w.append(100, missing)
        with pytest.raises(ValueError, match="event kind"):
            w.event(1, "explosion", "no such kind")


def test_exception_leaves_readable_incomplete_log(tmp_path):
    path = tmp_path / "c.mcap"
    with pytest.raises(KeyboardInterrupt):
        with RunLogWriter(path, channels=standard_channels(), blueprint=False) as w:
            w.append(0, runup_block(0, 800))
            raise KeyboardInterrupt
    info = log_info(path)
    assert info.indexed and not info.complete
    assert "KeyboardInterrupt" in info.metadata["twin.run.end"]["reason"]
    ticks, _ = read_log(path, "speed")
    assert len(ticks) == 800


@settings(max_examples=60, deadline=None)
@given(first=st.integers(-2**40, 2**62), n=st.integers(0, 5000), nf=st.integers(1, 12),
       dtype=st.sampled_from(["<f4", "<f8", "<i2", "<i4"]))
def test_block_head_parses_as_protobuf(first, n, nf, dtype):
    data = bytes(range(256)) * 3
    b = schemas.Block.FromString(schemas.block_head(first, n, nf, dtype, len(data)) + data)
    assert (b.first_tick, b.tick_count, b.field_count, b.dtype, b.data) == (first, n, nf, dtype, data)


def test_jointstate_roundtrip():
    names = ("x max", "x min", "a much longer name")
    vals = np.array([1.5, -2.25e-7, np.pi])
    t, n, v = schemas.decode_jointstate(schemas.encode_jointstate(3_000_025_000, names, vals))
    assert t == 3_000_025_000 and n == names
    np.testing.assert_array_equal(v, vals)


def test_message_indexes_point_at_their_messages(run_log):
    """Every MessageIndex entry points at a Message of that channel and log time (what indexed readers use)."""
    import struct

    from mcap.records import MessageIndex
    from mcap.stream_reader import StreamReader, get_chunk_data_stream  # noqa: F401

    path, _ = run_log
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        checked = 0
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset)
            chunk = next(iter(StreamReader(f, skip_magic=True, emit_chunks=True).records))
            import zstandard
            body = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
            assert len(body) == chunk.uncompressed_size
            for cid, off in ci.message_index_offsets.items():
                f.seek(off)
                idx = next(iter(StreamReader(f, skip_magic=True).records))
                assert isinstance(idx, MessageIndex) and idx.channel_id == cid
                for log_time, pos in idx.records:
                    opcode, _, ch, _, lt = struct.unpack_from("<BQHIQ", body, pos)
                    assert (opcode, ch, lt) == (0x05, cid, log_time)
                    checked += 1
        assert checked == sum(summary.statistics.channel_message_counts.values())


def _log_reference(t_ns, level, name, text):
    """CDR of rcl_interfaces/msg/Log through the generic (slow) encoder: the oracle."""
    c = schemas._Cdr()
    c.time(t_ns)
    c.u8(level)
    for s in (name, text, "", ""):
        c.string(s)
    c.u32(0)
    return bytes(c.b)


@settings(max_examples=80, deadline=None)
@given(t=st.integers(0, 2**31 * 10**9 - 1), level=st.sampled_from([20, 30, 40]), name=st.text(max_size=20),
       text=st.text(max_size=60))
def test_fast_log_encoder_matches_generic_cdr(t, level, name, text):
    assert schemas.encode_log(t, level, name, text) == _log_reference(t, level, name, text)


@settings(max_examples=60, deadline=None)
@given(tick=st.integers(0, 2**50), kind=st.sampled_from(["fault", "current_limit"]), text=st.text(max_size=40),
       value=st.floats(allow_nan=False), n=st.integers(0, 80))
def test_hand_encoded_event_and_shape_parse_as_protobuf(tick, kind, text, value, n):
    e = schemas.Event.FromString(schemas.encode_event(tick, kind, text, value))
    assert (e.tick, e.kind, e.text, e.value) == (tick, kind, text, value)
    z, x, y = np.linspace(0, 1, n), np.arange(n) * 1e-6, -np.arange(n) * 1e-7
    s = schemas.Shape.FromString(schemas.encode_shape(tick, z, x, y))
    assert s.tick == tick and list(s.z_m) == list(z) and list(s.x_m) == list(x) and list(s.y_m) == list(y)
