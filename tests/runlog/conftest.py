"""Shared fixtures: a small synthetic run log written once per test session."""
from __future__ import annotations

import numpy as np
import pytest

from twin.runlog import RunLogWriter, standard_channels, standard_limits
from twin.runlog.synthetic import runup_block, shape_sample

BLOCK = 1000  # ticks per append (not a multiple of... a divisor of nothing special: 1000 = 25 * 40)
NBLOCKS = 12
ODD_BLOCKS = (997, 43, 1960)  # block lengths that do not line up with the 40-tick view windows


def write_run(path, *, blocks=None, duration_s=0.5, events=True, **writer_options):
    """Write a synthetic run; return the blocks given to the writer (copies)."""
    given = []
    sizes = blocks or [BLOCK] * NBLOCKS
    with RunLogWriter(path, channels=standard_channels(), limits=standard_limits(),
                      metadata={"seed": "7", "scenario": "runup"},
                      attachments={"scenario.toml": b"[[step]]\nkind = \"ramp\"\n", "rig.toml": b"name = \"rig\"\n"},
                      **writer_options) as w:
        tick = 0
        for n in sizes:
            b = runup_block(tick, n, duration_s=duration_s, top_rpm=3000.0)
            given.append((tick, {k: v.copy() for k, v in b.items()}))
            w.append(tick, b)
            w.shape(tick, *shape_sample(tick, duration_s=duration_s))
            tick += n
        if events:
            w.event(1234, "scenario_step", "ramp to 3000 rpm", 314.159)
            w.event(5000, "current_limit", "upper_x at limit", 7.6)
            w.event(6001, "touchdown_contact", "node 2 touches down")
    return given


def concat(given, channel):
    """Ticks and values of one channel over all given blocks."""
    ticks = np.concatenate([t0 + np.arange(len(b[channel])) for t0, b in given])
    vals = np.concatenate([b[channel].reshape(len(b[channel]), -1) for _, b in given])
    return ticks, vals


@pytest.fixture(scope="session")
def run_log(tmp_path_factory):
    """``(path, given)`` of a complete synthetic log with uneven block sizes."""
    path = tmp_path_factory.mktemp("runlog") / "run.mcap"
    given = write_run(path, blocks=[BLOCK] * 6 + list(ODD_BLOCKS) + [BLOCK] * 3)
    return path, given
