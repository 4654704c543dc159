"""Flux-depth model of the radial AMB rotor losses (SI: T, m, Hz, W, W/kg).

Method (Meeker, Filatov, Maslen, "Effect of magnetic hysteresis on rotational losses in
heteropolar magnetic bearings", IEEE Trans. Magn. 40 (2004) 3302; Schweitzer & Maslen,
*Magnetic Bearings* (2009), chapter on losses): the stator's pole pattern is fixed in the
stator frame; the rotor turns through it, so a rotor point sees the spatial harmonics of the
air-gap flux density as time harmonics, mechanical order ``n`` at ``n f_rot``.

1. **Surface harmonics.** The radial flux density at the rotor surface ``B_r(R, theta)``
   is the pole pattern of :func:`twin.thermal.losses.rotor_waveform` (``B_p`` of the
   reluctance network under pole ``p``, N S S N N S S N, linear to zero at each slot centre).
   Its Fourier series ``B_r = Re sum_n A_n e^{i n theta}`` (n >= 1; the pattern carries no
   mean flux) has the pole-pair orders 2, 6, 10, ... and the slot-edge orders above them.
2. **Depth.** In the laminated rotor yoke (high, uniform permeability, thin sheets in the
   plane of the field) the field is the gradient of a harmonic potential, ``psi ~ (a r^n + b
   r^-n) e^{i n theta}``. The solid steel shaft under the stack (bore radius ``r_i``) screens
   the field (skin depth ``delta = sqrt(2 / (omega mu sigma))`` of 0.3-0.7 mm at 0.5-1 kHz,
   much less than ``r_i``): the radial flux density vanishes at ``r_i``. With
   ``rho = r / R``, ``beta = (r_i / R)^(2n)``::

       B_r     = Re A_n g_r(rho) e^{i n theta},     g_r = (rho^(n-1) - beta rho^(-n-1)) / (1 - beta)
       B_theta = Re i A_n g_t(rho) e^{i n theta},   g_t = (rho^(n-1) + beta rho^(-n-1)) / (1 - beta)

   (``div B = 0``, ``curl H = 0``). Without the shaft (``beta = 0``) both reduce to the
   ``(r/R)^(n-1)`` decay of a full cylinder: a high harmonic stays in a skin of ``~R/n``, the
   pole-pair wave (n = 2) fills the yoke.
3. **Loss density at a depth** (W/kg, Bertotti, :func:`twin.thermal.losses.waveform_loss_density`
   for hysteresis and excess): each harmonic turns the field vector at constant magnitude, a
   rotating flux. The alternating-flux (Epstein) coefficients are applied to each of the two
   components' waveforms and the mean of the two is the alternating equivalent; the rotating-
   flux excess over it is ``amb_rotor_loss_factor`` (docs/physics.md 8.1: 1.3-2; for the classical eddy
   part it is exactly 2). Classical eddy currents per harmonic with the lamination's own skin effect
   (Stoll, *The analysis of eddy currents*, 1974; Bertotti 1998, Eq. 12.13)::

       p_c,n = k_c (n f B_n)^2 F(xi_n),   F(xi) = (3 / xi) (sinh xi - sin xi) / (cosh xi - cos xi),
       xi_n = d / delta_n,   delta_n = sqrt(2 / (2 pi n f mu_0 mu_r sigma_lam))

   (``F -> 1`` for thin sheets, ``3 / xi`` for thick ones).
4. **Active volume.** Only the stack under the poles carries the field: the axial pole length
   ``amb_pole_length_m`` (the stack overhang beyond it carries only fringing flux), the annulus
   ``r_i < r < R``. Loss ``P = factor rho_lam L_pole int_{r_i}^{R} p(r) 2 pi r dr`` by Gauss-Legendre
   on graded sub-intervals towards the surface.
5. **Shaft.** The tangential field at the shaft surface ``H = B_theta(r_i) / (mu_0 mu_lam)`` drives
   eddy currents in the solid shaft: a travelling wave on a conductor of surface impedance
   ``(1 + i) / (sigma delta)``, ``P/A = H^2 / (2 sigma delta)`` (peak ``H``; linear iron,
   Stoll 1974). It is milliwatts here (the laminations carry the flux at ``mu_r ~ 3000``) and is
   reported, not dropped.

The eddy part is not ``~ f^2`` any more (``F`` falls with frequency); the hysteresis part is
``~ f`` and the excess ``~ f^1.5`` exactly. :class:`DepthLoss` keeps the per-harmonic eddy weights
so the loss is exact at every speed.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

MU0 = 4e-7 * math.pi
#: samples of one revolution for the depth waveforms (the slot-edge spectrum falls as 1/n^2)
N_SAMPLES = 2048
#: graded depth intervals (fractions of R from the surface) and their Gauss-Legendre orders
_DEPTH_SPLIT = ((0.0, 0.01, 8), (0.01, 0.04, 8), (0.04, 0.15, 10), (0.15, 1.0, 14))


def lamination_skin_factor(xi):
    """``F(xi) = (3/xi)(sinh xi - sin xi)/(cosh xi - cos xi)``: the classical eddy loss of a sheet of
    thickness ``d`` with its own skin effect over the thin-sheet value (``xi = d / delta``); 1 at 0."""
    xi = np.asarray(xi, dtype=float)
    out = np.ones_like(xi)
    big = xi > 30.0
    mid = (xi > 1e-3) & ~big
    x = xi[mid]
    out[mid] = 3.0 / x * (np.sinh(x) - np.sin(x)) / (np.cosh(x) - np.cos(x))
    out[big] = 3.0 / xi[big]
    return out


def skin_depth_m(f_hz, mu_r: float, sigma_s_per_m: float):
    """``delta = sqrt(2 / (2 pi f mu_0 mu_r sigma))`` (m)."""
    f = np.maximum(np.asarray(f_hz, dtype=float), 1e-30)
    return np.sqrt(2.0 / (2 * math.pi * f * MU0 * mu_r * sigma_s_per_m))


def surface_harmonics(pole_b_t: np.ndarray, slot_fraction: float, nsamp: int = N_SAMPLES) -> np.ndarray:
    """Complex amplitudes ``A_n`` (T), n = 0 .. nsamp/2, of the rotor surface waveform
    ``B_r(theta) = Re sum_n A_n e^{i n theta}`` (``A_0`` the mean, real)."""
    from twin.thermal.remag import rotor_waveform
    ang, b = rotor_waveform(np.asarray(pole_b_t, dtype=float), slot_fraction)
    th = np.arange(nsamp) * 2 * math.pi / nsamp
    x = np.interp(th, np.append(ang, 2 * math.pi), np.append(b, b[0]))
    c = np.fft.rfft(x) / nsamp
    c[1:] *= 2.0
    return c


def depth_profiles(n: np.ndarray, rho, rho_i: float, screened: bool = True):
    """``(g_r, g_t)`` of each harmonic order ``n`` (1-d) at the depths ``rho = r/R`` (1-d): shape (rho, n)."""
    n = np.asarray(n, dtype=float)[None, :]
    rho = np.asarray(rho, dtype=float)[:, None]
    if not screened:
        g = rho ** (n - 1)
        return g, g
    beta = rho_i ** (2 * n)
    a = rho ** (n - 1)
    b = np.exp(2 * n * math.log(rho_i) - (n + 1) * np.log(rho))     # beta rho^(-n-1), no overflow
    return (a - b) / (1 - beta), (a + b) / (1 - beta)


def depth_nodes(rho_i: float) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes ``rho`` in ``[rho_i, 1]`` graded towards the surface, and weights for
    ``int f(rho) rho d rho``."""
    xs, ws = [], []
    for s0, s1, k in _DEPTH_SPLIT:
        a, b = max(1.0 - s1, rho_i), 1.0 - s0
        if b <= a:
            continue
        x, w = np.polynomial.legendre.leggauss(k)
        r = 0.5 * (a + b) + 0.5 * (b - a) * x
        xs.append(r)
        ws.append(0.5 * (b - a) * w * r)
        if a <= rho_i:
            break
    return np.concatenate(xs), np.concatenate(ws)


