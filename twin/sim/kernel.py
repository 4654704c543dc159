"""The 40 kHz kernel: one main cycle of the FPGA per tick, numba-compiled.

Order of one tick ``k`` (time ``t_k = k dt``), as in the hardware's main cycle
(paper Section 2.2):

1. **sense**: the ADC samples the position chain's output (the chain's value
   at ``t_k - 14.3 us``, computed exactly last tick) and the anti-aliased
   control current; white noise; quantisation to the firmware's int16 codes.
2. **firmware**: ``firmware_model.fw_step`` turns the codes into duty codes.
3. **amplifier + coils**: the H-bridge is off during acquisition and
   computation (3 us), then applies ``+-U_supply`` for ``|duty|`` clock
   counts centred in the remaining 22 us window (mean delay 14 us, paper
   2.2). Each coil ``U = R I + L I' + k_ind dq'`` is solved exactly segment
   by segment (piecewise exponential, back-EMF held over the cycle), giving
   the current at the next sample, its cycle mean and its ripple.
4. **forces** at the tick's midpoint: nonlinear reluctance-network AMB
   force of both opposing coils from the mean current (never the
   linearisation), contact forces, unbalance ``m e (Omega^2, Omega')``.
5. **integrate**: exact modal update of the mechanics (see ``model.py``).
6. **outputs**, sensor chain update, statistics, logging.

All arrays come preallocated; nothing is allocated per tick.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from firmware_model.kernel import fw_step
from firmware_model.reference_float import float_step
from twin.magnetics import amb_force
from twin.sim import model as mdl
from twin.sim.contact import contact_forces

# statistics (float) slots
S_DEFL = 0      # 5: max radial relative deflection at nodes 2, 3, 6, 8, 9 (m)
S_IC = 5        # 4: max |I_c| per channel (A)
S_U = 9         # 4: max |U| mean per cycle per channel (V)
S_B = 13        # 2: max pole flux density per bearing (T)
NSTAT = 15
# counters (int) slots
K_CON_ON = 0    # 3: contact onsets
K_CON_T = 3     # 3: ticks in contact
K_ILIM_T = 6    # 4: ticks with |I_c| > I_B
K_ILIM_ON = 10  # 4: onsets of |I_c| > I_B
K_ULIM_T = 14   # 4: ticks at the duty limit
K_SAT_T = 18    # 2: ticks with a pole above 0.9 B_sat
K_EV_DROP = 20  # events dropped (buffer full)
K_ABORT = 21    # tick + 1 at which the run was stopped (deflection beyond any clearance, or not finite)
NCOUNT = 22
# event kinds
E_CONTACT, E_CURRENT_LIMIT, E_VOLTAGE_LIMIT, E_OVERFLOW, E_STEP, E_FAULT = 0, 1, 2, 3, 4, 5
EVENT_NAMES = ("touchdown_contact", "current_limit", "voltage_limit", "fixed_point_overflow",
               "scenario_step", "fault")
# envelope row: t_s, speed, 5 deflections, 4 |I_c|, 4 |U|
ENV_COLS = 15
# rows of BlockOut.log_f
LF_POS, LF_IC, LF_RIPPLE, LF_U = 0, 1, 2, 3
NLOGF = 4


class SimData(NamedTuple):
    """Mutable state of a run; every field is an array (scalars as length-1 arrays)."""
    tick: np.ndarray          # (1,) int64
    cell: np.ndarray          # (1,) int64 current speed cell
    set_idx: np.ndarray       # (1,) int64 register set in use
    sw_pos: np.ndarray        # (1,) int64 next switch
    zr: np.ndarray            # (n_z,) modal state, real part
    zi: np.ndarray            # (n_z,) modal state, imaginary part
    y: np.ndarray             # (NOUT,) outputs at t_k
    coil_i: np.ndarray        # (4,) control current at t_k (A)
    cur_filt: np.ndarray      # (4,) anti-aliased current at t_k (A)
    sen_s: np.ndarray         # (4, 3) sensor chain states at t_k
    sen_in: np.ndarray        # (4,) chain input at t_k (m)
    pos_next: np.ndarray      # (4,) chain output at t_k - delay (m)
    fw_state: np.ndarray      # (NSTATE,) int64
    fw_counters: np.ndarray   # (NCOUNTER,) int64
    rng: np.ndarray           # (1,) uint64 splitmix64 state
    flags: np.ndarray         # (12,) int64 onset flags: contact 3, current limit 4, voltage limit 4, firmware counters 1
    stats: np.ndarray         # (NSTAT,)
    counts: np.ndarray        # (NCOUNT,) int64
    sync_acc: np.ndarray      # (3, nsync) complex: synchronous response per speed bin (sensors u/l, specimen)
    sync_n: np.ndarray        # (nsync,) int64
    env_acc: np.ndarray       # (ENV_COLS,) running maxima of the envelope window
    duty: np.ndarray          # (4,) int64 duty codes of this tick
    duty_f: np.ndarray        # (4,) the same as float counts (the float reference's unrounded output)
    fw_fstate: np.ndarray     # (NSTATE,) state of the float reference controller
    adc: np.ndarray           # (8,) int64
    u: np.ndarray             # (NIN,) inputs scratch
    cycle: np.ndarray         # (12,) this cycle's mean currents, ripples, mean voltages
    race_omega: np.ndarray    # (3,) spin speed of the touchdown bearings' races (rad/s)
    con_scratch: np.ndarray   # (3, 8) contact solver scratch
    x_scratch: np.ndarray     # (2 n_xi,) scratch for basis changes and shapes
    harm: np.ndarray          # (N_HARMONICS,) complex: e^{j h phi} of this tick


class BlockOut(NamedTuple):
    """Per-block outputs, preallocated by the runner; ``n`` ticks per block."""
    log_adc: np.ndarray       # (n, 8) int64 (or (0, 8) with logging off)
    log_f: np.ndarray         # (n, NLOGF, 4) float per channel: sensor position (m), sampled I_c (A),
                              # current ripple peak-to-peak within the cycle (A), mean coil voltage (V)
    log_defl: np.ndarray      # (n, 10) deflections at nodes 2, 3, 6, 8, 9 (x, y), m
    log_duty: np.ndarray      # (n, 4) int64
    log_speed: np.ndarray     # (n, 2) speed rad/s, bias A
    env: np.ndarray           # (nwin, ENV_COLS)
    shape_xi: np.ndarray      # (nshape, n_xi)
    shape_tick: np.ndarray    # (nshape,) int64
    events: np.ndarray        # (nev, 4) float: tick, kind, channel, value
    nevents: np.ndarray       # (1,) int64
    nshape: np.ndarray        # (1,) int64
    nenv: np.ndarray          # (1,) int64


@njit(cache=True)
def _uniform(rng):
    """splitmix64 (Steele et al. 2014): a uniform in (0, 1); state in ``rng[0]``."""
    rng[0] += np.uint64(0x9E3779B97F4A7C15)
    z = rng[0]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _gauss_pair(rng):
    """Two independent standard normals (Box-Muller)."""
    r = math.sqrt(-2.0 * math.log(_uniform(rng)))
    t = 2.0 * math.pi * _uniform(rng)
    return r * math.cos(t), r * math.sin(t)


@njit(cache=True)
def speed_phase(m, tick, t_s):
    """Spin speed (rad/s), acceleration (rad/s^2) and angle (rad) of the profile at ``t_s``."""
    nseg = m.seg_tick0.shape[0]
    s = nseg - 1
    while s > 0 and tick < m.seg_tick0[s]:
        s -= 1
    tau = t_s - m.seg_tick0[s] * m.dt_s
    a = m.seg_alpha[s]
    w = m.seg_omega0[s] + a * tau
    phi = m.seg_phi0[s] + m.seg_omega0[s] * tau + 0.5 * a * tau * tau
    return w, a, phi


@njit(cache=True)
def pwm_coil(i0, y0, u_on, t1, t_on, t2, e_emf, r_ohm, l_h, tau_f):
    """Exact control-coil current over one main cycle of three constant-voltage segments.

    ``L I' = u - R I - e`` per segment (0 V for ``t1``, ``u_on`` for ``t_on``, 0 V
    for ``t2``): ``I(h) = I_ss + (I0 - I_ss) e^{-h R/L}``, ``I_ss = (u - e)/R``.
    The anti-alias low-pass ``y' = (I - y)/tau_f`` is driven by the current,
    taken as linear within a segment (its curvature ``h/tau_L < 1e-3`` is negligible).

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
        a = math.exp(-h * r_ohm / l_h)
        iss = (u - e_emf) / r_ohm
        i1 = iss + (i - iss) * a
        integral += iss * h + (i - iss) * (l_h / r_ohm) * (1.0 - a)
        af = math.exp(-h / tau_f)
        slope = (i1 - i) / h
        y = i1 - tau_f * slope + (y - i + tau_f * slope) * af
        i = i1
        total += h
        if i < imin:
            imin = i
        if i > imax:
            imax = i
    return i, integral / total, imin, imax, y


