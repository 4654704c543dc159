"""Figures fit for a report: what each figure function draws, checked against closed forms and its inputs."""
from __future__ import annotations

import numpy as np
import pytest

from twin.analysis.campbell import CampbellResult


def test_backward_crossing_with_1x_in_closed_form():
    # branch f(s) = 400 Hz - s / 200 (backward), 1x = s / 60: they meet at s = 400 / (1/60 + 1/200) rpm
    from twin.analysis.figures import backward_crossings
    s = np.linspace(0.0, 30_000.0, 31)
    # a flat backward-labelled branch (a stator mode, 290 Hz) is no rotor mode: neither numbered nor crossed
    branches = np.array([20.0 - s / 5000.0, 20.0 + s / 5000.0, 290.0 + 0 * s, 400.0 - s / 200.0, 400.0 + s / 200.0])
    whirl = np.array([-1, 1, -1, -1, 1])[:, None] * np.ones_like(s)
    res = CampbellResult(s, [[] for _ in s], branches, whirl, [])
    cross = backward_crossings(res)
    assert len(cross) == 2
    want = 400.0 / (1 / 60 + 1 / 200)
    (m2, rpm2, hz2), = [c for c in cross if c[0] == 2]
    assert rpm2 == pytest.approx(want, rel=1e-9) and hz2 == pytest.approx(want / 60.0, rel=1e-9)
    (m1, rpm1, _), = [c for c in cross if c[0] == 1]          # the 20 Hz pair's backward branch, mode 1
    assert rpm1 == pytest.approx(20.0 / (1 / 60 + 1 / 5000), rel=1e-9)


def test_campbell_figure_labels_criticals_and_the_mode4_crossing(tmp_path, monkeypatch):
    from matplotlib.axes import Axes

    from twin.analysis import figures as F
    s = np.linspace(0.0, 30_000.0, 61)
    f0 = (16.0, 58.0, 125.0, 400.0)
    branches = np.array([f for f0k in f0 for f in (f0k - s / 1000.0, f0k + s / 1000.0)])
    whirl = np.array([w for _ in f0 for w in (-1, 1)])[:, None] * np.ones_like(s)
    res = CampbellResult(s, [[] for _ in s], branches, whirl, [1_012.0, 3_488.0])
    texts = []
    real = Axes.annotate
    monkeypatch.setattr(Axes, "annotate", lambda self, text, *a, **k: texts.append(text) or real(self, text, *a, **k))
    F.plot_campbell(res, tmp_path / "c.png", title="t")
    assert "1,012 rpm" in texts and "3,488 rpm" in texts
    mode4 = [t for t in texts if t.startswith("mode 4 backward x 1x")]
    want = 400.0 / (1 / 60 + 1 / 1000)
    assert len(mode4) == 1 and f"{want:,.0f} rpm" in mode4[0]


def test_plan_bars_are_categorical_per_bias(tmp_path, monkeypatch):
    from matplotlib.axes import Axes

    from twin.thermal.figures import plan_figure
    seen = {}
    real_bar, real_ticks = Axes.bar, Axes.set_xticklabels
    monkeypatch.setattr(Axes, "bar", lambda self, x, h, *a, **k: seen.setdefault("x", list(x)) and real_bar(
        self, x, h, *a, **k))
    monkeypatch.setattr(Axes, "set_xticklabels", lambda self, labels, *a, **k: seen.update(labels=list(labels))
                        or real_ticks(self, labels, *a, **k))
    rows = [{"bias_current_a": b, "test_days": d, "t15k_s": t, "cycle_s": t + 21, "steady_rotor_upper_c": 92.0}
            for b, d, t in ((2.4, 75.2, 11.5), (2.6, 86.3, 16.3), (3.0, 118.8, 30.3))]
    plan_figure({"biases": rows, "cycles": 200_000, "max_rotor_temp_c": 92.0, "t30k_s": 1.0}, tmp_path / "p.png")
    assert list(seen["x"]) == [0, 1, 2] and seen["labels"] == ["2.4 A", "2.6 A", "3 A"]
    assert (tmp_path / "p.png").stat().st_size > 0


def test_shipped_design_figures_redraw_from_their_json(tmp_path, monkeypatch):
    # `python -m twin.design.report N.design.json sweep.json` draws the shipped figures again without a design
    import shutil
    from pathlib import Path

    from twin.design import report
    docs = Path(__file__).resolve().parents[1] / "docs" / "design"
    for name in ("opt_ib_2p4.design.json", "sweep.json"):
        shutil.copy(docs / name, tmp_path / name)
    titles = []
    real = report.plot_gamma
    monkeypatch.setattr(report, "plot_gamma", lambda *a, **k: titles.append(real(*a, **k)) or titles[-1])
    assert report.main([str(tmp_path / "opt_ib_2p4.design.json"), str(tmp_path / "sweep.json")]) == 0
    assert (tmp_path / "opt_ib_2p4.gamma.png").stat().st_size > 0 and (tmp_path / "sweep.png").stat().st_size > 0
    assert titles[0].startswith("opt_ib_2p4, I_B = 2.4 A: Gamma_max = 1.198 > 1, not permissible")
