"""Compile a rig + scenario into the flat arrays the 40 kHz kernel steps with.

Everything here runs once, in Python, before the first tick:

* **Mechanics** (rotor modally reduced, stator rigid bodies, PMSM negative
  stiffness, and a reference AMB stiffness ``k_ref = k_x(I_B) < 0`` so that
  the held remainder of the AMB force is small) as ``x' = A(Omega) x + B u``
  with ``x = [xi, xi']``. Each bias of the scenario's controller sets, a pair
  ``(I_B,upper, I_B,lower)`` (equal unless a set gives ``lower_bias_current_a``),
  has its own bank of speed cells with its own ``k_ref`` per bearing, over the speeds the
  run visits while that bias is in force; a switch moves the state to the
  other bank's basis (the same physical ``x``). For every speed cell (width ``speed_cell_rpm``)
  ``A`` is diagonalised, ``A = V Lambda V^-1``, and integrated exactly over
  one tick with the inputs held (zero-order hold, the exponential
  integrator): ``z_{k+1} = e^{Lambda dt} z_k + Lambda^-1 (e^{Lambda dt} - 1) V^-1 B u_k``.
  Only one eigenvalue of each complex-conjugate pair is kept (the state is
  real, so the partner is the conjugate); ``x = Re(V D z)`` with ``D = 2``
  for complex and ``1`` for real eigenvalues. A mode's free response is
  therefore exact at any frequency: a 5 kHz mode at dt = 25 us is neither
  damped nor detuned (``tests/test_sim_physics.py`` shows it).
* **Inputs** ``u`` (held over the tick, evaluated at its midpoint): the AMB
  force remainder per channel (4), contact forces at the two touchdown
  bearings and the specimen catcher (6), and the unbalance as two
  directions ``a``, ``b`` with scalar weights ``Omega^2 cos(phi) + Omega' sin(phi)``
  and ``Omega^2 sin(phi) - Omega' cos(phi)`` (docs/physics.md 3.5), twice (the
  rig's unbalance and a fragment that a fault may add).
* **Outputs** ``y = C x``: relative deflection and velocity at the AMBs,
  the sensors and the contact locations.
* **Runout** of the sensor targets (:class:`twin.inputs.rig.RunoutSpec`): one pattern
  per target, the x and y sensors reading it a quarter turn apart, as
  harmonic coefficients ``c_h`` per channel (:func:`_runout_coefficients`).
* **Bias winding**: its flux linkage ``psi_B(I_B)`` from the network as a
  table, for the bias amplifier's voltage-limited slew (:mod:`twin.sim.parts`),
  one amplifier per bearing, each slewing to its own bearing's bias. The coil
  inductance, back-EMF constant and the network force of each bearing are
  taken at that bearing's bias.
* **Sensor chain** (paper 2.3): analog 50 kHz, digital 10 kHz and
  anti-alias 5.6 kHz first-order low-passes in series, driven by the
  relative position as a first-order hold between ticks and integrated
  exactly; the 14.3 us delay is exact because the chain is linear: the
  sample at ``t_k`` is the chain's output at ``t_k - tau``, which lies in
  the previous tick.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg as sla

from firmware_model import formats as fwf
from firmware_model.params import Amplifier, build_registers, load_params
from firmware_model.reference_float import build_float_registers
from twin.magnetics.coil import bias_flux_linkage_v_s, coil_back_emf_constant_v_s_per_m, coil_inductance_h
from twin.magnetics.linearise import amb_linearisation
from twin.magnetics.spec import compile_amb
from twin.sim.parts import pulse_growth_table
from twin.analysis.linear import CHANNEL_LOCATION, SENSOR_LOCATION, mechanics
from twin.inputs.rig import RigSpec
from twin.inputs.scenario import Scenario

# input columns
U_AMB = 0          # 4: AMB force remainder, channels upper_x, upper_y, lower_x, lower_y (N)
U_CONTACT = 4      # 6: contact force x, y at touchdown_upper, touchdown_lower, specimen (N)
U_UNB = 10         # 2: rig unbalance directions a, b (weights in rad^2/s^2)
U_FRAG = 12        # 2: fragment unbalance directions a, b
NIN = 14
# output rows
Y_AMB = 0          # 4: relative AMB deflection (m)
Y_AMB_V = 4        # 4: relative AMB velocity (m/s)
Y_SEN = 8          # 4: relative deflection at the sensors (m)
Y_CON = 12         # 6: relative deflection at the contact locations (m)
Y_CON_V = 18       # 6: relative velocity there (m/s); rows of cz only: the contact gate evaluates them where needed
NOUT = 24
CONTACT_LOCATIONS = ("touchdown_upper", "touchdown_lower", "specimen")
# fault kinds (kernel codes)
F_SENSOR_LOST, F_SUPPLY_DIP, F_UNBALANCE_JUMP, F_CONTROLLER_OFF = 0, 1, 2, 3
F_WATCHDOG = 4  # not a scenario fault: the event an external controller's watchdog trip logs (twin.sim.extctrl)
FAULT_CODE = {"sensor_lost": F_SENSOR_LOST, "supply_dip": F_SUPPLY_DIP,
              "unbalance_jump": F_UNBALANCE_JUMP, "controller_off": F_CONTROLLER_OFF}
N_HARMONICS = 12   # runout harmonics 1x..12x
#: locations of the synchronous (1x) response, rows of SimData.sync_acc
SYNC_LOCATIONS = ("upper_sensor", "lower_sensor", "specimen", "amb_upper", "amb_lower", "tdb_upper", "tdb_lower")


class SimModel(NamedTuple):
    """Constant arrays of one compiled run (SI). Shapes in the comments."""
    # sizes and timing
    dt_s: float
    n_xi: int                     # model DOFs (reduced rotor + stator)
    n_z: int                      # modal states kept (one per conjugate pair)
    # speed cells, in one bank per (upper, lower) bias pair in force (the reference stiffness k_x(I_B) differs)
    cell_width_rad_s: float
    bank_first: np.ndarray        # (nbank,) int64 first cell of each bank in the cell arrays
    bank_lo: np.ndarray           # (nbank,) int64 speed cell number (Omega / width) of that first cell
    bank_n: np.ndarray            # (nbank,) int64 cells in the bank
    bank_k_ref: np.ndarray        # (nbank, 2) reference AMB stiffness k_x(I_B) of the upper, lower bearing in the
                                  # bank's mechanics (N/m, negative)
    cell_vd: np.ndarray           # (ncell, 2 n_xi, n_z) complex: x = Re(vd z)
    cell_w: np.ndarray            # (ncell, n_z, 2 n_xi) complex: z = w x
    cell_hcon: np.ndarray         # (ncell, 6, 6) contact compliance over one tick: dq_con(t+dt) per held contact force
    # the modal update in real arithmetic, laid out for the kernel's vectorised loops over the states:
    # z <- lam z + bz u, y = Re(cz z) with D folded into cz
    cell_lam_re: np.ndarray       # (ncell, n_z) Re e^{lambda dt}
    cell_lam_im: np.ndarray       # (ncell, n_z) Im e^{lambda dt}
    cell_bzT_re: np.ndarray       # (ncell, NIN, n_z) bz transposed, real part
    cell_bzT_im: np.ndarray       # (ncell, NIN, n_z)
    cell_czT_re: np.ndarray       # (ncell, n_z, NOUT) cz transposed, real part
    cell_czT_im: np.ndarray       # (ncell, n_z, NOUT)
    # speed profile
    seg_tick0: np.ndarray         # (nseg,) int64 first tick of each segment
    seg_omega0: np.ndarray        # (nseg,) rad/s at the segment start
    seg_alpha: np.ndarray         # (nseg,) rad/s^2
    seg_phi0: np.ndarray          # (nseg,) rad, spin angle at the segment start
    # AMB and coils
    amb_p: np.ndarray             # (AMB_NPARAM,) network parameters
    coil_r_ohm: float
    # bias winding (four horseshoe coils in series, one bias amplifier per bearing)
    bias_r_ohm: float
    bias_psi_grid_a: np.ndarray   # (npsi,) bias currents of the flux-linkage table (A)
    bias_psi_v_s: np.ndarray      # (npsi,) bias flux linkage psi_B there (V s), network at the centre
    # controller sets and schedule
    regs: np.ndarray              # (nset, NREG) int64
    float_ctrl: bool              # run the float64 reference controller instead of the fixed point
    fregs: np.ndarray             # (nset, NREG) float64 registers of the float reference
    set_bias_a: np.ndarray        # (nset, 2) bias current of each set, upper and lower bearing (A)
    set_bank: np.ndarray          # (nset,) int64 speed-cell bank of each set
    set_coil_l_h: np.ndarray      # (nset, 2) control channel inductance at each bearing's bias (H)
    set_coil_kind: np.ndarray     # (nset, 2) back-EMF constant (V s/m)
    set_pwm_edge: np.ndarray      # (nset, 2, 4) per bearing e^{-c R/L}, e^{-(dt-c) R/L}, e^{-c/tau_aa},
                                  # e^{-(dt-c)/tau_aa}; c = PWM window centre
    set_pulse_growth: np.ndarray  # (nset, 2, duty_max + 1, 4) parts.pulse_growths of each duty code
    sw_tick: np.ndarray           # (nsw,) int64 ticks at which a set is loaded, ascending
    sw_set: np.ndarray            # (nsw,) int64
    # amplifier
    supply_v: float
    window_start_s: float         # acquisition + compute (s)
    window_s: float               # PWM window (s)
    duty_counts_per_cycle: int
    duty_max: int
    # sensor chain (3 first-order sections) with FOH input: [E11 | E12 | E13] (see _foh_matrices)
    sen_t: np.ndarray             # (3, 5) over one tick
    sen_d: np.ndarray             # (5,) output row (third section) over dt - delay
    aa_tau_s: float               # anti-alias low-pass time constant (current channels)
    pos_lsb_m: float
    cur_lsb_a: float
    # noise
    noise_on: bool
    pos_noise_m: float            # white position noise (RMS)
    cur_noise_a: float            # white current noise (RMS)
    runout_re: np.ndarray         # (N_HARMONICS, 4) real part of c_h of harmonic h = 1.. per channel (parts.runout)
    runout_im: np.ndarray         # (N_HARMONICS, 4) its imaginary part
    # test inputs
    inj_amp_v: np.ndarray         # (4,) amplitude of a sinusoidal voltage injection per channel (V)
    inj_omega_rad_s: float        # its angular frequency
    # excitation through the firmware's test-signal registers (DATAPATH.md step 0): row
    # tick % n_exc is written before each tick (positions, then currents; ADC codes)
    exc_on: bool                  # False: the registers stay 0 and the kernel skips the writes
    exc_codes: np.ndarray         # (n_exc, 8) int64
    unbalance_scale: float        # 1 with the rig's unbalance, 0 without
    # contacts
    con_gap_m: np.ndarray         # (3,)
    con_radius_m: np.ndarray      # (3,) journal radius (m)
    con_k: float
    con_c: float
    con_mu: float
    con_race_inertia: np.ndarray  # (3,) polar inertia of each catcher's race (kg m^2); 0 = fixed ring
    # faults
    fault_kind: np.ndarray        # (nf,) int64
    fault_tick0: np.ndarray       # (nf,) int64
    fault_tick1: np.ndarray       # (nf,) int64 (exclusive; huge for permanent)
    fault_channel: np.ndarray     # (nf,) int64
    fault_value: np.ndarray       # (nf,) float64
    # a relative deflection beyond this ends the run (m): no clearance of the rig is that large
    abort_deflection_m: float
    # magnetic saturation threshold for counting (T)
    bsat_count_t: float
    # rotor deflection shape: relative x (rows 0..nn-1) and y (nn..2nn-1) at every node from xi
    shape_map: np.ndarray         # (2 nnodes, n_xi)
    shape_z_m: np.ndarray         # (nnodes,)
    env_every_ticks: int          # envelope window (ticks)
    # synchronous response bins (rows: SYNC_LOCATIONS)
    sync_rows: np.ndarray         # (len(SYNC_LOCATIONS),) int64 output row of each location's x (y = x + 1)
    sync_bin_width_rad_s: float
    nsync: int
    # the drive's encoder (rig [encoder]): angle word into the firmware's angle register every tick
    enc_bits: int                 # counts per revolution 2^enc_bits
    enc_delay_s: float            # latency of the word (s)


def _cells(A0, A1, B, C, omegas, dt):
    """Diagonalise ``A0 + Omega A1`` per cell; returns the per-cell arrays.

    The number of kept modal states can differ between cells (a real pair of
    unstable poles becomes a complex pair when gyroscopics couple x and y);
    the arrays are sized for the largest count and padded with inert zeros.
    """
    n2 = A0.shape[0]
    per = []
    for w in omegas:
        lam, V = sla.eig(A0 + w * A1)
        # LAPACK (dgeev) returns real eigenvalues with an exactly zero imaginary part and complex
        # ones as exact conjugate pairs; classify exactly. A tolerance would treat a nearly real
        # conjugate pair as two real modes and leave their non-physical (imaginary) combination
        # free to grow unseen at the rate of an unstable pole.
        real = lam.imag == 0.0
        sel = np.flatnonzero((lam.imag > 0.0) | real)
        Vi = np.linalg.inv(V)
        lam_s = lam[sel]
        d = np.where(real[sel], 1.0, 2.0)
        x = lam_s * dt
        safe = np.where(np.abs(x) > 1e-8, x, 1.0)
        phi1 = np.where(np.abs(x) > 1e-8, np.expm1(x) / safe, 1.0 + x / 2) * dt
        per.append((np.exp(x), phi1[:, None] * (Vi[sel] @ B), (C @ V[:, sel]) * d[None, :],
                    V[:, sel] * d[None, :], Vi[sel]))
    ns = max(p[0].shape[0] for p in per)
    nc = len(omegas)
    out = dict(lam=np.zeros((nc, ns), complex), bz=np.zeros((nc, ns, B.shape[1]), complex),
               cz=np.zeros((nc, C.shape[0], ns), complex), vd=np.zeros((nc, n2, ns), complex),
               w=np.zeros((nc, ns, n2), complex))
    for c, (lam, bz, cz, vd, w) in enumerate(per):
        k = lam.shape[0]
        out["lam"][c, :k] = lam
        out["bz"][c, :k] = bz
        out["cz"][c, :, :k] = cz
        out["vd"][c, :, :k] = vd
        out["w"][c, :k] = w
    return out


def _foh_matrices(A, B, h, ramp_t):
    """Exact response over ``h`` of ``s' = A s + B u`` with ``u`` ramping by 1/ramp_t per second."""
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A
    M[:n, n] = B
    M[n, n + 1] = 1.0 / ramp_t
    E = sla.expm(M * h)
    return E[:n, :n], E[:n, n], E[:n, n + 1]


