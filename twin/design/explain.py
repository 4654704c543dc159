"""What limits gamma on a rig (``twin design explain``): binding systems, parameter sensitivities, what would help.

1. **Binding systems.** At the optimum of Eq. 22 (re-optimised warm from the given set by the
   epigraph method, :func:`twin.design.optimize.sqp_pass`), every local maximum of ``sigma_max``
   within :data:`BINDING_RTOL` of gamma is a binding point: its system (``G_zw`` or ``W_S S`` at a
   speed; continuous or the firmware's Tustin loop), frequency, and the signal paths of its
   singular vectors (``H v = sigma u``): the outputs ``z`` with the largest ``|u_i|^2`` and the
   inputs ``w`` with the largest ``|v_j|^2`` (names of :mod:`twin.design.plant`).
2. **Sensitivities.** Each uncertain rig parameter of :data:`PERTURBATIONS` is multiplied by
   ``1 + step``, the plant rebuilt, and Eq. 22 re-optimised warm from the nominal optimum with
   the same speed sets by a local method (:func:`optimum`), the factor applied in
   :data:`CONTINUATION_STEPS` steps with a re-optimisation after each (a continuation, so the
   optimum followed is the nominal one); ``d gamma / d ln p ~ (gamma(p (1 + step)) - gamma) / ln(1 + step)``. A
   re-optimised gamma is the honest quantity (the optimal controller adapts to the rig); the
   change with the nominal controller kept (``fixed``) is reported beside it: an upper bound
   of the re-optimised change (Danskin's theorem, 1967: the optimal value's derivative weights
   the binding points' derivatives by their multipliers, the fixed controller's takes the
   largest).
3. **What would help.** From the sensitivities, linearly: the factor on each parameter that
   would bring gamma to the target (the paper's 0.99 at 4.3 A) and whether it lies in the
   parameter's plausible range (each with its source), and gamma with every parameter at the
   favourable end of its range (a first-order estimate, to be confirmed by a design).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from twin.design import optimize as O
from twin.design import structure as S
from twin.design.objective import Problem, top_singular_vectors
from twin.design.plant import W_NAMES, Z_NAMES, PlantModel
from twin.design.weights import DesignSpec

#: a local maximum within this relative distance of gamma is binding
BINDING_RTOL = 5e-3
#: each perturbation is applied in this many steps, the optimum re-optimised warm after each (measured
#: at 4.3 A, G_zw at 0 rpm, n_q +20 %: in one step the local method left the optimum for one 5 % worse,
#: d gamma/d ln n_q 0.144; in 4 steps 0.0560, in 10 steps 0.0552, with a 1 % step 0.050)
CONTINUATION_STEPS = 4


@dataclass(frozen=True)
class Perturbation:
    """One uncertain parameter: ``apply(rig, spec, factor) -> (rig, spec)`` multiplies it by ``factor``."""
    name: str
    label: str
    step: float
    plausible: tuple[float, float]     # factors on the rig's value
    source: str
    apply: object


def _rotor(rig, **kw):
    return dataclasses.replace(rig, rotor=dataclasses.replace(rig.rotor, **kw))


def _damping(j):
    def apply(rig, spec, f):
        z = list(rig.rotor.modal_damping_ratios)
        z[j] *= f
        return _rotor(rig, modal_damping_ratios=tuple(z)), spec
    return apply


def _moduli(select):
    def apply(rig, spec, f):
        els = tuple(dataclasses.replace(e, youngs_modulus_pa=e.youngs_modulus_pa * f, shear_modulus_pa=e.shear_modulus_pa * f)
                    if select(e) else e for e in rig.rotor.elements)
        return _rotor(rig, elements=els), spec
    return apply


def _amb_gap(rig, spec, f):
    return dataclasses.replace(rig, amb=dataclasses.replace(rig.amb, air_gap_m=rig.amb.air_gap_m * f)), spec


def _pmsm_gap(rig, spec, f):
    return dataclasses.replace(rig, pmsm=dataclasses.replace(rig.pmsm, magnetic_gap_m=rig.pmsm.magnetic_gap_m * f)), spec


def _spring(k, fields):
    def apply(rig, spec, f):
        sp = list(rig.stator.springs)
        sp[k] = dataclasses.replace(sp[k], **{n: getattr(sp[k], n) * f for n in fields})
        return dataclasses.replace(rig, stator=dataclasses.replace(rig.stator, springs=tuple(sp))), spec
    return apply


def _sensor(field):
    def apply(rig, spec, f):
        return dataclasses.replace(rig, sensors=dataclasses.replace(rig.sensors, **{field: getattr(rig.sensors, field) * f})), spec
    return apply


def _amp_delay(rig, spec, f):
    """The amplifier's mean delay ``a + c + (T - a - c)/2`` times ``f`` through the compute time ``c``."""
    a = rig.amplifier
    T = 1.0 / a.main_cycle_hz
    c = 2.0 * f * a.delay_s - T - a.acquisition_s
    if c < 0:
        raise ValueError(f"amplifier delay x{f:g} is below its acquisition + half window")
    return dataclasses.replace(rig, amplifier=dataclasses.replace(a, compute_s=c)), spec


