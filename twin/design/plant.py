"""The weighted generalized plant ``P_W(s, Omega, I_B)`` (paper Fig. 8) and ``P_W,S`` (Fig. 11A).

Signals (SI before weighting, dimensionless after):

* ``w`` (20): ``w_fun[0..7]`` unbalance (``F_un = W_Fun w``), ``w_ud[0..3]`` voltage
  disturbance (``U_d = W_Ud w``), ``w_nq[0..3]`` position noise, ``w_ni[0..3]`` current
  noise (``n = W_n w``);
* ``u`` (4): controller output (V), ``U_set = u + U_d``;
* ``z`` (18): ``z_dq[0..9] = W_dq dq``, ``z_i[0..3] = W_I I_c``, ``z_u[0..3] = W_U u``;
* ``y`` (8): ``y[0..3] = y_sen + n_q`` (m), ``y[4..7] = I_f + n_I`` (A).

``G_zw = P_zw + P_zu K (I - P_yu K)^-1 P_yw`` with ``u = K y`` (Eq. 10; the paper writes
``u = -C y``, the sign sits in ``K = -C``). The sensitivity plant has ``w = n_q`` (4),
``z = W_S (y_sen + n_q)`` (4) and the same ``u``, ``y``, so ``W_S S = W_S [(I - P_yu K)^-1]_qq``
(Eq. 20).

:class:`PlantModel` holds, per bias current, the linear mechanics and couplings of
:func:`twin.analysis.linear.plant`; :meth:`PlantModel.frequency_response` evaluates the plant's
blocks at any speed and frequencies from the second-order mechanics directly
(``Z(s) = M s^2 + (D + Omega G) s + K`` by its modal expansion, one eigenproblem per speed), which is
what makes the design fast; :func:`weighted_plant` and :func:`sensitivity_plant` build the
same systems as python-control ``StateSpace`` objects with named signals (the tests
check the two against each other).
"""
from __future__ import annotations

import functools

from dataclasses import dataclass

import control
import numpy as np

from twin.analysis import linear
from twin.design import weights as W
from twin.design.compensation import DesignCompensation, augment_loop
from twin.inputs.rig import RigSpec

N_W, N_U, N_Z, N_Y = 20, 4, 18, 8
W_NAMES = ([f"w_fun[{i}]" for i in range(8)] + [f"w_ud[{i}]" for i in range(4)]
           + [f"w_nq[{i}]" for i in range(4)] + [f"w_ni[{i}]" for i in range(4)])
Z_NAMES = ([f"z_dq[{i}]" for i in range(10)] + [f"z_i[{i}]" for i in range(4)]
           + [f"z_u[{i}]" for i in range(4)])
U_NAMES = [f"u[{i}]" for i in range(4)]
Y_NAMES = [f"y[{i}]" for i in range(8)]


def _pade_at(delay_s: float, s: np.ndarray) -> np.ndarray:
    num, den = control.pade(delay_s, 3)
    return np.polyval(num, s) / np.polyval(den, s)


def _lp_at(f_hz: float, s: np.ndarray) -> np.ndarray:
    w = W.TWO_PI * f_hz
    return w / (s + w)


@dataclass(frozen=True)
class FrequencyBlocks:
    """``P_W(j w)`` split as in Eq. 9, each ``(nf, rows, cols)`` complex."""
    s: np.ndarray
    P_zw: np.ndarray
    P_zu: np.ndarray
    P_yw: np.ndarray
    P_yu: np.ndarray


