"""Loss models of the spindle (paper Section 1 and 4; PHYSICS.md 8.1-8.2). SI inside: W, W/kg, T, Hz, rad/s.

Remagnetisation (Steinmetz/Bertotti, Bertotti 1998; Schweitzer & Maslen 2009, ch. on losses)
---------------------------------------------------------------------------------------------
For a flux density ``B(t)`` of period ``T_p`` the loss density (W/kg) is the sum of

* hysteresis ``p_h = k_h / T_p * sum_loops (dB_loop / 2)^alpha``, the loops found by rainflow
  counting of the periodic waveform (a minor loop counts with its own amplitude);
* classical eddy currents ``p_c = k_c / (2 pi^2) <(dB/dt)^2>``;
* excess losses ``p_e = k_e / C_e <|dB/dt|^1.5>``, ``C_e = (2 pi)^1.5 <|cos|^1.5>``;

which for a sinusoid ``B^ sin(2 pi f t)`` is the closed form
``p = k_h f B^^alpha + k_c (f B^)^2 + k_e (f B^)^1.5`` (:func:`steinmetz_sine_w_per_kg`).
Waveforms are periodic and piecewise linear (nodes ``t_k, B_k``), so the
averages are exact sums over the pieces.

Radial AMB rotor (the largest rotor loss, paper Section 1)
----------------------------------------------------------
A point of the rotor lamination surface turns past the 8 poles once per
revolution. Under pole ``p`` it sees that pole's flux density ``B_p`` from the
reluctance network of :mod:`twin.magnetics` (bias and control flux, the
rig's polarity sequence N S S N N S S N); across the slot between two pole
faces (``amb_slot_fraction`` of the pitch) the density falls linearly to zero
at the slot centre and rises to the next pole's value. N S S N gives two
major loops per revolution (remagnetisation at 2 f_rot, 1 kHz at 30,000 rpm)
and, between equal poles, four minor loops of half the swing. The bearing's
loss is ``amb_rotor_loss_factor * m_lam * p``, ``m_lam`` the lamination mass
of the stack (rig: the added mass over ``amb_stack_length_m`` at the AMB
location) and the factor the rotating-flux / lumped-flux excess (PHYSICS.md
8.1: 1.3-2; calibrated). For a fixed bias and control current the waveform
in the rotor's angle is fixed, so ``p = a f + b f^2 + c f^1.5`` in the
rotational frequency: :func:`amb_rotor_coefficients`.

Other losses [est, PHYSICS.md 8.2]
----------------------------------
* thrust disk (solid, homopolar bias, independent of the radial I_B):
  ``P = P_0 + P_30k (Omega/Omega_30k)^2`` (ripple; eddy currents from runout and
  the disk's non-uniformity grow with speed squared);
* PMSM rotor (magnet and sleeve eddy currents): ``P = P_30k (Omega/Omega_30k)^2 + c_T T^2``,
  slot harmonics with speed, current harmonics with the torque current;
* PMSM stator copper ``P = 3/2 R_ph (T / k_t)^2`` for the torque ``T = J_p dOmega/dt``
  (vacuum: no windage; ``J_p`` the rotor's polar inertia from the rig). Braking is
  the same torque magnitude in generator mode: the copper and current-harmonic
  losses use ``|T|``, the kinetic energy goes back into the drive's DC link
  (outside the spindle), so braking heats the spindle as much as accelerating;
* PMSM stator iron: the sinusoid closed form at ``f_e = p_pole_pairs f_rot`` and the
  tooth flux density;
* radial AMB stator copper ``I_B^2 R_bias + 2 I_c,rms^2 R_c`` per bearing (rig's coil
  resistances); AMB stator iron: the control flux swing at 1x (the bias flux is DC in the stator);
* the axial AMB's stator copper, a constant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

OMEGA_30K = 30000.0 * 2.0 * math.pi / 60.0
#: mean of |cos|^1.5 over a period: Gamma(5/4) / (sqrt(pi) Gamma(7/4))
_MEAN_ABS_COS_1P5 = math.gamma(1.25) / (math.sqrt(math.pi) * math.gamma(1.75))
C_EXCESS = (2.0 * math.pi) ** 1.5 * _MEAN_ABS_COS_1P5

#: loss components, in this order in every array; the node each heats is in :data:`COMPONENT_NODE`
COMPONENTS = ("amb_rotor_upper", "amb_rotor_lower", "thrust_disk", "pmsm_rotor",
              "amb_copper_upper", "amb_copper_lower", "amb_stator_iron_upper", "amb_stator_iron_lower",
              "axial_amb_copper", "pmsm_copper", "pmsm_stator_iron")
ROTOR_COMPONENTS = COMPONENTS[:4]
#: where each component is dissipated: a rotor location of the rig (z of that location) or a stator node
COMPONENT_NODE = {
    "amb_rotor_upper": ("rotor", "amb_upper"), "amb_rotor_lower": ("rotor", "amb_lower"),
    "thrust_disk": ("rotor", "thrust_disk"), "pmsm_rotor": ("rotor", "pmsm"),
    "amb_copper_upper": ("stator", "stator_amb_upper"), "amb_copper_lower": ("stator", "stator_amb_lower"),
    "amb_stator_iron_upper": ("stator", "stator_amb_upper"),
    "amb_stator_iron_lower": ("stator", "stator_amb_lower"),
    "axial_amb_copper": ("stator", "stator_amb_upper"),
    "pmsm_copper": ("stator", "stator_pmsm"), "pmsm_stator_iron": ("stator", "stator_pmsm"),
}


def steinmetz_sine_w_per_kg(f_hz: float, b_peak_t: float, lp) -> float:
    """Closed form for a sinusoidal flux: ``k_h f B^alpha + k_c (f B)^2 + k_e (f B)^1.5`` (W/kg)."""
    fb = f_hz * b_peak_t
    return (lp.steinmetz_kh_w_per_kg * f_hz * b_peak_t ** lp.steinmetz_alpha
            + lp.eddy_kc_w_per_kg * fb * fb + lp.excess_ke_w_per_kg * fb ** 1.5)


def _turning_points(b: np.ndarray) -> np.ndarray:
    """The periodic sequence's reversals, rotated to start at the largest |B|, closed (first = last)."""
    k0 = int(np.argmax(np.abs(b)))
    x = np.roll(b, -k0)
    x = np.append(x, x[0])
    keep = [x[0]]
    for v in x[1:]:
        if v == keep[-1]:
            continue
        if len(keep) >= 2 and (keep[-1] - keep[-2]) * (v - keep[-1]) > 0:
            keep[-1] = v          # still rising / falling
        else:
            keep.append(v)
    return np.asarray(keep)


