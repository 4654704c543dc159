"""Loss models of the spindle (paper Section 1 and 4; docs/physics.md 8.1-8.2). SI inside: W, W/kg, T, Hz, rad/s.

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
location) and the factor the rotating-flux / lumped-flux excess (docs/physics.md
8.1: 1.3-2; calibrated). For a fixed bias and control current the waveform
in the rotor's angle is fixed, so ``p = a f + b f^2 + c f^1.5`` in the
rotational frequency: :func:`amb_rotor_coefficients`.

Flux-depth model (default, ``amb_rotor_model = "flux_depth"``)
--------------------------------------------------------------
The waveform above is the rotor *surface*. :mod:`twin.thermal.fluxdepth` decomposes it into
spatial harmonics, lets each decay into the laminated yoke on the screening shaft, integrates the
loss density over the active (pole-length) annulus and applies ``amb_rotor_loss_factor`` as the
rotating-flux factor; ``amb_rotor_model = "surface"`` keeps the surface waveform on the whole stack
mass (the time-domain meter of :mod:`twin.thermal.rotorloss` still does; :func:`meter_factor` is the
scalar that makes it agree).

Temperature, windage
--------------------
:func:`temperature_scales` (copper, lamination conductivity, magnet remanence; the losses are
evaluated at their nodes' temperatures, :func:`twin.thermal.cycle.steady_with_feedback`) and
:func:`windage_coefficients` (gas shear and conduction at the chamber pressure; half of the windage
heats the rotor, half the wall it faces).

Other losses [est, docs/physics.md 8.2]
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

Dissimilar bias (paper Section 5: "allowing dissimilar I_B for the upper and lower AMB")
----------------------------------------------------------------------------------------
:func:`loss_model` takes one bias for both radial bearings or a pair ``(I_B,u, I_B,l)`` (A). The two
bearings are separate magnetic circuits (the same ``[amb]`` reluctance network each), so every
bias-dependent part of a bearing is that bearing's own: its rotor loss (pole fluxes at its own bias,
surface or flux-depth model), its bias copper ``I_B,k^2 R_bias`` and its stator iron (the control swing
``B(I_B,k + sqrt2 I_c,rms) - B(I_B,k)`` about its own bias). The control current's rms
(``amb_control_current_rms_a``) is the same in both: the loss model does not scale it with the
bearing's force-current factor. An equal pair is the single bias, bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.thermal.params import STATOR_NODES
from twin.thermal.remag import (  # noqa: F401  (re-exported: the loss models' public names)
    C_EXCESS, _turning_points, lamination_mass_kg, rainflow_ranges, rotor_waveform)

OMEGA_30K = 30000.0 * 2.0 * math.pi / 60.0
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


T_REF_C = 20.0   # the temperature of the rig's resistances and loss coefficients


def temperature_scales(lp, temps_c):
    """Scale factors of the temperature-dependent losses at the temperatures ``temps_c`` (deg C, per
    component, :data:`COMPONENTS` order; ``None``: all at :data:`T_REF_C`), linear about 20 C:

    * copper ``R(T) = R_20 (1 + alpha_Cu (T - 20))``, alpha_Cu = 3.93e-3 /K (annealed copper, IEC 60028);
    * SiFe lamination conductivity ``sigma(T) = sigma_20 / (1 + alpha_rho (T - 20))``: the classical eddy part
      ``~ sigma``, the excess part ``~ sqrt(sigma)`` (Bertotti 1998, Eq. 12.49); alpha_rho ~ 1.3e-3 /K
      [est: Matthiessen's rule, the 3 % Si alloy's 48 uOhm cm at 20 C plus pure iron's 0.063 uOhm cm/K];
      hysteresis falls slightly with T and is held (conservative);
    * the PMSM rotor's slot-harmonic eddy losses ``~ B_r^2``, ``B_r(T) = B_r,20 (1 + alpha_Br (T - 20))``,
      alpha_Br = -0.12 %/K (sintered NdFeB, e.g. VAC VACODYM 745 data sheet: -0.08 to -0.12 %/K).

    Returns ``(sigma_scale upper, sigma_scale lower, copper scale per component, remanence^2 scale)``.
    """
    if temps_c is None:
        return 1.0, 1.0, np.ones(len(COMPONENTS)), 1.0
    t = np.asarray(temps_c, dtype=float) - T_REF_C
    i = COMPONENTS.index
    sig = [1.0 / (1.0 + lp.lamination_resistivity_temp_coeff_per_k * t[i(c)])
           for c in ("amb_rotor_upper", "amb_rotor_lower")]
    cu = 1.0 + lp.copper_resistance_temp_coeff_per_k * t
    br2 = max(0.0, 1.0 + lp.magnet_remanence_temp_coeff_per_k * t[i("pmsm_rotor")]) ** 2
    return sig[0], sig[1], cu, br2


def windage_coefficients(tp, rotor_nodes):
    """Gas shear on each rotor lump (W per (rad/s)^2): ``P = k omega^2``, and its gas-conduction
    conductance to the surface it faces (W/K), at the chamber pressure of ``[thermal]``.

    Shear, transition regime by Sherman's interpolation (Sherman, "A survey of experimental results and
    methods for the transition regime of rarefied gas dynamics", Rarefied Gas Dynamics 1963; Bird,
    *Molecular Gas Dynamics* 1994): ``1/tau = 1/tau_fm + 1/tau_c`` with the free-molecular
    ``tau_fm = a_t p u / sqrt(2 pi R_s T)`` (a surface moving tangentially at ``u`` through gas at rest,
    tangential accommodation ``a_t``) and the laminar Couette ``tau_c = mu u / g`` (gap ``g``). So
    ``tau = k_tau u``, and ``P = k_tau omega^2 (A_cyl R^2 + A_face r_f^2 / 2)`` (cylinder at R, faces as
    disks of outer radius r_f). Gas conduction alike: free molecular ``h_fm = a_e (g+1)/(g-1)
    sqrt(R_s / (8 pi T)) p`` (Kennard, *Kinetic Theory of Gases* 1938; ~1.2 W/(m^2 K Pa) for air at
    300 K with a_e = 1), ``a_e = a^2 / (2 a - a^2)`` between two surfaces of energy accommodation ``a``;
    continuum ``h_c = k_gas / g``; ``1/h = 1/h_fm + 1/h_c``. ``p = 0``: perfect vacuum, both zero.
    """
    p = tp.chamber_pressure_pa
    kw, kg = np.zeros(len(rotor_nodes)), np.zeros(len(rotor_nodes))
    if p <= 0:
        return kw, kg
    t_gas = tp.ambient_c + 273.15
    rs = 8.314462618 / tp.gas_molar_mass_kg_per_mol
    c = math.sqrt(2 * math.pi * rs * t_gas)
    g_ = tp.gas_heat_capacity_ratio
    a = tp.gas_accommodation
    a_e = a * a / (2 * a - a * a)
    h_fm = a_e * (g_ + 1) / (g_ - 1) * math.sqrt(rs / (8 * math.pi * t_gas)) * p
    for k, r in enumerate(rotor_nodes):
        gap = r.radial_gap_m
        k_tau = 1.0 / (c / (a * p) + gap / tp.gas_viscosity_pa_s)
        length = r.z_to_m - r.z_from_m
        rr = r.radiating_diameter_m / 2
        rf = (r.face_outer_diameter_m or r.radiating_diameter_m) / 2
        kw[k] = k_tau * (2 * math.pi * rr * length * rr * rr + r.face_area_m2 * rf * rf / 2)
        h = 1.0 / (1.0 / h_fm + gap / tp.gas_conductivity_w_per_m_k)
        kg[k] = h * (2 * math.pi * rr * length + r.face_area_m2)
    return kw, kg


def component_names(tp) -> tuple[str, ...]:
    """All loss components of a rig: :data:`COMPONENTS` then the windage of each rotor lump (the rotor's
    half) and, for a lump facing a stator node, the half the gas carries to that stator."""
    names = list(COMPONENTS)
    for r in tp.rotor_nodes:
        names.append(f"windage_{r.name}")
    for r in tp.rotor_nodes:
        if r.faces in STATOR_NODES:
            names.append(f"windage_{r.name}_wall")
    return tuple(names)


#: share of the windage power that heats the moving surface (the rest the molecules carry to the wall:
#: in free-molecular Couette flow a molecule takes m u^2 of work, keeps 1/2 m u^2 as kinetic energy)
WINDAGE_ROTOR_SHARE = 0.5


def bias_pair(i_b) -> tuple[float, float]:
    """``(upper, lower)`` bias (A) of ``i_b``: one number for both radial bearings, or a pair."""
    if isinstance(i_b, (tuple, list, np.ndarray)):
        if len(i_b) != 2:
            raise ValueError(f"a bias pair is (upper, lower) in A, not {len(i_b)} values")
        return float(i_b[0]), float(i_b[1])
    return float(i_b), float(i_b)


@dataclass(frozen=True)
class LossModel:
    """Everything the loss components need, compiled once per rig and bias (SI); each radial bearing at
    its own bias ``i_b_upper`` / ``i_b_lower`` (A)."""
    i_b_upper: float
    i_b_lower: float
    amb_upper_1hz: LossDensity
    amb_lower_1hz: LossDensity
    lam_mass_upper_kg: float
    lam_mass_lower_kg: float
    polar_inertia_kg_m2: float
    #: per bearing (upper, lower): the sine closed form's f, f^2, f^1.5 parts of the stator iron (W)
    amb_stator_iron_w_per_hz: tuple[tuple[float, float, float], tuple[float, float, float]]
    bias_resistance_ohm: float
    control_resistance_ohm: float
    lp: object
    depth_upper: object = None          # twin.thermal.fluxdepth.DepthLoss (amb_rotor_model = "flux_depth")
    depth_lower: object = None
    names: tuple = COMPONENTS
    windage_w_per_rad2: np.ndarray = None   # per rotor lump: P = k omega^2
    wall_of: tuple = ()                     # rotor lump index of each *_wall component
    temps_c: np.ndarray = None              # per component (COMPONENTS order), None: 20 C

    @property
    def i_b(self):
        """The bias (A): one number when both bearings carry the same, else the pair ``(upper, lower)``."""
        return self.i_b_upper if self.i_b_upper == self.i_b_lower else (self.i_b_upper, self.i_b_lower)

    def at_temperatures(self, temps_c) -> "LossModel":
        """The same model with the temperature-dependent parts at ``temps_c`` (deg C, per component)."""
        from dataclasses import replace as _r
        return _r(self, temps_c=None if temps_c is None else np.asarray(temps_c, dtype=float)[:len(COMPONENTS)])

    def amb_rotor_parts_w(self, omega_rad_s, which: int = 0):
        """``(hysteresis, eddy, excess, shaft)`` (W) of one bearing's rotor (0 upper, 1 lower)."""
        f = np.abs(np.asarray(omega_rad_s, dtype=float)) / (2.0 * math.pi)
        s_up, s_lo, _, _ = temperature_scales(self.lp, self.temps_c)
        d = (self.depth_upper, self.depth_lower)[which]
        if d is not None:
            return d.parts_w(f, sigma_scale=(s_up, s_lo)[which])
        dens = (self.amb_upper_1hz, self.amb_lower_1hz)[which]
        m = (self.lam_mass_upper_kg, self.lam_mass_lower_kg)[which] * self.lp.amb_rotor_loss_factor
        sc = (s_up, s_lo)[which]
        return (m * dens.hysteresis * f, m * dens.eddy * sc * f * f, m * dens.excess * math.sqrt(sc) * f ** 1.5,
                0.0 * f)

    def components_w(self, omega_rad_s, domega_dt_rad_s2) -> np.ndarray:
        """Loss of every component (W), shape ``(len(self.names),) + omega.shape``."""
        lp = self.lp
        w = np.abs(np.asarray(omega_rad_s, dtype=float))
        f = w / (2.0 * math.pi)
        torque = self.polar_inertia_kg_m2 * np.abs(np.asarray(domega_dt_rad_s2, dtype=float)) + 0.0 * w
        s2 = (w / OMEGA_30K) ** 2
        _, _, cu, br2 = temperature_scales(lp, self.temps_c)
        i = COMPONENTS.index
        iron_amb = [a * f + b * f * f + c * f ** 1.5 for a, b, c in self.amb_stator_iron_w_per_hz]
        cu_amb = [i_b ** 2 * self.bias_resistance_ohm + 2.0 * lp.amb_control_current_rms_a ** 2
                  * self.control_resistance_ohm + 0.0 * w for i_b in (self.i_b_upper, self.i_b_lower)]
        fe = lp.pmsm_pole_pairs * f
        pm_iron = lp.pmsm_stator_iron_mass_kg * (
            lp.steinmetz_kh_w_per_kg * fe * lp.pmsm_stator_flux_density_t ** lp.steinmetz_alpha
            + lp.eddy_kc_w_per_kg * (fe * lp.pmsm_stator_flux_density_t) ** 2
            + lp.excess_ke_w_per_kg * (fe * lp.pmsm_stator_flux_density_t) ** 1.5)
        i_ph = torque / lp.pmsm_torque_constant_n_m_per_a
        rows = [
            sum(self.amb_rotor_parts_w(w, 0)), sum(self.amb_rotor_parts_w(w, 1)),
            lp.thrust_disk_loss_standstill_w + lp.thrust_disk_loss_30k_w * s2,
            br2 * lp.pmsm_rotor_loss_30k_w * s2 + lp.pmsm_rotor_loss_per_torque2_w_per_n2m2 * torque ** 2,
            cu[i("amb_copper_upper")] * cu_amb[0], cu[i("amb_copper_lower")] * cu_amb[1], iron_amb[0], iron_amb[1],
            cu[i("axial_amb_copper")] * lp.axial_amb_copper_w + 0.0 * w,
            cu[i("pmsm_copper")] * 1.5 * lp.pmsm_phase_resistance_ohm * i_ph ** 2,
            pm_iron,
        ]
        if self.windage_w_per_rad2 is not None:
            kw = self.windage_w_per_rad2
            rows += [WINDAGE_ROTOR_SHARE * k * w * w for k in kw]
            rows += [(1.0 - WINDAGE_ROTOR_SHARE) * kw[j] * w * w for j in self.wall_of]
        return np.stack(rows)


