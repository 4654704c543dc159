"""Steady-state unbalance response of the controlled rig: the linear closed loop driven at 1x.

At a constant spin speed ``Omega`` the unbalance ``u_j = m_j e_j e^{j phi_j}``
(kg m) at plane ``j`` exerts ``F_x = m_j e_j Omega^2 cos(Omega t + phi_j)``,
``F_y = m_j e_j Omega^2 sin(Omega t + phi_j)`` (docs/physics.md 3.5), i.e. the
phasors (``f(t) = Re(F e^{j Omega t})``)::

    F_x = u_j Omega^2,   F_y = -j u_j Omega^2

The closed loop (plant of the paper's Fig. 5 from :func:`twin.analysis.linear.plant`,
the controller of :func:`twin.analysis.closedloop.controller` at the bias of the
parameter set in force at that speed, :func:`twin.analysis.closedloop.closed_loop`)
answers with the state phasor ``X = (j Omega I - A(Omega))^-1 B F``; any
relative deflection ``d = S xi`` (rotor minus stator, m) follows as
``D = S X``, the AMB control currents (A) as ``C_i X``. This is the classic
steady-state unbalance response of rotordynamics (e.g. Genta, *Dynamics of
Rotating Systems*, 2005, Sec. 4.8), here of the controlled rig instead of a
rotor on fixed bearings. It ignores the ramp rate (the run-up's peak lags it
by a fraction of the resonance width), the AMB nonlinearity, the PWM and the
fixed-point quantisation.

Of a pair of outputs ``(x, y) = Re([X, Y] e^{j Omega t})`` the forward 1x
component is ``(X + j Y)/2``, the radius of the forward circular orbit: the
quantity the simulator's kernel demodulates with ``e^{-j phi}``
(:func:`twin.sim.runner.synchronous_response`).

How it is computed:

* the closed-loop matrix is affine in ``Omega``, ``A(Omega) = A0 + Omega Ag``
  (only the gyroscopic term ``Omega G`` of the mechanics depends on it), so
  it is built once per controller set (:func:`loop_at_bias`) and evaluated
  for every speed from the two matrices;
* the response is linear in the complex unbalances,
  ``X(Omega) = sum_j u_j h_j(Omega)``: the influence coefficients ``h_j``
  (response per 1 kg m at phase 0, :func:`influence_coefficients`) are
  computed once per rig and controller, and the unbalance phases are then
  free to change (this is what makes them cheap to calibrate,
  :mod:`twin.calibrate`);
* the loop mixes metres, volts and amperes over many decades (entries of
  ``A`` from 1e-3 to 3e10 1/s), so every solve is done on the diagonally
  balanced matrix ``T^-1 A T`` (``scipy.linalg.matrix_balance``, as
  :func:`twin.analysis.closedloop.frequency_response`); ``T`` is that of ``A0``, once
  per set: on the reference rig the result is within 3e-14 of balancing at
  every speed, where the unbalanced solve is off by up to 2e-11.

Location names (:data:`LOCATIONS`) are those of the run summary's
synchronous response (:data:`twin.sim.model.SYNC_LOCATIONS`) plus the two
control currents; :data:`LOCATION_ALIASES` maps the rig's touchdown names
(``touchdown_upper``, ``touchdown_lower``, accepted in calibration files) to
them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg as sla

from twin.analysis.closedloop import closed_loop
from twin.analysis.linear import DEFLECTION_LOCATIONS, mechanics, plant

#: relative-deflection outputs: name in the result (the run summary's) -> rig location
DEFLECTIONS = {
    "upper_sensor": "sensor_upper", "lower_sensor": "sensor_lower", "specimen": "specimen",
    "amb_upper": "amb_upper", "amb_lower": "amb_lower",
    "tdb_upper": "touchdown_upper", "tdb_lower": "touchdown_lower",
}
#: control-current outputs: name -> closed-loop outputs ``i_c`` (x, y)
CURRENTS = {"current_upper": (0, 1), "current_lower": (2, 3)}
#: every output location, in the row order of :class:`InfluenceCoefficients`
LOCATIONS = tuple(DEFLECTIONS) + tuple(CURRENTS)
#: other accepted names -> name in :data:`LOCATIONS` (the rig's names of the touchdown bearings)
LOCATION_ALIASES = {"touchdown_upper": "tdb_upper", "touchdown_lower": "tdb_lower"}
#: speeds solved at once (bounds the stacked ``(n, ns, ns)`` complex matrices to ~20 MB)
_BATCH = 64


@dataclass(frozen=True)
class LoopAtBias:
    """One controller set's closed loop, affine in speed: ``A = A0 + Omega Ag`` (Omega in rad/s).

    Attributes
    ----------
    A0, Ag : ndarray (ns, ns)
        State matrix at standstill (1/s) and its derivative in speed (-).
    B_un : ndarray (ns, 8)
        Unbalance force inputs (x, y per plane, N).
    C_out : ndarray (2 * len(LOCATIONS), ns)
        x and y rows of every location in :data:`LOCATIONS` (m, A).
    scale : ndarray (ns,)
        Diagonal balancing ``T`` of ``A0`` (powers of 2): the solves use ``T^-1 A T``.
    cl0 : control.StateSpace
        The closed loop at standstill (labelled, for the sensitivity).
    """
    A0: np.ndarray
    Ag: np.ndarray
    B_un: np.ndarray
    C_out: np.ndarray
    scale: np.ndarray
    cl0: object

    def max_real_pole(self, omega_rad_s: float) -> float:
        """Largest real part of the closed-loop poles at a speed (1/s)."""
        return float(np.max(np.linalg.eigvals(self.A0 + omega_rad_s * self.Ag).real))


def loop_at_bias(rig, ps) -> LoopAtBias:
    """Build :class:`LoopAtBias` for a controlled rig and a ``firmware_model.params.ParameterSet``.

    The plant is linearised at the set's ``bias_current_a``; ``Ag`` is the
    gyroscopic block ``-M^-1 G`` of the mechanics' ``[xi, xi']`` states.
    """
    ib = ps.plant_bias
    mech = mechanics(rig, with_stator=True, bias_current_a=ib, include_pmsm=True)
    cl0 = closed_loop(rig, ps, speed_rad_s=0.0, plant_sys=plant(rig, speed_rad_s=0.0, bias_current_a=ib, mech=mech))
    ns, n = cl0.A.shape[0], mech.M.shape[0]
    # the mechanics' [xi, xi'] are the first states of the closed loop (plant first, its
    # electromechanical block first): check it on the deflection outputs
    dq = [cl0.output_labels.index(f"dq[{i}]") for i in range(2 * len(DEFLECTION_LOCATIONS))]
    s_dq = np.vstack([mech.relative(rig, loc) for loc in DEFLECTION_LOCATIONS])
    if not (np.allclose(cl0.C[dq, :n], s_dq, rtol=0, atol=1e-12) and not np.any(cl0.C[dq, n:])):
        raise RuntimeError("closed-loop state order changed: xi is not the first block")
    Ag = np.zeros((ns, ns))
    Ag[n:2 * n, n:2 * n] = -np.linalg.solve(mech.M, mech.G)
    rows = []
    for loc in DEFLECTIONS.values():
        sel = np.zeros((2, ns))
        sel[:, :n] = mech.relative(rig, loc)
        rows.append(sel)
    for ix, iy in CURRENTS.values():
        rows.append(cl0.C[[cl0.output_labels.index(f"i_c[{ix}]"), cl0.output_labels.index(f"i_c[{iy}]")]])
    b_in = [cl0.input_labels.index(f"f_un[{i}]") for i in range(8)]
    _, (scale, _) = sla.matrix_balance(cl0.A, permute=False, separate=True)
    return LoopAtBias(cl0.A, Ag, cl0.B[:, b_in], np.vstack(rows), scale, cl0)


@dataclass(frozen=True)
class InfluenceCoefficients:
    """Steady-state 1x response per unit unbalance (1 kg m, phase 0) at each plane.

    Attributes
    ----------
    speeds_rpm : ndarray (ns,)
    x, y : ndarray complex (len(LOCATIONS), ns, nplanes)
        Phasors of the x and y outputs (m or A per kg m) per location, speed and plane.
    h : ndarray complex (len(LOCATIONS), ns, nplanes)
        Forward component ``(x + j y) / 2``.
    """
    speeds_rpm: np.ndarray
    x: np.ndarray
    y: np.ndarray
    h: np.ndarray

    @staticmethod
    def _u(unbalance_kg_m, phase_rad) -> np.ndarray:
        return np.asarray(unbalance_kg_m, float) * np.exp(1j * np.asarray(phase_rad, float))

    def phasors(self, unbalance_kg_m, phase_rad) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)``, each ``(len(LOCATIONS), ns)`` complex (m, A), for these unbalances (kg m, rad)."""
        u = self._u(unbalance_kg_m, phase_rad)
        return self.x @ u, self.y @ u

    def forward(self, unbalance_kg_m, phase_rad) -> np.ndarray:
        """``(len(LOCATIONS), ns)`` complex forward 1x component (m, A) for these unbalances."""
        return self.h @ self._u(unbalance_kg_m, phase_rad)

    def amplitude(self, unbalance_kg_m, phase_rad) -> np.ndarray:
        """``(len(LOCATIONS), ns)``: forward 1x amplitude (m, A) for these unbalances."""
        return np.abs(self.forward(unbalance_kg_m, phase_rad))