class PlantModel:
    """Linear plant of one rig at one bias current (paper Fig. 5), ready for any speed.

    Parameters
    ----------
    rig : RigSpec
        A full rig (AMBs, sensors, amplifier; stator and PMSM are included when present).
    bias_current_a : float
        The bias current of both bearings, or of the upper one when ``lower_bias_a`` is given (A).
    spec : DesignSpec
    lower_bias_a : float, optional
        A different bias current of the lower bearing (A): dissimilar bias, paper Section 5.
    compensation : DesignCompensation, optional
        The firmware's synchronous notch in the loop (:mod:`twin.design.compensation`): the plant's
        measured positions ``y[0..3]`` pass through ``F(s)`` at every speed it is active at, so every
        system, stability test and exact norm closes ``K F`` instead of ``K``.
    """

    def __init__(self, rig: RigSpec, bias_current_a: float, spec: W.DesignSpec | None = None, *,
                 lower_bias_a: float | None = None, compensation: DesignCompensation | None = None):
        if not rig.is_full or rig.sensors is None or rig.amplifier is None:
            raise ValueError(f"{rig.source}: controller design needs [amb], [sensors] and [amplifier]")
        self.rig, self.bias, self.spec = rig, float(bias_current_a), spec or W.DesignSpec()
        #: ``(upper, lower)`` bias currents (A)
        self.biases = (self.bias, self.bias if lower_bias_a is None else float(lower_bias_a))
        #: per channel ``[ux, uy, lx, ly]`` (4,)
        self.channel_bias = np.repeat(np.asarray(self.biases), 2)
        self.compensation = compensation
        #: the weighted plants' state spaces per speed (:func:`weighted_plant`, :func:`sensitivity_plant`):
        #: controller-independent, and python-control's interconnection was a sixth of a sweep design's time
        self.ss_cache: dict = {}
        #: the modal expansion of the mechanics per speed (:meth:`_modal`)
        self._modal_cache: dict = {}
        self.mech = linear.mechanics(rig, with_stator=True, bias_current_a=self.biases, include_pmsm=True)
        amb = rig.amb
        #: per channel (4,): force-current factor (N/A), coil inductance (H), back-EMF constant (V s/m)
        self.k_i, self.L, self.k_ind = linear.channel_constants(amb, self.biases)
        self.R = amb.control_coil_resistance_ohm
        self.u_max = rig.amplifier.max_mean_voltage_v
        m = self.mech
        ch = linear.CHANNELS
        self.s_amb = np.vstack([m.relative(rig, linear.CHANNEL_LOCATION[c.split("_")[0]])[0 if c.endswith("x") else 1]
                                for c in ch])
        self.s_sen = np.vstack([m.relative(rig, linear.SENSOR_LOCATION[c.split("_")[0]])[0 if c.endswith("x") else 1]
                                for c in ch])
        self.s_dq = np.vstack([m.relative(rig, loc) for loc in linear.DEFLECTION_LOCATIONS])
        self.b_un = np.vstack([m.rotor_node(u.node) for u in rig.rotor.unbalances]).T
        if self.b_un.shape[1] != 8:
            raise ValueError(f"{rig.source}: the design's unbalance input needs four unbalance planes "
                             f"(paper Fig. 9), the rig has {self.b_un.shape[1] // 2}")
        self.unbalance_kg_m = np.array([u.unbalance_kg_m for u in rig.rotor.unbalances])

    # ------------------------------------------------------------ frequency domain --
    def plant_blocks(self, omega: float, s: np.ndarray):
        """Physical plant at speed ``omega`` (rad/s) and ``s`` (nf,): dict of ``(nf, ., .)`` blocks.

        Keys ``dq_f`` (10x8), ``dq_u`` (10x4), ``i_f`` (4x8), ``i_u`` (4x4), ``q_f`` (4x8),
        ``q_u`` (4x4) from the unbalance forces (N) and the coil voltages ``U`` (V, after the
        amplifier delay), and the scalar chains ``amp``, ``sen``, ``cur`` (nf,).
        """
        s = np.asarray(s, complex)
        P, Q, lam = self._modal(float(omega))
        Y = (P[None] / (s[:, None] - lam[None])[:, None, :]) @ Q[None]   # (nf, 18, 12): O Z(s)^-1 [s_amb^T, b_un]
        na, nd = len(self.s_amb), len(self.s_dq)
        H, Hf = Y[:, :na, :4], Y[:, :na, 4:]                             # (nf, 4, 4), (nf, 4, 8)
        rows = {"dq": Y[:, na:na + nd], "q": Y[:, na + nd:]}
        # (L s + R) i + k_ind s q_amb = U, q_amb = H k_i i + Hf f, per channel
        coil = ((s[:, None] * self.L[None] + self.R)[:, :, None] * np.eye(4)[None]
                + s[:, None, None] * self.k_ind[None, :, None] * H * self.k_i[None, None, :])
        Yc = np.linalg.inv(coil)                                         # i = Yc (U - k_ind s Hf f)
        i_u = Yc
        i_f = -(Yc * self.k_ind[None, None, :] * s[:, None, None]) @ Hf
        out = {"i_u": i_u, "i_f": i_f}
        for key, SX in rows.items():
            SXa, SXb = SX[:, :, :4], SX[:, :, 4:]
            out[f"{key}_u"] = (SXa * self.k_i[None, None, :]) @ i_u
            out[f"{key}_f"] = (SXa * self.k_i[None, None, :]) @ i_f + SXb
        sen, amp = self.rig.sensors, self.rig.amplifier
        out["amp"] = _pade_at(amp.delay_s, s)
        out["sen"] = (_pade_at(sen.delay_s, s) * _lp_at(sen.analog_lowpass_hz, s)
                      * _lp_at(sen.digital_lowpass_hz, s) * _lp_at(sen.antialias_lowpass_hz, s))
        out["cur"] = _lp_at(sen.antialias_lowpass_hz, s)
        return out

    def _modal(self, omega: float):
        """``(P, Q, lambda)`` with ``O Z(s)^-1 R = P diag(1 / (s - lambda)) Q`` at speed ``omega`` (rad/s).

        ``Z(s) = M s^2 + (D + Omega G) s + K``; in first-order form ``A = [[0, I], [-M^-1 K, -M^-1 (D +
        Omega G)]]``, ``B = [0; M^-1 R]``, ``Z(s)^-1 R = [I 0] (s I - A)^-1 B``, and with ``A = V diag(lambda)
        V^-1``: ``P = O V[:n]`` (``O`` the 18 output rows: AMB, deflection, sensor), ``Q = V^-1 B``
        (``R`` the 12 inputs: AMB forces, unbalance). One eigenproblem per speed, then ``O(n)`` per
        frequency and output instead of an LU of ``Z`` (the modal expansion of the resolvent, e.g.
        Tisseur & Meerbergen, SIAM Review 43, 2001, Section 3.5; the rotor is not defective). Cached per speed.
        """
        cache = self._modal_cache
        if omega not in cache:
            if len(cache) > 512:
                cache.clear()
            m = self.mech
            n = len(m.M)
            Mi = np.linalg.inv(m.M)
            A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ m.K, -Mi @ (m.D + omega * m.G)]])
            lam, V = np.linalg.eig(A)
            R = np.hstack([self.s_amb.T, self.b_un])                     # (n, 12)
            Q = np.linalg.solve(V, np.vstack([np.zeros_like(R), Mi @ R]))
            cache[omega] = (np.vstack([self.s_amb, self.s_dq, self.s_sen]) @ V[:n], Q, lam)
        return cache[omega]

    def frequency_response(self, omega: float, freqs_hz: np.ndarray) -> FrequencyBlocks:
        """``P_W(j 2 pi f)`` at speed ``omega`` (rad/s): the blocks of Eq. 9."""
        sp = self.spec
        s = 1j * W.TWO_PI * np.asarray(freqs_hz, float)
        nf = len(s)
        b = self.plant_blocks(omega, s)
        amp, sen, cur = b["amp"][:, None, None], b["sen"][:, None, None], b["cur"][:, None, None]
        wf = (W.unbalance_bandpass(s, omega, sp)[:, None, None]
              * W.unbalance_gains(self.unbalance_kg_m, omega)[None, None, :])      # (nf, 1, 8)
        wud = W.w_voltage_disturbance(sp, self.u_max).gain
        wdq = W.w_dq(sp)[None, :, None]
        wi = np.stack([W.w_current(sp, b).at(s) for b in self.channel_bias], axis=1)[:, :, None]
        wu = W.w_voltage(sp, self.u_max).at(s)
        wnq = W.w_noise(sp.n_q_max_m, sp).at(s)
        wni = W.w_noise(sp.n_i_max_a, sp).at(s)
        eye4 = np.eye(4)[None]
        P_zw = np.zeros((nf, N_Z, N_W), complex)
        P_zw[:, 0:10, 0:8] = wdq * b["dq_f"] * wf
        P_zw[:, 0:10, 8:12] = wdq * b["dq_u"] * amp * wud
        P_zw[:, 10:14, 0:8] = wi * b["i_f"] * wf
        P_zw[:, 10:14, 8:12] = wi * b["i_u"] * amp * wud
        P_zu = np.zeros((nf, N_Z, N_U), complex)
        P_zu[:, 0:10] = wdq * b["dq_u"] * amp
        P_zu[:, 10:14] = wi * b["i_u"] * amp
        P_zu[:, 14:18] = wu[:, None, None] * eye4
        P_yw = np.zeros((nf, N_Y, N_W), complex)
        P_yw[:, 0:4, 0:8] = sen * b["q_f"] * wf
        P_yw[:, 0:4, 8:12] = sen * b["q_u"] * amp * wud
        P_yw[:, 0:4, 12:16] = wnq[:, None, None] * eye4
        P_yw[:, 4:8, 0:8] = cur * b["i_f"] * wf
        P_yw[:, 4:8, 8:12] = cur * b["i_u"] * amp * wud
        P_yw[:, 4:8, 16:20] = wni[:, None, None] * eye4
        P_yu = np.zeros((nf, N_Y, N_U), complex)
        P_yu[:, 0:4] = sen * b["q_u"] * amp
        P_yu[:, 4:8] = cur * b["i_u"] * amp
        return FrequencyBlocks(s, P_zw, P_zu, P_yw, P_yu)

    def compensated(self, fb: FrequencyBlocks, omega: float) -> FrequencyBlocks:
        """``fb`` (of ``P_W`` or ``P_W,S``) with the notch on the measured positions at ``omega`` (rad/s).

        The controller sees ``y_c = F y`` (:mod:`twin.design.compensation`): rows 0..3 of ``P_yw`` and
        ``P_yu`` times ``F``; ``z`` (deflections, currents, voltages, ``W_S`` times the measured position
        before the notch) is unchanged. Unchanged without a compensation or where it is off.
        """
        comp = self.compensation
        if comp is None or not comp.active(omega * 30.0 / np.pi):
            return fb
        F = comp.response(omega, fb.s)[:, :, None]
        P_yw, P_yu = fb.P_yw.astype(complex), fb.P_yu.astype(complex)     # P_W,S's P_yw is real (a selector)
        P_yw[:, :4] *= F
        P_yu[:, :4] *= F
        return FrequencyBlocks(fb.s, fb.P_zw, fb.P_zu, P_yw, P_yu)

    def sensitivity_response(self, P_yu: np.ndarray, s: np.ndarray) -> FrequencyBlocks:
        """``P_W,S(j w)`` (Fig. 11A) from ``P_yu``: ``z = W_S (y_q)``, ``w = n_q``."""
        nf = len(s)
        ws = W.w_sensitivity(self.spec).at(s)[:, None, None]
        E = np.zeros((N_Y, 4))
        E[:4, :4] = np.eye(4)
        P_zw = ws * np.broadcast_to(np.eye(4), (nf, 4, 4))
        P_zu = ws * P_yu[:, 0:4, :]
        P_yw = np.broadcast_to(E, (nf, N_Y, 4))
        return FrequencyBlocks(s, P_zw, P_zu, P_yw, P_yu)

    # ------------------------------------------------------------ state space --
    def _base(self):
        """Realisations of :func:`twin.analysis.linear.plant` at 0 and 1 rad/s (same interconnection, same state order)."""
        if not hasattr(self, "_p01"):
            p0 = linear.plant(self.rig, speed_rad_s=0.0, bias_current_a=self.biases, mech=self.mech)
            p1 = linear.plant(self.rig, speed_rad_s=1.0, bias_current_a=self.biases, mech=self.mech)
            self._p01 = (p0, p1.A - p0.A)
        return self._p01

    def plant_ss(self, omega: float) -> control.StateSpace:
        """The physical plant of :func:`twin.analysis.linear.plant` (inputs ``f_un``, ``u_set``) at ``omega`` rad/s.

        Only the gyroscopic block depends on the speed, linearly: ``A(Omega) = A0 + Omega A1``.
        """
        p0, A1 = self._base()
        return control.ss(p0.A + omega * A1, p0.B, p0.C, p0.D, inputs=p0.input_labels,
                          outputs=p0.output_labels, name="plant")

    def loop_matrices(self):
        """``(A0, A1, B, C)`` of the ``u_set -> y_sen, i_f`` plant, ``A(Omega) = A0 + Omega A1``."""
        p0, A1 = self._base()
        iu = [p0.input_labels.index(f"u_set[{i}]") for i in range(4)]
        iy = ([p0.output_labels.index(f"y_sen[{i}]") for i in range(4)]
              + [p0.output_labels.index(f"i_f[{i}]") for i in range(4)])
        return p0.A, A1, p0.B[:, iu], p0.C[iy]

    def loop_at(self, omega: float, loop=None):
        """``(A, B, C)`` of the ``u_set -> y`` plant the controller is closed on at ``omega`` (rad/s), with the
        notch's states where the compensation is active (:func:`twin.design.compensation.augment_loop`)."""
        A0, A1, B, C = loop or self.loop_matrices()
        return augment_loop(A0 + omega * A1, B, C, self.compensation, omega)

    def notch_ss(self, omega: float, i: int, inp: str, out: str):
        """The notch of channel ``i`` at ``omega`` as a block ``inp -> out`` (identity where it is off)."""
        comp = self.compensation
        if comp is None or not comp.active(omega * 30.0 / np.pi):
            return control.ss([], [], [], [[1.0]], inputs=inp, outputs=out, name=f"notch{i}")
        A, B, C = comp.realisation(omega)
        j = slice(2 * i, 2 * i + 2)
        return control.ss(A[j, j], B[j, i:i + 1], C[i:i + 1, j], [[1.0]], inputs=inp, outputs=out,
                          name=f"notch{i}")