def _unbalance(rig, spec, f):
    ub = tuple(dataclasses.replace(u, unbalance_kg_m=u.unbalance_kg_m * f) for u in rig.rotor.unbalances)
    return _rotor(rig, unbalances=ub), spec


def _noise(field):
    def apply(rig, spec, f):
        return rig, dataclasses.replace(spec, **{field: getattr(spec, field) * f})
    return apply


_RIG = "scenarios/rigs/reference.toml"
PERTURBATIONS = (
    *(Perturbation(f"zeta_{j + 1}", f"modal damping, mode pair {j + 1}", 0.2, (0.5, 2.0),
                   f"{_RIG} [rotor] modal_damping_ratios[{j}], calibrated to the paper's PID run-up; the paper fits "
                   "its modal damping to measurements (Section 2.4) and gives no values: a factor 2 either way [est]",
                   _damping(j)) for j in range(4)),
    Perturbation("rotor_moduli", "rotor E and G (every bending mode's frequency ~ sqrt)", 0.05, (0.9, 1.1),
                 f"{_RIG}: geometry and materials [est], calibrated to the paper's Fig. 3 frequencies (a few %)",
                 _moduli(lambda e: True)),
    Perturbation("specimen_moduli", "FRP specimen E and G (the modes of the overhung specimen)", 0.1, (0.7, 1.3),
                 f"{_RIG}: filament-wound FRP, 40 GPa axial [est]; FRP laminates span about +-30 %",
                 _moduli(lambda e: e.youngs_modulus_pa < 5e10 and e.density_kg_m3 < 2000)),
    Perturbation("amb_gap", "AMB effective gap (k_i, k_x, L)", 0.02, (0.4e-3 / 0.4389e-3, 1.1),
                 f"{_RIG} [amb] air_gap_m 0.4389 mm, calibrated; paper Section 2.2: 0.4 mm nominal",
                 _amb_gap),
    Perturbation("pmsm_gap", "PMSM magnetic gap (its negative stiffness)", 0.05, (2.5 / 2.899, 1.15),
                 f"{_RIG} [pmsm] magnetic_gap_m 2.899 mm, calibrated (was 2.5 mm, PHYSICS.md 5.3 [est])",
                 _pmsm_gap),
    Perturbation("base_springs", "stator base springs (4 k_h, k_v l^2)", 0.2, (0.5, 2.0),
                 f"{_RIG} [[stator.springs]] ground-frame [est], a 3.6 Hz rigid-body mode", _spring(0, (
                     "stiffness_n_per_m", "rotational_stiffness_n_m_per_rad"))),
    Perturbation("lid_tilt", "containment lid tilt stiffness (the 283 Hz housing mode)", 0.1, (0.8, 1.25),
                 f"{_RIG} [[stator.springs]] frame-housing, tuned to 283 Hz (paper Section 4: excited at 17,000 rpm)",
                 _spring(1, ("rotational_stiffness_n_m_per_rad",))),
    Perturbation("sensor_delay", "sensor delay", 0.2, (0.8, 1.2),
                 f"{_RIG} [sensors] delay_s 14.3 us (paper Section 2.3); +-20 % [est]", _sensor("delay_s")),
    Perturbation("antialias", "anti-alias low-pass of position and current", 0.1, (0.9, 1.1),
                 f"{_RIG} [sensors] antialias_lowpass_hz 5.6 kHz (paper Section 2.3); component tolerance [est]",
                 _sensor("antialias_lowpass_hz")),
    Perturbation("digital_lp", "digital position low-pass", 0.1, (0.9, 1.1),
                 f"{_RIG} [sensors] digital_lowpass_hz 10 kHz (paper Section 2.3)", _sensor("digital_lowpass_hz")),
    Perturbation("amp_delay", "amplifier delay", 0.1, (0.93, 1.2),
                 f"{_RIG} [amplifier]: acquisition + compute + half a 25 us window = 14 us (paper: 14 us)",
                 _amp_delay),
    Perturbation("unbalance", "unbalance magnitudes (all four planes)", 0.2, (0.5, 2.0),
                 "paper Section 3.1: estimated from test masses (3.6, 2.9, 18.9, 16.3 g mm); a factor 2 [est]",
                 _unbalance),
    Perturbation("noise_q", "position noise scaling n_dq,max", 0.2, (0.4, 1.0),
                 "paper Section 3.1: 0.4 um measured, 1 um chosen to cover the target's scratches",
                 _noise("n_q_max_m")),
    Perturbation("noise_i", "current noise scaling n_I,max", 0.2, (0.8, 1.2),
                 "paper Section 3.1: 1.2 mA, the measured standard deviation; +-20 % [est]", _noise("n_i_max_a")),
)