def _unit_forces(nplanes: int) -> np.ndarray:
    """``(2 nplanes, nplanes)`` force phasors per unit ``u_j Omega^2``: ``F_x = 1``, ``F_y = -j`` at plane j."""
    f = np.zeros((2 * nplanes, nplanes), complex)
    f[0::2, :] = np.eye(nplanes)
    f[1::2, :] = -1j * np.eye(nplanes)
    return f


def unbalance_forces(rig, omega_rad_s: float) -> np.ndarray:
    """``(8,)`` complex force phasors (N) at the rig's unbalance planes: ``[F_x0, F_y0, F_x1, ...]``."""
    ub = rig.rotor.unbalances
    u = InfluenceCoefficients._u([p.unbalance_kg_m for p in ub], [p.phase_rad for p in ub])
    return omega_rad_s ** 2 * (_unit_forces(len(ub)) @ u)


def influence_coefficients(loops: dict, schedule: Callable, speeds_rpm) -> InfluenceCoefficients:
    """Influence coefficients over speed.

    Parameters
    ----------
    loops : dict
        ``key -> LoopAtBias``.
    schedule : callable
        ``schedule(speed_rpm) -> key``: the controller set in force at a speed.
    speeds_rpm : array_like (ns,)

    Returns
    -------
    InfluenceCoefficients
    """
    speeds = np.asarray(speeds_rpm, float)
    nloc = len(LOCATIONS)
    nplanes = next(iter(loops.values())).B_un.shape[1] // 2
    hx = np.zeros((nloc, len(speeds), nplanes), complex)
    hy = np.zeros_like(hx)
    keys = [schedule(s) for s in speeds]
    f = _unit_forces(nplanes)
    for key in dict.fromkeys(keys):
        lp = loops[key]
        sc = lp.scale
        # balanced: T^-1 (j w I - A) T y = T^-1 B F, outputs C T y
        A0, Ag = lp.A0 / sc[:, None] * sc[None, :], lp.Ag / sc[:, None] * sc[None, :]
        bf, c = (lp.B_un / sc[:, None]) @ f, lp.C_out * sc[None, :]
        eye = np.eye(A0.shape[0])
        idx_all = np.array([i for i, k in enumerate(keys) if k == key])
        for b in range(0, len(idx_all), _BATCH):
            idx = idx_all[b:b + _BATCH]
            w = speeds[idx] * np.pi / 30.0
            rhs = bf[None, :, :] * (w ** 2)[:, None, None]                              # (nw, ns, nplanes)
            mats = 1j * w[:, None, None] * eye[None] - (A0[None] + w[:, None, None] * Ag[None])
            out = np.einsum("os,wsp->owp", c, np.linalg.solve(mats, rhs))              # (2 nloc, nw, nplanes)
            hx[:, idx, :], hy[:, idx, :] = out[0::2], out[1::2]
    return InfluenceCoefficients(speeds, hx, hy, 0.5 * (hx + 1j * hy))


