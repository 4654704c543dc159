"""A writer killed with SIGKILL leaves a log readable up to its last complete chunk."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from twin.runlog import log_info, read_log, read_view
from twin.runlog.synthetic import runup_block

WRITER = textwrap.dedent("""
    import sys, time
    from twin.runlog import RunLogWriter, standard_channels, standard_limits
    from twin.runlog.synthetic import runup_block
    w = RunLogWriter(sys.argv[1], channels=standard_channels(), limits=standard_limits(),
                     attachments={"scenario.toml": b"x = 1\\n"}, chunk_bytes=100_000)
    tick = 0
    while True:
        w.append(tick, runup_block(tick, 2000, duration_s=10.0))
        w.event(tick, "scenario_step", f"block at {tick}")
        tick += 2000
        if tick >= 40_000:
            print("written", flush=True)
            time.sleep(0.2)
""")


@pytest.fixture(scope="module")
def killed_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("killed") / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        t0 = time.time()
        line = proc.stdout.readline()
        assert line.strip() == "written", "writer did not start"
        while path.stat().st_size < 1_000_000 and time.time() - t0 < 60:
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    return path


def test_killed_log_is_marked_incomplete(killed_log):
    info = log_info(killed_log)
    assert not info.indexed  # no summary, no footer
    assert not info.complete
    assert info.metadata["twin.run"]["complete"] == "false"
    assert "twin.run.end" not in info.metadata
    assert info.attachments == {"scenario.toml": b"x = 1\n"}


def test_killed_log_data_is_exact_up_to_last_chunk(killed_log):
    ticks, vals = read_log(killed_log, "deflection")
    assert len(ticks) >= 2000 and ticks[0] == 0
    np.testing.assert_array_equal(ticks, np.arange(len(ticks)))  # no gaps
    ref = np.concatenate([runup_block(k, 2000, duration_s=10.0)["deflection"] for k in range(0, len(ticks), 2000)])
    np.testing.assert_array_equal(vals, ref[:len(ticks)])
    t, _, v = read_view(killed_log, "/view/deflection/n3")
    assert len(t) > 0 and np.all(np.diff(t) == 40 * 25_000)


def test_killed_log_opens_in_rerun_with_recover(killed_log):
    rrc = pytest.importorskip("rerun.chunk")
    chunks = list(rrc.McapReader(str(killed_log), timeline_type="duration_ns", recover=True,
                                 include_topic_regex=["^/view/deflection/n2$"]).stream())
    rows = sum(c.num_rows for c in chunks if c.entity_path == "/view/deflection/n2/position")
    assert rows > 0