def _problem(rig, spec, bias, sets, st, theta, tick):
    pm = PlantModel(rig, bias, spec)
    return pm, Problem(pm, sets["G"], sets["S"], st, theta=theta, firmware_dt_s=tick)


def optimum(pr: Problem, x0: np.ndarray, *, max_outer: int | None = None):
    """Warm re-optimisation of Eq. 22 from ``x0``; ``(x, gamma)`` (gamma on the grid).

    By default the trust-region SQP alone (:func:`twin.design.optimize.trust_pass`), a local method
    that follows the optimum ``x0`` is at as the rig changes: the design's own minimisation begins
    with smooth stages that leave that optimum for another one (measured at 4.3 A, G_zw at 0 rpm,
    n_q +20 %: through them d gamma/d ln n_q 0.063, where two designs gave 0.017), and a sensitivity is
    the derivative of one optimum's value. ``max_outer``: the epigraph method of
    :func:`twin.design.optimize.sqp_pass` alone, at most that many runs.
    """
    if not pr.stable(S.to_theta(x0)):
        return x0, np.inf
    if max_outer is None:
        x, _ = O.trust_pass(pr, x0)
    else:
        x, _ = O.sqp_pass(pr, x0, max_outer=max_outer)
    return x, pr.value(S.to_theta(x))


def binding(pr: Problem, theta, *, rtol: float = BINDING_RTOL, top: int = 3) -> list[dict]:
    """The binding points at ``theta``: system, frequency, value, the strongest output and input paths."""
    gamma = pr.value(theta)
    out = []
    for b in pr.batches:
        if b.empty:
            continue
        sig, (K, Q, R, H) = b.values(theta, pr.st)
        for k, sys in enumerate(b.systems):
            idx = np.nonzero(b.owner == k)[0]
            v = sig[idx]
            left, right = np.r_[-np.inf, v[:-1]], np.r_[v[1:], -np.inf]
            for j in np.nonzero((v >= left) & (v >= right) & (v >= gamma * (1 - rtol)))[0]:
                i = idx[j]
                u1, v1 = top_singular_vectors(H[i:i + 1], sig[i:i + 1])
                zn = Z_NAMES if sys.kind == "G" else [f"y_dq[{c}]" for c in range(4)]
                wn = W_NAMES if sys.kind == "G" else [f"n_dq[{c}]" for c in range(4)]
                pu, pv = np.abs(u1[0]) ** 2, np.abs(v1[0]) ** 2
                out.append({"system": ("G_zw" if sys.kind == "G" else f"W_S S ({sys.mode})"),
                            "speed_rpm": sys.speed_rpm, "loop": "Tustin" if sys.dt_s else "continuous",
                            "frequency_hz": float(sys.freqs_hz[j]), "sigma": float(v[j]),
                            "outputs": [(zn[c], float(pu[c])) for c in np.argsort(pu)[::-1][:top]],
                            "inputs": [(wn[c], float(pv[c])) for c in np.argsort(pv)[::-1][:top]]})
    return sorted(out, key=lambda d: -d["sigma"])


