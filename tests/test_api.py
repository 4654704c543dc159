"""The public Python interface (twin/api.py): lazy, and its wrappers keep their promises."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_import_twin_stays_light():
    """``import twin`` (which the command line does) loads neither numpy nor the API; a name loads it."""
    code = ("import sys, twin; light = 'numpy' not in sys.modules and 'twin.api' not in sys.modules; "
            "f = twin.load_rig; print(light, 'twin.api' in sys.modules, f.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["True", "True", "twin.api"]


def test_every_exported_name_exists_and_is_documented():
    import twin
    from twin import api
    for name in twin._API:
        f = getattr(twin, name)
        assert f is getattr(api, name)
        assert f.__doc__ and len(f.__doc__.strip()) > 40, name
    assert set(twin._API) <= set(api.__all__)


def test_simulate_seconds_stops_there_and_read_log_times_are_ticks(tmp_path):
    """``seconds`` ends the run at that simulated time; the log's times are whole 25 us ticks from 0."""
    import twin
    log = tmp_path / "short.mcap"
    run = twin.simulate(ROOT / "scenarios" / "smoke.toml", log=log, seconds=0.05)
    assert run.summary["sim_time_s"] == 0.05
    ch = twin.read_log(log, "speed")
    assert len(ch.time_s) == 2000
    np.testing.assert_allclose(np.diff(ch.time_s), 25e-6, rtol=1e-12)
    assert ch.time_s[0] == 0.0 and ch.unit