@njit(cache=True)
def _event(out, tick, kind, channel, value, counts):
    j = out.nevents[0]
    if j < out.events.shape[0]:
        out.events[j, 0] = tick
        out.events[j, 1] = kind
        out.events[j, 2] = channel
        out.events[j, 3] = value
        out.nevents[0] = j + 1
    else:
        counts[K_EV_DROP] += 1


@njit(cache=True)
def _outputs(czT_re, czT_im, zr, zi, y):
    """``y = Re(cz z)`` from the split modal state (``czT`` is ``cz`` transposed, D factors folded in).

    The loop runs over the outputs innermost so that it vectorises without
    reassociating sums (no fastmath). Helpers take arrays, not the
    model/data tuples: a call that is not inlined copies a NamedTuple argument.
    """
    for r in range(y.shape[0]):
        y[r] = 0.0
    for j in range(zr.shape[0]):
        a = zr[j]
        b = zi[j]
        for r in range(y.shape[0]):
            y[r] += czT_re[j, r] * a - czT_im[j, r] * b


@njit(cache=True)
def _change_cell(vd_old, w_new, zr, zi, x):
    """Map the modal state to another speed cell's basis: ``x = Re(vd_old z)``, ``z = w_new x``."""
    for r in range(vd_old.shape[0]):
        acc = 0.0
        for j in range(vd_old.shape[1]):
            acc += vd_old[r, j].real * zr[j] - vd_old[r, j].imag * zi[j]
        x[r] = acc
    for j in range(w_new.shape[0]):
        ar = 0.0
        ai = 0.0
        for r in range(w_new.shape[1]):
            ar += w_new[j, r].real * x[r]
            ai += w_new[j, r].imag * x[r]
        zr[j] = ar
        zi[j] = ai


