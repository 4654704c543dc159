"""The radial AMB's description and its flat parameter array (paper Sec. 2.2, Table 1; docs/physics.md 1).

:class:`AmbSpec` is one 8-pole DWS bearing as the rig file gives it (SI units);
:func:`compile_amb` lays it out as the float64 array ``p`` that every numba kernel of
:mod:`twin.magnetics.network` reads through the ``AMB_*`` index constants below.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.tomlread import Table

MU0 = 4e-7 * math.pi  # H/m; the 2019 SI value differs by 5e-10 relative

# flat AMB parameter array from compile_amb(), float64, shape (AMB_NPARAM,)
AMB_GAP_M = 0            # nominal radial air gap g0 (m)
AMB_IRON_GAP_M = 1       # iron reluctance per pole as an equivalent gap, l_fe/(2 mu_r) (m)
AMB_MIN_GAP_M = 2        # smallest air gap used, 0.05 g0 (m); guards a rotor on the pole
AMB_TURNS_PER_POLE = 3   # N/2, turns of one pole coil (bias and control alike)
AMB_INV_BSAT_PER_T = 4   # 1 / B_sat (1/T); 0 means no saturation
AMB_POLE_AREA_M2 = 5     # pole face area A (m^2)
AMB_FORCE_DERATING = 6   # eps_F, lumped fringing/leakage factor on the force (-)
AMB_RESISTANCE_OHM = 7   # control channel resistance R, both horseshoe coils in series (Ohm)
AMB_LEAKAGE_H = 8        # control channel leakage inductance, added to the network's (H)
AMB_COS_ALPHA = 9        # cos of the pole half angle (-)
AMB_POLE_COS = 10        # cos(theta_p), p = 0..7, slice [10:18]
AMB_POLE_SIN = 18        # sin(theta_p), slice [18:26]
AMB_POLE_SIGN = 26       # polarity s_p (+1 N, -1 S), slice [26:34]
AMB_POLE_WX = 34         # x control winding weight w_p (+1 on +x, -1 on -x, else 0), [34:42]
AMB_POLE_WY = 42         # y control winding weight, [42:50]
AMB_NPARAM = 50
AMB_NPOLE = 8


@dataclass(frozen=True)
class AmbSpec:
    """One radial heteropolar 8-pole AMB with differential winding scheme.

    Parameters
    ----------
    air_gap_m : float
        Nominal radial air gap g0 (m), paper Sec. 2.2: 0.4 mm.
    pole_area_m2 : float
        Pole face area A of one pole (m^2).
    turns_per_horseshoe : float
        N, turns of one horseshoe coil (both pole coils, N/2 each, in
        series). The bias coil and the control coil of a horseshoe both have
        N turns.
    pole_half_angle_rad : float
        Angle alpha between a pole axis and its horseshoe axis (rad); pi/8
        for 8 poles. Only cos(alpha) enters the closed forms; the network
        places its poles at +-pi/8 regardless (it is an 8-pole network).
    iron_path_length_m : float
        Iron path length l_fe of one horseshoe flux loop, stator and rotor
        iron together (m). Enters as the equivalent gap l_fe/(2 mu_r) per pole.
    iron_relative_permeability : float
        mu_r of the laminations in the unsaturated range (-).
    saturation_flux_density_t : float
        B_sat (T), asymptote of the pole flux density; ``math.inf`` switches
        saturation off (only programmatically, not from a rig file).
    force_derating : float
        eps_F in (0, 1], lumped fringing/leakage factor on the pole forces;
        the motional back-EMF gets the same factor so that k_ind = k_i.
    control_coil_resistance_ohm : float
        R of one control channel (both horseshoe coils of an axis in series
        plus leads) (Ohm).
    leakage_inductance_h : float
        Extra inductance of the control channel from leakage flux outside
        the network (H), added to the network's dpsi/dI_c.
    bias_coil_resistance_ohm : float
        R of the bearing's bias winding: the four horseshoe bias coils in
        series on one bias amplifier (Ohm). Default: twice the control
        channel's (same wire and turns, twice the coils) [est].
    """

    air_gap_m: float
    pole_area_m2: float
    turns_per_horseshoe: float
    pole_half_angle_rad: float
    iron_path_length_m: float
    iron_relative_permeability: float
    saturation_flux_density_t: float
    force_derating: float
    control_coil_resistance_ohm: float
    leakage_inductance_h: float = 0.0
    bias_coil_resistance_ohm: float = math.nan

    def __post_init__(self):
        if math.isnan(self.bias_coil_resistance_ohm):
            object.__setattr__(self, "bias_coil_resistance_ohm", 2.0 * self.control_coil_resistance_ohm)
        checks = (
            ("air_gap_m", self.air_gap_m > 0),
            ("pole_area_m2", self.pole_area_m2 > 0),
            ("turns_per_horseshoe", self.turns_per_horseshoe > 0),
            ("pole_half_angle_rad", 0 < self.pole_half_angle_rad < math.pi / 2),
            ("iron_path_length_m", self.iron_path_length_m >= 0),
            ("iron_relative_permeability", self.iron_relative_permeability >= 1),
            ("saturation_flux_density_t", self.saturation_flux_density_t > 0),
            ("force_derating", 0 < self.force_derating <= 1),
            ("control_coil_resistance_ohm", self.control_coil_resistance_ohm >= 0),
            ("leakage_inductance_h", self.leakage_inductance_h >= 0),
            ("bias_coil_resistance_ohm", self.bias_coil_resistance_ohm > 0),
        )
        for name, ok in checks:
            if not ok:
                raise ValueError(f"AmbSpec.{name} = {getattr(self, name)!r} is out of range")

    @classmethod
    def reference(cls) -> "AmbSpec":
        """The reference bearing of docs/physics.md 1.6 [est].

        Gives k = 1.41e-6 N m^2/A^2, textbook k_i = 152 N/A at I_B = 4.3 A
        before iron, derating and saturation.
        """
        return cls(
            air_gap_m=0.4e-3,                 # paper Sec. 2.2, nominal radial gap
            pole_area_m2=6.0e-4,              # docs/physics.md 1.6: ~25 mm x 24 mm pole face
            turns_per_horseshoe=90.0,         # docs/physics.md 1.6: 45 per pole, k = 1.41e-6 N m^2/A^2
            pole_half_angle_rad=math.pi / 8,  # 8 poles: 22.5 deg
            iron_path_length_m=0.15,          # docs/physics.md 1.2: l_fe ~ 0.15 m (+25 um effective gap)
            iron_relative_permeability=3000.0,  # docs/physics.md 1.2: SiFe laminations, unsaturated
            saturation_flux_density_t=1.5,    # docs/physics.md 1.2/1.6: SiFe, lower end of 1.5-1.8 T
            force_derating=0.9,               # docs/physics.md 1.2: common 0.8-0.95, middle; not identified
            control_coil_resistance_ohm=0.4,  # docs/physics.md 1.6/5.3: 2 x 0.17 Ohm Cu + leads
            leakage_inductance_h=0.0,         # not identified; network inductance only
        )

    @classmethod
    def from_table(cls, t: Table) -> "AmbSpec":
        """Read an ``[amb]`` rig-file table; every key is required (a rig names its bearing).

        Keys: ``air_gap_m``, ``pole_area_m2``, ``turns_per_horseshoe``,
        ``pole_half_angle_deg`` (converted to rad here), ``iron_path_length_m``,
        ``iron_relative_permeability``, ``saturation_flux_density_t``,
        ``force_derating``, ``control_coil_resistance_ohm``,
        ``leakage_inductance_h``; optional ``bias_coil_resistance_ohm``.

        Raises
        ------
        InputError
            Naming file, key and allowed range, for a bad or unknown key.
        """
        spec = cls(
            air_gap_m=t.number("air_gap_m", lo=0, hi=5e-3, lo_open=True),
            pole_area_m2=t.number("pole_area_m2", lo=0, hi=0.1, lo_open=True),
            turns_per_horseshoe=t.number("turns_per_horseshoe", lo=0, hi=1e4, lo_open=True),
            pole_half_angle_rad=math.radians(
                t.number("pole_half_angle_deg", lo=0, hi=45, lo_open=True)),
            iron_path_length_m=t.number("iron_path_length_m", lo=0, hi=10),
            iron_relative_permeability=t.number("iron_relative_permeability", lo=1, hi=1e6),
            saturation_flux_density_t=t.number("saturation_flux_density_t", lo=0, hi=5,
                                               lo_open=True),
            force_derating=t.number("force_derating", lo=0, hi=1, lo_open=True),
            control_coil_resistance_ohm=t.number("control_coil_resistance_ohm", lo=0, hi=100),
            leakage_inductance_h=t.number("leakage_inductance_h", lo=0, hi=1.0),
            bias_coil_resistance_ohm=(t.number("bias_coil_resistance_ohm", lo=0, lo_open=True, hi=100)
                                      if t.has("bias_coil_resistance_ohm") else math.nan),
        )
        t.done()
        return spec


def compile_amb(spec: AmbSpec) -> np.ndarray:
    """Flat float64 parameter array for the numba kernels.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.

    Returns
    -------
    numpy.ndarray
        Shape ``(AMB_NPARAM,)``; layout in the ``AMB_*`` index constants of
        this module (scalars at 0..9, then five per-pole tables of 8).
    """
    p = np.zeros(AMB_NPARAM)
    p[AMB_GAP_M] = spec.air_gap_m
    p[AMB_IRON_GAP_M] = spec.iron_path_length_m / (2.0 * spec.iron_relative_permeability)
    p[AMB_MIN_GAP_M] = 0.05 * spec.air_gap_m
    p[AMB_TURNS_PER_POLE] = 0.5 * spec.turns_per_horseshoe
    p[AMB_INV_BSAT_PER_T] = 1.0 / spec.saturation_flux_density_t  # inf -> 0
    p[AMB_POLE_AREA_M2] = spec.pole_area_m2
    p[AMB_FORCE_DERATING] = spec.force_derating
    p[AMB_RESISTANCE_OHM] = spec.control_coil_resistance_ohm
    p[AMB_LEAKAGE_H] = spec.leakage_inductance_h
    p[AMB_COS_ALPHA] = math.cos(spec.pole_half_angle_rad)
    # poles at -22.5, 22.5, 67.5, ..., 292.5 deg, built from c, s so that
    # mirror poles are bitwise symmetric
    c = math.cos(math.pi / 8)
    s = math.sin(math.pi / 8)
    p[AMB_POLE_COS:AMB_POLE_COS + 8] = [c, c, s, -s, -c, -c, -s, s]
    p[AMB_POLE_SIN:AMB_POLE_SIN + 8] = [-s, s, c, c, s, -s, -c, -c]
    p[AMB_POLE_SIGN:AMB_POLE_SIGN + 8] = [1, -1, -1, 1, 1, -1, -1, 1]
    p[AMB_POLE_WX:AMB_POLE_WX + 8] = [1, 1, 0, 0, -1, -1, 0, 0]
    p[AMB_POLE_WY:AMB_POLE_WY + 8] = [0, 0, 1, 1, 0, 0, -1, -1]
    return p

