"""The kernel's per-tick part models besides mechanics, AMB, contacts and firmware.

Amplifier and coil (PWM segments solved exactly; the freewheel decay of a
tripped bridge; the bias amplifier's slew), sensor chain with the fractional
delay, target runout, measurement noise, the ADC's codes and the speed profile.
Each is a small ``@njit(inline="always")`` function of arrays and scalars that
:func:`twin.sim.kernel.run_ticks` composes once per 25 us main cycle.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from twin.magnetics.simd import div4, sqrt4
from twin.sim.modalvec import project


@njit(cache=True, inline="always")
def _uniform(rng):
    """splitmix64 (Steele et al. 2014): a uniform in (0, 1); state in ``rng[0]``."""
    rng[0] += np.uint64(0x9E3779B97F4A7C15)
    z = rng[0]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _polar_point(rng):
    """A point uniform in the unit disc and its ``s = a^2 + b^2``: the polar method's rejection step."""
    while True:
        a = 2.0 * _uniform(rng) - 1.0
        b = 2.0 * _uniform(rng) - 1.0
        s = a * a + b * b
        if 0.0 < s < 1.0:
            return a, b, s


@njit(cache=True, inline="always")
def gauss_pair(rng):
    """Two independent standard normals: Marsaglia's polar method (Marsaglia & Bray 1964).

    A point uniform in the unit disc (accepted with probability pi/4) is scaled
    by ``sqrt(-2 ln s / s)``: the same pair as Box-Muller without sine and cosine.
    """
    a, b, s = _polar_point(rng)
    f = math.sqrt(-2.0 * math.log(s) / s)
    return a * f, b * f


@njit(cache=True, inline="always")
def gauss_pairs(rng, out):
    """Four :func:`gauss_pair` draws into ``out`` (8,), pair ``k`` in ``out[2k], out[2k+1]``: the same
    uniforms in the same order and the same bits; the square roots and divisions of the four pairs
    four lanes wide (:mod:`twin.magnetics.simd`). ``out`` holds the accepted points until then, and each
    ``s = a^2 + b^2`` is formed again from them, the same expression (one rejection loop in the compiled
    code, not four)."""
    for k in range(4):
        a, b, _ = _polar_point(rng)
        out[2 * k] = a
        out[2 * k + 1] = b
    s0 = out[0] * out[0] + out[1] * out[1]
    s1 = out[2] * out[2] + out[3] * out[3]
    s2 = out[4] * out[4] + out[5] * out[5]
    s3 = out[6] * out[6] + out[7] * out[7]
    q = div4(-2.0 * math.log(s0), -2.0 * math.log(s1), -2.0 * math.log(s2), -2.0 * math.log(s3), s0, s1, s2, s3)
    f = sqrt4(q[0], q[1], q[2], q[3])
    for k in range(4):
        out[2 * k] *= f[k]
        out[2 * k + 1] *= f[k]


@njit(cache=True, inline="always")
def _adc_code(q):
    """An ADC code from a value in LSBs: rounded, saturated to int16."""
    return min(max(int(round(q)), -32768), 32767)


