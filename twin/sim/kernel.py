"""The 40 kHz kernel: one main cycle of the FPGA per tick, numba-compiled.

Order of one tick ``k`` (time ``t_k = k dt``), as in the hardware's main cycle
(paper Section 2.2):

1. **sense**: the ADC samples the position chain's output (the chain's value
   at ``t_k - 14.3 us``, computed exactly last tick) and the anti-aliased
   control current; white noise; quantisation to the firmware's int16 codes.
2. **firmware**: ``firmware_model.fw_step`` (or an external controller,
   ``twin.sim.extctrl``, e.g. the RTL) turns the codes into duty codes; with
   ``m.exc_on`` the excitation row ``tick % n_exc`` of ``m.exc_codes`` is first
   written into its test-signal registers (DATAPATH.md step 0), as a rig's host
   writes its FPGA's registers between main cycles.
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
6. **outputs**, sensor chain update (relative position plus target runout),
   synchronous response, statistics, logging.

Bias and trips: each bearing has its own bias amplifier and its own bias (a set
may give the lower bearing a bias of its own). A controller switch starts each
bias amplifier's slew to its bearing's bias in the new set (``+-U_supply`` across
the bias winding, ~1.5 ms for 7.6 -> 4.3 A; :func:`twin.sim.parts.bias_slew_start`)
and moves the state to the speed cells built with those biases' ``k_x``. Each
bearing's coil inductance, back-EMF constant, network force and current limit
``|I_c| > I_B`` are those of its own bias. A ``controller_off`` fault is an
amplifier trip: all bridges open, control currents freewheel into the DC link
(:func:`twin.sim.parts.trip_coil`, ``tau = L/R`` = 35 ms towards ``-U/R``,
zero after ``tau ln(1 + R |I| / U)``, < 0.5 ms), the bias windings likewise
(2.2 ms from 4.3 A), the rotor falls into the catchers, and the controller is
held in reset; when the fault ends the firmware restarts from its reset state
and the bias slews back up.

All arrays come preallocated; nothing is allocated per tick.

Where the time goes (``python -m twin.sim.tickprofile``: the cycle counter read
between the steps below; hold_15k at 15,000 rpm, 0.6-0.7 us per tick on an idle
core of the 2-core development box, up to twice that while other jobs share the
host), in shares of a tick: the AMB network 21 % (both bearings in one call,
their first passes side by side; two square roots and a division per pole and
pass, four poles per vector instruction), the firmware 15 %, the PWM coils 12 %
(each duty code's two exponentials looked up; three segments with divisions),
speed profile, runout harmonics and sensor chains 10 %, the output projection 8 %
(18 rows x 28 complex modal states, four rows per vector instruction:
:mod:`twin.sim.modalvec`), the noise 8 % (8 normals: the polar method's
logarithms), then the modal update (four states per instruction), statistics,
the synchronous response and the unbalance's sine and cosine 3 % each. Each step
keeps its operations in the order that gives the bits of earlier runs; what would
be faster changes the round-off (single precision, trigonometric recurrences, a
faster normal generator). Things that cost most before are gone: atomic reference
counting of arrays read from the tuples (40 % of a tick; now locals, compiled
without reference counting), three network passes per bearing (now one, the last
Newton step extrapolated) and the projection's sums kept in memory (a fifth of a
tick; now in vector registers).
"""
from __future__ import annotations

import math
from pathlib import Path

from numba import njit
from numba.core.options import DefaultOptions

import firmware_model
from firmware_model.kernel import fw_step
from firmware_model.reference_float import float_step
from twin.jitcache import invalidate_if_changed
from twin.magnetics.network import amb_force_pair
from twin.magnetics.simd import sqrt4
from twin.sim import model as mdl
from twin.sim.contact import contact_candidates, contact_forces
from twin.sim.extctrl import EXT_STOP, EXT_TRIP, call_controller
from twin.sim.modalvec import advance
from twin.sim.state import (DEFL_ROWS, ENV_COLS, E_CONTACT, E_CURRENT_LIMIT, E_FAULT, E_OVERFLOW, E_STEP, E_VOLTAGE_LIMIT,
                            K_ABORT, K_CON_ON, K_EXT_STOP, K_CON_T, K_ILIM_ON, K_ILIM_T, K_SAT_T, K_ULIM_T, LF_IC, LF_POS,
                            LF_RIPPLE, LF_U, METER_EVERY, S_B, S_DEFL, S_IC, S_U, _add_input, _change_cell,
                            _event, _load_set, _outputs, _write_test_signals)