def rainflow_ranges(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rainflow count (ASTM E1049-85, three-point rule) of a periodic sequence.

    Returns the ranges ``dB`` and their counts (1 per full cycle, 0.5 per residual half cycle);
    started at the largest |B| a periodic sequence leaves no residue but the closing half cycles.
    """
    ranges, counts, stack = [], [], []
    for v in _turning_points(np.asarray(b, dtype=float)):
        stack.append(v)
        while len(stack) >= 3:
            x = abs(stack[-1] - stack[-2])
            y = abs(stack[-2] - stack[-3])
            if x < y:
                break
            if len(stack) == 3:    # y contains the starting point: a half cycle
                ranges.append(y)
                counts.append(0.5)
                del stack[0]
            else:
                ranges.append(y)
                counts.append(1.0)
                del stack[-3:-1]
    for a, c in zip(stack[:-1], stack[1:]):
        ranges.append(abs(c - a))
        counts.append(0.5)
    return np.asarray(ranges), np.asarray(counts)


@dataclass(frozen=True)
class LossDensity:
    """Remagnetisation loss density of one waveform (W/kg)."""
    hysteresis: float
    eddy: float
    excess: float

    @property
    def total(self) -> float:
        return self.hysteresis + self.eddy + self.excess


def waveform_loss_density(t_s: np.ndarray, b_t: np.ndarray, period_s: float, lp) -> LossDensity:
    """Bertotti loss density (W/kg) of the periodic piecewise-linear waveform through ``(t_s, b_t)``.

    ``t_s`` rises within ``[0, period_s)``; the last node joins the first one period later.
    """
    t = np.append(np.asarray(t_s, dtype=float), t_s[0] + period_s)
    b = np.append(np.asarray(b_t, dtype=float), b_t[0])
    dt = np.diff(t)
    db = np.diff(b)
    if np.any(dt <= 0):
        raise ValueError("waveform times must rise within one period")
    slope = db / dt
    r, n = rainflow_ranges(np.asarray(b_t, dtype=float))
    p_h = lp.steinmetz_kh_w_per_kg / period_s * float(np.sum(n * (0.5 * r) ** lp.steinmetz_alpha))
    p_c = lp.eddy_kc_w_per_kg / (2.0 * math.pi ** 2) * float(np.sum(slope * slope * dt)) / period_s
    p_e = lp.excess_ke_w_per_kg / C_EXCESS * float(np.sum(np.abs(slope) ** 1.5 * dt)) / period_s
    return LossDensity(p_h, p_c, p_e)


def amb_pole_flux_t(amb_params: np.ndarray, i_b: float, ic_x: float = 0.0, ic_y: float = 0.0,
                    dx: float = 0.0, dy: float = 0.0) -> np.ndarray:
    """The 8 signed pole flux densities (T) of the reluctance network (:func:`twin.magnetics.amb_pole_flux_density`)."""
    from twin.magnetics.network import amb_pole_flux_density
    out = np.zeros(8)
    amb_pole_flux_density(amb_params, dx, dy, ic_x, ic_y, i_b, out)
    return out


def rotor_waveform(pole_b_t: np.ndarray, slot_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Flux density a rotor surface point sees over one revolution, as nodes (angle in rad, B in T).

    Poles at ``theta_p = -22.5 deg + 45 deg p`` (:func:`twin.magnetics.compile_amb`), each face
    ``(1 - slot_fraction) 45 deg`` wide with its own ``B_p``; zero at each slot centre.
    The rotor point at angle ``phi`` (rotor frame) is under the stator angle ``phi`` at time 0;
    turning forward it meets the poles in increasing order.
    """
    pitch = math.pi / 4
    half = 0.5 * (1.0 - slot_fraction) * pitch
    ang, val = [], []
    for p in range(8):
        c = -math.pi / 8 + p * pitch
        ang += [c - half, c + half, c + 0.5 * pitch]
        val += [pole_b_t[p], pole_b_t[p], 0.0]
    ang = np.asarray(ang) - (ang[0])
    return ang, np.asarray(val)


def amb_rotor_density_per_hz(amb_params: np.ndarray, i_b: float, lp, ic_x: float = 0.0,
                             ic_y: float = 0.0) -> LossDensity:
    """Rotor-lamination loss density (W/kg) at ``f_rot = 1 Hz``: hysteresis, eddy, excess.

    At ``f_rot`` the parts scale as ``f``, ``f^2`` and ``f^1.5`` (the waveform in the rotor's
    angle does not depend on the speed).
    """
    ang, b = rotor_waveform(amb_pole_flux_t(amb_params, i_b, ic_x, ic_y), lp.amb_slot_fraction)
    return waveform_loss_density(ang / (2.0 * math.pi), b, 1.0, lp)


def amb_rotor_loss_w(density_1hz: LossDensity, f_rot_hz, lam_mass_kg: float, factor: float):
    """One bearing's rotor loss (W) at ``f_rot_hz`` (scalar or array) from the 1 Hz density."""
    f = np.asarray(f_rot_hz, dtype=float)
    return factor * lam_mass_kg * (density_1hz.hysteresis * f + density_1hz.eddy * f * f
                                   + density_1hz.excess * f ** 1.5)


def lamination_mass_kg(rig, location: str, stack_length_m: float) -> float:
    """Added (lamination) mass on the rotor elements within +-stack/2 of ``location`` (kg)."""
    z = np.asarray(rig.rotor.node_z_m)
    zc = z[rig.rotor.locations[location]]
    m = 0.0
    for e, el in enumerate(rig.rotor.elements):
        a, b = max(z[e], zc - stack_length_m / 2), min(z[e + 1], zc + stack_length_m / 2)
        if b > a:
            m += el.added_mass_per_length_kg_m * (b - a)
    return m


def polar_inertia_kg_m2(rig) -> float:
    """Polar moment of inertia of the whole rotor (kg m^2): elements, their added masses, disks."""
    z = np.asarray(rig.rotor.node_z_m)
    j = 0.0
    for e, el in enumerate(rig.rotor.elements):
        L = z[e + 1] - z[e]
        ro, ri = el.outer_diameter_m / 2, el.inner_diameter_m / 2
        j += el.density_kg_m3 * math.pi / 2 * (ro ** 4 - ri ** 4) * L
        j += el.added_polar_inertia_per_length_kg_m * L
    return j + sum(d.polar_inertia_kg_m2 for d in rig.rotor.disks)


@dataclass(frozen=True)
class LossModel:
    """Everything the loss components need, compiled once per rig and bias (SI)."""
    i_b: float
    amb_upper_1hz: LossDensity
    amb_lower_1hz: LossDensity
    lam_mass_upper_kg: float
    lam_mass_lower_kg: float
    polar_inertia_kg_m2: float
    amb_stator_iron_w_per_hz: tuple[float, float, float]   # the sine closed form's f, f^2, f^1.5 parts
    bias_resistance_ohm: float
    control_resistance_ohm: float
    lp: object

    def components_w(self, omega_rad_s, domega_dt_rad_s2) -> np.ndarray:
        """Loss of every component (W), shape ``(len(COMPONENTS),) + omega.shape``."""
        lp = self.lp
        w = np.abs(np.asarray(omega_rad_s, dtype=float))
        f = w / (2.0 * math.pi)
        torque = self.polar_inertia_kg_m2 * np.abs(np.asarray(domega_dt_rad_s2, dtype=float)) + 0.0 * w
        s2 = (w / OMEGA_30K) ** 2
        a, b, c = self.amb_stator_iron_w_per_hz
        iron_amb = a * f + b * f * f + c * f ** 1.5
        cu_amb = self.i_b ** 2 * self.bias_resistance_ohm + 2.0 * lp.amb_control_current_rms_a ** 2 \
            * self.control_resistance_ohm + 0.0 * w
        fe = lp.pmsm_pole_pairs * f
        pm_iron = lp.pmsm_stator_iron_mass_kg * (
            lp.steinmetz_kh_w_per_kg * fe * lp.pmsm_stator_flux_density_t ** lp.steinmetz_alpha
            + lp.eddy_kc_w_per_kg * (fe * lp.pmsm_stator_flux_density_t) ** 2
            + lp.excess_ke_w_per_kg * (fe * lp.pmsm_stator_flux_density_t) ** 1.5)
        i_ph = torque / lp.pmsm_torque_constant_n_m_per_a
        return np.stack([
            amb_rotor_loss_w(self.amb_upper_1hz, f, self.lam_mass_upper_kg, lp.amb_rotor_loss_factor),
            amb_rotor_loss_w(self.amb_lower_1hz, f, self.lam_mass_lower_kg, lp.amb_rotor_loss_factor),
            lp.thrust_disk_loss_standstill_w + lp.thrust_disk_loss_30k_w * s2,
            lp.pmsm_rotor_loss_30k_w * s2 + lp.pmsm_rotor_loss_per_torque2_w_per_n2m2 * torque ** 2,
            cu_amb, cu_amb, iron_amb, iron_amb,
            lp.axial_amb_copper_w + 0.0 * w,
            1.5 * lp.pmsm_phase_resistance_ohm * i_ph ** 2,
            pm_iron,
        ])


def loss_model(trig, i_b: float, lp=None) -> LossModel:
    """Compile the loss model of a :class:`twin.thermal.params.ThermalRig` at bias ``i_b`` (A).

    ``lp`` overrides the rig's ``[losses]`` (calibration).
    """
    from twin.magnetics.spec import compile_amb
    lp = trig.losses if lp is None else lp
    rig = trig.rig
    amb = compile_amb(rig.amb)
    dens = amb_rotor_density_per_hz(amb, i_b, lp)
    # stator iron: the control flux swing at 1x, sinusoid of amplitude B(I_B + sqrt2 I_rms) - B(I_B)
    b0 = abs(amb_pole_flux_t(amb, i_b)[0])
    b1 = abs(amb_pole_flux_t(amb, i_b, math.sqrt(2.0) * lp.amb_control_current_rms_a)[0])
    bc = abs(b1 - b0)
    m = lp.amb_stator_iron_mass_kg
    iron = (m * lp.steinmetz_kh_w_per_kg * bc ** lp.steinmetz_alpha, m * lp.eddy_kc_w_per_kg * bc * bc,
            m * lp.excess_ke_w_per_kg * bc ** 1.5)
    return LossModel(
        i_b=i_b, amb_upper_1hz=dens, amb_lower_1hz=dens,
        lam_mass_upper_kg=lamination_mass_kg(rig, "amb_upper", lp.amb_stack_length_m),
        lam_mass_lower_kg=lamination_mass_kg(rig, "amb_lower", lp.amb_stack_length_m),
        polar_inertia_kg_m2=polar_inertia_kg_m2(rig), amb_stator_iron_w_per_hz=iron,
        bias_resistance_ohm=rig.amb.bias_coil_resistance_ohm,
        control_resistance_ohm=rig.amb.control_coil_resistance_ohm, lp=lp)