def unbalance_response(rig, params_schedule, speeds_rpm) -> dict:
    """Steady-state 1x response of the closed loop to the rig's unbalance (the linear run-up prediction).

    Parameters
    ----------
    rig : RigSpec
        A full rig (AMBs, sensors, amplifier) with ``[[rotor.unbalances]]``.
    params_schedule : ParameterSet or callable
        The controller in use: one ``firmware_model.params.ParameterSet`` for
        all speeds, or ``params_schedule(speed_rpm) -> ParameterSet`` (e.g.
        :func:`scenario_schedule`, 7.6 A below 6,000 rpm, 4.3 A above); its
        ``bias_current_a`` sets the plant's linearisation.
    speeds_rpm : array_like (ns,)

    Returns
    -------
    dict
        ``"speeds_rpm"``: ``(ns,)`` float; then per location of :data:`LOCATIONS`
        a dict: ``"x"``, ``"y"``: ``(ns,)`` complex phasors of the relative
        deflection (m) or control current (A), ``x(t) = Re(X e^{j Omega t})``,
        rotor angle 0 at ``t = 0``; ``"forward"``: ``(ns,)`` complex
        forward-whirl amplitude ``(X + j Y) / 2`` (what the simulator's
        synchronous response demodulates); ``"amplitude_m"`` (deflections) or
        ``"amplitude_a"`` (currents): ``(ns,)`` its magnitude.
    """
    schedule: Callable = params_schedule if callable(params_schedule) else (lambda rpm: params_schedule)
    speeds = np.asarray(speeds_rpm, float)
    sets = {}  # id -> ParameterSet: the sets are held, so an id is not reused
    keys = []
    for rpm in speeds:
        ps = schedule(float(rpm))
        sets.setdefault(id(ps), ps)
        keys.append(id(ps))
    loops = {k: loop_at_bias(rig, ps) for k, ps in sets.items()}
    at = dict(zip(speeds.tolist(), keys))
    ic = influence_coefficients(loops, lambda rpm: at[float(rpm)], speeds)
    ub = rig.rotor.unbalances
    u = ([p.unbalance_kg_m for p in ub], [p.phase_rad for p in ub])
    x, y = ic.phasors(*u)
    fwd = ic.forward(*u)
    out: dict = {"speeds_rpm": speeds}
    for i, loc in enumerate(LOCATIONS):
        unit = "amplitude_a" if loc in CURRENTS else "amplitude_m"
        out[loc] = {"x": x[i], "y": y[i], "forward": fwd[i], unit: np.abs(fwd[i])}
    return out


