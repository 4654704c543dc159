"""The radial AMB's nonlinear reluctance network: pole fluxes, forces and flux linkages (numba).

Radial AMB (paper Sec. 2.2, Eqs. 2-3; docs/physics.md Sec. 1)
---------------------------------------------------------
Both radial bearings are heteropolar with 8 poles (4 horseshoes) and a
differential winding scheme (DWS). The nonlinear force is the 8-pole
reluctance network of docs/physics.md 1.3:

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
  ``l_fe / (2 mu_r)`` per pole (docs/physics.md 1.2, "effective gap");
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

Sign convention (the paper's and docs/physics.md's): ``F = k_i I_c - k_x dq`` with
``k_i = dF/dI_c > 0`` and ``k_x = -dF/d(dq) < 0``; a positive control
current pulls the rotor towards the positive horseshoe, a positive
displacement gives a positive (destabilising) force.

Textbook values and what the network gives
------------------------------------------
At the centre the network reduces exactly to two opposing horseshoes,
``F = k [(I_B + I_c)^2 - (I_B - I_c)^2] / g0^2`` with
``k = mu0 N^2 A cos(alpha) / 4``, so ``k_i = 4 k I_B / g0^2`` (textbook,
Schweitzer & Maslen 2009, Ch. 4; docs/physics.md 1.2). The negative stiffness is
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

from pathlib import Path

import numpy as np
from numba import njit

from twin.jitcache import invalidate_if_changed
from twin.magnetics.spec import (AMB_FORCE_DERATING, AMB_GAP_M, AMB_INV_BSAT_PER_T, AMB_IRON_GAP_M,
                                 AMB_MIN_GAP_M, AMB_NPOLE, AMB_POLE_AREA_M2,
                                 AMB_POLE_COS, AMB_POLE_SIGN, AMB_POLE_SIN,
                                 AMB_POLE_WX, AMB_POLE_WY, AMB_TURNS_PER_POLE)
from twin.magnetics.simd import div4, sqrt4

# this module's compiled functions inline the pole constants and the vector square roots: recompile on a change
invalidate_if_changed(__file__, [str(Path(__file__).resolve().parent / f) for f in ("spec.py", "simd.py")])

# most bracketed Newton steps on the yoke-rotor potential (usually 1-2 are
# taken; tests check the flux-conservation residual over a wide range)
AMB_NEWTON_STEPS = 4
# amb_force stops Newton once the next step is below this share of the MMF spread and
# takes the force sums to first order in that step instead of another pass. Their error
# is second order in it: against a root-found network, 5e-9 of the summed pole forces in
# normal operation (4.3 A, 1 A, 50 um), 3e-7 at worst (10 A, saturated);
# tests/test_magnetics.py checks both.
AMB_EXTRAPOLATE_STEP = 1e-4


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
    # mu0 / g_p four poles at a time (simd.div4: the same quotients, one instruction)
    a0 = div4(mu0, mu0, mu0, mu0, _pole_gap(p, dx, dy, 0), _pole_gap(p, dx, dy, 1),
              _pole_gap(p, dx, dy, 2), _pole_gap(p, dx, dy, 3))
    a1 = div4(mu0, mu0, mu0, mu0, _pole_gap(p, dx, dy, 4), _pole_gap(p, dx, dy, 5),
              _pole_gap(p, dx, dy, 6), _pole_gap(p, dx, dy, 7))
    a = (a0[0], a0[1], a0[2], a0[3], a1[0], a1[1], a1[2], a1[3])
    m = (_pole_mmf(p, ic_x, ic_y, i_b, 0), _pole_mmf(p, ic_x, ic_y, i_b, 1),
         _pole_mmf(p, ic_x, ic_y, i_b, 2), _pole_mmf(p, ic_x, ic_y, i_b, 3),
         _pole_mmf(p, ic_x, ic_y, i_b, 4), _pole_mmf(p, ic_x, ic_y, i_b, 5),
         _pole_mmf(p, ic_x, ic_y, i_b, 6), _pole_mmf(p, ic_x, ic_y, i_b, 7))
    return a, m


@njit(cache=True, inline="always")
def _sat(b_lin, inv_bsat):
    """Saturated flux density ``B_lin (1 + u^4)^(-1/4)``, u = B_lin/B_sat, and dB/dB_lin.

    The scalar definition; the network evaluates it four poles at a time (:func:`_sat4`,
    the same bits: tests/test_magnetics.py compares them)."""
    u = b_lin * inv_bsat
    u2 = u * u
    r = 1.0 / np.sqrt(np.sqrt(1.0 + u2 * u2))
    r2 = r * r
    return b_lin * r, r * r2 * r2


@njit(cache=True, inline="always")
def _sat4(bl0, bl1, bl2, bl3, inv_bsat):
    """:func:`_sat` of four poles at once: the same operations, the two square roots and the division of
    each four lanes wide (:mod:`twin.magnetics.simd`); returns ``(B_p, ...)``, ``(dB_p/dB_lin, ...)``."""
    u0 = bl0 * inv_bsat
    u1 = bl1 * inv_bsat
    u2 = bl2 * inv_bsat
    u3 = bl3 * inv_bsat
    q0 = u0 * u0
    q1 = u1 * u1
    q2 = u2 * u2
    q3 = u3 * u3
    s = sqrt4(1.0 + q0 * q0, 1.0 + q1 * q1, 1.0 + q2 * q2, 1.0 + q3 * q3)
    s = sqrt4(s[0], s[1], s[2], s[3])
    r0, r1, r2, r3 = div4(1.0, 1.0, 1.0, 1.0, s[0], s[1], s[2], s[3])
    return ((bl0 * r0, bl1 * r1, bl2 * r2, bl3 * r3),
            (r0 * (r0 * r0) * (r0 * r0), r1 * (r1 * r1) * (r1 * r1), r2 * (r2 * r2) * (r2 * r2),
             r3 * (r3 * r3) * (r3 * r3)))


@njit(cache=True, inline="always")
def _sat_poles(a, m, v, inv_bsat):
    """:func:`_sat` of the 8 poles at potential ``v``: ``B_p``, ``dB_p/dB_lin`` as two 8-tuples."""
    b0, d0 = _sat4(a[0] * (m[0] - v), a[1] * (m[1] - v), a[2] * (m[2] - v), a[3] * (m[3] - v), inv_bsat)
    b1, d1 = _sat4(a[4] * (m[4] - v), a[5] * (m[5] - v), a[6] * (m[6] - v), a[7] * (m[7] - v), inv_bsat)
    return (b0[0], b0[1], b0[2], b0[3], b1[0], b1[1], b1[2], b1[3]), \
        (d0[0], d0[1], d0[2], d0[3], d1[0], d1[1], d1[2], d1[3])


@njit(cache=True, inline="always")
def _network(p, a, m, extrapolate):
    """Solve the network: yoke-rotor potential V (A) and the raw pole sums.

    Flux conservation ``sum_p A B_p(V) = 0`` (docs/physics.md 1.3). Starts from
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
    v, lo, hi, tol, tol_x = _network_start(a, m, extrapolate)
    inv = p[AMB_INV_BSAT_PER_T]
    s, ds, sx, sy, dsx, dsy, bmax = _network_pass(p, a, m, v, inv)
    return _network_finish(p, a, m, inv, v, lo, hi, tol, tol_x, s, ds, sx, sy, dsx, dsy, bmax)


