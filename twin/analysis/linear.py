"""Linear models of the rig: mechanics with linear couplings, and the plant of the paper's Fig. 5.

Mechanics (second order, full or modally reduced)::

    M q'' + (D + Omega G) q' + K q = B_f f

with ``q = T xi`` (``T`` the reduction basis; identity for the full model),
rotor and stator DOFs, and every coupling that is linear at an operating
point folded into ``K`` and ``D``:

* linear supports of a minimal rig (to ground);
* the AMBs, either as springs (the paper's Fig. 3 setting) or linearised
  at a bias current, ``F = k_i I_c - k_x dq`` with ``k_x < 0`` (paper Eq. 2),
  so ``K += k_x S^T S`` on the relative deflection ``dq = S q``;
* the PMSM's negative stiffness, half at each PMSM node (paper Eq. 6).

The plant (paper Fig. 5) adds the coil electrics ``U = R I_c + L I_c' +
k_ind dq'`` (Eq. 3), the amplifier delay (14 us), and the sensor chain
(14.3 us delay, 50 kHz analog and 10 kHz digital low-pass, 5.6 kHz
anti-alias low-pass; paper Section 2.3), each delay as a third-order Pade
approximant as in the paper. Low-pass filters are first order (the paper
names only their cut-offs).
"""
from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg as sla

from twin.magnetics.coil import coil_back_emf_constant_v_s_per_m, coil_inductance_h
from twin.magnetics.linearise import amb_linearisation
from twin.rotor.modal import rotor_basis
from twin.magnetics.pmsm import pmsm_negative_stiffness_n_per_m
from twin.inputs.rig import RigSpec
from twin.rotor.structure import (build_structure, node_selector, reference_support_stiffness,
                            relative_selector, support_matrices)

#: AMB control channels, in the firmware's order
CHANNELS = ("upper_x", "upper_y", "lower_x", "lower_y")
CHANNEL_LOCATION = {"upper": "amb_upper", "lower": "amb_lower"}
SENSOR_LOCATION = {"upper": "sensor_upper", "lower": "sensor_lower"}
#: locations of the relative-deflection outputs (paper Fig. 5: nodes 2, 3, 6, 8, 9)
DEFLECTION_LOCATIONS = ("touchdown_upper", "amb_upper", "amb_lower", "touchdown_lower", "specimen")


@dataclass(frozen=True)
class Mechanics:
    """Second-order linear mechanics in model coordinates ``xi`` (``q = T xi``).

    Attributes
    ----------
    M, D, K, G : ndarray (n, n)
        Mass, damping, stiffness (with the couplings), gyroscopic matrix per rad/s.
    T : ndarray (n_phys, n)
        Physical DOFs ``[q_r, q_s]`` from model coordinates.
    n_rotor : int
        Rotor DOFs in the physical vector.
    with_stator : bool
    """
    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    G: np.ndarray
    T: np.ndarray
    n_rotor: int
    with_stator: bool

    def relative(self, rig: RigSpec, location: str) -> np.ndarray:
        """``(2, n)``: relative deflection (x, y) at a location from ``xi``."""
        return relative_selector(rig, location, self.n_rotor, self.with_stator) @ self.T

    def rotor_node(self, node: int) -> np.ndarray:
        """``(2, n)``: absolute rotor translation (x, y) at a node from ``xi``."""
        return node_selector(self.T.shape[0], node) @ self.T

    def rotor_translations(self):
        """``(Cx, Cy)``, each ``(nnodes, n)``: rotor x and y at every node from ``xi``."""
        nn = self.n_rotor // 4
        return self.T[0:self.n_rotor:4][:nn], self.T[2:self.n_rotor:4][:nn]

    def state_matrix(self, omega_rad_s: float) -> np.ndarray:
        """First-order ``A`` for ``[xi, xi']`` at a spin speed (rad/s)."""
        n = self.M.shape[0]
        minv = np.linalg.inv(self.M)
        return np.block([[np.zeros((n, n)), np.eye(n)],
                         [-minv @ self.K, -minv @ (self.D + omega_rad_s * self.G)]])


def bias_per_bearing(bias_current_a) -> dict:
    """``{"upper": I_B,u, "lower": I_B,l}`` (A) from one bias for both bearings or a pair ``(upper, lower)``."""
    if np.ndim(bias_current_a) == 0:
        return {"upper": float(bias_current_a), "lower": float(bias_current_a)}
    upper, lower = (float(v) for v in bias_current_a)
    return {"upper": upper, "lower": lower}


def channel_constants(amb, bias_current_a):
    """``(k_i, L, k_ind)`` per channel of :data:`CHANNELS` (each ``(4,)``) at the bearings' bias currents.

    ``k_i`` force-current factor (N/A, paper Eq. 2), ``L`` control-coil inductance (H), ``k_ind`` back-EMF
    constant (V s/m), each at its bearing's bias (:func:`bias_per_bearing`).
    """
    b = bias_per_bearing(bias_current_a)
    per = {k: (amb_linearisation(amb, v)[0], coil_inductance_h(amb, v), coil_back_emf_constant_v_s_per_m(amb, v))
           for k, v in b.items()}
    rows = [per[c.split("_")[0]] for c in CHANNELS]
    return tuple(np.array([r[j] for r in rows]) for j in range(3))


