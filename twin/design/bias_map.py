"""Dissimilar bias (paper Section 5): designs on a grid of upper x lower bias currents, a two-dimensional Fig. 12.

Each grid point ``(I_B,u, I_B,l)`` is one design of Eq. 22 with the upper bearing linearised at ``I_B,u``
and the lower at ``I_B,l`` (:class:`twin.design.plant.PlantModel` with ``lower_bias_a``: each bearing's
negative stiffness ``k_x``, force factor ``k_i``, coil inductance and back-EMF at its own bias, and each
bearing's current weight ``W_I = k_I / I_B`` of Eq. 13 with its own bias). A point is permissible when its
``Gamma_max <= 1`` over 0-30,000 rpm (Eq. 23), as on the diagonal.

The designs are warm: each starts from the equal-bias design (a directory of ``twin design sweep``
outputs or shipped designs, ``start_dir``) whose bias is nearest to the point's mean bias, and is minimised
by the trust method from there (:func:`twin.design.procedure.design` with ``warm``), within a budget of
objective evaluations. One Dask task per point (:mod:`twin.batch.cluster`); a point whose files exist with
the same inputs is not designed again, so an interrupted map resumes.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import numpy as np

RECORD_KEYS = ("bias_current_a", "lower_bias_current_a", "gamma", "gamma_exact", "feasible", "Gamma_max",
               "Gamma_min", "wall_time_s", "objective_evaluations")


def point_tag(upper_a: float, lower_a: float) -> str:
    """``(2.4, 3.0) -> "ib_u2p40_l3p00"`` (a grid point's file stem)."""
    return f"ib_u{upper_a:.2f}_l{lower_a:.2f}".replace(".", "p")


def start_designs(start_dir: Path) -> dict[float, Path]:
    """Equal-bias designs in ``start_dir``: bias (A) -> ``N.design.json`` (with its ``N.toml`` beside it)."""
    out = {}
    for p in sorted(Path(start_dir).glob("*.design.json")):
        try:
            d = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if (isinstance(d, dict) and d.get("bias_current_a") is not None and d.get("lower_bias_current_a") is None
                and d.get("compensation") is None and Path(str(p)[:-len(".design.json")] + ".toml").exists()
                and re.match(r"opt_ib_\d+p\d+$", p.name[:-len(".design.json")])):
            out[float(d["bias_current_a"])] = p
    return out


def nearest_start(starts: dict[float, Path], upper_a: float, lower_a: float) -> Path:
    """The start design whose bias is nearest to the point's mean bias (the lower one on a tie)."""
    mean = 0.5 * (upper_a + lower_a)
    return starts[min(starts, key=lambda b: (abs(b - mean), b))]


def point_key(rig_text: str, upper_a: float, lower_a: float, start: Path, opts: dict) -> str:
    """Cache key of a grid point: rig, biases, start design, options and the design package's source."""
    from twin.design.sweep import SOURCE_DIGEST
    h = hashlib.sha256(rig_text.encode())
    h.update(f"{upper_a:.6f}|{lower_a:.6f}|".encode())
    h.update(Path(start).read_bytes())
    h.update(json.dumps(opts, sort_keys=True).encode())
    h.update(SOURCE_DIGEST)
    return h.hexdigest()[:16]


def cached(out_dir: Path, upper_a: float, lower_a: float, key: str | None) -> dict | None:
    """The record of a finished grid point with the same inputs (any inputs: ``key`` None), else None."""
    from twin.design.sweep import cached_design
    d = cached_design(Path(out_dir, f"{point_tag(upper_a, lower_a)}.design.json"), key)
    if d is None:
        return None
    rec = {k: d.get(k) for k in RECORD_KEYS}
    rec["lower_bias_current_a"] = d.get("lower_bias_current_a") or d.get("bias_current_a")
    return rec


def point_task(rig_path: str, upper_a: float, lower_a: float, out_dir: str, start_json: str, opts: dict,
               key: str) -> dict:
    """One grid point's design, written to ``out_dir``; returns its record (runs on a worker)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from firmware_model.params import load_params
    from twin.design.procedure import design
    from twin.design.report import write_design
    from twin.design.sweep import _to_file, continuation
    from twin.inputs.rig import load_rig
    rig = load_rig(rig_path)
    d = json.loads(Path(start_json).read_text())
    start = load_params(start_json[:-len(".design.json")] + ".toml")
    speeds = {k: d[f"design_speeds_{k}_rpm"] for k in ("G", "S")}
    name = point_tag(upper_a, lower_a)
    with open(Path(out_dir, f"{name}.log"), "w") as fh:
        r = design(rig, upper_a, name=name, starts=0, start_params=start, design_speeds=speeds, warm=True,
                   firmware_loops=continuation(d)[1], lower_bias_a=None if lower_a == upper_a else lower_a,
                   log=_to_file(fh), **opts)
    write_design(r, Path(out_dir), rig_source=rig_path, extra={"cache_key": key, "continued_from": str(start_json)})
    return cached(Path(out_dir), upper_a, lower_a, None)


def summary(upper: list[float], lower: list[float], records: dict) -> dict:
    """The map as JSON: ``Gamma_max[i][j]`` at ``(upper[i], lower[j])``, the permissible points and the lowest
    bias sums."""
    G = [[records[(u, v)]["Gamma_max"] for v in lower] for u in upper]
    ok = [[bool(records[(u, v)]["feasible"]) for v in lower] for u in upper]
    perm = [(u, v) for u in upper for v in lower if records[(u, v)]["feasible"]]
    best = min(((u, v) for u in upper for v in lower), key=lambda p: (records[p]["Gamma_max"] or np.inf))
    return {"upper_bias_a": upper, "lower_bias_a": lower, "Gamma_max": G, "feasible": ok,
            "gamma": [[records[(u, v)]["gamma"] for v in lower] for u in upper],
            "permissible": [list(p) for p in perm],
            "lowest_permissible_sum_a": (None if not perm else list(min(perm, key=lambda p: (p[0] + p[1], p)))),
            "lowest_permissible_equal_a": min((u for u, v in perm if u == v), default=None),
            "smallest_Gamma_max": {"upper_bias_a": best[0], "lower_bias_a": best[1],
                                   "Gamma_max": records[best]["Gamma_max"]}}


def plot_map(res: dict, path: Path, *, title: str) -> None:
    """``Gamma_max`` over upper x lower bias as a coloured grid, the permissible points marked, the diagonal
    (equal bias, the paper's Fig. 12) dashed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm
    up, lo = np.asarray(res["upper_bias_a"]), np.asarray(res["lower_bias_a"])
    G = np.array([[np.nan if v is None else v for v in row] for row in res["Gamma_max"]], float)
    fig, ax = plt.subplots(figsize=(6.4, 5.4), dpi=120)
    finite = G[np.isfinite(G)]
    hi = max(1.05, float(finite.max()) if finite.size else 1.05)
    lo_v = min(0.95, float(finite.min()) if finite.size else 0.95)
    m = ax.pcolormesh(lo, up, G, shading="nearest", cmap="RdYlGn_r", norm=TwoSlopeNorm(1.0, lo_v, hi))
    fig.colorbar(m, ax=ax, label="Gamma_max over 0-30,000 rpm (Eq. 23; permissible <= 1)")
    for i, u in enumerate(up):
        for j, v in enumerate(lo):
            txt = "-" if not np.isfinite(G[i, j]) else f"{G[i, j]:.3f}"
            ax.text(v, u, txt, ha="center", va="center", fontsize=7,
                    fontweight="bold" if res["feasible"][i][j] else "normal")
    both = [max(up.min(), lo.min()), min(up.max(), lo.max())]
    ax.plot(both, both, "k--", lw=0.8, label="equal bias (paper Fig. 12)")
    p = res["lowest_permissible_sum_a"]
    if p:
        ax.plot(p[1], p[0], "o", mfc="none", mec="k", ms=18, label=f"lowest permissible: {p[0]:g} / {p[1]:g} A")
    ax.set_xlabel("lower bearing bias I_B,l (A)")
    ax.set_ylabel("upper bearing bias I_B,u (A)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    tmp = Path(str(path) + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