@njit(cache=True, inline="always")
def _network_start(a, m, extrapolate):
    """:func:`_network`'s start: the linear network's potential, the bracket and the two tolerances."""
    num = 0.0
    den = 0.0
    lo = np.inf
    hi = -np.inf
    for k in range(AMB_NPOLE):
        num += a[k] * m[k]
        den += a[k]
        lo = min(lo, m[k])
        hi = max(hi, m[k])
    return num / den, lo, hi, 1e-12 * (hi - lo), extrapolate * (hi - lo)


@njit(cache=True, inline="always")
def _network_pass(p, a, m, v, inv):
    """One pass of :func:`_network` at potential ``v``: ``sum B_p``, its derivative, the force sums, their
    derivatives and ``max |B_p|``."""
    s = 0.0
    ds = 0.0
    sx = 0.0
    sy = 0.0
    dsx = 0.0
    dsy = 0.0
    bmax = 0.0
    bs, dbs = _sat_poles(a, m, v, inv)
    for k in range(AMB_NPOLE):
        b = bs[k]
        db = dbs[k]
        s += b
        ds += a[k] * db
        f = b * b
        sx += f * p[AMB_POLE_COS + k]
        sy += f * p[AMB_POLE_SIN + k]
        g = b * a[k] * db  # -(1/2) d(B_p^2)/dV
        dsx += g * p[AMB_POLE_COS + k]
        dsy += g * p[AMB_POLE_SIN + k]
        bmax = max(bmax, abs(b))
    return s, ds, sx, sy, dsx, dsy, bmax


# The passes after the first are rare (normal operation takes one pass and extrapolates): compiled once as
# a call, not inlined into every function that solves the network (inlined, amb_force_pair's cold compile
# took 7.9 s of CPU, as a call 4.8 s); the same operations, the same bits.
@njit(cache=True, nogil=True)
def _network_pass_call(p, a, m, v, inv):
    return _network_pass(p, a, m, v, inv)


@njit(cache=True, inline="always")
def _network_finish(p, a, m, inv, v, lo, hi, tol, tol_x, s, ds, sx, sy, dsx, dsy, bmax):
    """:func:`_network` after its first pass (the pass's results given): the Newton steps that follow."""
    for it in range(AMB_NEWTON_STEPS + 1):
        if it > 0:
            s, ds, sx, sy, dsx, dsy, bmax = _network_pass_call(p, a, m, v, inv)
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
    docstring (docs/physics.md 1.3; Schweitzer & Maslen 2009, Ch. 4). Never
    linearised. The kernel's version: one network pass in normal operation,
    the last Newton step taken to first order (``AMB_EXTRAPOLATE_STEP``;
    :func:`amb_force_converged` iterates to 1e-12). No allocation; 80-110 ns
    per call on the 2-core development box (two square roots and a division
    per pole and pass, four poles per vector instruction).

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


