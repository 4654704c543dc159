"""What limits gamma on a rig (``twin design explain``): binding systems, parameter sensitivities, what would help.

1. **Binding systems.** At the optimum of Eq. 22 (the given set, re-minimised warm first unless
   ``polish=False``), every local maximum of ``sigma_max`` on the grid within :data:`BINDING_RTOL`
   of gamma, refined in frequency (:func:`local_peak`), is a binding peak: its system (``G_zw`` or
   ``W_S S`` at a speed; continuous or the firmware's Tustin loop), frequency, multiplier, and the
   signal paths of its singular vectors (``H v = sigma u``): the outputs ``z`` with the largest
   ``|u_i|^2`` and the inputs ``w`` with the largest ``|v_j|^2`` (names of :mod:`twin.design.plant`).
2. **Sensitivities.** Each uncertain rig parameter ``p`` of :data:`PERTURBATIONS` is multiplied by
   ``(1 + step)^{+-1}`` and the plant rebuilt. At a minimax optimum ``gamma* = max_k sigma_k(x*)``
   the optimal value's derivative is the multiplier-weighted derivative of the binding peaks
   (Danskin's theorem, 1967; the envelope theorem of the epigraph problem's Lagrangian, e.g.
   Bonnans & Shapiro, *Perturbation Analysis of Optimization Problems*, 2000, Thm. 4.13)::

       d gamma* / d ln p = sum_k lambda_k d sigma_k / d ln p,   lambda >= 0, sum lambda = 1,
       sum_k lambda_k d sigma_k / dx = 0   (on the parameters not held by a bound)

   ``lambda`` is found from the binding peaks' controller gradients by non-negative least squares
   (:func:`multipliers`); with more binding peaks than free parameters it is not unique, and the
   optimal value has a kink: its one-sided rates down and up (:func:`derivative_range`, the extremes
   over all multipliers) are reported beside it and used for the range's ends. ``d sigma_k / d ln p``
   comes from a central difference of each binding peak with the controller held (:func:`local_peak`,
   the peak re-found in frequency). The residual
   ``|sum lambda_k grad sigma_k| / max |grad sigma_k|`` says how stationary the design is (0 at a
   KKT point); this estimate does not depend on how tightly a warm re-optimisation converges.
   ``reoptimise=True`` also re-optimises Eq. 22 warm from the nominal optimum for every
   perturbation by a local method, the factor applied in :data:`CONTINUATION_STEPS` steps (the
   definition; as accurate as the optimiser's convergence), and the
   change with the nominal controller kept (``fixed``, the largest peak's change) is reported beside
   both: an upper bound of the re-optimised change.
3. **What would help.** From the sensitivities, linearly: the factor on each parameter that
   would bring gamma to the target (the paper's 0.99 at 4.3 A) and whether it lies in the
   parameter's plausible range (each with its source), and gamma with every parameter at the
   favourable end of its range together (the directional derivative along the combined change: a
   first-order estimate, to be confirmed by a design).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from twin.design import optimize as O
from twin.design import structure as S
from twin.design.compensation import DesignCompensation
from scipy.optimize import nnls

from twin.design.objective import F_MIN_HZ, S_FULL_BOUND, Batch, Problem, System, system_blocks, top_singular_vectors
from twin.design.plant import W_NAMES, Z_NAMES, FrequencyBlocks, PlantModel
from twin.design.weights import DesignSpec

#: a local maximum within this relative distance of gamma is binding
BINDING_RTOL = 5e-3
#: with ``reoptimise``, each perturbation is applied in this many steps, the optimum re-optimised warm
#: after each (measured at 4.3 A, G_zw at 0 rpm, n_q +20 %: in one step the local method left the optimum
#: for one 5 % worse, d gamma/d ln n_q 0.144; in 4 steps 0.0560, in 10 steps 0.0552, with a 1 % step 0.050)
CONTINUATION_STEPS = 4
#: a binding peak is re-found within this relative frequency window after a perturbation (a 5 % change
#: of the moduli moves a bending mode by 2.5 %)
PEAK_WINDOW = 0.08


@dataclass(frozen=True)
class Perturbation:
    """One uncertain parameter: ``apply(rig, spec, factor) -> (rig, spec)`` multiplies it by ``factor``."""
    name: str
    label: str
    step: float
    plausible: tuple[float, float]     # factors on the rig's value
    source: str
    apply: object
    #: "rig" (an uncertain property of the rig model) or "input" (a disturbance or noise level of the
    #: paper's weighted plant, Section 3.1: the same in the paper's design, so not a cause of a difference)
    kind: str = "rig"


def _rotor(rig, **kw):
    return dataclasses.replace(rig, rotor=dataclasses.replace(rig.rotor, **kw))


def _damping(j):
    def apply(rig, spec, f):
        z = list(rig.rotor.modal_damping_ratios)
        z[j] *= f
        return _rotor(rig, modal_damping_ratios=tuple(z)), spec
    return apply


def _frequency(j):
    def apply(rig, spec, f):
        a = list(rig.rotor.modal_frequency_factors) + [1.0] * max(0, j + 1 - len(rig.rotor.modal_frequency_factors))
        a[j] *= f
        return _rotor(rig, modal_frequency_factors=tuple(a)), spec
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
                   f"{_RIG} [rotor] modal_damping_ratios[{j}], "
                   + ("calibrated to the paper's PID run-up" if j < 4 else "[est]") + "; the paper fits "
                   "its modal damping to measurements (Section 2.4) and gives no values: a factor 2 either way [est]",
                   _damping(j)) for j in range(6)),
    *(Perturbation(f"freq_{j + 1}", f"frequency of mode pair {j + 1} (~{f0:g} Hz on 1e6 N/m supports)", 0.02, rng,
                   f"{_RIG} [rotor]: beam model of the paper's Fig. 3 rotor [est]; a spectral stiffness update "
                   f"(rotor.modal_frequency_factors[{j}]); {why}", _frequency(j))
      for j, f0, rng, why in ((0, 16.6, (0.9, 1.1), "specimen on its jointed hub: +-10 % [est]"),
                              (1, 57.5, (0.9, 1.1), "specimen on its jointed hub: +-10 % [est]"),
                              (2, 125, (0.95, 1.05), "paper Fig. 7B: model and measured Campbell agree to a few %"),
                              (3, 400, (0.95, 1.05), "paper Fig. 3: about 400 Hz; Fig. 7B: the model's 4th "
                               "frequency is ~10 Hz above the measured one"),
                              (4, 990, (0.95, 1.05), "paper Section 2.1: about 1 kHz; shaft bending, +-5 % [est]"),
                              (5, 1725.4, (0.95, 1.05), "shaft bending: geometry [est], +-5 %"))),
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
                 f"{_RIG} [pmsm] magnetic_gap_m 2.899 mm, calibrated (was 2.5 mm, docs/physics.md 5.3 [est])",
                 _pmsm_gap),
    Perturbation("base_springs", "stator base springs (4 k_h, k_v l^2)", 0.2, (0.5, 2.0),
                 f"{_RIG} [[stator.springs]] ground-frame [est], a 3.6 Hz rigid-body mode", _spring(0, (
                     "stiffness_n_per_m", "rotational_stiffness_n_m_per_rad"))),
    Perturbation("lid_tilt", "containment lid tilt stiffness (the 283 Hz housing mode)", 0.1, (0.8, 1.25),
                 f"{_RIG} [[stator.springs]] frame-housing, tuned to 283 Hz (paper Section 4: excited at 17,000 rpm)",
                 _spring(1, ("rotational_stiffness_n_m_per_rad",))),
    Perturbation("lid_damping", "containment lid damping (the 283 Hz housing mode's zeta ~ 0.04)", 0.2, (0.5, 2.0),
                 f"{_RIG} [[stator.springs]] frame-housing damping [est]", _spring(1, (
                     "damping_n_s_per_m", "rotational_damping_n_m_s_per_rad"))),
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
                 _unbalance, "input"),
    Perturbation("noise_q", "position noise scaling n_dq,max", 0.2, (0.4, 1.0),
                 "paper Section 3.1: 0.4 um measured, 1 um chosen to cover the target's scratches",
                 _noise("n_q_max_m"), "input"),
    Perturbation("noise_i", "current noise scaling n_I,max", 0.2, (0.8, 1.2),
                 "paper Section 3.1: 1.2 mA, the measured standard deviation; +-20 % [est]", _noise("n_i_max_a"),
                 "input"),
)


def optimum(pr: Problem, x0: np.ndarray, *, max_outer: int | None = None):
    """Warm re-optimisation of Eq. 22 from ``x0``; ``(x, gamma)`` (gamma on the grid).

    By default the trust-region SQP alone (:func:`twin.design.optimize.trust_pass`), a local method
    that follows the optimum ``x0`` is at as the rig changes: the design's own minimisation begins
    with smooth stages that leave that optimum for another one (measured at 4.3 A, G_zw at 0 rpm,
    n_q +20 %: through them d gamma/d ln n_q 0.063, where two designs gave 0.017), and a sensitivity is
    the derivative of one optimum's value. The trust method runs until it stops on its own, not at its
    iteration cap (:func:`twin.design.optimize.trust_converged`; measured at 4.3 A, G_zw at 0 rpm, from
    the shipped set: 0.3786 after one pass of 300 iterations with a KKT residual of only 1e-3, where the
    sensitivities disagreed with two designs by a factor 10; 0.3225 after the third pass, which stopped
    on its step, and they agree to 2 %). ``max_outer``: the epigraph method of
    :func:`twin.design.optimize.sqp_pass` alone, at most that many runs.
    """
    if not pr.stable(S.to_theta(x0)):
        return x0, np.inf
    if max_outer is None:
        x = O.trust_converged(pr, x0)
    else:
        x, _ = O.sqp_pass(pr, x0, max_outer=max_outer)
    return x, pr.value(S.to_theta(x))


@dataclass
class Peak:
    """One binding peak: its system, refined frequency, value and controller gradient ``d sigma / dx`` (22,)."""
    system: System
    frequency_hz: float
    sigma: float
    grad: np.ndarray


def _system_batch(pm: PlantModel, sys: System, freqs_hz: np.ndarray) -> Batch:
    """``sys`` closed on plant ``pm`` at the frequencies ``freqs_hz`` (the same kind, loop and mode)."""
    fb = system_blocks(pm, sys.kind, sys.speed_rpm, freqs_hz)
    if sys.mode == "bound":
        fb = FrequencyBlocks(fb.s, fb.P_zw / sys.bound, fb.P_zu / sys.bound, fb.P_yw, fb.P_yu)
    return Batch([System(sys.kind, sys.speed_rpm, freqs_hz, fb, sys.dt_s, sys.mode, sys.bound)])


def local_peak(pm: PlantModel, sys: System, theta, st: S.Structure, f_hz: float, *, rel: float = PEAK_WINDOW,
               points: int = 81, stages: int = 4, gradient: bool = False):
    """The largest ``sigma_max`` of ``sys`` (on plant ``pm``) within ``f_hz (1 +- rel)``: ``(sigma, f, grad)``.

    A bracketing search on log-spaced frequencies, narrowed ``stages`` times to the best point's
    neighbours (the peak to ``(2 rel / points) / (points/2)^(stages-1)`` relatively). ``grad``
    (``d sigma / dx``, 22) only with ``gradient``. A Tustin loop's window stays below its Nyquist frequency.
    """
    lo, hi = f_hz / (1.0 + rel), f_hz * (1.0 + rel)
    if sys.dt_s:
        hi = min(hi, 0.499 / sys.dt_s)
    for _ in range(stages):
        fine = np.geomspace(max(lo, F_MIN_HZ), hi, points)
        b = _system_batch(pm, sys, fine)
        sig, cache = b.values(theta, st)
        i = int(np.argmax(sig))
        lo, hi = fine[max(i - 1, 0)], fine[min(i + 1, points - 1)]
    g = b.point_gradients(theta, st, sig, cache, np.array([i]))[:, 0] if gradient else None
    return float(sig[i]), float(fine[i]), g


def binding_peaks(pr: Problem, theta, *, rtol: float = BINDING_RTOL) -> list[Peak]:
    """Every local maximum of the grid within ``rtol`` of gamma, refined in frequency, with its gradient."""
    sigs = [(b, b.values(theta, pr.st)[0]) for b in pr.batches if not b.empty]
    gamma = max(sig.max() for _, sig in sigs)
    out = []
    for b, sig in sigs:
        for k, sys in enumerate(b.systems):
            v = sig[b.owner == k]
            left, right = np.r_[-np.inf, v[:-1]], np.r_[v[1:], -np.inf]
            for j in np.nonzero((v >= left) & (v >= right) & (v >= gamma * (1 - rtol)))[0]:
                s_, f_, g_ = local_peak(pr.pm, sys, theta, pr.st, float(sys.freqs_hz[j]), gradient=True)
                if not any(p.system is sys and abs(p.frequency_hz / f_ - 1) < 1e-6 for p in out):
                    out.append(Peak(sys, f_, s_, g_))
    return sorted(out, key=lambda p: -p.sigma)


def multipliers(grads: np.ndarray) -> tuple[np.ndarray, float]:
    """KKT multipliers of the epigraph problem at a minimax point: ``(lambda, residual)``.

    ``min |grads^T lambda|`` subject to ``lambda >= 0``, ``sum lambda = 1`` (``grads`` is ``(m, n)``,
    the binding peaks' gradients on the free parameters), by non-negative least squares with the
    sum as a heavily weighted extra row (Lawson & Hanson, *Solving Least Squares Problems*, 1974,
    Ch. 23, ``scipy.optimize.nnls``). ``residual`` = ``|grads^T lambda| / max_k |grads_k|``: 0 at a
    stationary point of the max, up to 1 far from one.
    """
    m = len(grads)
    scale = max(float(np.abs(grads).max()), 1e-300)
    big = 1e3
    A = np.vstack([grads.T / scale, big * np.ones((1, m))])
    lam, _ = nnls(A, np.r_[np.zeros(grads.shape[1]), big])
    lam = lam / max(lam.sum(), 1e-300)
    res = float(np.linalg.norm(grads.T @ lam) / max(np.linalg.norm(grads, axis=1).max(), 1e-300))
    return lam, res


def derivative_range(grads: np.ndarray, dsig: np.ndarray, lam: np.ndarray) -> tuple[float, float]:
    """The one-sided derivatives of the optimal value, ``(rate down, rate up)`` of ``d gamma* / d ln p``.

    With more binding peaks than free parameters plus one the multipliers are not unique, and the
    optimal value has a kink in ``p``: its directional derivative is ``max sum_k lambda_k dsig_k``
    over the set ``Lambda`` of multipliers (Bonnans & Shapiro 2000, Thm. 4.24; for a convex problem
    exactly, otherwise on the local optimum), so ``gamma*(p f) ~ gamma* + ln f * hi`` for ``f > 1`` and
    ``gamma* + ln f * lo`` for ``f < 1`` with ``lo = min``, ``hi = max`` over ``Lambda``. A design is
    stationary only to its optimiser's tolerance, so ``Lambda`` is ``lambda >= 0``, ``sum lambda = 1``,
    ``|grads^T lambda|_inf <= 1.1 r`` with ``r`` the smallest such residual any ``lambda`` reaches (a
    looser set widens the range fast: at 4.3 A with 63 binding peaks, twice the residual of ``lam``
    made every parameter's gain vanish). Linear programmes (``scipy.optimize.linprog``, HiGHS). Unique
    multipliers give ``lo = hi``.
    """
    from scipy.optimize import linprog
    m, n = grads.shape
    G = grads.T / max(float(np.abs(grads).max()), 1e-300)
    ones = np.ones((n, 1))
    # the smallest residual: min t s.t. -t <= G lambda <= t on the simplex (variables lambda, t)
    r = linprog(np.r_[np.zeros(m), 1.0], A_ub=np.block([[G, -ones], [-G, -ones]]), b_ub=np.zeros(2 * n),
                A_eq=np.r_[np.ones(m), 0.0][None], b_eq=[1.0], bounds=(0, None), method="highs")
    eps = max(1.1 * (r.fun if r.status == 0 else float(np.abs(G @ lam).max())), 1e-9)
    a_ub, b_ub = np.vstack([G, -G]), np.full(2 * n, eps)
    out = []
    for sign in (1.0, -1.0):
        q = linprog(sign * dsig, A_ub=a_ub, b_ub=b_ub, A_eq=np.ones((1, m)), b_eq=[1.0], bounds=(0, None),
                    method="highs")
        out.append(sign * q.fun if q.status == 0 else float(lam @ dsig))
    return out[0], out[1]


def free_parameters(theta, st: S.Structure) -> np.ndarray:
    """``(22,)`` bool: active parameters not held by a bound (the KKT conditions are equalities there)."""
    x = S.to_x(theta)
    lo, hi = np.array(S.x_bounds()).T
    return st.active() & (x > lo + 1e-6) & (x < hi - 1e-6)


def peak_values(peaks: list[Peak], theta, st, rig, spec, bias_a: float, p: Perturbation, factor: float,
                plant_kw: dict | None = None):
    """Every binding peak's value (re-found in frequency) with ``p`` times ``factor`` and the controller held."""
    rig_p, spec_p = p.apply(rig, spec, factor)
    pm = PlantModel(rig_p, bias_a, spec_p, **(plant_kw or {}))
    return np.array([local_peak(pm, k.system, theta, st, k.frequency_hz)[0] for k in peaks]), (rig_p, spec_p, pm)


def peak_derivatives(peaks: list[Peak], theta, st, rig, spec, bias_a: float, p: Perturbation,
                     plant_kw: dict | None = None):
    """``(d sigma_k / d ln p, sigma_k(p (1 + step)), perturbed (rig, spec, plant))`` with the controller held.

    Central differences; one-sided where ``p / (1 + step)`` is not a valid rig (an amplifier delay below
    its acquisition window).
    """
    f = 1.0 + p.step
    up, perturbed = peak_values(peaks, theta, st, rig, spec, bias_a, p, f, plant_kw)
    try:
        down, span = peak_values(peaks, theta, st, rig, spec, bias_a, p, 1.0 / f, plant_kw)[0], 2.0 * np.log(f)
    except ValueError:
        down, span = np.array([k.sigma for k in peaks]), np.log(f)
    return (up - down) / span, up, perturbed


def binding(pr: Problem, theta, peaks: list[Peak] | None = None, lam: np.ndarray | None = None,
            top: int = 3) -> list[dict]:
    """The binding peaks as rows: system, speed, loop, frequency, value, multiplier, strongest output/input paths."""
    peaks = binding_peaks(pr, theta) if peaks is None else peaks
    out = []
    for n, pk in enumerate(peaks):
        sys = pk.system
        b = _system_batch(pr.pm, sys, np.array([pk.frequency_hz]))
        sig, (_, _, _, H) = b.values(theta, pr.st)
        u1, v1 = top_singular_vectors(H, sig)
        zn = Z_NAMES if sys.kind == "G" else [f"y_dq[{c}]" for c in range(4)]
        wn = W_NAMES if sys.kind == "G" else [f"n_dq[{c}]" for c in range(4)]
        pu, pv = np.abs(u1[0]) ** 2, np.abs(v1[0]) ** 2
        out.append({"system": ("G_zw" if sys.kind == "G" else f"W_S S ({sys.mode})"),
                    "speed_rpm": sys.speed_rpm, "loop": "Tustin" if sys.dt_s else "continuous",
                    "frequency_hz": pk.frequency_hz, "sigma": pk.sigma,
                    "multiplier": None if lam is None else float(lam[n]),
                    "outputs": [(zn[c], float(pu[c])) for c in np.argsort(pu)[::-1][:top]],
                    "inputs": [(wn[c], float(pv[c])) for c in np.argsort(pv)[::-1][:top]]})
    return out


def explain(rig, bias_a: float, theta0: np.ndarray, st: S.Structure, sets: dict, *, tick_s: float | None,
            names=None, target: float = 0.99, polish: bool = True, reoptimise: bool = False,
            max_outer: int | None = None, s_objective: str = "full", s_bound: float = S_FULL_BOUND,
            lower_bias_a: float | None = None, compensation: dict | None = None,
            position_noise_m: float | None = None, log=print) -> dict:
    """Nominal optimum, binding peaks, and the sensitivity of gamma to every perturbation (see the module).

    ``tick_s``: the firmware's Tustin loops join Eq. 22 at this tick (None: continuous loops only).
    ``polish``: first re-minimise warm from ``theta0`` (the multipliers need a stationary point);
    ``reoptimise``: also re-optimise every perturbed problem (slow: one design per parameter).
    ``lower_bias_a``, ``compensation``, ``position_noise_m``: the design model's levers below the paper's bias,
    as :func:`twin.design.procedure.design` takes them.
    """
    spec = DesignSpec() if position_noise_m is None else DesignSpec(n_q_max_m=float(position_noise_m))
    plant_kw = {"lower_bias_a": lower_bias_a, "compensation": DesignCompensation.from_record(compensation)}
    pm = PlantModel(rig, bias_a, spec, **plant_kw)
    pr = Problem(pm, sets["G"], sets["S"], st, theta=theta0, firmware_dt_s=tick_s, s_objective=s_objective, s_bound=s_bound)
    x0 = S.to_x(theta0)
    g_start = pr.value(theta0)
    if polish:
        x0, _ = optimum(pr, x0, max_outer=max_outer)
    theta = S.to_theta(x0)
    pr.refresh(theta)
    peaks = binding_peaks(pr, theta)
    g0 = max(p.sigma for p in peaks)
    free = free_parameters(theta, st)
    grads = np.array([p.grad[free] for p in peaks])
    lam, resid = multipliers(grads)
    log(f"nominal: gamma {g0:.4f} (grid at the start {g_start:.4f}) at G {sets['G']} / S {sets['S']} rpm; "
        f"{len(peaks)} binding peaks, KKT residual {resid:.2g}")
    rows = []
    for p in PERTURBATIONS:
        if names and p.name not in names:
            continue
        f = 1.0 + p.step
        dsig, up, (rig_p, spec_p, pm_p) = peak_derivatives(peaks, theta, st, rig, spec, bias_a, p, plant_kw)
        sens = float(lam @ dsig)
        rate_down, rate_up = derivative_range(grads, dsig, lam)
        pr_p = Problem(pm_p, sets["G"], sets["S"], st, theta=theta, firmware_dt_s=tick_s, s_objective=s_objective,
                       s_bound=s_bound)
        # the held controller: the binding peaks re-found, and any other grid peak that rose above them
        fixed = max(float(up.max()), pr_p.value(theta))
        row = {"name": p.name, "label": p.label, "kind": p.kind, "step": p.step, "d_gamma_d_ln_p": sens,
               "d_gamma_d_ln_p_down": rate_down, "d_gamma_d_ln_p_up": rate_up,
               "d_gamma_d_ln_p_fixed": (fixed - g0) / np.log(f), "gamma_fixed_controller": fixed,
               "peak_derivatives": dsig.tolist()}
        if reoptimise:                      # continuation: the optimum followed in steps of f^(1/steps)
            xk = x0
            for k in range(1, CONTINUATION_STEPS + 1):
                rig_k, spec_k = p.apply(rig, spec, f ** (k / CONTINUATION_STEPS))
                pr_k = Problem(PlantModel(rig_k, bias_a, spec_k, **plant_kw), sets["G"], sets["S"], st, theta=S.to_theta(xk),
                               firmware_dt_s=tick_s, s_objective=s_objective, s_bound=s_bound)
                xk, g = optimum(pr_k, xk, max_outer=max_outer)
            row["gamma_reoptimised"] = min(g, fixed)
            row["d_gamma_d_ln_p_reoptimised"] = (row["gamma_reoptimised"] - g0) / np.log(f)
        lo, hi = p.plausible
        ends = [g0 + rate_down * np.log(lo), g0 + rate_up * np.log(hi)]      # each end with its one-sided rate
        with np.errstate(over="ignore", divide="ignore"):
            # the target below gamma: down the parameter if that lowers gamma (rate_down > 0), else up
            need = (1.0 if target >= g0 else float(np.exp((target - g0) / rate_down)) if rate_down > 0 else
                    float(np.exp((target - g0) / rate_up)) if rate_up < 0 else np.inf)
        row.update({"plausible": [lo, hi], "gamma_at_plausible_ends": ends, "factor_for_target": need,
                    "target_in_plausible_range": bool(lo <= need <= hi), "source": p.source})
        rows.append(row)
        extra = f", re-optimised {row['d_gamma_d_ln_p_reoptimised']:+.4f}" if reoptimise else ""
        log(f"  {p.name:16s}: d gamma/d ln p {sens:+.4f} (down {rate_down:+.4f}, up {rate_up:+.4f}; "
            f"fixed controller {row['d_gamma_d_ln_p_fixed']:+.4f}{extra})")
    def favourable(kinds):
        """Every parameter of ``kinds`` at the end of its range that lowers gamma (none: left), together:
        the directional derivative along the combined change, ``max_Lambda lambda . sum_i ln f_i dsig_i``
        (:func:`derivative_range`; not the sum of the single changes, which only bounds it from above)."""
        comb = np.zeros(len(peaks))
        for r in rows:
            if r["kind"] in kinds and min(r["gamma_at_plausible_ends"]) < g0:
                end = int(np.argmin(r["gamma_at_plausible_ends"]))
                comb += np.log(r["plausible"][end]) * np.asarray(r["peak_derivatives"])
        return g0 + derivative_range(grads, comb, lam)[1]
    return {"bias_current_a": bias_a, "lower_bias_current_a": lower_bias_a, "compensation": compensation,
            "position_noise_m": spec.n_q_max_m, "speed_sets": sets, "gamma": g0, "gamma_start": g_start, "target": target,
            "kkt_residual": resid, "binding": binding(pr, theta, peaks, lam), "sensitivities": rows,
            "gamma_all_favourable_first_order": favourable(("rig", "input")),
            "gamma_rig_favourable_first_order": favourable(("rig",)), "parameters": {n: float(v) for n, v in zip(S.NAMES, theta)}}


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
    ax.set_yticklabels([f"{r['label']} (x{r['plausible'][0]:.3g} / x{r['plausible'][1]:.3g})" for r in rows], fontsize=7)
    ax.axvline(g0, color="k", lw=0.8)
    ax.axvline(result["target"], color="C2", lw=0.8, ls="--", label=f"target {result['target']}")
    ax.set_xlabel("gamma, first order (blue: range's low end, red: high end)")
    ax.set_title(f"I_B = {result['bias_current_a']:g} A: gamma {g0:.4f}", fontsize=10)
    ax.legend(fontsize=7)
    _save(fig, path)
