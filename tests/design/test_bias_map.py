"""``twin design map`` (dissimilar bias) and the lever options: what they refuse, how points are named, started,
cached and summarised, and the figure (the designs themselves are those of ``design()``, tested elsewhere)."""
import json
from pathlib import Path

import numpy as np
import pytest

from twin import cli
from twin.design import bias_map as BM

ROOT = Path(__file__).resolve().parents[2]
RIG = str(ROOT / "scenarios" / "rigs" / "reference.toml")


def _run(argv, capsys):
    code = cli.main(argv)
    return code, capsys.readouterr()


@pytest.mark.parametrize("extra, option", [
    (["--upper-bias-a", "2:1:0.5", "--lower-bias-a", "2"], "--upper-bias-a"),
    (["--upper-bias-a", "2", "--lower-bias-a", "12"], "--lower-bias-a"),
    (["--upper-bias-a", "2", "--lower-bias-a", "2", "--compensation", "force-free", "--comp-gain-per-s", "5000"],
     "--comp-gain-per-s"),
    (["--upper-bias-a", "2", "--lower-bias-a", "2", "--compensation", "force-free", "--comp-phase-deg", "0,200"],
     "--comp-phase-deg"),
    (["--upper-bias-a", "2", "--lower-bias-a", "2", "--compensation", "force-free", "--comp-from-rpm", "-5"],
     "--comp-from-rpm"),
])
def test_map_refuses_bad_options_before_anything_is_written(tmp_path, capsys, extra, option):
    out = tmp_path / "m"
    code, io = _run(["design", "map", RIG, "--out", str(out)] + extra, capsys)
    assert code == 2 and option in io.err
    assert not out.exists()


def test_map_refuses_a_start_dir_without_designs(tmp_path, capsys):
    code, io = _run(["design", "map", RIG, "--upper-bias-a", "2", "--lower-bias-a", "2", "--out",
                     str(tmp_path / "m"), "--start-dir", str(tmp_path)], capsys)
    assert code == 2 and "design.json" in io.err and str(tmp_path) in io.err


def test_single_design_refuses_a_bad_lower_bias(tmp_path, capsys):
    code, io = _run(["design", RIG, "--bias-a", "2.4", "--lower-bias-a", "0", "--out", str(tmp_path / "d")], capsys)
    assert code == 2 and "--lower-bias-a" in io.err


def test_points_start_from_the_nearest_equal_bias_design():
    starts = BM.start_designs(ROOT / "docs" / "design")
    assert {2.4, 3.0, 4.3} <= set(starts)
    assert all(p.name.startswith("opt_ib_") for p in starts.values())
    assert BM.nearest_start(starts, 2.0, 2.6).name == "opt_ib_2p4.design.json"      # mean 2.3
    assert BM.nearest_start(starts, 4.0, 4.6).name == "opt_ib_4p3.design.json"
    assert BM.point_tag(2.4, 3.0) == "ib_u2p40_l3p00"


def test_summary_finds_the_lowest_permissible_pair_and_the_figure_is_written(tmp_path):
    up, lo = [2.0, 2.5, 3.0], [2.0, 3.0]
    rec = {}
    for u in up:
        for v in lo:
            g = 0.8 + 0.15 * (3.0 - u) + 0.1 * (3.0 - v)          # permissible where g <= 1
            rec[(u, v)] = {"Gamma_max": g, "feasible": g <= 1.0, "gamma": g - 0.01}
    res = BM.summary(up, lo, rec)
    assert res["lowest_permissible_sum_a"] == [2.5, 2.0]        # Gamma_max 0.975, 4.5 A in all; (2.0, 2.0): 1.05
    assert res["lowest_permissible_equal_a"] == 3.0
    assert res["smallest_Gamma_max"] == {"upper_bias_a": 3.0, "lower_bias_a": 3.0, "Gamma_max": 0.8}
    assert res["Gamma_max"][0][1] == pytest.approx(0.95)
    BM.plot_map(res, tmp_path / "map.png", title="test")
    assert (tmp_path / "map.png").stat().st_size > 10_000


def test_cached_point_needs_the_same_key(tmp_path):
    d = {"bias_current_a": 2.0, "lower_bias_current_a": 3.0, "Gamma_max": 1.1, "feasible": False, "cache_key": "k1"}
    (tmp_path / f"{BM.point_tag(2.0, 3.0)}.design.json").write_text(json.dumps(d))
    assert BM.cached(tmp_path, 2.0, 3.0, "k1")["lower_bias_current_a"] == 3.0
    assert BM.cached(tmp_path, 2.0, 3.0, "k2") is None
    assert BM.cached(tmp_path, 2.0, 2.0, None) is None
    assert np.isclose(BM.cached(tmp_path, 2.0, 3.0, None)["Gamma_max"], 1.1)