@njit(cache=True, inline="always")
def amb_force_pair(p, dx0, dy0, icx0, icy0, ib0, dx1, dy1, icx1, icy1, ib1):
    """:func:`amb_force` of two bearings with the same parameters ``p``: the same bits, about a tenth faster.

    One network's pass is a chain of dependent slow instructions (divisions, two square roots, a
    division, the sums, the Newton step): taken one after the other, the two bearings wait out two
    such chains; here their first passes are written side by side, so the processor overlaps them
    (134 ns for both against 151 ns for two :func:`amb_force` calls, in isolation). Returns
    ``(fx, fy, bmax)`` of the first bearing, then of the second.
    """
    inv = p[AMB_INV_BSAT_PER_T]
    a0, m0 = _poles(p, dx0, dy0, icx0, icy0, ib0)
    a1, m1 = _poles(p, dx1, dy1, icx1, icy1, ib1)
    v0, lo0, hi0, tol0, tx0 = _network_start(a0, m0, AMB_EXTRAPOLATE_STEP)
    v1, lo1, hi1, tol1, tx1 = _network_start(a1, m1, AMB_EXTRAPOLATE_STEP)
    s0, ds0, sx0, sy0, dsx0, dsy0, bm0 = _network_pass(p, a0, m0, v0, inv)
    s1, ds1, sx1, sy1, dsx1, dsy1, bm1 = _network_pass(p, a1, m1, v1, inv)
    _, sx0, sy0, bm0 = _network_finish(p, a0, m0, inv, v0, lo0, hi0, tol0, tx0, s0, ds0, sx0, sy0, dsx0, dsy0, bm0)
    _, sx1, sy1, bm1 = _network_finish(p, a1, m1, inv, v1, lo1, hi1, tol1, tx1, s1, ds1, sx1, sy1, dsx1, dsy1, bm1)
    fx0, fy0, bm0 = _force_of(p, sx0, sy0, bm0)
    fx1, fy1, bm1 = _force_of(p, sx1, sy1, bm1)
    return fx0, fy0, bm0, fx1, fy1, bm1


# The converged solve (Newton to 1e-12) of the functions the model build and the design call, compiled once
# as a call rather than inlined into each (their cold compile was 2-3 s of CPU apiece); the same bits.
@njit(cache=True, nogil=True)
def _network_converged(p, a, m):
    return _network(p, a, m, 0.0)


@njit(cache=True)
def amb_force_converged(p, dx, dy, ic_x, ic_y, i_b):
    """:func:`amb_force` with Newton run to 1e-12 of the MMF spread (no extrapolation).

    For the linearisation and the maximum forces, which take differences of forces.
    """
    a, m = _poles(p, dx, dy, ic_x, ic_y, i_b)
    _, sx, sy, bmax = _network_converged(p, a, m)
    return _force_of(p, sx, sy, bmax)


@njit(cache=True, inline="always")
def _force_of(p, sx, sy, bmax):
    """The force (N) from the network's sums: ``eps_F A / (2 mu0) (sx, sy)``, and ``bmax``."""
    c = p[AMB_FORCE_DERATING] * p[AMB_POLE_AREA_M2] / (2.0 * 4e-7 * np.pi)
    return c * sx, c * sy, bmax


@njit(cache=True, inline="always")
def _force(p, dx, dy, ic_x, ic_y, i_b, extrapolate):
    a, m = _poles(p, dx, dy, ic_x, ic_y, i_b)
    _, sx, sy, bmax = _network(p, a, m, extrapolate)
    return _force_of(p, sx, sy, bmax)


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
    v = _network_converged(p, a, m)[0]
    s = 0.0
    bs, _ = _sat_poles(a, m, v, p[AMB_INV_BSAT_PER_T])
    for k in range(AMB_NPOLE):
        out[k] = bs[k]
        s += bs[k]
    return s


@njit(cache=True)
def amb_flux_linkage(p, dx, dy, ic_x, ic_y, i_b):
    """Flux linkage of the x and y control channels from the network (V s).

    ``psi_j = sum_p (N/2) s_p w_jp A B_p`` (docs/physics.md 1.3, last line),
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
    v = _network_converged(p, a, m)[0]
    px = 0.0
    py = 0.0
    bs, _ = _sat_poles(a, m, v, p[AMB_INV_BSAT_PER_T])
    for k in range(AMB_NPOLE):
        w = p[AMB_POLE_SIGN + k] * bs[k]
        px += p[AMB_POLE_WX + k] * w
        py += p[AMB_POLE_WY + k] * w
    c = p[AMB_TURNS_PER_POLE] * p[AMB_POLE_AREA_M2]
    return c * px, c * py