@dataclass(frozen=True)
class DepthLoss:
    """One bearing's flux-depth rotor loss, compiled at one bias (coefficients at ``f_rot = 1 Hz``).

    ``P(f) = factor (hyst f + exc f^1.5 + f^2 sum_n eddy_n F(xi_n(f))) + shaft(f)`` (W).
    """
    hysteresis_w: float            # W at 1 Hz (x f)
    excess_w: float                # W at 1 Hz (x f^1.5)
    eddy_order: np.ndarray         # harmonic orders n
    eddy_w: np.ndarray             # thin-sheet eddy W at 1 Hz of each order (x f^2 F)
    xi_1hz: np.ndarray             # d / delta of each order at f_rot = 1 Hz (xi ~ sqrt f)
    shaft_w_per_hz_half: np.ndarray  # shaft loss per order at 1 Hz (x f^0.5)
    active_mass_kg: float
    factor: float
    eddy_log_u: np.ndarray = None  # ln of sigma_scale x f_rot (Hz) on a grid: the eddy sum tabulated,
    eddy_table: np.ndarray = None  # sum_n eddy_n F(xi_n sqrt(u)) (linear in ln u between; error < 1e-4)

    def parts_w(self, f_rot_hz, sigma_scale: float = 1.0):
        """``(hysteresis, eddy, excess, shaft)`` (W) at ``f_rot_hz`` (scalar or array), the factor applied
        to the lamination parts (the shaft's is the linear solid-iron loss, no factor).

        ``sigma_scale`` multiplies the lamination conductivity (temperature): the thin-sheet eddy part
        ``~ sigma``, ``xi ~ sqrt(sigma)``, the excess part ``~ sqrt(sigma)``.
        """
        f = np.abs(np.asarray(f_rot_hz, dtype=float))
        if self.eddy_table is not None:
            lu = np.log(np.maximum(sigma_scale * f.reshape(-1), 1e-300))
            eddy = f.reshape(-1) ** 2 * np.interp(lu, self.eddy_log_u, self.eddy_table)
        else:
            xi = self.xi_1hz[None, :] * np.sqrt(sigma_scale * f.reshape(-1, 1))
            eddy = (f.reshape(-1, 1) ** 2 * self.eddy_w[None, :] * lamination_skin_factor(xi)).sum(axis=1)
        shaft = (np.sqrt(f.reshape(-1, 1)) * self.shaft_w_per_hz_half[None, :]).sum(axis=1)
        shp = f.shape
        return (self.factor * self.hysteresis_w * f, self.factor * sigma_scale * eddy.reshape(shp),
                self.factor * math.sqrt(sigma_scale) * self.excess_w * f ** 1.5, shaft.reshape(shp))

    def total_w(self, f_rot_hz, sigma_scale: float = 1.0):
        h, e, x, s = self.parts_w(f_rot_hz, sigma_scale)
        return h + e + x + s


