"""The controlled rig as linear models: the controller in continuous form, closed loop, sensitivity.

The controller is the firmware's structure (paper Fig. 10A; ``firmware_model``)
as continuous transfer functions, per radial direction (same set for x and y):

* ``I*_u = -(C_q,uu y_u + C_q,ul y_l)``, ``I*_l = -(C_q,lu y_u + C_q,ll y_l)``
* ``C_q,ii(s) = [Kp + Ki/s + Kd s/(1 + s/w_d)] / (1 + s/w_lp)`` (decentral PID)
* ``C_q,ij(s) = (Kp + Kd s)/(1 + s/w_lp)`` (PD coupling)
* ``U_set = C_I(s) (I* - I_f)``, ``C_I(s) = (Kp + Ki/s)/(1 + s/w_lp)`` (current PI)

The command limit and the voltage clamp are not part of the linear model.

The blocks are connected by signal name as python-control's ``interconnect`` does (same
signals, same state order: the blocks' states one after the other), but algebraically
(:func:`connect`): with all blocks stacked, ``x' = A x + B u_b``, ``y_b = C x + D u_b``, and the
connections ``u_b = H y_b + G r`` (``r`` the external inputs),

    y_b = M (C x + D G r),  M = (I - D H)^-1
    x'  = (A + B H M C) x + B (G + H M D G) r

``interconnect`` linearises the connected system numerically (one evaluation per state and
input), which took about 0.2 s per closed loop; ``tests/test_closedloop.py`` checks the two
against each other (matrices, poles and frequency response).
Sensitivity (paper Eq. 7, ISO 14839-3): noise ``n_i`` added to the measured
position ``i``; ``S_ii = (y_i + n_i)/n_i``. ISO 14839-3 zones on the peak of
``|S_ii|``: A < 9.5 dB (3), B < 12 dB (4), C < 14 dB (5), D above.
"""
from __future__ import annotations

import functools

import control
import numpy as np
import scipy.linalg as sla

from twin.analysis.linear import plant
from twin.checks import num
from twin.errors import InputError

#: ISO 14839-3 zone limits on the peak sensitivity (dB): A/B, B/C, C/D
ISO_14839_ZONES_DB = (9.5, 12.0, 14.0)


def iso_zone(peak_db: float) -> str:
    """ISO 14839-3 zone (A, B, C or D) of a peak sensitivity in dB."""
    for zone, limit in zip("ABC", ISO_14839_ZONES_DB):
        if peak_db < limit:
            return zone
    return "D"


def _lp(f_hz, enabled=True):
    if not enabled:
        return control.tf([1.0], [1.0])
    w = 2 * np.pi * f_hz
    return control.tf([w], [1.0, w])


def _pid(p):
    s = control.tf([1.0, 0.0], [1.0])
    wd = 2 * np.pi * p.d_lowpass_hz
    c = p.kp_a_per_m + p.ki_a_per_m_s / s + p.kd_a_s_per_m * s * _lp(p.d_lowpass_hz) / wd * wd
    return c * _lp(p.lowpass_hz)


def _pd(p):
    s = control.tf([1.0, 0.0], [1.0])
    return (p.kp_a_per_m + p.kd_a_s_per_m * s) * _lp(p.lowpass_hz)


def _pi(p):
    s = control.tf([1.0, 0.0], [1.0])
    return (p.kp_v_per_a + p.ki_v_per_a_s / s) * _lp(p.lowpass_hz, p.lowpass_enabled)