@njit(cache=True)
def _add_input(bzT_re, bzT_im, r, value, zr, zi):
    """``z += bz[:, r] value`` for one held input."""
    for j in range(zr.shape[0]):
        zr[j] += bzT_re[r, j] * value
        zi[j] += bzT_im[r, j] * value


@njit(cache=True)
def sensor_step(m, s, q_old, q_new):
    """Advance one position channel's sensor chain by a tick; return the next ADC sample (m).

    The chain (analog 50 kHz, digital 10 kHz, anti-alias 5.6 kHz low-passes,
    states ``s`` (3,), updated in place) is driven by the relative position
    as a straight line from ``q_old`` (at ``t_k``) to ``q_new`` (at ``t_k + dt``)
    and integrated exactly. The sample the ADC takes at ``t_k + dt`` is the
    chain's output at ``t_k + dt - tau`` (the evaluation unit's delay ``tau``),
    which lies inside this tick.
    """
    r = q_new - q_old
    nxt = m.sen_e12_d[2] * q_old + m.sen_e13_d[2] * r
    for j in range(3):
        nxt += m.sen_e11_d[2, j] * s[j]
    s0 = m.sen_e12_t[0] * q_old + m.sen_e13_t[0] * r
    s1 = m.sen_e12_t[1] * q_old + m.sen_e13_t[1] * r
    s2 = m.sen_e12_t[2] * q_old + m.sen_e13_t[2] * r
    for j in range(3):
        s0 += m.sen_e11_t[0, j] * s[j]
        s1 += m.sen_e11_t[1, j] * s[j]
        s2 += m.sen_e11_t[2, j] * s[j]
    s[0] = s0
    s[1] = s1
    s[2] = s2
    return nxt