def _stator_iron_w_per_hz(amb: np.ndarray, i_b: float, b_bias_t: float, lp) -> tuple[float, float, float]:
    """One bearing's stator iron (W at 1 Hz, parts in ``f``, ``f^2``, ``f^1.5``): the control flux swing at 1x,
    a sinusoid of amplitude ``B_c = |B(I_B + sqrt2 I_c,rms) - B(I_B)|`` about the bearing's own bias ``I_B`` (A)
    in ``amb_stator_iron_mass_kg``: ``m (k_h B_c^alpha f + k_c B_c^2 f^2 + k_e B_c^1.5 f^1.5)`` (the
    Steinmetz/Bertotti sine closed form, :func:`steinmetz_sine_w_per_kg`)."""
    b1 = abs(amb_pole_flux_t(amb, i_b, math.sqrt(2.0) * lp.amb_control_current_rms_a)[0])
    bc = abs(b1 - b_bias_t)
    m = lp.amb_stator_iron_mass_kg
    return (m * lp.steinmetz_kh_w_per_kg * bc ** lp.steinmetz_alpha, m * lp.eddy_kc_w_per_kg * bc * bc,
            m * lp.excess_ke_w_per_kg * bc ** 1.5)


def loss_model(trig, i_b, lp=None, tp=None) -> LossModel:
    """Compile the loss model of a :class:`twin.thermal.params.ThermalRig` at bias ``i_b`` (A): one number for
    both radial bearings or a pair ``(upper, lower)``, each bearing's rotor loss, bias copper and stator iron
    at its own bias (module docstring, "Dissimilar bias").

    ``lp`` / ``tp`` override the rig's ``[losses]`` / ``[thermal]`` (calibration).
    """
    from twin.magnetics.spec import compile_amb
    from twin.thermal.fluxdepth import bearing_depth_loss
    lp = trig.losses if lp is None else lp
    tp = trig.thermal if tp is None else tp
    rig = trig.rig
    amb = compile_amb(rig.amb)
    biases = bias_pair(i_b)
    locs = ("amb_upper", "amb_lower")
    dens = tuple(amb_rotor_density_per_hz(amb, b, lp) for b in biases)
    poles = tuple(amb_pole_flux_t(amb, b) for b in biases)
    depth = (None, None)
    if lp.amb_rotor_model == "flux_depth":
        depth = tuple(bearing_depth_loss(rig, lp, loc, pb) for loc, pb in zip(locs, poles))
    iron = tuple(_stator_iron_w_per_hz(amb, b, abs(pb[0]), lp) for b, pb in zip(biases, poles))
    kw, _ = windage_coefficients(tp, tp.rotor_nodes)
    wall_of = tuple(k for k, r in enumerate(tp.rotor_nodes) if r.faces in STATOR_NODES)
    return LossModel(
        i_b_upper=biases[0], i_b_lower=biases[1], amb_upper_1hz=dens[0], amb_lower_1hz=dens[1],
        lam_mass_upper_kg=lamination_mass_kg(rig, "amb_upper", lp.amb_stack_length_m),
        lam_mass_lower_kg=lamination_mass_kg(rig, "amb_lower", lp.amb_stack_length_m),
        polar_inertia_kg_m2=polar_inertia_kg_m2(rig), amb_stator_iron_w_per_hz=iron,
        bias_resistance_ohm=rig.amb.bias_coil_resistance_ohm,
        control_resistance_ohm=rig.amb.control_coil_resistance_ohm, lp=lp,
        depth_upper=depth[0], depth_lower=depth[1], names=component_names(tp),
        windage_w_per_rad2=kw, wall_of=wall_of)


