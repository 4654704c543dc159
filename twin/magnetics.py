"""Magnetic and electrical physics of the radial AMBs (the PMSM is in :mod:`twin.pmsm`).

Radial AMB (paper Sec. 2.2, Eqs. 2-3; PHYSICS.md Sec. 1)
---------------------------------------------------------
Both radial bearings are heteropolar with 8 poles (4 horseshoes) and a
differential winding scheme (DWS). The nonlinear force is the 8-pole
reluctance network of PHYSICS.md 1.3:

* pole ``p`` sits at angle ``theta_p = -22.5 deg + p * 45 deg`` (p = 0..7),
  horseshoes are the pole pairs (0, 1) = +x, (2, 3) = +y, (4, 5) = -x,
  (6, 7) = -y, so each horseshoe is centred on its axis and its two poles
  are at +-alpha = +-22.5 deg from it;
* polarity pattern N S S N N S S N (``s_p = +1, -1, -1, +1, +1, -1, -1, +1``),
  so each horseshoe closes its own bias flux and neighbouring horseshoes
  face each other with equal polarity;
* both the bias coil and the control coil of a horseshoe have ``N`` turns in
  total (N/2 on each of its two poles, the two pole coils in series). The
  pole MMF is ``Theta_p = s_p (N/2) (I_B + w_p I_c)`` with ``w_p = +1`` on the
  positive horseshoe of the axis, ``-1`` on the negative one: the two
  opposing horseshoes carry N (I_B + I_c) and N (I_B - I_c);
* the control coils of the two horseshoes of one axis are in series on one
  amplifier (the "channel" of paper Eq. 3, current I_c);
* pole gap ``g_p = g0 - dx cos(theta_p) - dy sin(theta_p)`` (dx, dy: rotor
  minus stator at the bearing), plus a constant iron share
  ``l_fe / (2 mu_r)`` per pole (PHYSICS.md 1.2, "effective gap");
* the stator yoke and the rotor are each one magnetic node; the rotor-yoke
  potential ``V`` follows from flux conservation ``sum_p Phi_p = 0``;
* saturation is a smooth, odd, monotone flux-density limit on each pole
  branch, ``B_p = B_lin / (1 + (B_lin / B_sat)^4)^(1/4)`` with
  ``B_lin = mu0 (Theta_p - V) / g_eff,p`` (a lumped saturable branch, not a
  B(H) curve of the iron): 0.4 % below linear at 0.4 B_sat, 1.5 % at
  0.5 B_sat, 0.84 B_sat at B_lin = B_sat, never above B_sat; the
  incremental slope is ``(1 + u^4)^(-5/4)``. The exponent 4 costs two square
  roots per pole (the exponent 8 knee costs three and was 30 % slower).
  With it the flux conservation is a monotone scalar equation in ``V``,
  solved by at most AMB_NEWTON_STEPS bracketed Newton steps;
* pole force ``eps_F B_p^2 A / (2 mu0)`` along the pole axis, towards the
  pole, ``eps_F`` the lumped fringing/leakage derating.

Sign convention (the paper's and PHYSICS.md's): ``F = k_i I_c - k_x dq`` with
``k_i = dF/dI_c > 0`` and ``k_x = -dF/d(dq) < 0``; a positive control
current pulls the rotor towards the positive horseshoe, a positive
displacement gives a positive (destabilising) force.

Textbook values and what the network gives
------------------------------------------
At the centre the network reduces exactly to two opposing horseshoes,
``F = k [(I_B + I_c)^2 - (I_B - I_c)^2] / g0^2`` with
``k = mu0 N^2 A cos(alpha) / 4``, so ``k_i = 4 k I_B / g0^2`` (textbook,
Schweitzer & Maslen 2009, Ch. 4; PHYSICS.md 1.2). The negative stiffness is
different: with the gaps taken along the pole axes and all eight poles
sharing the yoke and rotor potentials, the bias flux of the y-horseshoes also
stiffens x, and the ideal network gives the isotropic
``k_x = -mu0 N^2 A I_B^2 / g0^3 = -4 k I_B^2 / (g0^3 cos(alpha))``, i.e.
1/cos(22.5 deg) = 1.082 times the textbook ``-4 k I_B^2 / g0^3``; hence
``k_x / k_i = -I_B / (g0 cos(alpha))``. The textbook form treats the gap of
the x-horseshoes as closing by the full dx and ignores the y-horseshoes.
Both closed forms are provided (:func:`amb_ideal_stiffness_n_per_m`,
:func:`amb_network_stiffness_n_per_m`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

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

# most bracketed Newton steps on the yoke-rotor potential (usually 1-2 are
# taken; tests check the flux-conservation residual over a wide range)
AMB_NEWTON_STEPS = 4
# amb_force stops Newton once the next step is below this share of the MMF spread and
# takes the force sums to first order in that step instead of another pass. Their error
# is second order in it: against a root-found network, 5e-9 of the summed pole forces in
# normal operation (4.3 A, 1 A, 50 um), 3e-7 at worst (10 A, saturated);
# tests/test_magnetics.py checks both.
AMB_EXTRAPOLATE_STEP = 1e-4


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
        """The reference bearing of PHYSICS.md 1.6 [est].

        Gives k = 1.41e-6 N m^2/A^2, textbook k_i = 152 N/A at I_B = 4.3 A
        before iron, derating and saturation.
        """
        return cls(
            air_gap_m=0.4e-3,                 # paper Sec. 2.2, nominal radial gap
            pole_area_m2=6.0e-4,              # PHYSICS 1.6: ~25 mm x 24 mm pole face
            turns_per_horseshoe=90.0,         # PHYSICS 1.6: 45 per pole, k = 1.41e-6 N m^2/A^2
            pole_half_angle_rad=math.pi / 8,  # 8 poles: 22.5 deg
            iron_path_length_m=0.15,          # PHYSICS 1.2: l_fe ~ 0.15 m (+25 um effective gap)
            iron_relative_permeability=3000.0,  # PHYSICS 1.2: SiFe laminations, unsaturated
            saturation_flux_density_t=1.5,    # PHYSICS 1.2/1.6: SiFe, lower end of 1.5-1.8 T
            force_derating=0.9,               # PHYSICS 1.2: common 0.8-0.95, middle; not identified
            control_coil_resistance_ohm=0.4,  # PHYSICS 1.6/5.3: 2 x 0.17 Ohm Cu + leads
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


@njit(cache=True, inline="always")
def _pole_gap(p, dx, dy, k):
    """Effective gap of pole k (m): guarded air gap plus iron share."""
    g = p[AMB_GAP_M] - dx * p[AMB_POLE_COS + k] - dy * p[AMB_POLE_SIN + k]
    if g < p[AMB_MIN_GAP_M]:
        g = p[AMB_MIN_GAP_M]
    return g + p[AMB_IRON_GAP_M]


@njit(cache=True, inline="always")
def _pole_mmf(p, ic_x, ic_y, i_b, k):
    """MMF of pole k (A): bias plus control winding, ``s_p (N/2)(I_B + w_p I_c)``."""
    return p[AMB_POLE_SIGN + k] * p[AMB_TURNS_PER_POLE] * (
        i_b + p[AMB_POLE_WX + k] * ic_x + p[AMB_POLE_WY + k] * ic_y)


@njit(cache=True, inline="always")
def _poles(p, dx, dy, ic_x, ic_y, i_b):
    """Pole permeances per area mu0/g_eff (H/m^2) and MMFs (A), as two 8-tuples."""
    mu0 = 4e-7 * np.pi
    a = (mu0 / _pole_gap(p, dx, dy, 0), mu0 / _pole_gap(p, dx, dy, 1),
         mu0 / _pole_gap(p, dx, dy, 2), mu0 / _pole_gap(p, dx, dy, 3),
         mu0 / _pole_gap(p, dx, dy, 4), mu0 / _pole_gap(p, dx, dy, 5),
         mu0 / _pole_gap(p, dx, dy, 6), mu0 / _pole_gap(p, dx, dy, 7))
    m = (_pole_mmf(p, ic_x, ic_y, i_b, 0), _pole_mmf(p, ic_x, ic_y, i_b, 1),
         _pole_mmf(p, ic_x, ic_y, i_b, 2), _pole_mmf(p, ic_x, ic_y, i_b, 3),
         _pole_mmf(p, ic_x, ic_y, i_b, 4), _pole_mmf(p, ic_x, ic_y, i_b, 5),
         _pole_mmf(p, ic_x, ic_y, i_b, 6), _pole_mmf(p, ic_x, ic_y, i_b, 7))
    return a, m


@njit(cache=True, inline="always")
def _sat(b_lin, inv_bsat):
    """Saturated flux density ``B_lin (1 + u^4)^(-1/4)``, u = B_lin/B_sat, and dB/dB_lin."""
    u = b_lin * inv_bsat
    u2 = u * u
    r = 1.0 / np.sqrt(np.sqrt(1.0 + u2 * u2))
    r2 = r * r
    return b_lin * r, r * r2 * r2


@njit(cache=True, inline="always")
def _network(p, a, m, extrapolate):
    """Solve the network: yoke-rotor potential V (A) and the raw pole sums.

    Flux conservation ``sum_p A B_p(V) = 0`` (PHYSICS.md 1.3). Starts from
    the linear network ``V = sum(a_p Theta_p) / sum(a_p)`` (exact without
    saturation, then one pass only) and takes up to AMB_NEWTON_STEPS Newton
    steps on the monotone decreasing ``sum_p B_p(V)``, kept inside the
    bracket ``[min Theta_p, max Theta_p]``. It stops when the next step is
    below 1e-12 of the MMF spread and returns the sums of the last pass, so
    the force error is below ~1e-12 relative; the result is a deterministic
    function of the inputs.

    With ``extrapolate`` > 0 it stops as soon as the next step ``dV`` is below
    ``extrapolate`` times the MMF spread and returns ``V + dV`` with the sums
    taken to first order, ``S(V + dV) = S(V) + dV dS/dV`` (``dB_p/dV = -a_p
    dB_p/dB_lin``): one pass instead of three in normal operation, with an
    error of second order in ``dV``.

    Returns
    -------
    v : float
        Yoke-rotor potential (A) at which the sums were taken.
    sx, sy : float
        ``sum_p B_p^2 cos(theta_p)``, ``sum_p B_p^2 sin(theta_p)`` (T^2).
    bmax : float
        ``max_p |B_p|`` (T).
    """
    num = 0.0
    den = 0.0
    lo = np.inf
    hi = -np.inf
    for k in range(AMB_NPOLE):
        num += a[k] * m[k]
        den += a[k]
        lo = min(lo, m[k])
        hi = max(hi, m[k])
    v = num / den
    inv = p[AMB_INV_BSAT_PER_T]
    tol = 1e-12 * (hi - lo)
    tol_x = extrapolate * (hi - lo)
    sx = 0.0
    sy = 0.0
    bmax = 0.0
    for it in range(AMB_NEWTON_STEPS + 1):
        s = 0.0
        ds = 0.0
        sx = 0.0
        sy = 0.0
        dsx = 0.0
        dsy = 0.0
        bmax = 0.0
        for k in range(AMB_NPOLE):
            b, db = _sat(a[k] * (m[k] - v), inv)
            s += b
            ds += a[k] * db
            f = b * b
            sx += f * p[AMB_POLE_COS + k]
            sy += f * p[AMB_POLE_SIN + k]
            g = b * a[k] * db  # -(1/2) d(B_p^2)/dV
            dsx += g * p[AMB_POLE_COS + k]
            dsy += g * p[AMB_POLE_SIN + k]
            bmax = max(bmax, abs(b))
        if inv == 0.0 or it == AMB_NEWTON_STEPS:
            break
        # bracketed Newton step on sum_p B_p(V), decreasing in V
        if s > 0.0:
            lo = v
        else:
            hi = v
        step = s / ds
        if abs(step) <= tol:
            break
        if abs(step) <= tol_x:
            sx -= 2.0 * step * dsx
            sy -= 2.0 * step * dsy
            v += step
            break
        v_new = v + step
        if not (lo < v_new < hi):
            v_new = 0.5 * (lo + hi)
        v = v_new
    return v, sx, sy, bmax


@njit(cache=True, inline="always")
def amb_force(p, dx, dy, ic_x, ic_y, i_b):
    """Nonlinear force of one radial AMB on the rotor (8-pole reluctance network).

    ``F = eps_F sum_p B_p^2 A / (2 mu0) [cos theta_p, sin theta_p]`` with the
    pole flux densities of the saturable network described in the module
    docstring (PHYSICS.md 1.3; Schweitzer & Maslen 2009, Ch. 4). Never
    linearised. The kernel's version: one network pass in normal operation,
    the last Newton step taken to first order (``AMB_EXTRAPOLATE_STEP``;
    :func:`amb_force_converged` iterates to 1e-12). No allocation; about
    0.05 us per call on the 2-core development box (two square roots and a
    division per pole and pass).

    Parameters
    ----------
    p : numpy.ndarray
        Parameters from :func:`compile_amb`, shape ``(AMB_NPARAM,)``.
    dx, dy : float
        Rotor minus stator displacement at the bearing (m).
    ic_x, ic_y : float
        Control channel currents of the x and y axis (A); the DWS is meant
        for ``|I_c| <= I_B``, beyond it the far horseshoe's flux reverses.
    i_b : float
        Bias current (A), the same in all four bias coils.

    Returns
    -------
    fx, fy : float
        Force on the rotor (N); the stator gets ``-fx, -fy``.
    bmax : float
        Largest pole flux density magnitude (T), for saturation counting.
    """
    return _force(p, dx, dy, ic_x, ic_y, i_b, AMB_EXTRAPOLATE_STEP)


@njit(cache=True)
def amb_force_converged(p, dx, dy, ic_x, ic_y, i_b):
    """:func:`amb_force` with Newton run to 1e-12 of the MMF spread (no extrapolation).

    For the linearisation and the maximum forces, which take differences of forces.
    """
    return _force(p, dx, dy, ic_x, ic_y, i_b, 0.0)


@njit(cache=True, inline="always")
def _force(p, dx, dy, ic_x, ic_y, i_b, extrapolate):
    a, m = _poles(p, dx, dy, ic_x, ic_y, i_b)
    _, sx, sy, bmax = _network(p, a, m, extrapolate)
    c = p[AMB_FORCE_DERATING] * p[AMB_POLE_AREA_M2] / (2.0 * 4e-7 * np.pi)
    return c * sx, c * sy, bmax


@njit(cache=True)
def amb_pole_flux_density(p, dx, dy, ic_x, ic_y, i_b, out):
    """Signed flux density of each pole (T), from the yoke into the rotor.

    Parameters
    ----------
    p : numpy.ndarray
        Parameters from :func:`compile_amb`, shape ``(AMB_NPARAM,)``.
    dx, dy : float
        Rotor minus stator displacement (m).
    ic_x, ic_y : float
        Control channel currents (A).
    i_b : float
        Bias current (A).
    out : numpy.ndarray
        Output, shape ``(8,)``, written in place; pole order as
        ``theta_p = -22.5 deg + 45 deg p``.

    Returns
    -------
    float
        Residual of the flux conservation ``sum_p B_p`` (T), for checks.
    """
    a, m = _poles(p, dx, dy, ic_x, ic_y, i_b)
    v = _network(p, a, m, 0.0)[0]
    s = 0.0
    for k in range(AMB_NPOLE):
        b, _ = _sat(a[k] * (m[k] - v), p[AMB_INV_BSAT_PER_T])
        out[k] = b
        s += b
    return s


@njit(cache=True)
def amb_flux_linkage(p, dx, dy, ic_x, ic_y, i_b):
    """Flux linkage of the x and y control channels from the network (V s).

    ``psi_j = sum_p (N/2) s_p w_jp A B_p`` (PHYSICS.md 1.3, last line),
    without leakage inductance and without derating.

    Parameters
    ----------
    p : numpy.ndarray
        Parameters from :func:`compile_amb`, shape ``(AMB_NPARAM,)``.
    dx, dy : float
        Rotor minus stator displacement (m).
    ic_x, ic_y : float
        Control channel currents (A).
    i_b : float
        Bias current (A).

    Returns
    -------
    psi_x, psi_y : float
        Flux linkage of the x and y control channel (V s).
    """
    a, m = _poles(p, dx, dy, ic_x, ic_y, i_b)
    v = _network(p, a, m, 0.0)[0]
    px = 0.0
    py = 0.0
    for k in range(AMB_NPOLE):
        b, _ = _sat(a[k] * (m[k] - v), p[AMB_INV_BSAT_PER_T])
        w = p[AMB_POLE_SIGN + k] * b
        px += p[AMB_POLE_WX + k] * w
        py += p[AMB_POLE_WY + k] * w
    c = p[AMB_TURNS_PER_POLE] * p[AMB_POLE_AREA_M2]
    return c * px, c * py


def _params(spec_or_p) -> np.ndarray:
    if isinstance(spec_or_p, AmbSpec):
        return compile_amb(spec_or_p)
    return np.asarray(spec_or_p, dtype=np.float64)


def _steps(p: np.ndarray, i_b: float) -> tuple[float, float]:
    # central-difference steps: 1e-4 g0 keeps the O(h^2) truncation at 1e-8
    # relative and the cancellation error (F ~ 1e3 N, dF ~ 0.1 N) at 1e-12;
    # 1e-4 I_B (at least 1e-4 A) likewise for the current
    return 1e-4 * p[AMB_GAP_M], 1e-4 * max(abs(i_b), 1.0)


def amb_linearisation(spec_or_p, i_b: float) -> tuple[float, float]:
    """k_i and k_x of paper Eq. (2) from the nonlinear network at the centre.

    ``F ~ k_i I_c - k_x dq``, ``k_i = dF_x/dI_c``, ``k_x = -dF_x/d(dx)`` at
    ``dx = dy = I_c = 0`` by central differences (steps 1e-4 g0 and
    1e-4 max(I_B, 1 A)); includes iron, saturation and derating.

    Parameters
    ----------
    spec_or_p : AmbSpec or numpy.ndarray
        The bearing or its compiled parameters.
    i_b : float
        Bias current (A).

    Returns
    -------
    k_i : float
        Current gain (N/A), positive.
    k_x : float
        Stiffness coefficient (N/m), negative (destabilising).
    """
    p = _params(spec_or_p)
    hx, hi = _steps(p, i_b)
    fp = amb_force_converged(p, 0.0, 0.0, hi, 0.0, i_b)[0]
    fm = amb_force_converged(p, 0.0, 0.0, -hi, 0.0, i_b)[0]
    k_i = (fp - fm) / (2.0 * hi)
    fp = amb_force_converged(p, hx, 0.0, 0.0, 0.0, i_b)[0]
    fm = amb_force_converged(p, -hx, 0.0, 0.0, 0.0, i_b)[0]
    k_x = -(fp - fm) / (2.0 * hx)
    return k_i, k_x


def amb_force_constant_n_m2_per_a2(spec: AmbSpec) -> float:
    """Horseshoe force constant ``k = mu0 N^2 A cos(alpha) / 4`` (N m^2/A^2).

    PHYSICS.md 1.1; Schweitzer & Maslen 2009, Ch. 4 (ROSS cites p. 343).

    Parameters
    ----------
    spec : AmbSpec
        The bearing (iron, saturation and derating are not used).

    Returns
    -------
    float
        k (N m^2/A^2); one horseshoe gives ``F = k I^2 / g^2``.
    """
    return MU0 * spec.turns_per_horseshoe ** 2 * spec.pole_area_m2 * \
        math.cos(spec.pole_half_angle_rad) / 4.0


def amb_ideal_current_gain_n_per_a(spec: AmbSpec, i_b: float) -> float:
    """Textbook current gain ``k_i = 4 k I_B / g0^2`` (N/A).

    Ideal bearing (no iron, saturation or derating); PHYSICS.md 1.2,
    Schweitzer & Maslen 2009, Ch. 4. The network gives exactly this.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        k_i (N/A).
    """
    return 4.0 * amb_force_constant_n_m2_per_a2(spec) * i_b / spec.air_gap_m ** 2


def amb_ideal_stiffness_n_per_m(spec: AmbSpec, i_b: float) -> float:
    """Textbook stiffness coefficient ``k_x = -4 k I_B^2 / g0^3`` (N/m).

    Ideal opposing horseshoe pair with the gap closing by the full dx and the
    other axis ignored; PHYSICS.md 1.2, Schweitzer & Maslen 2009, Ch. 4,
    ROSS ``MagneticBearingElement``. The 8-pole network gives
    :func:`amb_network_stiffness_n_per_m`, 1/cos(alpha) times this.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        k_x (N/m), negative.
    """
    return -4.0 * amb_force_constant_n_m2_per_a2(spec) * i_b ** 2 / spec.air_gap_m ** 3


def amb_network_stiffness_n_per_m(spec: AmbSpec, i_b: float) -> float:
    """Ideal 8-pole network stiffness ``k_x = -mu0 N^2 A I_B^2 / g0^3`` (N/m).

    Derivation (module docstring): at the centre ``V`` is second order in
    the displacement, so each pole acts alone with
    ``dF_p/dx = mu0 A Theta_p^2 cos(theta_p) / g0^3``; summing
    ``Theta_p^2 cos^2(theta_p)`` over the 8 poles gives ``N^2 I_B^2`` (the
    y-horseshoes contribute the sin^2(alpha) share). Equals
    ``-4 k I_B^2 / (g0^3 cos(alpha))``; isotropic in x and y.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        k_x (N/m), negative.
    """
    return -MU0 * spec.turns_per_horseshoe ** 2 * spec.pole_area_m2 * i_b ** 2 / \
        spec.air_gap_m ** 3


def _coil_derivatives(spec: AmbSpec, i_b: float) -> tuple[float, float]:
    p = compile_amb(spec)
    hx, hi = _steps(p, i_b)
    dpsi_di = (amb_flux_linkage(p, 0.0, 0.0, hi, 0.0, i_b)[0]
               - amb_flux_linkage(p, 0.0, 0.0, -hi, 0.0, i_b)[0]) / (2.0 * hi)
    dpsi_dx = (amb_flux_linkage(p, hx, 0.0, 0.0, 0.0, i_b)[0]
               - amb_flux_linkage(p, -hx, 0.0, 0.0, 0.0, i_b)[0]) / (2.0 * hx)
    return dpsi_di, dpsi_dx


def coil_inductance_h(spec: AmbSpec, i_b: float) -> float:
    """Inductance L of one control channel at the centre, paper Eq. (3) (H).

    ``L = dpsi/dI_c + L_leak`` of the series control winding of one axis
    (both horseshoe coils) from the network. Ideal bearing:
    ``L = mu0 N^2 A / g0 = 2 L0`` with ``L0 = mu0 N^2 A / (2 g0)`` of one
    horseshoe coil (PHYSICS.md 1.4, channel form); the iron adds
    ``l_fe / (2 mu_r)`` to g0. Saturation lowers L (the incremental pole
    permeance falls with the slope of the B limit) so L drops with I_B at
    high bias. The bias winding is decoupled at the centre.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        L (H).
    """
    return _coil_derivatives(spec, i_b)[0] + spec.leakage_inductance_h


def coil_back_emf_constant_v_s_per_m(spec: AmbSpec, i_b: float) -> float:
    """Motional back-EMF constant k_ind of one control channel, paper Eq. (3) (V s/m).

    ``k_ind = eps_F dpsi/dx`` at the centre from the network. By power
    reciprocity (co-energy) k_ind = k_i in the unsaturated case, which is
    why the force derating eps_F is applied here too; under saturation the
    lumped B limit is not derived from a co-energy and k_ind, k_i differ by
    a few per cent.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        k_ind (V s/m).
    """
    return spec.force_derating * _coil_derivatives(spec, i_b)[1]


def amb_max_force_unsaturated_n(spec: AmbSpec, i_b: float) -> float:
    """DWS force limit without saturation, ``F_max = 4 k I_B^2 / g_eff^2 eps_F`` (N).

    At ``I_c = I_B`` (far horseshoe unexcited), ``g_eff = g0 + l_fe/(2 mu_r)``;
    equals ``k_i I_B`` for the ideal bearing. PHYSICS.md 1.2.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        F_max (N).
    """
    g = spec.air_gap_m + spec.iron_path_length_m / (2.0 * spec.iron_relative_permeability)
    return spec.force_derating * 4.0 * amb_force_constant_n_m2_per_a2(spec) * i_b ** 2 / g ** 2


def amb_max_force_saturated_n(spec: AmbSpec) -> float:
    """Saturation-limited force ``F_sat = eps_F B_sat^2 A cos(alpha) / mu0`` (N).

    One horseshoe at B_sat, the opposite one at zero; PHYSICS.md 1.2,
    Schweitzer & Maslen 2009, Ch. 4. The network approaches it only
    asymptotically (the B limit is smooth).

    Parameters
    ----------
    spec : AmbSpec
        The bearing.

    Returns
    -------
    float
        F_sat (N).
    """
    return spec.force_derating * spec.saturation_flux_density_t ** 2 * spec.pole_area_m2 * \
        math.cos(spec.pole_half_angle_rad) / MU0


def amb_max_force_n(spec_or_p, i_b: float) -> float:
    """Force of the nonlinear network at the centre with ``I_c = I_B`` (N).

    The DWS limit as the simulator sees it (iron, saturation, derating).

    Parameters
    ----------
    spec_or_p : AmbSpec or numpy.ndarray
        The bearing or its compiled parameters.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        Force (N).
    """
    return amb_force_converged(_params(spec_or_p), 0.0, 0.0, i_b, 0.0, i_b)[0]


def bias_flux_linkage_v_s(spec: AmbSpec, i_b: float) -> float:
    """Flux linkage of a bearing's bias winding at the centre, no control current (V s).

    The four horseshoe bias coils in series: ``psi_B = sum_p (N/2) s_p A B_p``
    (PHYSICS.md 1.3, last line) from the network with iron and saturation.
    ``psi_B / I_B`` is the bias winding's inductance (ideal bearing:
    ``2 mu0 N^2 A / g0``, twice a control channel's). At the centre the bias
    winding is decoupled from both control channels.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        psi_B (V s).
    """
    p = compile_amb(spec)
    b = np.zeros(AMB_NPOLE)
    amb_pole_flux_density(p, 0.0, 0.0, 0.0, 0.0, float(i_b), b)
    return float(p[AMB_TURNS_PER_POLE] * p[AMB_POLE_AREA_M2]
                 * np.sum(p[AMB_POLE_SIGN:AMB_POLE_SIGN + AMB_NPOLE] * b))
