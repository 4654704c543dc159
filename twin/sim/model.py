"""Compile a rig + scenario into the flat arrays the 40 kHz kernel steps with.

Everything here runs once, in Python, before the first tick:

* **Mechanics** (rotor modally reduced, stator rigid bodies, PMSM negative
  stiffness, and a reference AMB stiffness ``k_ref = k_x(I_B0) < 0`` so that
  the held remainder of the AMB force is small) as ``x' = A(Omega) x + B u``
  with ``x = [xi, xi']``. For every speed cell (width ``speed_cell_rpm``)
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
  and ``Omega^2 sin(phi) - Omega' cos(phi)`` (PHYSICS.md 3.5), twice (the
  rig's unbalance and a fragment that a fault may add).
* **Outputs** ``y = C x``: relative deflection and velocity at the AMBs,
  the sensors and the contact locations.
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
from twin import magnetics
from twin.linear import CHANNEL_LOCATION, SENSOR_LOCATION, mechanics
from twin.rig import RigSpec
from twin.scenario import Scenario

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
FAULT_CODE = {"sensor_lost": F_SENSOR_LOST, "supply_dip": F_SUPPLY_DIP,
              "unbalance_jump": F_UNBALANCE_JUMP, "controller_off": F_CONTROLLER_OFF}
N_HARMONICS = 11   # runout harmonics 2x..12x


class SimModel(NamedTuple):
    """Constant arrays of one compiled run (SI). Shapes in the comments."""
    # sizes and timing
    dt_s: float
    n_xi: int                     # model DOFs (reduced rotor + stator)
    n_z: int                      # modal states kept (one per conjugate pair)
    # speed cells
    cell_width_rad_s: float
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
    amb_p: np.ndarray             # (magnetics.AMB_NPARAM,) network parameters
    k_ref_n_per_m: float          # linear reference stiffness in the mechanics (negative)
    coil_r_ohm: float
    # controller sets and schedule
    regs: np.ndarray              # (nset, NREG) int64
    float_ctrl: bool              # run the float64 reference controller instead of the fixed point
    fregs: np.ndarray             # (nset, NREG) float64 registers of the float reference
    set_bias_a: np.ndarray        # (nset,) bias current of each set (A)
    set_coil_l_h: np.ndarray      # (nset,) control channel inductance at that bias (H)
    set_coil_kind: np.ndarray     # (nset,) back-EMF constant (V s/m)
    set_pwm_edge: np.ndarray      # (nset, 4) e^{-c R/L}, e^{-(dt-c) R/L}, e^{-c/tau_aa}, e^{-(dt-c)/tau_aa}; c = PWM window centre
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
    runout: np.ndarray            # (4, N_HARMONICS) complex: amplitude e^{j theta} of harmonic h=2..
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
    # synchronous response bins
    sync_bin_width_rad_s: float
    nsync: int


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
    bias0 = params[0].bias_current_a
    k_ref = magnetics.amb_linearisation(rig.amb, bias0)[1]

    mech = mechanics(rig, with_stator=True, amb_spring_n_per_m=k_ref, include_pmsm=True, reduced=True,
                     residual=False)
    n = mech.M.shape[0]
    minv = np.linalg.inv(mech.M)
    A0 = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ mech.K, -minv @ mech.D]])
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
    omegas = np.arange(ncell) * width
    omegas[0] = 1e-3 * width  # split the degenerate x/y pairs of standstill, well-conditioned V
    cells = _cells(A0, A1, B, C, omegas, dt)

    seg_tick0, seg_w0, seg_alpha, seg_phi0 = _speed_profile(scn, dt)

    # controller sets and switches (speed switches become the first tick at that speed)
    regs = np.vstack([build_registers(p, fw_amp).regs for p in params]).astype(np.int64)
    bias = np.array([p.bias_current_a for p in params])
    coil_l = np.array([magnetics.coil_inductance_h(rig.amb, ib) for ib in bias])
    coil_k = np.array([magnetics.coil_back_emf_constant_v_s_per_m(rig.amb, ib) for ib in bias])
    sw = []
    for i, s in enumerate(scn.switches, start=1):
        t = scn.switch_time_s(s)
        if t is not None:
            sw.append((int(math.ceil(t / dt - 1e-9)), i))
    sw.sort()
    sw_tick = np.array([t for t, _ in sw] + [np.iinfo(np.int64).max], np.int64)
    sw_set = np.array([i for _, i in sw] + [0], np.int64)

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

    rng = np.random.default_rng(scn.seed)
    h = np.arange(2, 2 + N_HARMONICS)
    # runout from target scratches (paper 3.1): harmonics of the spin, ~1 um at 2x falling as 1/h
    amp_h = sen.position_noise_m * 2.0 / h
    runout = amp_h[None, :] * np.exp(1j * rng.uniform(0, 2 * math.pi, (4, N_HARMONICS)))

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

    from twin.structure import body_point_selector, node_selector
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
    pwm_edge = np.array([[math.exp(-c_win * r_coil / lh), math.exp(-(dt - c_win) * r_coil / lh),
                          math.exp(-c_win / taus[2]), math.exp(-(dt - c_win) / taus[2])] for lh in coil_l])
    return SimModel(
        dt_s=dt, n_xi=n, n_z=cells["lam"].shape[1],
        cell_width_rad_s=width, cell_vd=cells["vd"], cell_w=cells["w"],
        cell_lam_re=cells["lam"].real.copy(), cell_lam_im=cells["lam"].imag.copy(),
        cell_bzT_re=np.ascontiguousarray(cells["bz"].transpose(0, 2, 1).real),
        cell_bzT_im=np.ascontiguousarray(cells["bz"].transpose(0, 2, 1).imag),
        cell_czT_re=np.ascontiguousarray(cells["cz"].transpose(0, 2, 1).real),
        cell_czT_im=np.ascontiguousarray(cells["cz"].transpose(0, 2, 1).imag),
        cell_hcon=np.einsum("crj,cjk->crk", cells["cz"][:, Y_CON:Y_CON + 6], cells["bz"][:, :, U_CONTACT:U_CONTACT + 6]).real.copy(),
        seg_tick0=seg_tick0, seg_omega0=seg_w0, seg_alpha=seg_alpha, seg_phi0=seg_phi0,
        amb_p=magnetics.compile_amb(rig.amb), k_ref_n_per_m=float(k_ref),
        coil_r_ohm=rig.amb.control_coil_resistance_ohm,
        regs=regs, float_ctrl=bool(float_controller),
        fregs=np.vstack([build_float_registers(p, fw_amp) for p in params]), set_bias_a=bias, set_coil_l_h=coil_l, set_coil_kind=coil_k, set_pwm_edge=pwm_edge,
        sw_tick=sw_tick, sw_set=sw_set,
        supply_v=amp.supply_voltage_v, window_start_s=window_start, window_s=dt - window_start,
        duty_counts_per_cycle=fw_amp.counts_per_cycle, duty_max=fw_amp.duty_max,
        sen_t=np.column_stack([e_t[0], e_t[1], e_t[2]]), sen_d=np.concatenate([e_d[0][2], [e_d[1][2], e_d[2][2]]]),
        aa_tau_s=taus[2], pos_lsb_m=fwf.POSITION_LSB_M, cur_lsb_a=fwf.CURRENT_LSB_A,
        noise_on=bool(scn.noise), pos_noise_m=0.4 * sen.position_noise_m, cur_noise_a=sen.current_noise_a,
        runout=runout if scn.noise else np.zeros_like(runout),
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
        sync_bin_width_rad_s=2 * math.pi / 60 * 50.0,
        nsync=int(scn.max_speed_rad_s / (2 * math.pi / 60 * 50.0)) + 2,
    )