@njit(cache=True, inline="always")
def adc_codes(pos_m, cur_a, gauss, noise_on, pos_noise_m, cur_noise_a, pos_lsb_m, cur_lsb_a, lost, adc):
    """The 8 ADC codes of a tick: positions ``pos_m`` (4,) and anti-aliased currents ``cur_a`` (4,) plus
    white noise (``sigma g`` with ``g`` the standard normals ``gauss`` (8,) of :func:`gauss_pairs`, pair
    ``ch`` for channel ``ch``), in LSBs, rounded to the nearest code and saturated to int16; a lost
    sensor channel ``lost`` reads 0. The 8 divisions by the LSB four lanes wide (the same quotients)."""
    v0, v1, v2, v3 = pos_m[0], pos_m[1], pos_m[2], pos_m[3]
    i0, i1, i2, i3 = cur_a[0], cur_a[1], cur_a[2], cur_a[3]
    if noise_on:
        v0 += pos_noise_m * gauss[0]
        v1 += pos_noise_m * gauss[2]
        v2 += pos_noise_m * gauss[4]
        v3 += pos_noise_m * gauss[6]
        i0 += cur_noise_a * gauss[1]
        i1 += cur_noise_a * gauss[3]
        i2 += cur_noise_a * gauss[5]
        i3 += cur_noise_a * gauss[7]
    qv = div4(v0, v1, v2, v3, pos_lsb_m, pos_lsb_m, pos_lsb_m, pos_lsb_m)
    qi = div4(i0, i1, i2, i3, cur_lsb_a, cur_lsb_a, cur_lsb_a, cur_lsb_a)
    for ch in range(4):
        adc[ch] = 0 if ch == lost else _adc_code(qv[ch])
        adc[4 + ch] = _adc_code(qi[ch])


@njit(cache=True, inline="always")
def profile_at(seg_tick0, seg_omega0, seg_alpha, seg_phi0, dt, tick, t_s):
    """Spin speed (rad/s), acceleration (rad/s^2) and angle (rad) of the profile at ``t_s``.

    Piecewise constant acceleration: ``Omega = Omega_0 + a tau``, ``phi = phi_0 +
    Omega_0 tau + a tau^2 / 2`` in the segment holding ``tick``.
    """
    s = seg_tick0.shape[0] - 1
    while s > 0 and tick < seg_tick0[s]:
        s -= 1
    tau = t_s - seg_tick0[s] * dt
    a = seg_alpha[s]
    w = seg_omega0[s] + a * tau
    phi = seg_phi0[s] + seg_omega0[s] * tau + 0.5 * a * tau * tau
    return w, a, phi


@njit(cache=True, inline="always")
def encoder_word(phi_rad, bits):
    """The drive encoder's angle word of spin angle ``phi_rad`` (rig ``[encoder]``, DATAPATH.md step 0b).

    ``n = floor(frac(phi / 2 pi) 2^bits)`` counts per revolution (the encoder truncates),
    left-aligned in the 32-bit angle register: ``n << (32 - bits)``. The caller passes the
    angle at ``t - delay_s`` (the transfer's latency).
    """
    turns = phi_rad / (2.0 * math.pi)
    frac = turns - math.floor(turns)
    full = 1 << bits
    n = int(frac * full)
    if n >= full:  # frac rounded up to 1.0
        n = 0
    return n << (32 - bits)


@njit(cache=True)
def speed_phase(m, tick, t_s):
    """:func:`profile_at` of the model's speed profile (for callers outside the kernel)."""
    return profile_at(m.seg_tick0, m.seg_omega0, m.seg_alpha, m.seg_phi0, m.dt_s, tick, t_s)


@njit(cache=True, inline="always")
def pwm_coil(i0, y0, u_on, t1, t_on, t2, e_emf, r_ohm, l_h, tau_f, decay):
    """Exact control-coil current over one main cycle of three constant-voltage segments.

    ``L I' = u - R I - e`` per segment (0 V for ``t1``, ``u_on`` for ``t_on``, 0 V
    for ``t2``): ``I(h) = I_ss + (I0 - I_ss) e^{-h R/L}``, ``I_ss = (u - e)/R``.
    The anti-alias low-pass ``y' = (I - y)/tau_f`` is driven by the current,
    taken as linear within a segment (its curvature ``h/tau_L < 1e-3`` is negligible).
    ``decay`` holds the segments' factors ``(e^{-t1 R/L}, e^{-t_on R/L},
    e^{-t2 R/L}, e^{-t1/tau_f}, e^{-t_on/tau_f}, e^{-t2/tau_f})``
    (from the duty code's entry of :func:`pulse_growth_table`, or :func:`centred_decays` for any other pulse).

    Returns
    -------
    i_end, i_mean, i_min, i_max, y_end : float
        Current at the cycle end (A), its cycle mean, extremes, filtered current at the end.
    """
    i = i0
    y = y0
    total = 0.0
    integral = 0.0
    imin = i0
    imax = i0
    for seg in range(3):
        if seg == 0:
            h = t1
            u = 0.0
        elif seg == 1:
            h = t_on
            u = u_on
        else:
            h = t2
            u = 0.0
        if h <= 0.0:
            continue
        a = decay[seg]
        iss = (u - e_emf) / r_ohm
        i1 = iss + (i - iss) * a
        integral += iss * h + (i - iss) * (l_h / r_ohm) * (1.0 - a)
        af = decay[3 + seg]
        slope = (i1 - i) / h
        y = i1 - tau_f * slope + (y - i + tau_f * slope) * af
        i = i1
        total += h
        if i < imin:
            imin = i
        if i > imax:
            imax = i
    return i, integral / total, imin, imax, y