def scenario_schedule(scn):
    """``schedule(speed_rpm) -> ParameterSet`` of a run-up scenario's controller switches.

    A switch at a speed applies from that speed up; a switch at a time applies
    from the profile's speed at that time (a monotonic run-up is assumed).
    """
    from firmware_model.params import load_params
    from twin.sim.model import speed_at
    steps = [(0.0, load_params(scn.controller))]
    for sw in scn.switches:
        w = sw.at_speed_rad_s if sw.at_speed_rad_s is not None else speed_at(scn, sw.at_time_s)
        steps.append((w * 30.0 / np.pi, load_params(sw.controller)))
    steps.sort(key=lambda s: s[0])

    def schedule(rpm: float):
        ps = steps[0][1]
        for at, p in steps:
            if rpm >= at:
                ps = p
        return ps
    return schedule


def peak_speed_rpm(result: dict, location: str, *, lo_rpm: float = 0.0, hi_rpm: float = np.inf) -> float:
    """Speed (rpm) of the largest amplitude at ``location`` within ``[lo_rpm, hi_rpm]``, refined by a parabola."""
    rpm = result["speeds_rpm"]
    r = result[location]
    a = r["amplitude_a"] if "amplitude_a" in r else r["amplitude_m"]
    idx = np.flatnonzero((rpm >= lo_rpm) & (rpm <= hi_rpm))
    k = idx[np.argmax(a[idx])]
    if 0 < k < len(rpm) - 1:
        y0, y1, y2 = a[k - 1], a[k], a[k + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            h = rpm[k + 1] - rpm[k]
            return float(rpm[k] + 0.5 * h * (y0 - y2) / den)
    return float(rpm[k])