def _speed_profile(scn: Scenario, dt):
    ticks = []
    w0s, alphas, phis = [], [], []
    phi = 0.0
    for s in scn.segments:
        t0 = int(round(s.t0_s / dt))
        a = (s.omega1_rad_s - s.omega0_rad_s) / s.duration_s
        ticks.append(t0)
        w0s.append(s.omega0_rad_s)
        alphas.append(a)
        phis.append(phi)
        phi += s.omega0_rad_s * s.duration_s + 0.5 * a * s.duration_s**2
    # after the last step the speed holds
    last = scn.segments[-1]
    ticks.append(int(round((last.t0_s + last.duration_s) / dt)))
    w0s.append(last.omega1_rad_s)
    alphas.append(0.0)
    phis.append(phi)
    return np.array(ticks, np.int64), np.array(w0s), np.array(alphas), np.array(phis)


def speed_at(scn: Scenario, t_s: float) -> float:
    """Spin speed (rad/s) of the scenario's profile at time ``t_s``."""
    return scn.speed_at(t_s)


def _switch_ticks(scn: Scenario, dt: float):
    """Ticks at which the switches load their sets (speed switches: the first tick at that speed), ascending.

    Returns ``(sw_tick, sw_set)``, each ``(nsw + 1,)`` int64 with a sentinel at the end.
    """
    sw = []
    for i, s in enumerate(scn.switches, start=1):
        t = scn.switch_time_s(s)
        if t is not None:
            sw.append((int(math.ceil(t / dt - 1e-9)), i))
    sw.sort()
    return (np.array([t for t, _ in sw] + [np.iinfo(np.int64).max], np.int64),
            np.array([i for _, i in sw] + [0], np.int64))