def explain(rig, bias_a: float, theta0: np.ndarray, st: S.Structure, sets: dict, *, tick_s: float | None,
            names=None, target: float = 0.99, max_outer: int | None = None, steps: int = CONTINUATION_STEPS,
            log=print) -> dict:
    """``tick_s``: the firmware's Tustin loops join Eq. 22 at this tick (None: continuous loops only)."""
    """Nominal optimum, binding points, and the sensitivity of gamma to every perturbation (see the module)."""
    spec = DesignSpec()
    pm, pr = _problem(rig, spec, bias_a, sets, st, theta0, tick_s)
    x0, g0 = optimum(pr, S.to_x(theta0), max_outer=max_outer)
    theta = S.to_theta(x0)
    log(f"nominal: gamma {g0:.4f} at G {sets['G']} / S {sets['S']} rpm")
    rows = []
    for p in PERTURBATIONS:
        if names and p.name not in names:
            continue
        f = 1.0 + p.step
        rig_p, spec_p = p.apply(rig, spec, f)
        _, pr_p = _problem(rig_p, spec_p, bias_a, sets, st, theta, tick_s)
        fixed = pr_p.value(theta)
        xk = x0
        for k in range(1, steps + 1):          # continuation: the optimum followed in steps of f^(1/steps)
            rig_k, spec_k = p.apply(rig, spec, f ** (k / steps))
            _, pr_k = _problem(rig_k, spec_k, bias_a, sets, st, S.to_theta(xk), tick_s)
            xk, g = optimum(pr_k, xk, max_outer=max_outer)
        g = min(g, fixed)
        sens = (g - g0) / np.log(f)
        lo, hi = p.plausible
        ends = {fac: g0 + sens * np.log(fac) for fac in (lo, hi)}
        need = np.exp((target - g0) / sens) if sens != 0 else np.inf
        rows.append({"name": p.name, "label": p.label, "step": p.step, "gamma": g, "gamma_fixed_controller": fixed,
                     "d_gamma_d_ln_p": sens, "d_gamma_d_ln_p_fixed": (fixed - g0) / np.log(f),
                     "plausible": [lo, hi], "gamma_at_plausible_ends": [ends[lo], ends[hi]],
                     "factor_for_target": need, "target_in_plausible_range": bool(lo <= need <= hi),
                     "source": p.source})
        log(f"  {p.name:16s} x{f:.3g}: gamma {g:.4f} (fixed controller {fixed:.4f}), d gamma/d ln p {sens:+.4f}")
    best = g0 + sum(min(0.0, *(e - g0 for e in r["gamma_at_plausible_ends"])) for r in rows)
    return {"bias_current_a": bias_a, "speed_sets": sets, "gamma": g0, "target": target,
            "binding": binding(pr, theta), "sensitivities": rows,
            "gamma_all_favourable_first_order": best, "parameters": {n: float(v) for n, v in zip(S.NAMES, theta)}}


def plot_tornado(result: dict, path) -> None:
    """Gamma at both ends of each parameter's plausible range (first order), sorted by the span."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from twin.design.report import _save
    rows = sorted(result["sensitivities"], key=lambda r: abs(r["gamma_at_plausible_ends"][1] - r["gamma_at_plausible_ends"][0]))
    g0 = result["gamma"]
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(rows) + 1.5), dpi=110)
    for k, r in enumerate(rows):
        a, b = r["gamma_at_plausible_ends"]
        ax.barh(k, a - g0, left=g0, color="C0", alpha=0.8)
        ax.barh(k, b - g0, left=g0, color="C3", alpha=0.8)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"{r['label']} (x{r['plausible'][0]:.2g} / x{r['plausible'][1]:.2g})" for r in rows], fontsize=7)
    ax.axvline(g0, color="k", lw=0.8)
    ax.axvline(result["target"], color="C2", lw=0.8, ls="--", label=f"target {result['target']}")
    ax.set_xlabel("gamma (first order from the re-optimised sensitivity; blue: low end, red: high end)")
    ax.set_title(f"I_B = {result['bias_current_a']:g} A: gamma {g0:.4f}", fontsize=10)
    ax.legend(fontsize=7)
    _save(fig, path)