def _fast_turning(x: np.ndarray) -> np.ndarray:
    """The reversals of a sampled periodic waveform (a pre-filter for the rainflow count)."""
    d = np.diff(np.append(x, x[0]))
    s = np.sign(d)
    nz = np.nonzero(s)[0]
    if nz.size == 0:
        return x[:1]
    s = s[nz]
    rev = nz[np.nonzero(s != np.roll(s, 1))[0]]
    return x[rev] if rev.size else x[:1]


def density_at_depths(amps: np.ndarray, rho: np.ndarray, rho_i: float, lp, *, screened: bool = True):
    """Per depth: alternating-equivalent hysteresis and excess densities (W/kg at 1 Hz), the mean of
    the radial and circumferential components' Bertotti values; shape ``(len(rho),)`` each."""
    from twin.thermal.remag import C_EXCESS, rainflow_ranges
    nmax = amps.size - 1
    n = np.arange(1, nmax + 1)
    gr, gt = depth_profiles(n, rho, rho_i, screened)
    nsamp = 2 * nmax
    dt = 1.0 / nsamp
    hyst = np.zeros(rho.size)
    exc = np.zeros(rho.size)
    for k in range(rho.size):
        for comp in (amps[1:] * gr[k], 1j * amps[1:] * gt[k]):
            spec = np.concatenate(([0.0], comp / 2.0)) * nsamp
            x = np.fft.irfft(spec, nsamp)
            r, c = rainflow_ranges(_fast_turning(x))
            hyst[k] += 0.5 * lp.steinmetz_kh_w_per_kg * float(np.sum(c * (0.5 * r) ** lp.steinmetz_alpha))
            db = np.diff(np.append(x, x[0]))
            exc[k] += 0.5 * lp.excess_ke_w_per_kg / C_EXCESS * float(np.sum(np.abs(db) ** 1.5)) / dt ** 0.5
    return hyst, exc