@njit(cache=True, inline="always")
def pulse_growths(t_on, r_ohm, l_h, tau_f):
    """The two exponentials of a pulse of length ``t_on`` (s) and their inverse squares.

    ``q = e^{t_on R/(2L)}``, ``1/q^2 = e^{-t_on R/L}`` (coil), ``q_f = e^{t_on/(2 tau_f)}``,
    ``1/q_f^2`` (anti-alias low-pass), as a 4-tuple for :func:`centred_decays_of`.
    """
    q = math.exp(0.5 * t_on * r_ohm / l_h)
    qf = math.exp(0.5 * t_on / tau_f)
    return q, 1.0 / (q * q), qf, 1.0 / (qf * qf)


@njit(cache=True, inline="always")
def centred_decays_of(q, q2, qf, qf2, edge):
    """:func:`pwm_coil`'s six decay factors for a pulse centred in the PWM window.

    With the window centre ``c`` the segments are ``t1 = c - t_on/2`` and
    ``t2 = (dt - c) - t_on/2``, so ``e^{-t1 x} = e^{-c x} q``, ``e^{-t2 x} =
    e^{-(dt-c) x} q`` and ``e^{-t_on x} = 1/q^2`` with ``q = e^{t_on x/2}``
    (:func:`pulse_growths`); ``edge`` holds ``(e^{-c R/L}, e^{-(dt-c) R/L},
    e^{-c/tau_f}, e^{-(dt-c)/tau_f})``.
    """
    return (edge[0] * q, q2, edge[1] * q, edge[2] * qf, qf2, edge[3] * qf)


@njit(cache=True, inline="always")
def centred_decays(t_on, edge, r_ohm, l_h, tau_f):
    """:func:`centred_decays_of` a pulse of any length ``t_on`` (two exponentials)."""
    q, q2, qf, qf2 = pulse_growths(t_on, r_ohm, l_h, tau_f)
    return centred_decays_of(q, q2, qf, qf2, edge)


@njit(cache=True)
def pulse_growth_table(coil_l_h, r_ohm, tau_f, dt, counts_per_cycle, duty_max):
    """:func:`pulse_growths` of every duty code, ``(nset, 2, duty_max + 1, 4)``.

    Code ``n`` switches the bridge on for ``t_on = |n| dt / counts`` (the kernel's
    expression, evaluated the same way), so a looked-up entry is the same to the bit as
    the two exponentials computed in the tick; ``coil_l_h`` (nset, 2) the control
    channel inductance of each set and bearing (H).
    """
    out = np.empty((coil_l_h.shape[0], 2, duty_max + 1, 4))
    for s in range(coil_l_h.shape[0]):
        for b in range(2):
            for n in range(duty_max + 1):
                t_on = abs(float(n)) * dt / counts_per_cycle
                q, q2, qf, qf2 = pulse_growths(t_on, r_ohm, coil_l_h[s, b], tau_f)
                out[s, b, n, 0] = q
                out[s, b, n, 1] = q2
                out[s, b, n, 2] = qf
                out[s, b, n, 3] = qf2
    return out