def meter_factor(rig, lp, i_b: float = 2.4, rpm: float = 30000.0) -> float:
    """The factor the time-domain meter (:mod:`twin.thermal.rotorloss`: the pole-face waveform on the whole
    stack mass, one coefficient per bearing) needs in place of ``amb_rotor_loss_factor`` to give the
    flux-depth loss of the upper bearing at ``i_b`` (A) and ``rpm``: ``P_depth / (m_stack p_surface)``.
    For the reference rig at 2.4 A (factor 1.377): 0.185 at 30,000 rpm, 0.217 at 15,000 rpm; with
    ``amb_rotor_model = "surface"`` it is ``amb_rotor_loss_factor`` itself."""
    from twin.magnetics.spec import compile_amb
    from twin.thermal.fluxdepth import bearing_depth_loss
    if lp.amb_rotor_model != "flux_depth":
        return float(lp.amb_rotor_loss_factor)
    amb = compile_amb(rig.amb)
    poles = amb_pole_flux_t(amb, i_b)
    f = rpm / 60.0
    depth = bearing_depth_loss(rig, lp, "amb_upper", poles).total_w(f)
    surf = amb_rotor_loss_w(amb_rotor_density_per_hz(amb, i_b, lp), f,
                            lamination_mass_kg(rig, "amb_upper", lp.amb_stack_length_m), 1.0)
    return float(depth / surf)