def _cached(build):
    """``build(pm, omega)`` once per plant model and speed (kept in ``pm.ss_cache``)."""
    @functools.wraps(build)
    def get(pm: PlantModel, omega: float):
        key = (build.__name__, float(omega))
        if key not in pm.ss_cache:
            pm.ss_cache[key] = build(pm, omega)
        return pm.ss_cache[key]
    return get


@_cached
def weighted_plant(pm: PlantModel, omega: float) -> control.StateSpace:
    """``P_W(s, Omega, I_B)`` (Fig. 8, Eqs. 8-16) as a ``StateSpace``: inputs ``w, u``, outputs ``z, y``."""
    sp = pm.spec
    P = pm.plant_ss(omega)
    umax = pm.u_max
    blocks = [P]
    bp = W.unbalance_bandpass_tf(omega, sp)
    g_un = W.unbalance_gains(pm.unbalance_kg_m, omega)
    wdq = W.w_dq(sp)
    wud = W.w_voltage_disturbance(sp, umax).gain
    for i in range(8):
        blocks.append(control.ss(bp * g_un[i], inputs=f"w_fun[{i}]", outputs=f"f_un[{i}]", name=f"W_fun{i}"))
    for i in range(10):
        blocks.append(control.ss([], [], [], [[wdq[i]]], inputs=f"dq[{i}]", outputs=f"z_dq[{i}]", name=f"W_dq{i}"))
    for i in range(4):
        blocks += [
            control.summing_junction([f"u[{i}]", f"ud[{i}]"], f"u_set[{i}]", name=f"uset{i}"),
            control.ss([], [], [], [[wud]], inputs=f"w_ud[{i}]", outputs=f"ud[{i}]", name=f"W_ud{i}"),
            control.ss(W.w_current(sp, pm.channel_bias[i]).tf(), inputs=f"i_c[{i}]", outputs=f"z_i[{i}]",
                       name=f"W_i{i}"),
            control.ss(W.w_voltage(sp, umax).tf(), inputs=f"u[{i}]", outputs=f"z_u[{i}]", name=f"W_u{i}"),
            control.ss(W.w_noise(sp.n_q_max_m, sp).tf(), inputs=f"w_nq[{i}]", outputs=f"nq[{i}]", name=f"W_nq{i}"),
            control.ss(W.w_noise(sp.n_i_max_a, sp).tf(), inputs=f"w_ni[{i}]", outputs=f"ni[{i}]", name=f"W_ni{i}"),
            control.summing_junction([f"y_sen[{i}]", f"nq[{i}]"], f"yr[{i}]", name=f"yq{i}"),
            pm.notch_ss(omega, i, f"yr[{i}]", f"y[{i}]"),
            control.summing_junction([f"i_f[{i}]", f"ni[{i}]"], f"y[{4 + i}]", name=f"yi{i}"),
        ]
    ins, outs = W_NAMES + U_NAMES, Z_NAMES + Y_NAMES
    return control.interconnect(blocks, inplist=ins, outlist=outs, inputs=ins, outputs=outs,
                                name="P_W")