@njit(cache=True, inline="always")
def sensor_step(sen_t, sen_d, s, ch, q_old, q_new):
    """Advance one position channel's sensor chain by a tick; return the next ADC sample (m).

    The chain (analog 50 kHz, digital 10 kHz, anti-alias 5.6 kHz low-passes,
    states ``s[ch]`` of ``s`` (4, 3), updated in place) is driven by the relative position
    as a straight line from ``q_old`` (at ``t_k``) to ``q_new`` (at ``t_k + dt``)
    and integrated exactly (``sen_t = [E11 | E12 | E13]`` over one tick). The
    sample the ADC takes at ``t_k + dt`` is the chain's output at ``t_k + dt - tau``
    (the evaluation unit's delay ``tau``), which lies inside this tick: ``sen_d``
    is the output row of the same matrices over ``dt - tau``.
    """
    r = q_new - q_old
    s0 = s[ch, 0]
    s1 = s[ch, 1]
    s2 = s[ch, 2]
    nxt = sen_d[0] * s0 + sen_d[1] * s1 + sen_d[2] * s2 + sen_d[3] * q_old + sen_d[4] * r
    n0 = sen_t[0, 0] * s0 + sen_t[0, 1] * s1 + sen_t[0, 2] * s2 + sen_t[0, 3] * q_old + sen_t[0, 4] * r
    n1 = sen_t[1, 0] * s0 + sen_t[1, 1] * s1 + sen_t[1, 2] * s2 + sen_t[1, 3] * q_old + sen_t[1, 4] * r
    n2 = sen_t[2, 0] * s0 + sen_t[2, 1] * s1 + sen_t[2, 2] * s2 + sen_t[2, 3] * q_old + sen_t[2, 4] * r
    s[ch, 0] = n0
    s[ch, 1] = n1
    s[ch, 2] = n2
    return nxt


@njit(cache=True, inline="always")
def harmonics(cos_phi, sin_phi, out):
    """``out[0, k] + j out[1, k] = e^{j (k+1) phi}``: the spin harmonics 1x, 2x, ... of the runout model."""
    e1 = complex(cos_phi, sin_phi)
    p = e1
    for k in range(out.shape[1]):
        out[0, k] = p.real
        out[1, k] = p.imag
        p *= e1


@njit(cache=True, inline="always")
def runout(coef_re, coef_im, harm, out):
    """Target runout (m) read by the four sensor channels, ``out[ch] = Re(sum_h c_h,ch e^{j h phi})``, h = 1, 2, ...

    ``coef_re + j coef_im`` (nh, 4) holds ``c_h = a_h e^{-j (beta_h + h alpha)}`` for a target
    pattern ``r(theta) = sum a_h cos(h theta + beta_h)`` seen by a sensor at
    stator angle ``alpha`` (x: 0, y: pi/2): ``r(alpha - phi) = Re(sum c_h e^{j h phi})``
    (:class:`twin.inputs.rig.RunoutSpec`; target scratches, paper 3.1); ``harm`` from
    :func:`harmonics`. The four channels' sums run in one vector (:func:`twin.sim.modalvec.project`).
    """
    project(coef_re, coef_im, harm[0], harm[1], out, 4)