def connect(blocks, inplist, outlist, *, name: str | None = None) -> control.StateSpace:
    """The blocks (python-control ``StateSpace`` with named signals) connected by signal name.

    A block input is driven by the block output of the same name, or else by the external
    input of that name (``inplist``); ``outlist`` names block outputs. The result has the
    inputs ``inplist`` and outputs ``outlist``, and the blocks' states in the order of
    ``blocks`` (as ``control.interconnect(blocks, inplist=..., outlist=..., inputs=inplist,
    outputs=outlist)``), built algebraically (module docstring).

    Raises
    ------
    ValueError
        A signal output by two blocks, a block input that nothing drives, an unknown
        output name, or an algebraic loop without a solution (``I - D H`` singular).
    """
    A = sla.block_diag(*[np.atleast_2d(b.A) if b.nstates else np.zeros((0, 0)) for b in blocks])
    B = sla.block_diag(*[b.B if b.nstates else np.zeros((0, b.ninputs)) for b in blocks])
    C = sla.block_diag(*[b.C if b.nstates else np.zeros((b.noutputs, 0)) for b in blocks])
    D = sla.block_diag(*[b.D for b in blocks])
    in_labels = [lab for b in blocks for lab in b.input_labels]
    out_labels = [lab for b in blocks for lab in b.output_labels]
    out_index = {}
    for k, lab in enumerate(out_labels):
        if lab in out_index:
            raise ValueError(f"signal {lab} is an output of two blocks")
        out_index[lab] = k
    ext_index = {lab: k for k, lab in enumerate(inplist)}
    H = np.zeros((len(in_labels), len(out_labels)))
    G = np.zeros((len(in_labels), len(inplist)))
    for i, lab in enumerate(in_labels):
        if lab in out_index:
            H[i, out_index[lab]] = 1.0
        elif lab in ext_index:
            G[i, ext_index[lab]] = 1.0
        else:
            raise ValueError(f"block input {lab} is driven by no block output and no external input")
    try:
        S = np.array([out_index[lab] for lab in outlist], int)
    except KeyError as e:
        raise ValueError(f"output {e.args[0]} is no block's output") from None
    # the static loop of the direct terms: y_b = C x + D (H y_b + G r)
    I_DH = np.eye(len(out_labels)) - D @ H
    if np.linalg.cond(I_DH) > 1e12:
        raise ValueError("the connection has an algebraic loop without a unique solution")
    sol = np.linalg.solve(I_DH, np.hstack([C, D @ G]))
    MC, MDG = sol[:, :C.shape[1]], sol[:, C.shape[1]:]
    Acl = A + B @ H @ MC
    Bcl = B @ (G + H @ MDG)
    return control.ss(Acl, Bcl, MC[S], MDG[S], inputs=list(inplist), outputs=list(outlist), name=name)


def controller(ps) -> control.StateSpace:
    """Continuous controller: inputs ``y_sen[0..3]``, ``i_f[0..3]``; outputs ``u_set[0..3]``.

    Channel order ``[upper_x, upper_y, lower_x, lower_y]``. ``ps`` is a
    ``firmware_model.params.ParameterSet`` (frozen: the realisation is kept per set's values,
    the transfer-function algebra took 0.15 s per call).
    """
    try:
        mats = _controller_matrices(ps)
    except TypeError:               # a set with an unhashable field: no caching
        mats = _controller_matrices.__wrapped__(ps)
    inputs = [f"y_sen[{i}]" for i in range(4)] + [f"i_f[{i}]" for i in range(4)]
    outputs = [f"u_set[{i}]" for i in range(4)]
    return control.ss(*(m.copy() for m in mats), inputs=inputs, outputs=outputs, name="controller")