def _bank_ranges(scn: Scenario, dt: float, sw_tick, sw_set, set_bank, nbank: int, width: float, ncell: int):
    """``[(lo, hi)]`` per bank: the speed cells the run visits while a set of that bank is in force.

    The profile's speeds over each interval between switches, one cell of margin each side (the kernel
    clamps to the bank's range; a bank never used gets one cell). A cell's matrices depend on its own
    speed only, so a run that starts at or holds a high speed builds only the cells around it, not every
    cell from standstill (1,500 eigenvalue problems, about 1.3 s, for a hold at 15,000 rpm in 10 rpm cells).
    """
    t_end = scn.duration_s
    bounds = [0.0] + [min(t * dt, t_end) for t in sw_tick[:-1]] + [t_end]
    sets = [0] + [int(s) for s in sw_set[:-1]]
    lo = [ncell] * nbank
    hi = [-1] * nbank
    for k, st in enumerate(sets):
        a, b = bounds[k], bounds[k + 1]
        ts = [a, b] + [s.t0_s for s in scn.segments if a < s.t0_s < b]
        ws = [speed_at(scn, t) for t in ts]
        bank = set_bank[st]
        lo[bank] = min(lo[bank], max(0, int(math.floor(min(ws) / width + 0.5)) - 1))
        hi[bank] = max(hi[bank], min(ncell - 1, int(math.floor(max(ws) / width + 0.5)) + 1))
    return [(lo_b, hi_b) if hi_b >= lo_b else (0, 0) for lo_b, hi_b in zip(lo, hi)]


