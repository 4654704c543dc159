"""Steady-state unbalance response of the controlled rig: the linear closed loop driven at 1x.

At a constant spin speed ``Omega`` the unbalance ``m_j e_j`` at plane ``j``
(angle ``phi_j``) exerts ``F_x = m_j e_j Omega^2 cos(Omega t + phi_j)``,
``F_y = m_j e_j Omega^2 sin(Omega t + phi_j)`` (PHYSICS.md 3.5), i.e. the
phasors (``f(t) = Re(F e^{j Omega t})``)::

    F_x = m_j e_j Omega^2 e^{j phi_j},   F_y = -j m_j e_j Omega^2 e^{j phi_j}

The closed loop (plant of the paper's Fig. 5 from :func:`twin.linear.plant`,
the controller of :func:`twin.closedloop.controller` at the bias of the
parameter set in force at that speed) answers with the state phasor
``X = (j Omega I - A)^-1 B F``; any relative deflection ``d = S xi`` follows as
``D = S X``. This is the classic steady-state unbalance response of
rotordynamics (e.g. Genta, *Dynamics of Rotating Systems*, 2005, Sec. 4.8),
here of the controlled rig instead of a rotor on fixed bearings. It ignores
the ramp rate (the run-up's peak lags it by a fraction of the resonance width),
the AMB nonlinearity, the PWM and the fixed-point quantisation.

The closed-loop matrix is affine in ``Omega`` (only the gyroscopic term
``Omega G`` depends on it), so it is built twice per parameter set
(``Omega = 0`` and ``1 rad/s``) and evaluated for every speed from the two.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.linalg as sla

from twin.closedloop import closed_loop
from twin.linear import mechanics, plant
from twin.rig import RigSpec

#: output locations: name in the result -> rig location
LOCATIONS = {
    "upper_sensor": "sensor_upper", "lower_sensor": "sensor_lower", "specimen": "specimen",
    "amb_upper": "amb_upper", "amb_lower": "amb_lower",
    "tdb_upper": "touchdown_upper", "tdb_lower": "touchdown_lower",
}


def _affine_closed_loop(rig: RigSpec, ps):
    """``(A0, A1, B_f, n_xi, mech)`` with ``A(Omega) = A0 + Omega A1``; ``B_f`` the 8 unbalance-force columns."""
    ib = ps.bias_current_a
    mech = mechanics(rig, with_stator=True, bias_current_a=ib, include_pmsm=True)
    cl0 = closed_loop(rig, ps, speed_rad_s=0.0, plant_sys=plant(rig, speed_rad_s=0.0, bias_current_a=ib, mech=mech))
    cl1 = closed_loop(rig, ps, speed_rad_s=1.0, plant_sys=plant(rig, speed_rad_s=1.0, bias_current_a=ib, mech=mech))
    n = mech.M.shape[0]
    # the mechanics' [xi, xi'] are the first states of the closed loop (plant first, its
    # electromechanical block first): check it on the deflection outputs
    dq = [cl0.output_labels.index(f"dq[{i}]") for i in range(10)]
    from twin.linear import DEFLECTION_LOCATIONS
    s_dq = np.vstack([mech.relative(rig, loc) for loc in DEFLECTION_LOCATIONS])
    if not (np.allclose(cl0.C[dq, :n], s_dq, rtol=0, atol=1e-12) and not np.any(cl0.C[dq, n:])):
        raise RuntimeError("closed-loop state order changed: xi is not the first block")
    cols = [cl0.input_labels.index(f"f_un[{i}]") for i in range(8)]
    return cl0.A, cl1.A - cl0.A, cl0.B[:, cols], n, mech


def unbalance_forces(rig: RigSpec, omega_rad_s: float) -> np.ndarray:
    """``(8,)`` complex force phasors (N) at the rig's unbalance planes: ``[F_x0, F_y0, F_x1, ...]``."""
    f = np.zeros(2 * len(rig.rotor.unbalances), complex)
    for j, u in enumerate(rig.rotor.unbalances):
        p = u.unbalance_kg_m * omega_rad_s**2 * np.exp(1j * u.phase_rad)
        f[2 * j], f[2 * j + 1] = p, -1j * p
    return f


def unbalance_response(rig: RigSpec, params_schedule, speeds_rpm) -> dict:
    """Steady-state 1x response of the closed loop to the rig's unbalance.

    Parameters
    ----------
    rig : RigSpec
        A full rig (AMBs, sensors, amplifier) with ``[[rotor.unbalances]]``.
    params_schedule : ParameterSet or callable
        The controller in use: one ``firmware_model.params.ParameterSet`` for
        all speeds, or ``params_schedule(speed_rpm) -> ParameterSet`` (e.g.
        :func:`scenario_schedule`); its ``bias_current_a`` sets the plant's
        linearisation.
    speeds_rpm : array_like (ns,)

    Returns
    -------
    dict
        ``"speeds_rpm"``: ``(ns,)`` float; then per location of :data:`LOCATIONS`
        (``upper_sensor``, ``lower_sensor``, ``specimen``, ``amb_upper``,
        ``amb_lower``, ``tdb_upper``, ``tdb_lower``; those the rig defines) a dict:
        ``"x"``, ``"y"``: ``(ns,)`` complex phasors of the relative deflection (m),
        ``x(t) = Re(X e^{j Omega t})``, rotor angle 0 at ``t = 0``;
        ``"forward"``: ``(ns,)`` complex forward-whirl amplitude ``(X + j Y) / 2``
        (what the simulator's synchronous response demodulates, m);
        ``"amplitude_m"``: ``(ns,)`` its magnitude.
    """
    schedule: Callable = params_schedule if callable(params_schedule) else (lambda rpm: params_schedule)
    speeds = np.asarray(speeds_rpm, float)
    locs = {k: v for k, v in LOCATIONS.items() if v in rig.rotor.locations}
    built = {}
    res = {k: {"x": np.zeros(len(speeds), complex), "y": np.zeros(len(speeds), complex)} for k in locs}
    for i, rpm in enumerate(speeds):
        ps = schedule(float(rpm))
        key = id(ps)
        if key not in built:
            A0, A1, Bf, n, mech = _affine_closed_loop(rig, ps)
            rows = {k: mech.relative(rig, v) for k, v in locs.items()}
            built[key] = (A0, A1, Bf, n, rows, ps)
        A0, A1, Bf, n, rows, _ = built[key]
        w = float(rpm) * np.pi / 30.0
        A = A0 + w * A1
        # diagonal balancing: the loop mixes m, V and A over many decades (as closedloop.frequency_response)
        Ab, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
        rhs = (Bf @ unbalance_forces(rig, w)) / sc
        X = np.linalg.solve(1j * w * np.eye(A.shape[0]) - Ab, rhs) * sc
        xi = X[:n]
        for k, s in rows.items():
            d = s @ xi
            res[k]["x"][i], res[k]["y"][i] = d[0], d[1]
    out: dict = {"speeds_rpm": speeds}
    for k, r in res.items():
        fwd = 0.5 * (r["x"] + 1j * r["y"])
        out[k] = {"x": r["x"], "y": r["y"], "forward": fwd, "amplitude_m": np.abs(fwd)}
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
    a = result[location]["amplitude_m"]
    idx = np.flatnonzero((rpm >= lo_rpm) & (rpm <= hi_rpm))
    k = idx[np.argmax(a[idx])]
    if 0 < k < len(rpm) - 1:
        y0, y1, y2 = a[k - 1], a[k], a[k + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            h = rpm[k + 1] - rpm[k]
            return float(rpm[k] + 0.5 * h * (y0 - y2) / den)
    return float(rpm[k])