@functools.lru_cache(maxsize=128)
def _controller_matrices(ps):
    """``(A, B, C, D)`` of :func:`controller` (read-only)."""
    blocks = []
    c_uu, c_ll = _pid(ps.pos_upper), _pid(ps.pos_lower)
    c_ul, c_lu = _pd(ps.cpl_upper_from_lower), _pd(ps.cpl_lower_from_upper)
    ci_u, ci_l = _pi(ps.cur_upper), _pi(ps.cur_lower)
    for iu, il in ((0, 2), (1, 3)):
        # position: I*_u = -(C_uu y_u + C_ul y_l), I*_l = -(C_lu y_u + C_ll y_l)
        for name, tf, src, dst in (("uu", c_uu, iu, iu), ("ul", c_ul, il, iu), ("lu", c_lu, iu, il),
                                   ("ll", c_ll, il, il)):
            blocks.append(control.ss(-tf, inputs=f"y_sen[{src}]", outputs=f"i_{name}[{dst}]",
                                     name=f"c_{name}{dst}"))
        blocks.append(control.summing_junction([f"i_uu[{iu}]", f"i_ul[{iu}]"], f"i_set[{iu}]", name=f"sum{iu}"))
        blocks.append(control.summing_junction([f"i_lu[{il}]", f"i_ll[{il}]"], f"i_set[{il}]", name=f"sum{il}"))
        for ch, ci in ((iu, ci_u), (il, ci_l)):
            blocks.append(control.summing_junction([f"i_set[{ch}]", f"-i_f[{ch}]"], f"e[{ch}]", name=f"err{ch}"))
            blocks.append(control.ss(ci, inputs=f"e[{ch}]", outputs=f"u_set[{ch}]", name=f"current{ch}"))
    inputs = [f"y_sen[{i}]" for i in range(4)] + [f"i_f[{i}]" for i in range(4)]
    outputs = [f"u_set[{i}]" for i in range(4)]
    c = connect(blocks, inputs, outputs, name="controller")
    mats = tuple(np.array(m, float) for m in (c.A, c.B, c.C, c.D))
    for m in mats:
        m.flags.writeable = False
    return mats


def closed_loop(rig, ps, *, speed_rad_s: float, bias_current_a: float | None = None,
                plant_sys: control.StateSpace | None = None) -> control.StateSpace:
    """Closed loop with inputs ``f_un[0..7]``, ``n[0..3]`` (position noise, m) and outputs of the plant.

    Outputs: ``dq[0..9]``, ``i_c[0..3]``, ``y_sen[0..3]``, ``i_f[0..3]``, ``y_meas[0..3]``
    (= y_sen + n, the signal the controller sees) and ``u_set[0..3]``.
    """
    ib = ps.plant_bias if bias_current_a is None else bias_current_a
    P = plant_sys if plant_sys is not None else plant(rig, speed_rad_s=speed_rad_s, bias_current_a=ib)
    C = controller(ps)
    C = control.ss(C.A, C.B, C.C, C.D, inputs=[f"y_meas[{i}]" for i in range(4)] + [f"i_f[{i}]" for i in range(4)],
                   outputs=[f"u_set[{i}]" for i in range(4)], name="controller")
    noise = control.ss([], [], [], np.hstack([np.eye(4), np.eye(4)]),
                       inputs=[f"y_sen[{i}]" for i in range(4)] + [f"n[{i}]" for i in range(4)],
                       outputs=[f"y_meas[{i}]" for i in range(4)], name="noise")
    outs = ([f"dq[{i}]" for i in range(10)] + [f"i_c[{i}]" for i in range(4)] + [f"y_sen[{i}]" for i in range(4)]
            + [f"i_f[{i}]" for i in range(4)] + [f"y_meas[{i}]" for i in range(4)] + [f"u_set[{i}]" for i in range(4)])
    ins = [f"f_un[{i}]" for i in range(8)] + [f"n[{i}]" for i in range(4)]
    return connect([P, C, noise], ins, outs, name="closed_loop")


#: speed (rad/s) of the second plant build of :func:`plant_over_speed`
_SECOND_SPEED_RAD_S = 1000.0


def plant_over_speed(rig, bias_current_a, mech=None):
    """``omega -> plant(rig, speed_rad_s=omega, ...)`` from two builds of :func:`twin.analysis.linear.plant`.

    Only the gyroscopic block depends on the speed, linearly: ``A(Omega) = A_0 + Omega A_1``
    with ``A_1 = (A(Omega_1) - A_0) / Omega_1``; ``B``, ``C``, ``D`` and the signal names are
    those of the plant. ``tests/test_unbalance_response.py`` checks the affinity of the closed loop.
    """
    from twin.analysis.linear import mechanics
    if mech is None:
        mech = mechanics(rig, with_stator=True, bias_current_a=bias_current_a, include_pmsm=True)
    p0 = plant(rig, speed_rad_s=0.0, bias_current_a=bias_current_a, mech=mech)
    p1 = plant(rig, speed_rad_s=_SECOND_SPEED_RAD_S, bias_current_a=bias_current_a, mech=mech)
    A1 = (p1.A - p0.A) / _SECOND_SPEED_RAD_S

    def at(speed_rad_s: float) -> control.StateSpace:
        return control.ss(p0.A + speed_rad_s * A1, p0.B, p0.C, p0.D, inputs=p0.input_labels,
                          outputs=p0.output_labels, name="plant")
    return at