@njit(cache=True)
def harmonics(phi, out):
    """``out[k] = e^{j (k+2) phi}``: the spin harmonics 2x, 3x, ... of the runout model."""
    e1 = complex(math.cos(phi), math.sin(phi))
    p = e1 * e1
    for k in range(out.shape[0]):
        out[k] = p
        p *= e1


@njit(cache=True)
def runout(coef, harm):
    """Target runout (m) of one sensor channel: ``Re(sum c_h e^{j h phi})`` (scratches, paper 3.1)."""
    acc = 0.0
    for k in range(coef.shape[0]):
        acc += coef[k].real * harm[k].real - coef[k].imag * harm[k].imag
    return acc


@njit(cache=True)
def run_ticks(m, d, nticks, log_on, out):
    """Advance the run by ``nticks`` main cycles, writing logs/envelopes/events into ``out``.

    Parameters
    ----------
    m : SimModel
    d : SimData (modified in place)
    nticks : int
    log_on : bool
        Fill the full-rate ``out.log_*`` arrays (rows 0..nticks-1).
    out : BlockOut
    """
    dt = m.dt_s
    out.nevents[0] = 0
    out.nshape[0] = 0
    out.nenv[0] = 0
    ncell = m.cell_lam_re.shape[0]
    env_every = m.env_every_ticks
    shape_every = max(1, nticks // out.shape_tick.shape[0]) if out.shape_tick.shape[0] > 0 else 0
    fw_total = 0
    for q in range(d.fw_counters.shape[0]):
        fw_total += d.fw_counters[q]
    for kk in range(nticks):
        tick = d.tick[0]
        t = tick * dt
        # --- schedule: register set switches and faults
        while tick >= m.sw_tick[d.sw_pos[0]]:
            d.set_idx[0] = m.sw_set[d.sw_pos[0]]
            d.sw_pos[0] += 1
            _event(out, tick, E_STEP, d.set_idx[0], m.set_bias_a[d.set_idx[0]], d.counts)
        s = d.set_idx[0]
        i_b = m.set_bias_a[s]
        supply = m.supply_v
        lost = -1
        ctrl_off = False
        frag_on = False
        for f in range(m.fault_kind.shape[0]):
            if m.fault_tick0[f] <= tick < m.fault_tick1[f]:
                if tick == m.fault_tick0[f]:
                    _event(out, tick, E_FAULT, m.fault_kind[f], m.fault_value[f], d.counts)
                kind = m.fault_kind[f]
                if kind == mdl.F_SENSOR_LOST:
                    lost = m.fault_channel[f]
                elif kind == mdl.F_SUPPLY_DIP:
                    supply = m.fault_value[f]
                elif kind == mdl.F_UNBALANCE_JUMP:
                    frag_on = True
                else:
                    ctrl_off = True
        # --- 1. sense: ADC codes of position and current
        for ch in range(4):
            v = d.pos_next[ch]
            ic = d.cur_filt[ch]
            if m.noise_on:
                g1, g2 = _gauss_pair(d.rng)
                v += m.pos_noise_m * g1
                ic += m.cur_noise_a * g2
            code = int(round(v / m.pos_lsb_m))
            code = min(max(code, -32768), 32767)
            d.adc[ch] = 0 if ch == lost else code
            code = int(round(ic / m.cur_lsb_a))
            d.adc[4 + ch] = min(max(code, -32768), 32767)
        # --- 2. firmware (bit-exact fixed point, or the float reference for comparison)
        if m.float_ctrl:
            float_step(m.fregs[s], d.fw_fstate, d.adc, d.duty_f)
            for ch in range(4):
                d.duty[ch] = int(round(d.duty_f[ch]))
        else:
            fw_step(m.regs[s], d.fw_state, d.fw_counters, d.adc, d.duty)
            for ch in range(4):
                d.duty_f[ch] = d.duty[ch]
        if ctrl_off:
            for ch in range(4):
                d.duty[ch] = 0
                d.duty_f[ch] = 0.0
        # --- 3. amplifier and coils over this cycle
        l_h = m.set_coil_l_h[s]
        k_ind = m.set_coil_kind[s]
        means = d.cycle  # mean currents (0:4), ripple (4:8), mean voltages (8:12) of this cycle
        for ch in range(4):
            t_on = abs(d.duty_f[ch]) * dt / m.duty_counts_per_cycle
            t1 = m.window_start_s + 0.5 * (m.window_s - t_on)
            t2 = dt - t1 - t_on
            if m.inj_amp_v[ch] != 0.0:
                # U_d: a test voltage added to the set voltage before the PWM (paper 3.1)
                u_set = d.duty_f[ch] * supply / m.duty_counts_per_cycle + m.inj_amp_v[ch] * math.sin(m.inj_omega_rad_s * t)
                t_on = min(abs(u_set) / supply, m.window_s / dt) * dt
                t1 = m.window_start_s + 0.5 * (m.window_s - t_on)
                t2 = dt - t1 - t_on
                u_on = supply if u_set >= 0 else -supply
            else:
                u_on = supply if d.duty_f[ch] >= 0 else -supply
            e = k_ind * d.y[mdl.Y_AMB_V + ch]
            i_end, i_avg, i_lo, i_hi, y_end = pwm_coil(d.coil_i[ch], d.cur_filt[ch], u_on, t1, t_on, t2, e,
                                                       m.coil_r_ohm, l_h, m.aa_tau_s)
            means[ch] = i_avg
            means[4 + ch] = i_hi - i_lo
            means[8 + ch] = u_on * t_on / dt
            if log_on:
                out.log_f[kk, LF_IC, ch] = d.coil_i[ch]
                out.log_f[kk, LF_RIPPLE, ch] = i_hi - i_lo
                out.log_f[kk, LF_U, ch] = u_on * t_on / dt
            d.coil_i[ch] = i_end
            d.cur_filt[ch] = y_end
        # --- 4. forces at the midpoint
        w_mid, alpha, phi_mid = speed_phase(m, tick, t + 0.5 * dt)
        cnew = int(w_mid / m.cell_width_rad_s + 0.5)
        if cnew > ncell - 1:
            cnew = ncell - 1
        if cnew != d.cell[0]:
            _change_cell(m.cell_vd[d.cell[0]], m.cell_w[cnew], d.zr, d.zi, d.x_scratch)
            d.cell[0] = cnew
            _outputs(m.cell_czT_re[cnew], m.cell_czT_im[cnew], d.zr, d.zi, d.y)
        u = d.u
        for b in range(2):
            dx = d.y[mdl.Y_AMB + 2 * b] + 0.5 * dt * d.y[mdl.Y_AMB_V + 2 * b]
            dy = d.y[mdl.Y_AMB + 2 * b + 1] + 0.5 * dt * d.y[mdl.Y_AMB_V + 2 * b + 1]
            fx, fy, bmax = amb_force(m.amb_p, dx, dy, means[2 * b], means[2 * b + 1], i_b)
            u[mdl.U_AMB + 2 * b] = fx + m.k_ref_n_per_m * dx
            u[mdl.U_AMB + 2 * b + 1] = fy + m.k_ref_n_per_m * dy
            if bmax > d.stats[S_B + b]:
                d.stats[S_B + b] = bmax
            if bmax > m.bsat_count_t:
                d.counts[K_SAT_T + b] += 1
        c_phi = math.cos(phi_mid)
        s_phi = math.sin(phi_mid)
        u[mdl.U_UNB] = (w_mid * w_mid * c_phi + alpha * s_phi) * m.unbalance_scale
        u[mdl.U_UNB + 1] = (w_mid * w_mid * s_phi - alpha * c_phi) * m.unbalance_scale
        u[mdl.U_FRAG] = (w_mid * w_mid * c_phi + alpha * s_phi) if frag_on else 0.0
        u[mdl.U_FRAG + 1] = (w_mid * w_mid * s_phi - alpha * c_phi) if frag_on else 0.0
        # --- log the state at t_k (before the step)
        if log_on:
            for ch in range(4):
                out.log_adc[kk, ch] = d.adc[ch]
                out.log_adc[kk, 4 + ch] = d.adc[4 + ch]
                out.log_f[kk, LF_POS, ch] = d.adc[ch] * m.pos_lsb_m
                out.log_duty[kk, ch] = d.duty[ch]
            out.log_defl[kk, 0] = d.y[mdl.Y_CON]
            out.log_defl[kk, 1] = d.y[mdl.Y_CON + 1]
            for r in range(4):
                out.log_defl[kk, 2 + r] = d.y[mdl.Y_AMB + r]
            for r in range(4):
                out.log_defl[kk, 6 + r] = d.y[mdl.Y_CON + 2 + r]
            w_t, _, _ = speed_phase(m, tick, t)
            out.log_speed[kk, 0] = w_t
            out.log_speed[kk, 1] = i_b
        # --- statistics on t_k
        for loc in range(5):
            if loc == 0:
                a0 = mdl.Y_CON
            elif loc == 1:
                a0 = mdl.Y_AMB
            elif loc == 2:
                a0 = mdl.Y_AMB + 2
            elif loc == 3:
                a0 = mdl.Y_CON + 2
            else:
                a0 = mdl.Y_CON + 4
            rr = math.sqrt(d.y[a0] ** 2 + d.y[a0 + 1] ** 2)
            if not rr < m.abort_deflection_m:  # also catches NaN
                d.counts[K_ABORT] = tick + 1
            if rr > d.stats[S_DEFL + loc]:
                d.stats[S_DEFL + loc] = rr
            if rr > d.env_acc[2 + loc]:
                d.env_acc[2 + loc] = rr
        for ch in range(4):
            ia = abs(d.coil_i[ch])
            if ia > d.stats[S_IC + ch]:
                d.stats[S_IC + ch] = ia
            if ia > d.env_acc[7 + ch]:
                d.env_acc[7 + ch] = ia
            ua = abs(means[8 + ch])
            if ua > d.stats[S_U + ch]:
                d.stats[S_U + ch] = ua
            if ua > d.env_acc[11 + ch]:
                d.env_acc[11 + ch] = ua
            over = abs(means[ch]) > i_b
            if over:
                d.counts[K_ILIM_T + ch] += 1
                if d.flags[3 + ch] == 0:
                    d.counts[K_ILIM_ON + ch] += 1
                    _event(out, tick, E_CURRENT_LIMIT, ch, means[ch], d.counts)
            d.flags[3 + ch] = 1 if over else 0
            at_lim = abs(d.duty_f[ch]) >= m.duty_max
            if at_lim:
                d.counts[K_ULIM_T + ch] += 1
                if d.flags[7 + ch] == 0:
                    _event(out, tick, E_VOLTAGE_LIMIT, ch, means[8 + ch], d.counts)
            d.flags[7 + ch] = 1 if at_lim else 0
        # --- 5. integrate the mechanics exactly over the tick (contact forces implicit, below)
        c = d.cell[0]
        lr = m.cell_lam_re[c]
        li = m.cell_lam_im[c]
        bzr = m.cell_bzT_re[c]
        bzi = m.cell_bzT_im[c]
        zr = d.zr
        zi = d.zi
        for j in range(zr.shape[0]):
            tr = lr[j] * zr[j] - li[j] * zi[j]
            zi[j] = lr[j] * zi[j] + li[j] * zr[j]
            zr[j] = tr
        for r in range(4):
            _add_input(bzr, bzi, mdl.U_AMB + r, u[mdl.U_AMB + r], zr, zi)
        _add_input(bzr, bzi, mdl.U_UNB, u[mdl.U_UNB], zr, zi)
        _add_input(bzr, bzi, mdl.U_UNB + 1, u[mdl.U_UNB + 1], zr, zi)
        if frag_on:
            _add_input(bzr, bzi, mdl.U_FRAG, u[mdl.U_FRAG], zr, zi)
            _add_input(bzr, bzi, mdl.U_FRAG + 1, u[mdl.U_FRAG + 1], zr, zi)
        if contact_forces(m.cell_czT_re[c], m.cell_czT_im[c], m.cell_hcon[c], d.y, zr, zi, u, d.con_scratch,
                          d.race_omega, m.con_gap_m, m.con_radius_m, m.con_race_inertia, m.con_k, m.con_c,
                          m.con_mu, w_mid, dt):
            for r in range(mdl.U_CONTACT, mdl.U_CONTACT + 6):
                _add_input(bzr, bzi, r, u[r], zr, zi)
        for j in range(3):
            on = u[mdl.U_CONTACT + 2 * j] != 0.0 or u[mdl.U_CONTACT + 2 * j + 1] != 0.0
            if on:
                d.counts[K_CON_T + j] += 1
                if d.flags[j] == 0:
                    d.counts[K_CON_ON + j] += 1
                    _event(out, tick, E_CONTACT, j, math.hypot(u[mdl.U_CONTACT + 2 * j], u[mdl.U_CONTACT + 2 * j + 1]),
                           d.counts)
            d.flags[j] = 1 if on else 0
        d.tick[0] = tick + 1
        # --- 6. outputs at t_{k+1}, sensor chain, synchronous response
        _outputs(m.cell_czT_re[d.cell[0]], m.cell_czT_im[d.cell[0]], d.zr, d.zi, d.y)
        w1, _, phi1 = speed_phase(m, tick + 1, t + dt)
        harmonics(phi1, d.harm)
        for ch in range(4):
            q_new = d.y[mdl.Y_SEN + ch] + runout(m.runout[ch], d.harm)
            d.pos_next[ch] = sensor_step(m, d.sen_s[ch], d.sen_in[ch], q_new)
            d.sen_in[ch] = q_new
        b = int(w1 / m.sync_bin_width_rad_s)
        if b < m.nsync:
            e = complex(math.cos(phi1), -math.sin(phi1))
            d.sync_acc[0, b] += complex(d.y[mdl.Y_SEN], d.y[mdl.Y_SEN + 1]) * e
            d.sync_acc[1, b] += complex(d.y[mdl.Y_SEN + 2], d.y[mdl.Y_SEN + 3]) * e
            d.sync_acc[2, b] += complex(d.y[mdl.Y_CON + 4], d.y[mdl.Y_CON + 5]) * e
            d.sync_n[b] += 1
        # fixed-point overflow events (any counter moved this tick)
        tot = 0
        for q in range(d.fw_counters.shape[0]):
            tot += d.fw_counters[q]
        # (one event per episode: a tick whose counters move after a quiet tick)
        if tot != fw_total:
            if d.flags[11] == 0:
                _event(out, tick, E_OVERFLOW, -1, float(tot - fw_total), d.counts)
            d.flags[11] = 1
            fw_total = tot
        else:
            d.flags[11] = 0
        # envelope window and shape snapshots
        if (tick + 1) % env_every == 0:
            j = out.nenv[0]
            if j < out.env.shape[0]:
                out.env[j, 0] = (tick + 1) * dt
                out.env[j, 1] = w1
                for r in range(2, ENV_COLS):
                    out.env[j, r] = d.env_acc[r]
                out.nenv[0] = j + 1
            for r in range(ENV_COLS):
                d.env_acc[r] = 0.0
        if shape_every > 0 and (kk + 1) % shape_every == 0:
            j = out.nshape[0]
            if j < out.shape_tick.shape[0]:
                vd = m.cell_vd[d.cell[0]]
                for r in range(m.n_xi):
                    acc = 0.0
                    for jj in range(vd.shape[1]):
                        acc += vd[r, jj].real * d.zr[jj] - vd[r, jj].imag * d.zi[jj]
                    out.shape_xi[j, r] = acc
                out.shape_tick[j] = tick + 1
                out.nshape[0] = j + 1
        if d.counts[K_ABORT] > 0:
            break