def _stack_banks(banks):
    """Concatenate the banks' cell arrays (:func:`_cells`), padding the modal axis to the largest count."""
    ns = max(bk["lam"].shape[1] for bk in banks)
    out = {}
    for key, axis in (("lam", 1), ("bz", 1), ("cz", 2), ("vd", 2), ("w", 1)):
        parts_ = []
        for bk in banks:
            pad = [(0, 0)] * bk[key].ndim
            pad[axis] = (0, ns - bk["lam"].shape[1])
            parts_.append(np.pad(bk[key], pad))
        out[key] = np.concatenate(parts_)
    return out


def _runout_coefficients(ro) -> np.ndarray:
    """``(4, N_HARMONICS)`` complex ``c_h = a_h e^{-j (beta_h + h alpha)}`` of :func:`twin.sim.parts.runout`
    (the model holds their real and imaginary parts transposed).

    Channels upper x, upper y, lower x, lower y; x sensors at ``alpha = 0``, y at
    ``pi/2`` (:class:`twin.inputs.rig.RunoutSpec`).
    """
    c = np.zeros((4, N_HARMONICS), complex)
    nh = min(len(ro.amplitudes_m), N_HARMONICS)
    h = np.arange(1, nh + 1)
    a = np.asarray(ro.amplitudes_m[:nh])
    for plane, beta in ((0, ro.upper_phases_rad), (1, ro.lower_phases_rad)):
        beta = np.asarray(beta[:nh])
        for axis, alpha in ((0, 0.0), (1, 0.5 * math.pi)):
            c[2 * plane + axis, :nh] = a * np.exp(-1j * (beta + h * alpha))
    return c