def max_real_pole(cl: control.StateSpace) -> float:
    """Largest real part of the closed-loop poles (1/s); negative means stable."""
    # scipy's eigvals: numpy's takes ~100x longer on these badly scaled matrices (twin.design.lft.eigenvalues)
    return float(np.max(sla.eigvals(cl.A, check_finite=False).real))


def first_unstable_speed(rig, ps, speeds_rpm) -> tuple[float, float] | None:
    """First of ``speeds_rpm`` at which the linear closed loop with ``ps`` has a pole with ``Re >= 0``.

    The plant is the Fig. 5 model with stator and PMSM at the set's bias
    current (as :func:`closed_loop_campbell`). Returns ``(speed_rpm,
    largest real part in 1/s)``, or ``None`` if the loop is stable at
    every speed given.
    """
    plant_at = plant_over_speed(rig, ps.plant_bias)
    for rpm in speeds_rpm:
        w = float(rpm) * np.pi / 30
        re = max_real_pole(closed_loop(rig, ps, speed_rad_s=w, plant_sys=plant_at(w)))
        if re >= 0:
            return float(rpm), re
    return None


def require_levitation(rig, scn, *, speeds_per_set: int = 3) -> None:
    """Refuse a scenario whose controller sets cannot levitate the rotor on the linear model.

    Each set (the initial one and every switch's) is checked at
    ``speeds_per_set`` evenly spaced speeds of the range the scenario runs
    it over (:meth:`twin.inputs.scenario.Scenario.controller_speed_ranges`).

    Raises
    ------
    InputError
        Naming the parameter file, the failing speed and the largest
        closed-loop pole real part.
    """
    from firmware_model.params import load_params
    for ctrl, lo, hi in scn.controller_speed_ranges():
        lo_rpm, hi_rpm = (round(w * 30 / np.pi, 6) for w in (lo, hi))
        ps = load_params(ctrl)
        bad = first_unstable_speed(rig, ps, np.unique(np.linspace(lo_rpm, hi_rpm, speeds_per_set)))
        if bad is not None:
            rpm, re = bad
            raise InputError(str(ctrl), "(closed loop)",
                             f"cannot levitate the rotor: the linear closed loop on rig {rig.name} is unstable at "
                             f"{num(round(rpm, 3))} rpm (largest pole real part {re:+.3g} 1/s); scenario {scn.name} "
                             f"uses this set from {num(lo_rpm)} to {num(hi_rpm)} rpm (pass --force to run anyway)")


def frequency_response(sys: control.StateSpace, freqs_hz, rows, cols) -> np.ndarray:
    """``C (sI - A)^-1 B + D`` at ``s = j 2 pi f``, ``(len(rows), len(cols), nf)``, after balancing ``A``.

    The interconnected models mix metres, volts and amperes over 10 decades of
    time constants; diagonal balancing (``scipy.linalg.matrix_balance``)
    keeps the evaluation accurate where an unbalanced realization loses digits.
    """
    Ab, (sc, _) = sla.matrix_balance(sys.A, permute=False, separate=True)
    Bb = sys.B[:, cols] / sc[:, None]
    Cb = sys.C[rows] * sc[None, :]
    D = sys.D[np.ix_(rows, cols)]
    eye = np.eye(Ab.shape[0])
    out = np.empty((len(rows), len(cols), len(freqs_hz)), complex)
    for k, f in enumerate(freqs_hz):
        out[:, :, k] = Cb @ np.linalg.solve(2j * np.pi * f * eye - Ab, Bb) + D
    return out