def depth_loss(pole_b_t: np.ndarray, lp, *, outer_radius_m: float, inner_radius_m: float, length_m: float,
               density_kg_m3: float, mu_r_lam: float, screened: bool = True, nsamp: int = N_SAMPLES) -> DepthLoss:
    """Compile the flux-depth loss of one bearing from its 8 pole flux densities (T); see the module docstring.

    ``lp`` supplies ``steinmetz_kh_w_per_kg, steinmetz_alpha, eddy_kc_w_per_kg, excess_ke_w_per_kg,
    amb_slot_fraction, amb_rotor_loss_factor, lamination_thickness_m, lamination_conductivity_s_per_m,
    shaft_conductivity_s_per_m, shaft_relative_permeability``.
    """
    amps = surface_harmonics(pole_b_t, lp.amb_slot_fraction, nsamp)
    return harmonics_loss(amps, lp, outer_radius_m=outer_radius_m, inner_radius_m=inner_radius_m,
                          length_m=length_m, density_kg_m3=density_kg_m3, mu_r_lam=mu_r_lam, screened=screened)


def harmonics_loss(amps: np.ndarray, lp, *, outer_radius_m: float, inner_radius_m: float, length_m: float,
                   density_kg_m3: float, mu_r_lam: float, screened: bool = True) -> DepthLoss:
    """:func:`depth_loss` from the surface harmonics ``A_n`` (T, n = 0 .. N/2, :func:`surface_harmonics`)."""
    rho_i = inner_radius_m / outer_radius_m
    rho, w = depth_nodes(rho_i)
    to_w = density_kg_m3 * length_m * 2 * math.pi * outer_radius_m ** 2   # int p rho d rho -> W
    hyst, exc = density_at_depths(amps, rho, rho_i, lp, screened=screened)
    n = np.arange(1, amps.size)
    a2 = np.abs(amps[1:]) ** 2
    # eddy: per harmonic, mean of the two components, int (g_r^2 + g_t^2)/2 rho d rho in closed form
    if screened:
        beta = rho_i ** (2 * n)
        ig = (1 + beta) / (2 * n * (1 - beta))
    else:
        ig = (1 - rho_i ** (2 * n)) / (2 * n)
    eddy_w = lp.eddy_kc_w_per_kg * n ** 2 * a2 * ig * to_w
    xi_1hz = lp.lamination_thickness_m / skin_depth_m(n * 1.0, mu_r_lam, lp.lamination_conductivity_s_per_m)
    # shaft: H_t = |A_n| g_t(rho_i) / (mu0 mu_lam); P = H^2 / (2 sigma delta) 2 pi r_i L; delta ~ f^-1/2
    if screened:
        gt_i = depth_profiles(n, np.array([rho_i]), rho_i, True)[1][0]
        h = np.abs(amps[1:]) * gt_i / (MU0 * mu_r_lam)
        delta_1hz = skin_depth_m(n * 1.0, lp.shaft_relative_permeability, lp.shaft_conductivity_s_per_m)
        shaft = h ** 2 / (2 * lp.shaft_conductivity_s_per_m * delta_1hz) * 2 * math.pi * inner_radius_m * length_m
    else:
        shaft = np.zeros(n.size)
    # the orders that carry the eddy loss (all but 1e-6 of it)
    order = np.argsort(-eddy_w)
    cum = np.cumsum(eddy_w[order])
    keep = np.zeros(n.size, dtype=bool)
    if cum[-1] > 0:
        keep[order[:int(np.searchsorted(cum, (1 - 1e-6) * cum[-1])) + 1]] = True
    mass = density_kg_m3 * length_m * math.pi * (outer_radius_m ** 2 - inner_radius_m ** 2)
    log_u = np.linspace(math.log(1e-3), math.log(1e5), 600)
    table = (eddy_w[keep][None, :] * lamination_skin_factor(xi_1hz[keep][None, :]
                                                           * np.sqrt(np.exp(log_u))[:, None])).sum(axis=1)
    return DepthLoss(hysteresis_w=float(hyst @ w) * to_w, excess_w=float(exc @ w) * to_w,
                     eddy_order=n[keep], eddy_w=eddy_w[keep], xi_1hz=xi_1hz[keep],
                     shaft_w_per_hz_half=shaft[keep], active_mass_kg=mass, factor=lp.amb_rotor_loss_factor,
                     eddy_log_u=log_u, eddy_table=table)


