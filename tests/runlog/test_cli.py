"""``twin replay`` and the CLI's handling of bad input."""
from __future__ import annotations

import pytest

from twin.cli import main


def test_replay_writes_richer_views(run_log, tmp_path, capsys):
    rrc = pytest.importorskip("rerun.chunk")
    path, _ = run_log
    out = tmp_path / "run.rrd"
    assert main(["replay", str(path), "--rrd", str(out)]) == 0
    assert "[5/5]" in capsys.readouterr().err  # progress is shown
    entities = {c.entity_path for c in rrc.RrdReader(out).stream()}
    for e in ("/replay/orbit/upper", "/replay/orbit/lower", "/replay/shape", "/replay/campbell/image",
              "/replay/envelope/deflection/n2", "/replay/envelope/control_current",
              "/view/deflection/n2/position", "/log"):
        assert e in entities, e
    assert not any(e.startswith("/full/") for e in entities)  # full-rate blocks stay in the log
    # an existing recording is not replaced silently
    assert main(["replay", str(path), "--rrd", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_replay_window(run_log, tmp_path):
    rrc = pytest.importorskip("rerun.chunk")
    path, _ = run_log
    out = tmp_path / "w.rrd"
    assert main(["replay", str(path), "--rrd", str(out), "--from", "0.1", "--to", "0.2"]) == 0
    times = []
    for c in rrc.RrdReader(out).stream():
        if c.entity_path == "/view/deflection/n2/position":
            times.extend(c.to_record_batch().column("message_log_time").cast("int64").to_pylist())
    assert times and min(times) >= 100_000_000 and max(times) < 200_000_000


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