def sensitivity(cl: control.StateSpace, freqs_hz) -> np.ndarray:
    """``|S_ii(j w)|`` (dB), ``(4, nf)``: noise on measured position i -> measured position i (paper Eq. 7)."""
    n_in = [cl.input_labels.index(f"n[{i}]") for i in range(4)]
    y_out = [cl.output_labels.index(f"y_meas[{i}]") for i in range(4)]
    H = frequency_response(cl, freqs_hz, y_out, n_in)
    return 20 * np.log10(np.abs(np.array([H[i, i] for i in range(4)])))


def sensitivity_peaks_db(cl: control.StateSpace, freqs_hz: np.ndarray) -> np.ndarray:
    """Peak ``|S_ii|`` (dB) per channel over ``freqs_hz``."""
    return sensitivity(cl, freqs_hz).max(axis=1)


def closed_loop_campbell(rig, schedule, speeds_rpm, *, fmax_hz: float = 1000.0):
    """Campbell diagram of the controlled rig (plant of Fig. 5 + controller, stator and PMSM included).

    Parameters
    ----------
    rig : RigSpec
    schedule : callable
        ``schedule(speed_rpm) -> ParameterSet``: the controller (and bias) in use at a speed,
        e.g. the run-up's 7.6 A set below 6,000 rpm and the 4.3 A set above.
    speeds_rpm : array
    fmax_hz : float

    Returns
    -------
    twin.analysis.campbell.CampbellResult
        Rotor modes only (controller and filter modes have no rotor participation and are left out).
    """
    from twin.analysis.campbell import campbell
    from twin.analysis.linear import mechanics
    mechs, plants = {}, {}

    def A_at(w):
        ps = schedule(w * 30 / np.pi)
        ib = ps.plant_bias
        if ib not in mechs:
            mechs[ib] = mechanics(rig, with_stator=True, bias_current_a=ib, include_pmsm=True)
            plants[ib] = plant_over_speed(rig, ib, mechs[ib])
        return closed_loop(rig, ps, speed_rad_s=w, plant_sys=plants[ib](w)).A

    A0 = A_at(0.0)
    mech = next(iter(mechs.values()))
    cx, cy = mech.rotor_translations()
    n = mech.M.shape[0]
    pad = np.zeros((cx.shape[0], A0.shape[0] - n))
    Cx, Cy = np.hstack([cx, pad]), np.hstack([cy, pad])  # xi is the first block of the closed loop's state
    # 3e-4: controller, filter and integrator modes stay below 1.2e-4 of the largest rotor share, the
    # stator's housing tilt (283 Hz, excited at 17,000 rpm) has 7e-4 to 2e-3 depending on the gains
    # (shares are normalised with the controller states); checked at 0-30,000 rpm with the run-up PID
    # before and after its calibration (1e-3 lost the housing tilt for the calibrated gains)
    return campbell(A_at, np.asarray(speeds_rpm, float) * np.pi / 30, Cx, Cy, fmax_hz=fmax_hz,
                    min_participation=3e-4)


def sensitivity_curves(rig, ps, speeds_rpm, freqs_hz):
    """``|S_ii(j w)|`` (dB) per speed and channel: noise on the measured position -> measured position.

    Returns ``(nspeed, 4, nfreq)`` in dB (paper Eq. 7).
    """
    out = np.zeros((len(speeds_rpm), 4, len(freqs_hz)))
    plant_at = plant_over_speed(rig, ps.plant_bias) if len(speeds_rpm) > 1 else None
    for k, rpm in enumerate(speeds_rpm):
        w = rpm * np.pi / 30
        cl = closed_loop(rig, ps, speed_rad_s=w, plant_sys=plant_at(w) if plant_at else None)
        eig = sla.eigvals(cl.A, check_finite=False)
        if eig.real.max() >= 0:
            raise InputError(ps.source, "(closed loop)", f"the linear closed loop on rig {rig.name} is unstable at "
                                                         f"{num(rpm)} rpm (largest pole real part "
                                                         f"{eig.real.max():+.3g} 1/s): no sensitivity")
        out[k] = sensitivity(cl, freqs_hz)
    return out
