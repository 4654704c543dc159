"""``twin design bench``: the design's speed on fixed design problems (a benchmark prints figures; no test asserts
times).

Two measurements: the objective with its gradient on the paper's eight systems at the shipped 4.3 A set
(evaluations per second, at two sharpnesses of the smoothing), and whole designs (gamma on the grid and
exact, evaluations, wall and CPU time) per bias, speed sets and optimiser. The targets: at
4.3 A with the default starts, Eq. 22 exact <= 1.005 at {0, 31,000} / {0, 31,000} and <= 1.13 at the
dense sets, each within 120 s on one core.
"""
from __future__ import annotations

import os
import time

#: the dense speed sets at 4.3 A (a flat Gamma with the full S objective)
DENSE_G_RPM = (0, 9700, 12500, 15500, 18000, 21000, 21750, 22250, 22750, 23250, 31000)
DENSE_S_RPM = (0, 5500, 9700, 31000)

TARGETS = ("targets (4.3 A, default starts): exact <= 1.005 at {0, 31,000} / {0, 31,000}, "
           "<= 1.13 at the dense sets, each within 120 s on one core")


def objective_rates(rig, sharpness=(20.0, 500.0), n: int = 20):
    """``(sharpness, frequency points, seconds per evaluation)`` of :meth:`Problem.smooth` at the shipped 4.3 A
    set on the paper's Fig. 11 speed sets (G 0/9,700/21,500/31,000, S 0/5,500/9,700/31,000 rpm)."""
    from firmware_model.params import PARAMS_DIR, load_params
    from twin.design import structure as S
    from twin.design.objective import Problem
    from twin.design.plant import PlantModel
    pm = PlantModel(rig, 4.3)
    theta, st = S.from_params(load_params(PARAMS_DIR / "opt_ib_4p3.toml"))     # a designed set: flat sigma
    pr = Problem(pm, [0, 9700, 21500, 31000], [0, 5500, 9700, 31000], st, theta=theta)
    x = S.to_x(theta)
    npts = sum(len(s.freqs_hz) for s in pr.systems)
    out = []
    for c in sharpness:
        pv = c / pr.value(theta)
        pr.smooth(x, pv)
        t0 = time.perf_counter()
        for _ in range(n):
            pr.smooth(x, pv)
        out.append((c, npts, (time.perf_counter() - t0) / n))
    return out


def cases(biases: list[float], dense: bool) -> list[tuple]:
    """``(bias, label, G rpm, S rpm)``: each bias at {0, 31,000}, and 4.3 A at the dense sets (second)."""
    out = [(b, "0, 31,000 / 0, 31,000", [0.0, 31_000.0], [0.0, 31_000.0]) for b in biases]
    if dense:
        out.insert(1 if biases and biases[0] == 4.3 else 0, (4.3, "dense", list(DENSE_G_RPM),
                                                             list(DENSE_S_RPM)))
    return out


def run_designs(rig, case_list, methods, starts: int):
    """One design per case and method (one round on the sets as given); yields each row as it finishes."""
    from twin.design.procedure import design
    for bias, label, G, Sset in case_list:
        for m in methods:
            t0, c0 = time.perf_counter(), time.process_time()
            r = design(rig, bias, name="bench", starts=starts, seed=1, max_rounds=1, method=m,
                       design_speeds={"G": G, "S": Sset}, exact_speeds=True, log=lambda *msg: None)
            yield {"bias_current_a": bias, "speed_sets": label, "method": m, "gamma": r.gamma,
                   "gamma_exact": r.gamma_exact, "evaluations": r.evaluations, "wall_time_s": time.perf_counter() - t0,
                   "cpu_time_s": time.process_time() - c0, "load_1min": os.getloadavg()[0],
                   "starts": [s["gamma"] for s in r.starts]}