from firmware_model.regmap import R_ANGLE
from twin.sim.parts import (adc_codes, bias_slew_start, bias_slew_step, centred_decays, centred_decays_of,
                            encoder_word, gauss_pairs, harmonics, profile_at, pwm_coil, runout, sensor_step,
                            trip_coil)

# The tick loop compiled without reference counting: arrays that numba's inliner
# hands to helpers otherwise get an atomic incref/decref pair per use, ~20 % of a
# tick even with every array hoisted into a local. Safe here because the kernel
# allocates nothing and every array it touches is owned by the caller's tuples for
# the whole call. ``_nrt`` is numba's own (underscore) option; without it the
# kernel compiles as usual, only slower.
_NO_REFCOUNT = {"_nrt": False} if hasattr(DefaultOptions, "_nrt") else {}

# the tick loop inlines these modules: recompile it when one of them changes
_HERE = Path(__file__).resolve().parent
_FW = Path(firmware_model.__file__).resolve().parent
invalidate_if_changed(__file__, [str(f) for f in (
    _FW / "kernel.py", _FW / "fixed.py", _FW / "formats.py", _FW / "regmap.py", _FW / "reference_float.py",
    _HERE.parent / "magnetics" / "network.py", _HERE.parent / "magnetics" / "spec.py",
    _HERE.parent / "magnetics" / "simd.py", _HERE / "contact.py", _HERE / "modalvec.py", _HERE / "model.py",
    _HERE / "parts.py", _HERE / "state.py", _HERE / "extctrl.py")])


# Two rarely taken paths are compiled as calls, not inlined into the tick loop: the float64 reference
# controller (only with --float-controller) and the contact forces (only when a contact can be near).
# Inlined, they made the tick loop's cold compile 85.0 s CPU instead of 76.8 s; the loop's results are
# the same to the bit (no fast-math: the same operations in the same order).
@njit(cache=True, nogil=True, **_NO_REFCOUNT)
def _float_step_call(fregs, fstate, adc, duty_f):
    float_step(fregs, fstate, adc, duty_f)


@njit(cache=True, nogil=True, **_NO_REFCOUNT)
def _contact_forces_call(czT_re, czT_im, H, y, zr, zi, u, cs, race_omega, gaps, radius, race_inertia, k_c, c_c, mu,
                         omega, dt):
    return contact_forces(czT_re, czT_im, H, y, zr, zi, u, cs, race_omega, gaps, radius, race_inertia, k_c, c_c, mu,
                          omega, dt)


# The firmware step, too, is a call: compiled apart from the loop, it cut the cold compile of a first run
# from 87.2 to 74.0 s CPU (side by side, load 6.5-7.6) with the same results to the bit and no measurable
# change of the CPU time per tick (twin bench, four alternating pairs: 1.82-2.16 us against 1.93-2.10 us).
@njit(cache=True, nogil=True, **_NO_REFCOUNT)
def _fw_step_call(regs, state, counters, adc, duty):
    fw_step(regs, state, counters, adc, duty)


# Compiled as calls too: the AMB network of both bearings (inlined, its 20 nested helpers were a fifth of the
# tick loop's compile) and the rarely taken bias slew start and tripped-bridge coil. The same operations in the
# same order: the same results to the bit.
@njit(cache=True, nogil=True, **_NO_REFCOUNT)
def _amb_force_pair_call(p, dx0, dy0, icx0, icy0, ib0, dx1, dy1, icx1, icy1, ib1):
    return amb_force_pair(p, dx0, dy0, icx0, icy0, ib0, dx1, dy1, icx1, icy1, ib1)


@njit(cache=True, nogil=True, **_NO_REFCOUNT)
def _bias_slew_start_call(bias, tick, i_to, u_supply, r_ohm, psi_grid_a, psi_v_s):
    bias_slew_start(bias, tick, i_to, u_supply, r_ohm, psi_grid_a, psi_v_s)