def compile_model(rig: RigSpec, scn: Scenario, *, n_cells_min: int = 1, float_controller: bool = False) -> SimModel:
    """Build the :class:`SimModel` of a run (seconds of Python; none of it per tick).

    ``float_controller`` swaps the bit-exact fixed-point firmware for its
    float64 reference (same structure and discretisation), to measure what
    the quantisation changes in closed loop.
    """
    # the rig's amplifier is the one source of tick, volts per duty count and duty limit:
    # the firmware's registers, the PWM below and the linear plant all take them from it
    fw_amp = Amplifier.from_rig(rig.amplifier, rig.source)
    dt = fw_amp.dt_s
    sets = [scn.controller] + [sw.controller for sw in scn.switches]
    params = [load_params(p) for p in sets]
    # one bank per (upper, lower) bias pair, in the order the sets first use them
    biases = sorted({p.bias_pair for p in params}, key=[p.bias_pair for p in params].index)
    k_of = {ib: amb_linearisation(rig.amb, ib)[1] for pair in biases for ib in pair}
    bank_k_ref = np.array([[k_of[u], k_of[lo]] for u, lo in biases])
    k_ref = bank_k_ref[0, 0]  # the mechanics' AMB spring; each bank adds its difference per bearing (d_k)

    mech = mechanics(rig, with_stator=True, amb_spring_n_per_m=k_ref, include_pmsm=True, reduced=True,
                     residual=False)
    n = mech.M.shape[0]
    minv = np.linalg.inv(mech.M)
    A1 = np.block([[np.zeros((n, n)), np.zeros((n, n))], [np.zeros((n, n)), -minv @ mech.G]])

    def rows(loc):
        return mech.relative(rig, loc)  # (2, n)

    amb_rows = np.vstack([rows(CHANNEL_LOCATION["upper"]), rows(CHANNEL_LOCATION["lower"])])
    sen_rows = np.vstack([rows(SENSOR_LOCATION["upper"]), rows(SENSOR_LOCATION["lower"])])
    con_rows = np.vstack([rows(loc) for loc in CONTACT_LOCATIONS])
    C = np.zeros((NOUT, 2 * n))
    C[Y_AMB:Y_AMB + 4, :n] = amb_rows
    C[Y_AMB_V:Y_AMB_V + 4, n:] = amb_rows
    C[Y_SEN:Y_SEN + 4, :n] = sen_rows
    C[Y_CON:Y_CON + 6, :n] = con_rows
    C[Y_CON_V:Y_CON_V + 6, n:] = con_rows

    B = np.zeros((2 * n, NIN))
    B[n:, U_AMB:U_AMB + 4] = minv @ amb_rows.T
    B[n:, U_CONTACT:U_CONTACT + 6] = minv @ con_rows.T
    a = np.zeros(n)
    b = np.zeros(n)
    for u in rig.rotor.unbalances:
        sel = mech.rotor_node(u.node)
        cj, sj = math.cos(u.phase_rad), math.sin(u.phase_rad)
        a += u.unbalance_kg_m * (cj * sel[0] + sj * sel[1])
        b += u.unbalance_kg_m * (-sj * sel[0] + cj * sel[1])
    B[n:, U_UNB] = minv @ a
    B[n:, U_UNB + 1] = minv @ b
    frag = [f for f in scn.faults if f.kind == "unbalance_jump"]
    if frag:
        f = frag[0]
        sel = mech.rotor_node(f.node)
        cj, sj = math.cos(f.unbalance_phase_rad), math.sin(f.unbalance_phase_rad)
        B[n:, U_FRAG] = minv @ (f.unbalance_kg_m * (cj * sel[0] + sj * sel[1]))
        B[n:, U_FRAG + 1] = minv @ (f.unbalance_kg_m * (-sj * sel[0] + cj * sel[1]))

    width = 2 * math.pi / 60 * scn.speed_cell_rpm
    ncell = max(n_cells_min, int(math.floor(scn.max_speed_rad_s / width + 0.5)) + 2)
    seg_tick0, seg_w0, seg_alpha, seg_phi0 = _speed_profile(scn, dt)
    sw_tick, sw_set = _switch_ticks(scn, dt)
    set_bank = np.array([biases.index(p.bias_pair) for p in params], np.int64)
    ranges = _bank_ranges(scn, dt, sw_tick, sw_set, set_bank, len(biases), width, ncell)
    # one bank of speed cells per bias pair: the mechanics carry k_ref = k_x(I_B) of each bearing's bias, so
    # the held remainder f - k_ref dq of the AMB force stays small whichever bias is in force
    banks = []
    for b, (lo, hi) in enumerate(ranges):
        k_u, k_l = bank_k_ref[b]
        # both forms are the same sum; an equal pair keeps the one factored form so that every equal-bias run
        # is the same to the bit as before bearings could differ
        if k_u == k_l:
            d_k = (k_u - k_ref) * sum(r.T @ r for r in (mech.relative(rig, loc)
                                                        for loc in CHANNEL_LOCATION.values()))
        else:  # each bearing's own k_x on its relative deflection
            d_k = sum((k_b - k_ref) * (r.T @ r) for k_b, r in zip((k_u, k_l), (mech.relative(rig, loc)
                                                                               for loc in CHANNEL_LOCATION.values())))
        A0 = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ (mech.K + d_k), -minv @ mech.D]])
        omegas = np.arange(lo, hi + 1) * width
        if lo == 0:
            omegas[0] = 1e-3 * width  # split the degenerate x/y pairs of standstill, well-conditioned V
        banks.append(_cells(A0, A1, B, C, omegas, dt))
    cells = _stack_banks(banks)
    bank_n = np.array([hi - lo + 1 for lo, hi in ranges], np.int64)
    bank_first = np.concatenate([[0], np.cumsum(bank_n)[:-1]]).astype(np.int64)
    bank_lo = np.array([lo for lo, _ in ranges], np.int64)

    # controller sets and switches (speed switches become the first tick at that speed)
    regs = np.vstack([build_registers(p, fw_amp).regs for p in params]).astype(np.int64)
    bias = np.array([p.bias_pair for p in params])               # (nset, 2)
    coil_l = np.array([[coil_inductance_h(rig.amb, ib) for ib in pair] for pair in bias])
    coil_k = np.array([[coil_back_emf_constant_v_s_per_m(rig.amb, ib) for ib in pair] for pair in bias])
    psi_grid = np.linspace(0.0, max(12.0, 1.5 * bias.max()), 241)
    psi_b = np.array([bias_flux_linkage_v_s(rig.amb, ib) for ib in psi_grid])

    amp = rig.amplifier
    sen = rig.sensors
    taus = [1 / (2 * math.pi * f) for f in (sen.analog_lowpass_hz, sen.digital_lowpass_hz, sen.antialias_lowpass_hz)]
    Af = np.zeros((3, 3))
    Bf = np.zeros(3)
    Af[0, 0] = -1 / taus[0]
    Bf[0] = 1 / taus[0]
    for i in (1, 2):
        Af[i, i - 1] = 1 / taus[i]
        Af[i, i] = -1 / taus[i]
    e_t = _foh_matrices(Af, Bf, dt, dt)
    e_d = _foh_matrices(Af, Bf, dt - sen.delay_s, dt)

    runout = _runout_coefficients(rig.runout) if (scn.runout and rig.runout is not None) \
        else np.zeros((4, N_HARMONICS), complex)

    gaps = np.array([rig.touchdown_gaps_m.get(loc, 1.0) for loc in CONTACT_LOCATIONS])
    radius = []
    for loc in CONTACT_LOCATIONS:
        node = rig.rotor.locations[loc]
        e = rig.rotor.elements[min(node, len(rig.rotor.elements) - 1)]
        radius.append(0.5 * e.outer_diameter_m)

    fk, f0, f1, fc, fv = [], [], [], [], []
    for f in scn.faults:
        fk.append(FAULT_CODE[f.kind])
        f0.append(int(round(f.at_time_s / dt)))
        f1.append(np.iinfo(np.int64).max if math.isinf(f.duration_s) else int(round((f.at_time_s + f.duration_s) / dt)))
        fc.append(f.channel)
        fv.append(f.supply_voltage_v if f.kind == "supply_dip" else 0.0)

    from twin.rotor.structure import body_point_selector, node_selector
    st = rig.stator
    names = [bd.name for bd in st.bodies]
    ib = names.index(st.default_body)
    nn = rig.rotor.nnodes
    shape_map = np.zeros((2 * nn, n))
    for i, z in enumerate(rig.rotor.node_z_m):
        sel = np.hstack([node_selector(mech.n_rotor, i),
                         -body_point_selector(len(names), ib, z, st.bodies[ib].cg_z_m)]) @ mech.T
        shape_map[i], shape_map[nn + i] = sel[0], sel[1]

    window_start = amp.acquisition_s + amp.compute_s
    c_win = 0.5 * (window_start + dt)  # the pulse is centred in the window [window_start, dt]
    r_coil = rig.amb.control_coil_resistance_ohm
    pwm_edge = np.array([[[math.exp(-c_win * r_coil / lh), math.exp(-(dt - c_win) * r_coil / lh),
                           math.exp(-c_win / taus[2]), math.exp(-(dt - c_win) / taus[2])] for lh in pair]
                         for pair in coil_l])
    return SimModel(
        dt_s=dt, n_xi=n, n_z=cells["lam"].shape[1],
        cell_width_rad_s=width, bank_first=bank_first, bank_lo=bank_lo, bank_n=bank_n, bank_k_ref=bank_k_ref,
        cell_vd=cells["vd"], cell_w=cells["w"],
        cell_lam_re=cells["lam"].real.copy(), cell_lam_im=cells["lam"].imag.copy(),
        cell_bzT_re=np.ascontiguousarray(cells["bz"].transpose(0, 2, 1).real),
        cell_bzT_im=np.ascontiguousarray(cells["bz"].transpose(0, 2, 1).imag),
        cell_czT_re=np.ascontiguousarray(cells["cz"].transpose(0, 2, 1).real),
        cell_czT_im=np.ascontiguousarray(cells["cz"].transpose(0, 2, 1).imag),
        cell_hcon=np.einsum("crj,cjk->crk", cells["cz"][:, Y_CON:Y_CON + 6], cells["bz"][:, :, U_CONTACT:U_CONTACT + 6]).real.copy(),
        seg_tick0=seg_tick0, seg_omega0=seg_w0, seg_alpha=seg_alpha, seg_phi0=seg_phi0,
        amb_p=compile_amb(rig.amb), coil_r_ohm=rig.amb.control_coil_resistance_ohm,
        bias_r_ohm=rig.amb.bias_coil_resistance_ohm, bias_psi_grid_a=psi_grid, bias_psi_v_s=psi_b,
        regs=regs, float_ctrl=bool(float_controller),
        fregs=np.vstack([build_float_registers(p, fw_amp) for p in params]), set_bias_a=bias, set_bank=set_bank,
        set_coil_l_h=coil_l, set_coil_kind=coil_k, set_pwm_edge=pwm_edge,
        set_pulse_growth=pulse_growth_table(np.asarray(coil_l, float), r_coil, taus[2], dt, fw_amp.counts_per_cycle,
                                            fw_amp.duty_max),
        sw_tick=sw_tick, sw_set=sw_set,
        supply_v=amp.supply_voltage_v, window_start_s=window_start, window_s=dt - window_start,
        duty_counts_per_cycle=fw_amp.counts_per_cycle, duty_max=fw_amp.duty_max,
        sen_t=np.column_stack([e_t[0], e_t[1], e_t[2]]), sen_d=np.concatenate([e_d[0][2], [e_d[1][2], e_d[2][2]]]),
        aa_tau_s=taus[2], pos_lsb_m=fwf.POSITION_LSB_M, cur_lsb_a=fwf.CURRENT_LSB_A,
        noise_on=bool(scn.noise), pos_noise_m=0.4 * sen.position_noise_m, cur_noise_a=sen.current_noise_a,
        runout_re=np.ascontiguousarray(runout.real.T), runout_im=np.ascontiguousarray(runout.imag.T),
        inj_amp_v=np.zeros(4), inj_omega_rad_s=0.0, exc_on=False, exc_codes=np.zeros((1, 8), np.int64),
        unbalance_scale=1.0 if scn.unbalance else 0.0,
        con_gap_m=gaps, con_radius_m=np.array(radius), con_k=rig.contact_stiffness_n_per_m,
        con_c=rig.contact_damping_n_s_per_m, con_mu=rig.friction_coefficient,
        con_race_inertia=np.array([rig.touchdown_race_inertia_kg_m2, rig.touchdown_race_inertia_kg_m2, 0.0]),
        fault_kind=np.array(fk, np.int64), fault_tick0=np.array(f0, np.int64), fault_tick1=np.array(f1, np.int64),
        fault_channel=np.array(fc, np.int64), fault_value=np.array(fv, float),
        abort_deflection_m=5.0 * max(float(gaps.max()), rig.amb.air_gap_m),
        bsat_count_t=0.9 * rig.amb.saturation_flux_density_t,
        env_every_ticks=max(1, int(round(scn.envelope_window_s / dt))), shape_map=shape_map, shape_z_m=np.asarray(rig.rotor.node_z_m),
        sync_rows=np.array([Y_SEN, Y_SEN + 2, Y_CON + 4, Y_AMB, Y_AMB + 2, Y_CON, Y_CON + 2], np.int64),
        sync_bin_width_rad_s=2 * math.pi / 60 * 50.0,
        nsync=int(scn.max_speed_rad_s / (2 * math.pi / 60 * 50.0)) + 2,
        enc_bits=int(rig.encoder.resolution_bits), enc_delay_s=float(rig.encoder.delay_s),
    )
