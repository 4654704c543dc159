"""The simulator's run state and its layout: the slots of the statistics, counters, events,
envelope and log rows, the :class:`SimData` and :class:`BlockOut` tuples the runner allocates, and
the small numba helpers the tick loop (:mod:`twin.sim.kernel`) inlines: outputs from the modal
state, basis changes between speed cells, inputs, register-set loading, test-signal writes, events.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from firmware_model.regmap import R_TST_CUR, R_TST_POS
from twin.sim import model as mdl
from twin.sim.modalvec import project

# statistics (float) slots
S_DEFL = 0      # 5: max radial relative deflection at nodes 2, 3, 6, 8, 9 (m)
S_IC = 5        # 4: max |I_c| per channel (A)
S_U = 9         # 4: max |U| mean per cycle per channel (V)
S_B = 13        # 2: max pole flux density per bearing (T)
NSTAT = 15
# x rows of the outputs behind S_DEFL's five locations (y row = x row + 1)
DEFL_ROWS = np.array([mdl.Y_CON, mdl.Y_AMB, mdl.Y_AMB + 2, mdl.Y_CON + 2, mdl.Y_CON + 4])
# counters (int) slots
K_CON_ON = 0    # 3: contact onsets
K_CON_T = 3     # 3: ticks in contact
K_ILIM_T = 6    # 4: ticks with |I_c| > I_B
K_ILIM_ON = 10  # 4: onsets of |I_c| > I_B
K_ULIM_T = 14   # 4: ticks at the duty limit
K_SAT_T = 18    # 2: ticks with a pole above 0.9 B_sat
K_EV_DROP = 20  # events dropped (buffer full)
K_ABORT = 21    # tick + 1 at which the run was stopped (deflection beyond any clearance, or not finite)
K_EXT_STOP = 22  # tick (after the last one run) at which the external controller stopped the run (extctrl.EXT_STOP)
NCOUNT = 23
# event kinds
E_CONTACT, E_CURRENT_LIMIT, E_VOLTAGE_LIMIT, E_OVERFLOW, E_STEP, E_FAULT = 0, 1, 2, 3, 4, 5
EVENT_NAMES = ("touchdown_contact", "current_limit", "voltage_limit", "fixed_point_overflow",
               "scenario_step", "fault")
# envelope row: t_s, speed, 5 deflections, 4 |I_c|, 4 |U|
ENV_COLS = 15
# rows of BlockOut.log_f
LF_POS, LF_IC, LF_RIPPLE, LF_U = 0, 1, 2, 3
NLOGF = 4
# the rotor-loss meter's sample rows (twin.thermal.rotorloss: NCOLS, DECIMATION), written by the kernel at
# block ticks 0, METER_EVERY, 2 METER_EVERY, ...: control currents (4, A), rotor minus stator at the AMBs
# upper x, y, lower x, y (4, m), spin speed (rad/s), bias of the upper and of the lower bearing (2, A), all at
# t_k as in the log rows
METER_EVERY = 8
METER_COLS = 11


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
    fw_regs: np.ndarray       # (NREG,) int64 the register set loaded (a copy: the test signals are written into it)
    fw_fregs: np.ndarray      # (NREG,) float64 the same for the float reference
    fw_counters: np.ndarray   # (NCOUNTER,) int64
    rng: np.ndarray           # (1,) uint64 splitmix64 state
    flags: np.ndarray         # (12,) int64 onset flags: contact 3, current limit 4, voltage limit 4, firmware counters 1
    stats: np.ndarray         # (NSTAT,)
    counts: np.ndarray        # (NCOUNT,) int64
    sync_acc: np.ndarray      # (len(SYNC_LOCATIONS), nsync) complex: synchronous response per speed bin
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
    harm: np.ndarray          # (2, N_HARMONICS): real and imaginary parts of e^{j h phi} of this tick
    runout_m: np.ndarray      # (4,) the target runout each sensor channel reads this tick (m)
    gauss: np.ndarray         # (8,) this tick's standard normals of the ADC noise (parts.gauss_pairs)
    bias: np.ndarray          # (2, 6) per bearing (upper, lower): bias in force (A) and its transition: from, to (A),
                              # start tick, tau_B (s), I_ss (A)
    trip: np.ndarray          # (1,) int64 1 while the amplifiers are tripped (controller_off)
    ext_ctrl: np.ndarray      # (3,) int64 external controller [step function address, handle, last return code]; 0: fw_step (extctrl.py)


class BlockOut(NamedTuple):
    """Per-block outputs, preallocated by the runner; ``n`` ticks per block."""
    log_adc: np.ndarray       # (n, 8) int64 (or (0, 8) with logging off)
    log_f: np.ndarray         # (n, NLOGF, 4) float per channel: sensor position (m), sampled I_c (A),
                              # current ripple peak-to-peak within the cycle (A), mean coil voltage (V)
    log_defl: np.ndarray      # (n, 10) deflections at nodes 2, 3, 6, 8, 9 (x, y), m
    log_duty: np.ndarray      # (n, 4) int64
    log_speed: np.ndarray     # (n, 3) speed rad/s, bias of the upper and of the lower bearing A
    log_rloss: np.ndarray     # (n, 2) AMB rotor loss upper, lower (W): filled by the runner (twin.thermal.rotorloss)
    env: np.ndarray           # (nwin, ENV_COLS)
    shape_xi: np.ndarray      # (nshape, n_xi)
    shape_tick: np.ndarray    # (nshape,) int64
    events: np.ndarray        # (nev, 4) float: tick, kind, channel, value
    nevents: np.ndarray       # (1,) int64
    nshape: np.ndarray        # (1,) int64
    nenv: np.ndarray          # (1,) int64
    meter: np.ndarray         # (ceil(n / METER_EVERY), METER_COLS) the rotor-loss meter's samples (or (0, METER_COLS))


# one signature: the kernel passes each event kind as a constant, which numba otherwise compiled
# as a separate specialisation per kind (six)
@njit("void(float64[:, ::1], int64[::1], int64, int64, int64, float64, int64[::1])", cache=True)
def _event(events, nevents, tick, kind, channel, value, counts):
    j = nevents[0]
    if j < events.shape[0]:
        events[j, 0] = tick
        events[j, 1] = kind
        events[j, 2] = channel
        events[j, 3] = value
        nevents[0] = j + 1
    else:
        counts[K_EV_DROP] += 1


@njit(cache=True, inline="always")
def _outputs(czT_re, czT_im, zr, zi, y):
    """``y = Re(cz z)`` from the split modal state (``czT`` is ``cz`` transposed, D factors folded in).

    Rows ``0 .. Y_CON_V - 1``: the contact velocities (the last rows, left at 0
    in ``y``) are only needed near a contact, where
    :func:`twin.sim.contact.contact_candidates` computes them. Four rows per
    vector instruction (:func:`twin.sim.modalvec.project`, the bits of the plain loop).
    Helpers take arrays, not the model/data tuples: a call that is not inlined
    copies a NamedTuple argument.
    """
    project(czT_re, czT_im, zr, zi, y, 18)  # mdl.Y_CON_V, written as a literal: it sets the vector blocks


if mdl.Y_CON_V != 18:  # checked at import (an assert would vanish under python -O)
    raise ImportError("twin.sim.state._outputs: its literal row count 18 is not mdl.Y_CON_V")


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


@njit(cache=True, inline="always")
def _add_input(bzT_re, bzT_im, r, value, zr, zi):
    """``z += bz[:, r] value`` for one held input."""
    for j in range(zr.shape[0]):
        zr[j] += bzT_re[r, j] * value
        zi[j] += bzT_im[r, j] * value


@njit(cache=True)
def _load_set(regs, fregs, fw_regs, fw_fregs):
    """Load register set ``regs`` (and the float reference's ``fregs``) into the firmware's registers."""
    for i in range(regs.shape[0]):
        fw_regs[i] = regs[i]
        fw_fregs[i] = fregs[i]


@njit(cache=True, inline="always")
def _write_test_signals(exc, row, fw_regs, fw_fregs):
    """Test-signal registers of this tick: ``exc[row]`` (positions, then currents; ADC codes)."""
    for j in range(4):
        fw_regs[R_TST_POS + j] = exc[row, j]
        fw_regs[R_TST_CUR + j] = exc[row, 4 + j]
        fw_fregs[R_TST_POS + j] = exc[row, j]
        fw_fregs[R_TST_CUR + j] = exc[row, 4 + j]