@_cached
def sensitivity_plant(pm: PlantModel, omega: float) -> control.StateSpace:
    """``P_W,S`` (Fig. 11A, Eqs. 20-21): inputs ``n_q[0..3], u``, outputs ``z_s[0..3] = W_S y_q``, ``y``."""
    P = pm.plant_ss(omega)
    ws = W.w_sensitivity(pm.spec).tf()
    blocks = [P]
    for i in range(4):
        blocks += [
            control.summing_junction([f"y_sen[{i}]", f"n_q[{i}]"], f"yr[{i}]", name=f"yq{i}"),
            pm.notch_ss(omega, i, f"yr[{i}]", f"y[{i}]"),
            control.ss([], [], [], [[1.0]], inputs=f"i_f[{i}]", outputs=f"y[{4 + i}]", name=f"yi{i}"),
            control.ss(ws, inputs=f"yr[{i}]", outputs=f"z_s[{i}]", name=f"W_s{i}"),
            control.ss([], [], [], [[1.0]], inputs=f"u[{i}]", outputs=f"u_set[{i}]", name=f"uset{i}"),
        ]
    ins = [f"n_q[{i}]" for i in range(4)] + U_NAMES
    outs = [f"z_s[{i}]" for i in range(4)] + Y_NAMES
    # the unbalance forces, displacements and currents of P are not in this loop (Fig. 11A): not a warning
    return control.interconnect(blocks, inplist=ins, outlist=outs, inputs=ins, outputs=outs, name="P_WS",
                                ignore_inputs=[f"f_un[{i}]" for i in range(8)],
                                ignore_outputs=[f"dq[{i}]" for i in range(10)] + [f"i_c[{i}]" for i in range(4)])
