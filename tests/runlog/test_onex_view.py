"""The view layer's 1x figure (``/figures/one_x``, tab "over speed") and ``twin view --compare``.

A synthetic log with a summary beside it whose 1x table comes from the 1x meter fed with known orbits
(tests/test_onex.py); a second summary, the same run with the compensation off, is the comparison.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.runlog.conftest import write_run
from tests.test_onex import _fake_model, _feed
from twin.errors import InputError
from twin.sim import onex

rrc = pytest.importorskip("rerun.chunk")


def _table(comp_on: bool) -> dict:
    """1x table of a 2,000 -> 6,000 rpm ramp whose 1x current drops 20 dB where the set (from 4,000 rpm) is on."""
    w0, w1 = 2000 * math.pi / 30, 6000 * math.pi / 30
    n = int(20.0 / 25e-6)
    m = _fake_model([0], [w0], [(w1 - w0) / 20.0], sw_tick=[n // 2], sw_set=[1],
                    comp=((0, 0), (1 if comp_on else 0, 0)))
    meter = onex.OneXMeter(m, ["pid", "pid_comp" if comp_on else "pid"])

    def signal(w, phi):
        r = np.where(w > 0.5 * (w0 + w1), 0.01 if comp_on else 0.1, 0.1)
        out = np.zeros((len(w), 8))
        out[:, 0], out[:, 1] = r * np.cos(phi), r * np.sin(phi)
        out[:, 2], out[:, 3] = 2 * r * np.cos(phi), 2 * r * np.sin(phi)
        out[:, 4], out[:, 5] = 3e-6 * np.cos(phi), 3e-6 * np.sin(phi)
        return out

    _feed(meter, m, n, signal)
    return meter.summary()


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("onex_view")
    path = d / "run.mcap"
    write_run(path)
    (d / "run.summary.json").write_text(json.dumps({"scenario": "ramp_comp", "synchronous_1x": _table(True)}))
    (d / "other.summary.json").write_text(json.dumps({"scenario": "ramp", "synchronous_1x": _table(False)}))
    (d / "old.summary.json").write_text(json.dumps({"scenario": "old"}))
    return d, path


def test_the_table_has_the_switch(logs):
    t = json.loads((logs[0] / "run.summary.json").read_text())["synchronous_1x"]
    on = [k for k, c in enumerate(t["compensation"]) if c == "force-free"]
    assert on and all(t["speed_min_rpm"][k] >= 3999.0 for k in on)
    i_on = [t["current_a"]["upper"][k] for k in on if t["speed_min_rpm"][k] > 4100.0]
    assert np.allclose(i_on, 0.01, rtol=0.02)


def test_view_layer_holds_the_1x_figure_and_its_tab_view(logs):
    from twin.runlog.viewblueprint import view_blueprint
    from twin.runlog.viewlayer import build_view_layer
    from twin.runlog.viewrrd import stored_blueprint_params

    _, path = logs
    out = build_view_layer(path, progress=lambda _: None)
    blobs = [c for c in rrc.RrdReader(str(out)).stream() if c.entity_path == "/figures/one_x"]
    assert len(blobs) == 1
    params = stored_blueprint_params(out)
    assert params["has_one_x"] is True
    view_blueprint(params)                      # the "over speed" tab with the 1x view builds
    doc = next(c for c in rrc.RrdReader(str(out)).stream() if c.entity_path == "/summary")
    text = doc.to_record_batch().column("TextDocument:text").to_pylist()[0][0]
    assert "**1x per AMB**" in text and "**force-free**" in text


def test_compare_draws_both_runs_and_refuses_a_summary_without_a_table(logs):
    from twin.runlog.cli import _comparison_figure

    d, path = logs
    png = _comparison_figure(path, str(d / "other.summary.json"))
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    with pytest.raises(InputError, match="synchronous_1x"):
        _comparison_figure(path, str(d / "old.summary.json"))
    with pytest.raises(InputError, match="file not found"):
        _comparison_figure(path, str(d / "missing.summary.json"))


def test_view_compare_bad_file_is_one_line_exit_2(logs, capsys):
    from twin.cli import main

    d, path = logs
    assert main(["view", str(path), "--compare", str(d / "old.summary.json")]) == 2
    err = capsys.readouterr().err
    assert "--compare" in err and len(err.strip().splitlines()) == 1
