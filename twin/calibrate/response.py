"""Steady-state unbalance response of the linear closed loop over speed (1x amplitude per location).

At spin speed ``Omega`` an unbalance ``u_k = m_k e_k e^{j phi_k}`` (kg m) at
plane k is the rotating force ``F = m e Omega^2 [cos(Omega t + phi), sin(Omega t + phi)]``,
in phasors ``F_x = u Omega^2``, ``F_y = -j u Omega^2``. The closed loop
(paper Fig. 5 plant + controller, :func:`twin.closedloop.closed_loop`) has
``A(Omega) = A_0 + Omega A_g`` (only the gyroscopic term depends on speed),
so the steady state is ``X = (j Omega I - A(Omega))^-1 B F``.

Of a pair of outputs ``(x, y) = Re([X, Y] e^{j Omega t})`` the forward 1x
component is ``(X + j Y)/2``, the radius of the forward circular orbit: the
quantity the simulator's kernel demodulates with ``e^{-j phi}``
(:func:`twin.sim.runner.synchronous_response`). It is linear in the complex
unbalances, ``z(Omega) = sum_k u_k h_k(Omega)``: the influence coefficients
``h_k`` are computed once per rig and controller, and unbalance phases are
then free to change (this is what makes them cheap to calibrate).

Locations: relative deflections (rotor minus stator, m) at the sensors, the
touchdown bearings, the AMBs and the specimen; control currents (A) of the
two AMBs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.closedloop import closed_loop
from twin.linear import mechanics, plant

#: deflection locations of the response (rig location names); the keys are the run summary's names
DEFLECTIONS = {"upper_sensor": "sensor_upper", "lower_sensor": "sensor_lower", "touchdown_upper": "touchdown_upper",
               "amb_upper": "amb_upper", "amb_lower": "amb_lower", "touchdown_lower": "touchdown_lower",
               "specimen": "specimen"}
#: control-current outputs: name -> closed-loop outputs i_c (x, y)
CURRENTS = {"current_upper": (0, 1), "current_lower": (2, 3)}
LOCATIONS = tuple(DEFLECTIONS) + tuple(CURRENTS)


@dataclass(frozen=True)
class LoopAtBias:
    """One controller set's closed loop, affine in speed: ``A = A0 + Omega Ag``.

    Attributes
    ----------
    A0, Ag : ndarray (ns, ns)
    B_un : ndarray (ns, 8)
        Unbalance force inputs (x, y per plane, N).
    C_out : ndarray (2 * len(LOCATIONS), ns)
        x and y rows of every location in :data:`LOCATIONS`.
    cl0 : control.StateSpace
        The closed loop at standstill (labelled, for the sensitivity).
    """
    A0: np.ndarray
    Ag: np.ndarray
    B_un: np.ndarray
    C_out: np.ndarray
    cl0: object

    def max_real_pole(self, omega_rad_s: float) -> float:
        """Largest real part of the closed-loop poles at a speed (1/s)."""
        return float(np.max(np.linalg.eigvals(self.A0 + omega_rad_s * self.Ag).real))


def loop_at_bias(rig, ps) -> LoopAtBias:
    """Build :class:`LoopAtBias` for a rig and a ``firmware_model.params.ParameterSet``."""
    ib = ps.bias_current_a
    mech = mechanics(rig, with_stator=True, bias_current_a=ib, include_pmsm=True)
    cl0 = closed_loop(rig, ps, speed_rad_s=0.0, plant_sys=plant(rig, speed_rad_s=0.0, bias_current_a=ib, mech=mech))
    ns, n = cl0.A.shape[0], mech.M.shape[0]
    # the speed enters only through the gyroscopic term of the mechanics block [xi, xi'] (the first states)
    Ag = np.zeros((ns, ns))
    Ag[n:2 * n, n:2 * n] = -np.linalg.solve(mech.M, mech.G)
    rows = []
    for loc in DEFLECTIONS.values():
        sel = np.zeros((2, ns))
        sel[:, :n] = mech.relative(rig, loc)  # xi is the first block of the closed loop's state
        rows.append(sel)
    for ix, iy in CURRENTS.values():
        rows.append(cl0.C[[cl0.output_labels.index(f"i_c[{ix}]"), cl0.output_labels.index(f"i_c[{iy}]")]])
    b_in = [cl0.input_labels.index(f"f_un[{i}]") for i in range(8)]
    return LoopAtBias(cl0.A, Ag, cl0.B[:, b_in], np.vstack(rows), cl0)


@dataclass(frozen=True)
class InfluenceCoefficients:
    """Forward 1x response per unit unbalance (1 kg m, phase 0) at each plane.

    Attributes
    ----------
    speeds_rpm : ndarray (ns,)
    h : ndarray complex (len(LOCATIONS), ns, nplanes)
        Forward complex amplitude (m or A per kg m) per location, speed and plane.
    """
    speeds_rpm: np.ndarray
    h: np.ndarray

    def amplitude(self, unbalance_kg_m, phase_rad) -> np.ndarray:
        """``(len(LOCATIONS), ns)``: forward 1x amplitude (m, A) for these unbalances."""
        u = np.asarray(unbalance_kg_m, float) * np.exp(1j * np.asarray(phase_rad, float))
        return np.abs(self.h @ u)


def influence_coefficients(loops: dict, schedule, speeds_rpm) -> InfluenceCoefficients:
    """Influence coefficients over speed.

    Parameters
    ----------
    loops : dict
        ``key -> LoopAtBias``.
    schedule : callable
        ``schedule(speed_rpm) -> key``: the controller set in force at a speed.
    speeds_rpm : array
    """
    speeds = np.asarray(speeds_rpm, float)
    nloc = len(LOCATIONS)
    nplanes = next(iter(loops.values())).B_un.shape[1] // 2
    h = np.zeros((nloc, len(speeds), nplanes), complex)
    keys = [schedule(s) for s in speeds]
    for key in dict.fromkeys(keys):
        lp = loops[key]
        idx = np.array([i for i, k in enumerate(keys) if k == key])
        w = speeds[idx] * np.pi / 30.0
        ns = lp.A0.shape[0]
        # rotating unit force at each plane: F_x = w^2, F_y = -j w^2
        f = np.zeros((8, nplanes), complex)
        f[0::2, :] = np.eye(nplanes)
        f[1::2, :] = -1j * np.eye(nplanes)
        rhs = (lp.B_un @ f)[None, :, :] * (w ** 2)[:, None, None]          # (nw, ns, nplanes)
        mats = 1j * w[:, None, None] * np.eye(ns)[None] - (lp.A0[None] + w[:, None, None] * lp.Ag[None])
        x = np.linalg.solve(mats, rhs)                                       # (nw, ns, nplanes)
        y = np.einsum("os,wsp->owp", lp.C_out, x)                            # (2 nloc, nw, nplanes)
        h[:, idx, :] = 0.5 * (y[0::2] + 1j * y[1::2])
    return InfluenceCoefficients(speeds, h)


def unbalance_response(rig, schedule_sets, speeds_rpm):
    """1x amplitude per location over speed for the rig's unbalance (the linear run-up prediction).

    Parameters
    ----------
    rig : RigSpec
    schedule_sets : callable
        ``schedule_sets(speed_rpm) -> ParameterSet`` (e.g. 7.6 A below 6,000 rpm, 4.3 A above).
    speeds_rpm : array

    Returns
    -------
    dict
        ``location -> ndarray (ns,)`` (m; A for the currents), with ``speeds_rpm``.
    """
    speeds = np.asarray(speeds_rpm, float)
    sets = {}
    for s in speeds:
        ps = schedule_sets(s)
        sets.setdefault(ps.name, ps)
    loops = {name: loop_at_bias(rig, ps) for name, ps in sets.items()}
    ic = influence_coefficients(loops, lambda s: schedule_sets(s).name, speeds)
    amp = ic.amplitude([u.unbalance_kg_m for u in rig.rotor.unbalances], [u.phase_rad for u in rig.rotor.unbalances])
    out = {loc: amp[i] for i, loc in enumerate(LOCATIONS)}
    out["speeds_rpm"] = speeds
    return out