@functools.lru_cache(maxsize=256)
def _cached(pole_key: tuple, lp_key: tuple, geo: tuple) -> DepthLoss:
    from types import SimpleNamespace
    names = ("steinmetz_kh_w_per_kg", "steinmetz_alpha", "eddy_kc_w_per_kg", "excess_ke_w_per_kg",
             "amb_slot_fraction", "amb_rotor_loss_factor", "lamination_thickness_m",
             "lamination_conductivity_s_per_m", "shaft_conductivity_s_per_m", "shaft_relative_permeability")
    lp = SimpleNamespace(**dict(zip(names, lp_key)))
    ro, ri, L, rho, mu = geo
    return depth_loss(np.asarray(pole_key), lp, outer_radius_m=ro, inner_radius_m=ri, length_m=L,
                      density_kg_m3=rho, mu_r_lam=mu)


def bearing_depth_loss(rig, lp, location: str, pole_b_t: np.ndarray) -> DepthLoss:
    """The flux-depth loss of the rig's bearing at ``location`` ("amb_upper"/"amb_lower"), cached.

    Geometry from ``[losses]`` (``amb_rotor_outer_diameter_m``, ``amb_rotor_inner_diameter_m``,
    ``amb_pole_length_m``); the lamination density from the rig's added mass over the stack
    (:func:`twin.thermal.remag.lamination_mass_kg`); ``mu_r`` from ``[amb]``. At 20 C; the temperature
    enters through :meth:`DepthLoss.parts_w`.
    """
    from twin.thermal.remag import lamination_mass_kg
    ro, ri = lp.amb_rotor_outer_diameter_m / 2, lp.amb_rotor_inner_diameter_m / 2
    m_stack = lamination_mass_kg(rig, location, lp.amb_stack_length_m)
    rho = m_stack / (math.pi * (ro * ro - ri * ri) * lp.amb_stack_length_m)
    sigma = lp.lamination_conductivity_s_per_m
    key = (lp.steinmetz_kh_w_per_kg, lp.steinmetz_alpha, lp.eddy_kc_w_per_kg,
           lp.excess_ke_w_per_kg, lp.amb_slot_fraction, lp.amb_rotor_loss_factor, lp.lamination_thickness_m,
           sigma, lp.shaft_conductivity_s_per_m, lp.shaft_relative_permeability)
    geo = (ro, ri, lp.amb_pole_length_m, rho, float(rig.amb.iron_relative_permeability))
    return _cached(tuple(float(v) for v in np.round(pole_b_t, 12)), key, geo)