@njit(cache=True, inline="always")
def trip_coil(i0, y0, e_emf, u_supply, r_ohm, l_h, dt, tau_f):
    """Control coil of a tripped H-bridge over one tick: freewheeling into the DC link, then blocked.

    With all four switches off the current commutates to the two diodes that
    return it to the DC link, so the coil sees ``-sign(I) U_supply`` (diode drops
    neglected): ``L I' = -sign(I0) U - R I - e``, i.e. ``I(t) = I_ss + (I0 - I_ss)
    e^{-t/tau}`` with ``tau = L/R`` and ``I_ss = (-sign(I0) U - e)/R``, until the
    current reaches 0 at ``t_0 = tau ln((I0 - I_ss)/(-I_ss))``; there the diodes
    block and the current stays 0 (a back-EMF ``|e| < U`` cannot reopen them).
    The anti-alias filter of the current measurement sees the current as linear
    within the tick.

    Returns
    -------
    i_end, i_mean, u_mean, y_end : float
        Current at the tick end (A), its tick mean (A), the mean coil voltage (V),
        the filtered current at the end (A).
    """
    if i0 == 0.0:
        return 0.0, 0.0, 0.0, y0 * math.exp(-dt / tau_f)
    sgn = 1.0 if i0 > 0.0 else -1.0
    tau = l_h / r_ohm
    iss = (-sgn * u_supply - e_emf) / r_ohm
    i1 = iss + (i0 - iss) * math.exp(-dt / tau)
    if sgn * i1 > 0.0:
        integral = iss * dt + (i0 - iss) * tau * (1.0 - math.exp(-dt / tau))
        t_on = dt
    else:
        t_on = tau * math.log((i0 - iss) / (-iss))
        integral = iss * t_on + tau * i0
        i1 = 0.0
    slope = (i1 - i0) / dt
    af = math.exp(-dt / tau_f)
    y = i1 - tau_f * slope + (y0 - i0 + tau_f * slope) * af
    return i1, integral / dt, -sgn * u_supply * t_on / dt, y


@njit(cache=True, inline="always")
def _interp_uniform(x, grid, values):
    """Linear interpolation in a table on a uniform ``grid`` (clamped at its ends; allocates nothing)."""
    n = grid.shape[0]
    u = (x - grid[0]) / (grid[n - 1] - grid[0]) * (n - 1)
    if u <= 0.0:
        return values[0]
    if u >= n - 1:
        return values[n - 1]
    k = int(u)
    f = u - k
    return values[k] + f * (values[k + 1] - values[k])


@njit(cache=True, inline="always")
def bias_slew_start(bias, tick, i_to, u_supply, r_ohm, psi_grid_a, psi_v_s):
    """Start a bias transition from the present bias ``bias[0]`` to ``i_to`` (A) at ``tick``.

    The bias amplifier (an asymmetric half bridge on the DC link) saturates its
    current controller: the bias winding sees ``+-U_supply`` (``-U`` through the
    two diodes when lowering, as in a trip) until the new set point is reached:
    ``L_B I' = +-U - R_B I``, ``I(t) = I_ss + (I_from - I_ss) e^{-t/tau_B}``,
    ``I_ss = +-U/R_B``, ``tau_B = L_B/R_B``. ``L_B`` is the chord inductance
    ``(psi_B(I_from) - psi_B(I_to)) / (I_from - I_to)`` of the network's bias
    flux linkage (saturation included), which makes the transition time exact
    for the flux the amplifier has to move (``int U dt = Delta psi + R int I dt``).

    ``bias`` (6,): present bias (A), from (A), to (A), start tick, tau_B (s), I_ss (A).
    """
    i_from = bias[0]
    bias[1] = i_from
    bias[2] = i_to
    bias[3] = tick
    if i_from == i_to:
        return
    l_chord = (_interp_uniform(i_from, psi_grid_a, psi_v_s) - _interp_uniform(i_to, psi_grid_a, psi_v_s)) / (i_from - i_to)
    bias[4] = l_chord / r_ohm
    bias[5] = (u_supply if i_to > i_from else -u_supply) / r_ohm


@njit(cache=True, inline="always")
def bias_slew_step(bias, tick, dt):
    """Bias current (A) at ``tick`` of the transition :func:`bias_slew_start` began; ``bias[0]`` updated."""
    i_from = bias[1]
    i_to = bias[2]
    t = (tick - bias[3]) * dt
    iss = bias[5]
    i = iss + (i_from - iss) * math.exp(-t / bias[4])
    if (i - i_to) * (i_from - i_to) <= 0.0:
        i = i_to
    bias[0] = i
    return i