@njit(cache=True, nogil=True, **_NO_REFCOUNT)
def _trip_coil_call(i0, y0, e_emf, u_supply, r_ohm, l_h, dt, tau_f):
    return trip_coil(i0, y0, e_emf, u_supply, r_ohm, l_h, dt, tau_f)


@njit(cache=True, nogil=True, **_NO_REFCOUNT)
def run_ticks(m, d, nticks, log_on, out):
    """Advance the run by ``nticks`` main cycles, writing logs/envelopes/events into ``out``.

    Every array the loop touches is taken out of the tuples into a local first
    (with reference counting, reading an array field of a tuple inside the loop
    cost an atomic update per access: ~40 % of the time per tick).

    Parameters
    ----------
    m : SimModel
    d : SimData (modified in place)
    nticks : int
    log_on : bool
        Fill the full-rate ``out.log_*`` arrays (rows 0..nticks-1).
    out : BlockOut
        With ``out.meter`` rows for the block, also the rotor-loss meter's samples (every
        ``METER_EVERY``-th tick; :mod:`twin.thermal.rotorloss`).

    ``nogil``: the loop runs without Python's lock, so independent runs on threads advance in
    parallel (``twin bench --lanes``); it touches only the arrays of its own ``m``, ``d`` and ``out``.
    """
    dt = m.dt_s
    # --- model arrays and scalars
    seg_tick0, seg_omega0, seg_alpha, seg_phi0 = m.seg_tick0, m.seg_omega0, m.seg_alpha, m.seg_phi0
    sw_tick, sw_set, set_bias_a = m.sw_tick, m.sw_set, m.set_bias_a
    set_coil_l_h, set_coil_kind = m.set_coil_l_h, m.set_coil_kind
    fault_kind, fault_tick0, fault_tick1 = m.fault_kind, m.fault_tick0, m.fault_tick1
    fault_channel, fault_value = m.fault_channel, m.fault_value
    inj_amp_v, amb_p, runout_re, runout_im = m.inj_amp_v, m.amb_p, m.runout_re, m.runout_im
    sen_t, sen_d = m.sen_t, m.sen_d
    con_gap, con_radius, con_inertia = m.con_gap_m, m.con_radius_m, m.con_race_inertia
    noise_on, pos_noise, cur_noise = m.noise_on, m.pos_noise_m, m.cur_noise_a
    pos_lsb, cur_lsb = m.pos_lsb_m, m.cur_lsb_a
    counts_per_cycle, duty_max = m.duty_counts_per_cycle, m.duty_max
    window_start, window = m.window_start_s, m.window_s
    r_coil, tau_aa = m.coil_r_ohm, m.aa_tau_s
    growth = m.set_pulse_growth
    bank_first, bank_lo, bank_n, bank_k_ref, set_bank = m.bank_first, m.bank_lo, m.bank_n, m.bank_k_ref, m.set_bank
    bias_r, psi_grid, psi_b = m.bias_r_ohm, m.bias_psi_grid_a, m.bias_psi_v_s
    sync_rows = m.sync_rows
    float_ctrl = m.float_ctrl
    env_every = m.env_every_ticks
    abort_m = m.abort_deflection_m
    # --- state arrays
    zr, zi, y, u = d.zr, d.zi, d.y, d.u
    coil_i, cur_filt, sen_s, sen_in, pos_next = d.coil_i, d.cur_filt, d.sen_s, d.sen_in, d.pos_next
    fw_state, fw_counters, fw_fstate = d.fw_state, d.fw_counters, d.fw_fstate
    adc, duty, duty_f, means = d.adc, d.duty, d.duty_f, d.cycle
    rng, gauss, flags, stats, counts = d.rng, d.gauss, d.flags, d.stats, d.counts
    sync_acc, sync_n, env_acc, harm, runout_m = d.sync_acc, d.sync_n, d.env_acc, d.harm, d.runout_m
    race_omega, con_scratch = d.race_omega, d.con_scratch
    bias, trip = d.bias, d.trip
    # an external controller (twin.sim.extctrl; the RTL under Verilator, the HIL port) in place of fw_step;
    # ext_ctrl[2] its last return code (bit 0: watchdog trip, bit 1: stop the run)
    ext_fn, ext_h = d.ext_ctrl[0], d.ext_ctrl[1]
    ext_rc = d.ext_ctrl[2]
    # --- block outputs
    events, nevents = out.events, out.nevents
    log_adc, log_f, log_defl, log_duty, log_speed = out.log_adc, out.log_f, out.log_defl, out.log_duty, out.log_speed
    env_out, shape_xi, shape_tick = out.env, out.shape_xi, out.shape_tick
    met = out.meter
    met_on = met.shape[0] * METER_EVERY >= nticks
    nevents[0] = 0
    out.nshape[0] = 0
    out.nenv[0] = 0
    nenv = 0
    nshape = 0
    shape_every = max(1, nticks // shape_tick.shape[0]) if shape_tick.shape[0] > 0 else 0
    fw_total = 0
    for q in range(fw_counters.shape[0]):
        fw_total += fw_counters[q]
    # views of the current speed cell and register set, renewed only when they change
    c = d.cell[0]
    lr, li = m.cell_lam_re[c], m.cell_lam_im[c]
    bzr, bzi = m.cell_bzT_re[c], m.cell_bzT_im[c]
    czr, czi = m.cell_czT_re[c], m.cell_czT_im[c]
    hcon = m.cell_hcon[c]
    s = d.set_idx[0]
    sw_pos = d.sw_pos[0]
    fw_regs, fw_fregs = d.fw_regs, d.fw_fregs
    _load_set(m.regs[s], m.fregs[s], fw_regs, fw_fregs)
    edge = m.set_pwm_edge[s]
    exc_on, exc = m.exc_on, m.exc_codes
    bank = set_bank[s]
    k_ref = bank_k_ref[bank]        # (2,) upper, lower
    tick = d.tick[0]
    for kk in range(nticks):
        t = tick * dt
        # --- schedule: register set switches and faults
        supply = m.supply_v
        while tick >= sw_tick[sw_pos]:
            s = sw_set[sw_pos]
            sw_pos += 1
            _load_set(m.regs[s], m.fregs[s], fw_regs, fw_fregs)
            edge = m.set_pwm_edge[s]
            _event(events, nevents, tick, E_STEP, s, set_bias_a[s, 0], counts)
            if trip[0] == 0:
                for b in range(2):
                    _bias_slew_start_call(bias[b], tick, set_bias_a[s, b], supply, bias_r, psi_grid, psi_b)
        lost = -1
        ctrl_off = False
        frag_on = False
        for f in range(fault_kind.shape[0]):
            if fault_tick0[f] <= tick < fault_tick1[f]:
                if tick == fault_tick0[f]:
                    _event(events, nevents, tick, E_FAULT, fault_kind[f], fault_value[f], counts)
                kind = fault_kind[f]
                if kind == mdl.F_SENSOR_LOST:
                    lost = fault_channel[f]
                elif kind == mdl.F_SUPPLY_DIP:
                    supply = fault_value[f]
                elif kind == mdl.F_UNBALANCE_JUMP:
                    frag_on = True
                else:
                    ctrl_off = True
        if ext_rc & EXT_TRIP:
            # the external controller's watchdog has tripped the amplifier (twin.sim.extctrl)
            if trip[0] == 0:
                _event(events, nevents, tick, E_FAULT, mdl.F_WATCHDOG, 0.0, counts)
            ctrl_off = True
        # --- amplifier trip (controller_off) and restart: the bias amplifiers follow (parts.bias_slew_start)
        if ctrl_off and trip[0] == 0:
            trip[0] = 1
            for b in range(2):
                _bias_slew_start_call(bias[b], tick, 0.0, supply, bias_r, psi_grid, psi_b)
        elif trip[0] == 1 and not ctrl_off:
            trip[0] = 0
            for b in range(2):
                _bias_slew_start_call(bias[b], tick, set_bias_a[s, b], supply, bias_r, psi_grid, psi_b)
        # each bearing's bias at t_k (bias[b, 0]; stepped only while it slews)
        for b in range(2):
            if bias[b, 0] != bias[b, 2]:
                bias_slew_step(bias[b], tick, dt)
        i_bu = bias[0, 0]
        i_bl = bias[1, 0]
        # --- the rotor-loss meter's sample of t_k (the values the log rows hold), every METER_EVERY-th tick
        if met_on and kk % METER_EVERY == 0:
            jm = kk // METER_EVERY
            for ch in range(4):
                met[jm, ch] = coil_i[ch]
                met[jm, 4 + ch] = y[mdl.Y_AMB + ch]
            w_t, _, _ = profile_at(seg_tick0, seg_omega0, seg_alpha, seg_phi0, dt, tick, t)
            met[jm, 8] = w_t
            met[jm, 9] = i_bu
            met[jm, 10] = i_bl
        # --- 1. sense: ADC codes of position and current
        if noise_on:
            gauss_pairs(rng, gauss)
        adc_codes(pos_next, cur_filt, gauss, noise_on, pos_noise, cur_noise, pos_lsb, cur_lsb, lost, adc)
        # --- 2. firmware (bit-exact fixed point, or the float reference for comparison), with
        # the excitation written into its test-signal registers
        if exc_on:
            _write_test_signals(exc, tick % exc.shape[0], fw_regs, fw_fregs)
        # the drive encoder's angle word (latency and resolution of the rig's [encoder]) into the angle register
        _, _, phi_enc = profile_at(seg_tick0, seg_omega0, seg_alpha, seg_phi0, dt, tick, t - m.enc_delay_s)
        fw_regs[R_ANGLE] = encoder_word(phi_enc, m.enc_bits)
        fw_fregs[R_ANGLE] = fw_regs[R_ANGLE]
        if ctrl_off:
            # tripped: the controller is held in reset (a restart starts from the reset state)
            for q in range(fw_state.shape[0]):
                fw_state[q] = 0
                fw_fstate[q] = 0.0
            for ch in range(4):
                duty[ch] = 0
                duty_f[ch] = 0.0
            if ext_fn != 0:
                ext_rc = call_controller(ext_fn, ext_h, 1, fw_regs.ctypes.data, adc.ctypes.data, duty.ctypes.data,
                                         fw_counters.ctypes.data)
        elif ext_fn != 0:
            ext_rc = call_controller(ext_fn, ext_h, 0, fw_regs.ctypes.data, adc.ctypes.data, duty.ctypes.data,
                                     fw_counters.ctypes.data)
            for ch in range(4):
                duty_f[ch] = duty[ch]
        elif float_ctrl:
            _float_step_call(fw_fregs, fw_fstate, adc, duty_f)
            for ch in range(4):
                duty[ch] = int(round(duty_f[ch]))
        else:
            _fw_step_call(fw_regs, fw_state, fw_counters, adc, duty)
            for ch in range(4):
                duty_f[ch] = duty[ch]
        # --- 3. amplifier and coils over this cycle: means holds the mean currents (0:4),
        # ripples (4:8) and mean voltages (8:12) of this cycle
        coil_lh = set_coil_l_h[s]
        coil_kind = set_coil_kind[s]
        for ch in range(4):
            l_h = coil_lh[ch >> 1]
            k_ind = coil_kind[ch >> 1]
            if ctrl_off:
                # tripped bridge: the coil current freewheels into the DC link (parts.trip_coil)
                i_end, i_avg, u_avg, y_end = _trip_coil_call(coil_i[ch], cur_filt[ch], k_ind * y[mdl.Y_AMB_V + ch],
                                                             supply, r_coil, l_h, dt, tau_aa)
                means[ch] = i_avg
                means[4 + ch] = abs(i_end - coil_i[ch])
                means[8 + ch] = u_avg
                if log_on:
                    log_f[kk, LF_IC, ch] = coil_i[ch]
                    log_f[kk, LF_RIPPLE, ch] = means[4 + ch]
                    log_f[kk, LF_U, ch] = u_avg
                coil_i[ch] = i_end
                cur_filt[ch] = y_end
                continue
            if inj_amp_v[ch] != 0.0:
                # U_d: a test voltage added to the set voltage before the PWM (paper 3.1)
                u_set = duty_f[ch] * supply / counts_per_cycle + inj_amp_v[ch] * math.sin(m.inj_omega_rad_s * t)
                t_on = min(abs(u_set) / supply, window / dt) * dt
                u_on = supply if u_set >= 0 else -supply
                decay = centred_decays(t_on, edge[ch >> 1], r_coil, l_h, tau_aa)
            else:
                t_on = abs(duty_f[ch]) * dt / counts_per_cycle
                u_on = supply if duty_f[ch] >= 0 else -supply
                code = abs(duty[ch])
                if float_ctrl or code > duty_max:
                    # a duty between codes (the float reference) or beyond the amplifier's table
                    decay = centred_decays(t_on, edge[ch >> 1], r_coil, l_h, tau_aa)
                else:
                    # the duty code's two exponentials, looked up (parts.pulse_growth_table: the same bits)
                    g = growth[s, ch >> 1, code]
                    decay = centred_decays_of(g[0], g[1], g[2], g[3], edge[ch >> 1])
            t1 = window_start + 0.5 * (window - t_on)
            t2 = dt - t1 - t_on
            e = k_ind * y[mdl.Y_AMB_V + ch]
            i_end, i_avg, i_lo, i_hi, y_end = pwm_coil(coil_i[ch], cur_filt[ch], u_on, t1, t_on, t2, e,
                                                       r_coil, l_h, tau_aa, decay)
            means[ch] = i_avg
            means[4 + ch] = i_hi - i_lo
            means[8 + ch] = u_on * t_on / dt
            if log_on:
                log_f[kk, LF_IC, ch] = coil_i[ch]
                log_f[kk, LF_RIPPLE, ch] = i_hi - i_lo
                log_f[kk, LF_U, ch] = u_on * t_on / dt
            coil_i[ch] = i_end
            cur_filt[ch] = y_end
        # --- 4. forces at the midpoint
        w_mid, alpha, phi_mid = profile_at(seg_tick0, seg_omega0, seg_alpha, seg_phi0, dt, tick, t + 0.5 * dt)
        nb = set_bank[s]
        cnew = int(w_mid / m.cell_width_rad_s + 0.5) - bank_lo[nb]
        if cnew > bank_n[nb] - 1:
            cnew = bank_n[nb] - 1
        if cnew < 0:
            cnew = 0
        cnew += bank_first[nb]
        if nb != bank:
            bank = nb
            k_ref = bank_k_ref[bank]
        if cnew != c:
            _change_cell(m.cell_vd[c], m.cell_w[cnew], zr, zi, d.x_scratch)
            c = cnew
            lr, li = m.cell_lam_re[c], m.cell_lam_im[c]
            bzr, bzi = m.cell_bzT_re[c], m.cell_bzT_im[c]
            czr, czi = m.cell_czT_re[c], m.cell_czT_im[c]
            hcon = m.cell_hcon[c]
            _outputs(czr, czi, zr, zi, y)
        dx0 = y[mdl.Y_AMB] + 0.5 * dt * y[mdl.Y_AMB_V]
        dy0 = y[mdl.Y_AMB + 1] + 0.5 * dt * y[mdl.Y_AMB_V + 1]
        dx1 = y[mdl.Y_AMB + 2] + 0.5 * dt * y[mdl.Y_AMB_V + 2]
        dy1 = y[mdl.Y_AMB + 3] + 0.5 * dt * y[mdl.Y_AMB_V + 3]
        fx0, fy0, bmax0, fx1, fy1, bmax1 = _amb_force_pair_call(amb_p, dx0, dy0, means[0], means[1], bias[0, 0],
                                                                dx1, dy1, means[2], means[3], bias[1, 0])
        u[mdl.U_AMB] = fx0 + k_ref[0] * dx0
        u[mdl.U_AMB + 1] = fy0 + k_ref[0] * dy0
        u[mdl.U_AMB + 2] = fx1 + k_ref[1] * dx1
        u[mdl.U_AMB + 3] = fy1 + k_ref[1] * dy1
        for b in range(2):
            bmax = bmax0 if b == 0 else bmax1
            if bmax > stats[S_B + b]:
                stats[S_B + b] = bmax
            if bmax > m.bsat_count_t:
                counts[K_SAT_T + b] += 1
        c_phi = math.cos(phi_mid)
        s_phi = math.sin(phi_mid)
        ua = w_mid * w_mid * c_phi + alpha * s_phi
        ub = w_mid * w_mid * s_phi - alpha * c_phi
        u[mdl.U_UNB] = ua * m.unbalance_scale
        u[mdl.U_UNB + 1] = ub * m.unbalance_scale
        u[mdl.U_FRAG] = ua if frag_on else 0.0
        u[mdl.U_FRAG + 1] = ub if frag_on else 0.0
        # --- log the state at t_k (before the step)
        if log_on:
            for ch in range(4):
                log_adc[kk, ch] = adc[ch]
                log_adc[kk, 4 + ch] = adc[4 + ch]
                log_f[kk, LF_POS, ch] = adc[ch] * pos_lsb
                log_duty[kk, ch] = duty[ch]
            log_defl[kk, 0] = y[mdl.Y_CON]
            log_defl[kk, 1] = y[mdl.Y_CON + 1]
            for r in range(4):
                log_defl[kk, 2 + r] = y[mdl.Y_AMB + r]
            for r in range(4):
                log_defl[kk, 6 + r] = y[mdl.Y_CON + 2 + r]
            w_t, _, _ = profile_at(seg_tick0, seg_omega0, seg_alpha, seg_phi0, dt, tick, t)
            log_speed[kk, 0] = w_t
            log_speed[kk, 1] = i_bu
            log_speed[kk, 2] = i_bl
        # --- statistics on t_k
        # the five radii, four square roots in one instruction (the same bits)
        r4 = sqrt4(y[DEFL_ROWS[0]] ** 2 + y[DEFL_ROWS[0] + 1] ** 2, y[DEFL_ROWS[1]] ** 2 + y[DEFL_ROWS[1] + 1] ** 2,
                   y[DEFL_ROWS[2]] ** 2 + y[DEFL_ROWS[2] + 1] ** 2, y[DEFL_ROWS[3]] ** 2 + y[DEFL_ROWS[3] + 1] ** 2)
        r_last = math.sqrt(y[DEFL_ROWS[4]] ** 2 + y[DEFL_ROWS[4] + 1] ** 2)
        for loc in range(5):
            rr = r4[loc] if loc < 4 else r_last
            if not rr < abort_m:  # also catches NaN
                counts[K_ABORT] = tick + 1
            if rr > stats[S_DEFL + loc]:
                stats[S_DEFL + loc] = rr
            if rr > env_acc[2 + loc]:
                env_acc[2 + loc] = rr
        for ch in range(4):
            ia = abs(coil_i[ch])
            if ia > stats[S_IC + ch]:
                stats[S_IC + ch] = ia
            if ia > env_acc[7 + ch]:
                env_acc[7 + ch] = ia
            uabs = abs(means[8 + ch])
            if uabs > stats[S_U + ch]:
                stats[S_U + ch] = uabs
            if uabs > env_acc[11 + ch]:
                env_acc[11 + ch] = uabs
            over = abs(means[ch]) > bias[ch >> 1, 0] and not ctrl_off
            if over:
                counts[K_ILIM_T + ch] += 1
                if flags[3 + ch] == 0:
                    counts[K_ILIM_ON + ch] += 1
                    _event(events, nevents, tick, E_CURRENT_LIMIT, ch, means[ch], counts)
            flags[3 + ch] = 1 if over else 0
            at_lim = abs(duty_f[ch]) >= duty_max
            if at_lim:
                counts[K_ULIM_T + ch] += 1
                if flags[7 + ch] == 0:
                    _event(events, nevents, tick, E_VOLTAGE_LIMIT, ch, means[8 + ch], counts)
            flags[7 + ch] = 1 if at_lim else 0
        # --- 5. integrate the mechanics exactly over the tick (contact forces implicit, below)
        near = contact_candidates(czr, czi, zr, zi, y, u, con_scratch, con_gap, dt)
        # z <- e^{lambda dt} z + bz u for the inputs held every tick, four states per vector instruction
        advance(lr, li, bzr, bzi, zr, zi, (mdl.U_AMB, mdl.U_AMB + 1, mdl.U_AMB + 2, mdl.U_AMB + 3, mdl.U_UNB, mdl.U_UNB + 1),
                (u[mdl.U_AMB], u[mdl.U_AMB + 1], u[mdl.U_AMB + 2], u[mdl.U_AMB + 3], u[mdl.U_UNB], u[mdl.U_UNB + 1]))
        if frag_on:
            _add_input(bzr, bzi, mdl.U_FRAG, u[mdl.U_FRAG], zr, zi)
            _add_input(bzr, bzi, mdl.U_FRAG + 1, u[mdl.U_FRAG + 1], zr, zi)
        if near and _contact_forces_call(czr, czi, hcon, y, zr, zi, u, con_scratch, race_omega, con_gap, con_radius,
                                         con_inertia, m.con_k, m.con_c, m.con_mu, w_mid, dt):
            for r in range(mdl.U_CONTACT, mdl.U_CONTACT + 6):
                _add_input(bzr, bzi, r, u[r], zr, zi)
        for j in range(3):
            on = u[mdl.U_CONTACT + 2 * j] != 0.0 or u[mdl.U_CONTACT + 2 * j + 1] != 0.0
            if on:
                counts[K_CON_T + j] += 1
                if flags[j] == 0:
                    counts[K_CON_ON + j] += 1
                    _event(events, nevents, tick, E_CONTACT, j,
                           math.hypot(u[mdl.U_CONTACT + 2 * j], u[mdl.U_CONTACT + 2 * j + 1]), counts)
            flags[j] = 1 if on else 0
        tick += 1
        # --- 6. outputs at t_{k+1}, sensor chain, synchronous response
        _outputs(czr, czi, zr, zi, y)
        w1, _, phi1 = profile_at(seg_tick0, seg_omega0, seg_alpha, seg_phi0, dt, tick, t + dt)
        c1 = math.cos(phi1)
        s1 = math.sin(phi1)
        harmonics(c1, s1, harm)
        runout(runout_re, runout_im, harm, runout_m)
        for ch in range(4):
            q_new = y[mdl.Y_SEN + ch] + runout_m[ch]
            pos_next[ch] = sensor_step(sen_t, sen_d, sen_s, ch, sen_in[ch], q_new)
            sen_in[ch] = q_new
        b = int(w1 / m.sync_bin_width_rad_s)
        if b < m.nsync:
            rot = complex(c1, -s1)
            for r in range(sync_rows.shape[0]):
                sync_acc[r, b] += complex(y[sync_rows[r]], y[sync_rows[r] + 1]) * rot
            sync_n[b] += 1
        # fixed-point overflow events (any counter moved this tick)
        tot = 0
        for q in range(fw_counters.shape[0]):
            tot += fw_counters[q]
        # (one event per episode: a tick whose counters move after a quiet tick)
        if tot != fw_total:
            if flags[11] == 0:
                _event(events, nevents, tick - 1, E_OVERFLOW, -1, float(tot - fw_total), counts)
            flags[11] = 1
            fw_total = tot
        else:
            flags[11] = 0
        # envelope window and shape snapshots
        if tick % env_every == 0:
            if nenv < env_out.shape[0]:
                env_out[nenv, 0] = tick * dt
                env_out[nenv, 1] = w1
                for r in range(2, ENV_COLS):
                    env_out[nenv, r] = env_acc[r]
                nenv += 1
            for r in range(ENV_COLS):
                env_acc[r] = 0.0
        if shape_every > 0 and (kk + 1) % shape_every == 0:
            if nshape < shape_tick.shape[0]:
                vd = m.cell_vd[c]
                for r in range(m.n_xi):
                    acc = 0.0
                    for jj in range(vd.shape[1]):
                        acc += vd[r, jj].real * zr[jj] - vd[r, jj].imag * zi[jj]
                    shape_xi[nshape, r] = acc
                shape_tick[nshape] = tick
                nshape += 1
        if ext_rc & EXT_STOP and counts[K_EXT_STOP] == 0:
            counts[K_EXT_STOP] = tick
        if counts[K_ABORT] > 0 or counts[K_EXT_STOP] > 0:
            break
    d.ext_ctrl[2] = ext_rc
    d.tick[0] = tick
    d.cell[0] = c
    d.set_idx[0] = s
    d.sw_pos[0] = sw_pos
    out.nenv[0] = nenv
    out.nshape[0] = nshape
