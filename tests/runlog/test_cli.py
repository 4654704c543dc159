"""``twin replay`` and the CLI's handling of bad input."""
from __future__ import annotations

import numpy as np
import pytest

from twin.cli import main


def test_replay_writes_the_view_layer(run_log, tmp_path, capsys):
    rrc = pytest.importorskip("rerun.chunk")
    path, _ = run_log
    out = tmp_path / "run.rrd"
    assert main(["replay", str(path), "--rrd", str(out)]) == 0
    assert "wrote" in capsys.readouterr().err  # progress is shown
    entities = {c.entity_path for c in rrc.RrdReader(out).stream()}
    for e in ("/plot/deflection/n2_tdb_upper", "/plot/current/upper_x", "/orbit/upper/sensor", "/orbit/lower/rotor",
              "/shape/rotor", "/summary", "/figures/over_speed", "/events"):
        assert e in entities, e
    assert not any(e.startswith("/full/") for e in entities)  # full-rate data only for a window
    assert rrc.RrdReader(out).blueprints()
    # an existing recording is not replaced silently
    assert main(["replay", str(path), "--rrd", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_replay_window(run_log, tmp_path):
    rrc = pytest.importorskip("rerun.chunk")
    path, given = run_log
    out = tmp_path / "w.rrd"
    assert main(["replay", str(path), "--rrd", str(out), "--from", "0.1", "--to", "0.2"]) == 0
    times, rows = [], []
    for c in rrc.RrdReader(out).stream():
        if c.entity_path == "/full/control_current":
            rb = c.to_record_batch()
            if "Scalars:scalars" in rb.schema.names:
                times.extend(rb.column("time").cast("int64").to_pylist())
                rows.extend(rb.column("Scalars:scalars").to_pylist())
    assert len(times) == 4000 and min(times) == 100_000_000 and max(times) == 199_975_000  # every tick
    ref = np.concatenate([b["control_current"] for _, b in given])[4000:8000]
    np.testing.assert_array_equal(np.array(rows)[np.argsort(times)], ref.astype(np.float64))  # exact


@pytest.mark.parametrize("argv, message", [
    (["replay", "/nonexistent/run.mcap"], "file not found"),
    (["view", "/nonexistent/run.mcap"], "file not found"),
    (["replay", __file__], "not an MCAP file"),
])
def test_bad_input_is_a_clean_error(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_bad_window_is_a_clean_error(run_log, capsys):
    path, _ = run_log
    assert main(["replay", str(path), "--from", "2", "--to", "1"]) == 2
    assert "--to" in capsys.readouterr().err


def test_replay_of_a_log_cut_at_half_shows_what_is_complete(tmp_path, capsys):
    """A crashed copy, cut at half its size: the complete blocks are replayed, the file is named incomplete."""
    from tests.runlog.conftest import write_run
    from twin.cli import main

    log = tmp_path / "full.mcap"
    write_run(log, blocks=[1000] * 8, chunk_bytes=1 << 12)  # a chunk per block: the cut keeps complete blocks
    log.with_suffix(".rbl").unlink()
    cut = tmp_path / "half.mcap"
    cut.write_bytes(log.read_bytes()[:log.stat().st_size // 2])
    out = tmp_path / "half.rrd"
    assert main(["replay", str(cut), "--rrd", str(out)]) == 0
    err = capsys.readouterr()
    assert f"{cut} is incomplete" in err.out + err.err
    assert out.stat().st_size > 10_000
    assert not list(tmp_path.glob("*.part"))