def mechanics(rig: RigSpec, *, with_stator: bool = False, amb_spring_n_per_m: float | None = None,
              bias_current_a: float | None = None, include_pmsm: bool = False,
              reduced: bool = True, residual: bool = True) -> Mechanics:
    """Linear mechanics of a rig at an operating point.

    Parameters
    ----------
    rig : RigSpec
    with_stator : bool
        Couple the stator bodies (otherwise the stator is rigid ground).
    amb_spring_n_per_m : float, optional
        Replace each AMB by an isotropic spring (N/m). Exclusive with ``bias_current_a``.
    bias_current_a : float or (float, float), optional
        Linearise the AMBs at this bias current (or ``(upper, lower)``): adds ``k_x`` (negative) on the
        AMB relative deflection. The control force ``k_i I_c`` is an input.
    include_pmsm : bool
        Add the PMSM's negative stiffness (paper Eqs. 4-6).
    reduced : bool
        Modal reduction of the rotor (:mod:`twin.rotor.modal`), else the full FE model.
    residual : bool
        Add the static residual vectors to the reduction basis. The simulator
        leaves them out: their Ritz frequencies (7-27 kHz) lie above the 20 kHz
        Nyquist frequency of the 40 kHz tick, where a held force cannot
        represent their quasi-static response.
    """
    if amb_spring_n_per_m is not None and bias_current_a is not None:
        raise ValueError("give amb_spring_n_per_m or bias_current_a, not both")
    with_stator = with_stator and rig.stator is not None
    st = build_structure(rig, with_stator=with_stator)
    n_rotor = st.n_rotor
    M, K, D, G = st.M.copy(), st.K.copy(), st.D.copy(), st.G.copy()
    n = M.shape[0]

    def add_relative(loc: str, k: float, c: float = 0.0):
        s = relative_selector(rig, loc, n_rotor, with_stator)
        K[:] += k * s.T @ s
        D[:] += c * s.T @ s

    ks, ds = support_matrices(rig, n_rotor)
    K[:n_rotor, :n_rotor] += ks
    D[:n_rotor, :n_rotor] += ds
    if rig.is_full:
        for bearing, loc in CHANNEL_LOCATION.items():
            if amb_spring_n_per_m is not None:
                k_amb = amb_spring_n_per_m
            elif bias_current_a is not None:
                k_amb = amb_linearisation(rig.amb, bias_per_bearing(bias_current_a)[bearing])[1]
            else:
                k_amb = 0.0
            add_relative(loc, k_amb)
        if include_pmsm and rig.pmsm is not None:
            k_p = pmsm_negative_stiffness_n_per_m(rig.pmsm)
            for loc in ("pmsm_upper", "pmsm_lower"):
                add_relative(loc, 0.5 * k_p)

    if not reduced:
        return Mechanics(M, D, K, G, np.eye(n), n_rotor, with_stator)
    T = reduction_matrix(rig, n, residual=residual)
    return Mechanics(T.T @ M @ T, T.T @ D @ T, T.T @ K @ T, T.T @ G @ T, T, n_rotor, with_stator)


def reduction_matrix(rig: RigSpec, n_phys: int, *, residual: bool = True) -> np.ndarray:
    """``T`` (n_phys, n_red): rotor reduction basis, stator DOFs kept as they are."""
    from twin.rotor.structure import rotor_matrices, rotor_stiffness_update
    Mr, Kr, _ = rotor_matrices(rig.rotor)
    k_ref = rotor_stiffness_update(rig, Mr, Kr) + reference_support_stiffness(rig, Mr.shape[0])
    loc = rig.rotor.locations
    nodes = {loc[k] for k in ("amb_upper", "amb_lower", "pmsm_upper", "pmsm_lower",
                              "touchdown_upper", "touchdown_lower", "specimen") if k in loc}
    nodes |= {s.node for s in rig.supports}
    basis = rotor_basis(Mr, k_ref, cutoff_hz=rig.reduction_cutoff_hz,
                        residual_nodes=tuple(sorted(nodes)) if residual else ())
    n_s = n_phys - Mr.shape[0]
    return sla.block_diag(basis.V, np.eye(n_s)) if n_s else basis.V


# --------------------------------------------------------------- plant --

def _lowpass(f_hz: float) -> control.TransferFunction:
    w = 2 * np.pi * f_hz
    return control.tf([w], [1.0, w])


def _pade(delay_s: float, order: int = 3) -> control.TransferFunction:
    num, den = control.pade(delay_s, order)
    return control.tf(num, den)


def position_sensor_tf(sensors) -> control.TransferFunction:
    """Position sensor chain: delay (3rd-order Pade), analog, digital and anti-alias low-pass (paper 2.3)."""
    return (_pade(sensors.delay_s) * _lowpass(sensors.analog_lowpass_hz) * _lowpass(sensors.digital_lowpass_hz)
            * _lowpass(sensors.antialias_lowpass_hz))


