"""A soft real-time run: its statistics, pre-flight table, log trace and view are there and consistent.

Nothing here asserts that deadlines were met: on a shared machine without an isolated core they are
not, and the run reports how often they were missed.
"""
from __future__ import annotations

import json
import subprocess
import sys

from .conftest import PARAMS, ROOT, SCN, controller, shm_url


def test_soft_real_time_run_reports_consistent_statistics(tmp_path):
    from twin.runlog import read_log
    from twin.runlog.viewpanels import hil_markdown
    url = shm_url()
    out = tmp_path / "out"
    with controller(url, PARAMS / "pid_runup_high_speed.toml", "--core", "0"):
        r = subprocess.run([sys.executable, "-m", "twin.cli", "hil", str(SCN / "hold_15k.toml"), "--controller", url,
                            "--mode", "soft", "--seconds", "1", "--log", "full", "--out", str(out), "--quiet",
                            "--core", "1", "--fifo", "0", "--connect-s", "120"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "pre-flight check" in r.stderr and "busy-wait pacing" in r.stderr
    assert "deadlines:" in r.stdout and "smallest headroom" in r.stdout
    h = json.loads((out / "hold_15k.hil.json").read_text())
    summary = json.loads((out / "hold_15k.hil.summary.json").read_text())
    assert summary["hil"] == h and h["mode"] == "soft" and h["ticks"] == 40_000
    # a tick has its own answer on time, or misses it; a late answer of the tick before may apply as well
    assert h["on_time"] + h["missing"] <= h["ticks"] <= h["on_time"] + h["missing"] + h["late"]
    assert sum(h["start_lateness_us"]["hist"]["count"]) == h["ticks"]
    assert sum(h["answer_latency_us"]["hist"]["count"]) == h["on_time"]
    assert sum(h["twin_compute_us"]["hist"]["count"]) == h["ticks"] - 1
    assert h["late_starts"] <= h["deadline_misses"] <= h["ticks"]
    assert h["deadline_misses"] >= h["ticks"] - h["on_time"]
    pf = h["preflight"]
    assert pf["pacing_periods"] == 40_000 and pf["round_trip"]["n"] == 4_000
    assert {"pinning", "scheduler", "memory", "load_1min"} <= set(pf)
    # the log's per-tick trace agrees with the counters
    ticks, trace = read_log(out / "hold_15k.hil.mcap", "hil_trace")
    flags = trace[:, 0]
    assert len(ticks) == h["ticks"]
    assert int((flags & 1 != 0).sum()) == h["on_time"]
    assert int((flags & 64 != 0).sum()) == h["deadline_misses"]
    assert int((flags & 32 != 0).sum()) == h["late_starts"]
    assert int((flags & 2 != 0).sum()) == h["late"]
    assert int((flags & 12 != 0).sum()) == h["missing"]
    assert int((flags & 15 == 0).sum()) == 0   # every tick: on time, late, held or zeroed
    # and the view layer's summary carries the table
    md = hil_markdown(h)
    assert f"{h['deadline_misses']:,}" in md and "pre-flight" in md
    assert (out / "hold_15k.hil.view.rrd").stat().st_size > 0