def plant(rig: RigSpec, *, speed_rad_s: float, bias_current_a: float, with_stator: bool = True,
          include_pmsm: bool = True, reduced: bool = True, residual: bool = True,
          mech: Mechanics | None = None) -> control.StateSpace:
    """Linearised plant of the paper's Fig. 5 as a python-control ``StateSpace``.

    Inputs (SI): ``f_un[0..7]`` unbalance forces (N) at the four planes
    (x, y each, in the rig's order), ``u_set[0..3]`` set voltages (V) of
    the channels :data:`CHANNELS`.

    Outputs: ``dq[0..9]`` relative deflections (m) at nodes 2, 3, 6, 8, 9
    (x, y each), ``i_c[0..3]`` control currents (A), ``y_sen[0..3]``
    measured and filtered sensor signals (m; upper x, upper y, lower x,
    lower y), ``i_f[0..3]`` filtered currents (A).

    The first states are the mechanics ``[xi, xi']`` of :func:`mechanics`
    (then the four coil currents). ``mech`` passes that model in, built with
    the same options and bias, to avoid rebuilding it for every speed.
    """
    if not rig.is_full or rig.sensors is None or rig.amplifier is None:
        raise ValueError(f"{rig.source}: the plant needs [amb], [sensors] and [amplifier]")
    if mech is None:
        mech = mechanics(rig, with_stator=with_stator, bias_current_a=bias_current_a,
                         include_pmsm=include_pmsm, reduced=reduced, residual=residual)
    k_i, L, k_ind = channel_constants(rig.amb, bias_current_a)
    R = rig.amb.control_coil_resistance_ohm
    n = mech.M.shape[0]
    minv = np.linalg.inv(mech.M)

    # selector rows of the AMB channels, sensors, deflection outputs, unbalance planes
    s_amb = np.vstack([mech.relative(rig, CHANNEL_LOCATION[c.split("_")[0]])[0 if c.endswith("x") else 1]
                       for c in CHANNELS])                                   # (4, n)
    s_sen = np.vstack([mech.relative(rig, SENSOR_LOCATION[c.split("_")[0]])[0 if c.endswith("x") else 1]
                       for c in CHANNELS])                                   # (4, n)
    s_dq = np.vstack([mech.relative(rig, loc) for loc in DEFLECTION_LOCATIONS])  # (10, n)
    b_un = np.vstack([mech.rotor_node(u.node) for u in rig.rotor.unbalances]).T  # (n, 8)

    # electromechanical block: x = [xi, xi', i_c]
    A = np.zeros((2 * n + 4, 2 * n + 4))
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, :n] = -minv @ mech.K
    A[n:2 * n, n:2 * n] = -minv @ (mech.D + speed_rad_s * mech.G)
    A[n:2 * n, 2 * n:] = minv @ s_amb.T * k_i[None, :]
    A[2 * n:, n:2 * n] = -(k_ind / L)[:, None] * s_amb
    A[2 * n:, 2 * n:] = np.diag(-R / L)
    B = np.zeros((2 * n + 4, 12))
    B[n:2 * n, 4:] = minv @ b_un
    B[2 * n:, :4] = np.diag(1.0 / L)
    C = np.zeros((18, 2 * n + 4))
    C[:10, :n] = s_dq
    C[10:14, :n] = s_sen
    C[14:18, 2 * n:] = np.eye(4)
    em = control.ss(A, B, C, 0, inputs=[f"u[{i}]" for i in range(4)] + [f"f_un[{i}]" for i in range(8)],
                    outputs=[f"dq[{i}]" for i in range(10)] + [f"q_sen[{i}]" for i in range(4)]
                    + [f"i_c[{i}]" for i in range(4)], name="electromechanics")

    amp = rig.amplifier
    sen = rig.sensors
    blocks = [em]
    chain = position_sensor_tf(sen)
    for i in range(4):
        blocks.append(control.ss(_pade(amp.delay_s), inputs=f"u_set[{i}]", outputs=f"u[{i}]", name=f"amp{i}"))
        blocks.append(control.ss(chain, inputs=f"q_sen[{i}]", outputs=f"y_sen[{i}]", name=f"sensor{i}"))
        blocks.append(control.ss(_lowpass(sen.antialias_lowpass_hz), inputs=f"i_c[{i}]", outputs=f"i_f[{i}]",
                                 name=f"current_filter{i}"))
    inputs = [f"f_un[{i}]" for i in range(8)] + [f"u_set[{i}]" for i in range(4)]
    outputs = ([f"dq[{i}]" for i in range(10)] + [f"i_c[{i}]" for i in range(4)]
               + [f"y_sen[{i}]" for i in range(4)] + [f"i_f[{i}]" for i in range(4)])
    return control.interconnect(blocks, inplist=inputs, outlist=outputs, inputs=inputs, outputs=outputs,
                                name="plant")
