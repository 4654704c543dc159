"""Stability of the generalized notch filter over speed (Herzog, Bühler, Gähler, Larsonneur 1996).

The notch per channel, ``N(s) = k (s cos xi - Omega sin xi) / (s^2 + Omega^2)`` (DATAPATH.md step 0b),
closes a loop through the rest of the controlled rig. To first order in the gain ``k`` it moves
the poles at ``s = +-j Omega`` to

    s = j Omega - (1/2) eig(K E G(j Omega)),   K = diag(k_b),  E = diag(e^{j xi_b})  (per channel)

with ``G = S`` (force-free: the notch sees the controller input, the input sensitivity ``S =
y_meas / n``) or ``G = S - I`` (runout: it sees the measured sensor signal). The loop is stable
iff every eigenvalue ``lambda`` of ``E G`` (``K`` > 0 scales them) has ``Re lambda > 0``, i.e.
``|arg lambda| < 90 deg``; the *phase margin* is ``90 deg - max |arg lambda|``, the convergence
rate of the slowest direction ``(k/2) min Re lambda`` (1/s).

Near a closed-loop mode close to ``Omega`` (on the reference rig mode 4's backward branch crosses
1x at about 21,500 rpm) ``S`` changes quickly and the first-order criterion is not enough: at a
fixed speed the notch is linear and time-invariant, so :meth:`_FrequencyModel.closed_loop_poles`
gives the exact poles of the loop with the notch, and :func:`require_notch_stability` refuses a
set whose notch makes the loop unstable at any speed it is used at (every :data:`CHECK_STEP_RPM`; ``twin run`` and ``twin hil`` call it after the
levitation check).

``S(j Omega)`` is evaluated from the plant ``P`` (:func:`twin.analysis.linear.plant`, affine in
``Omega``: built at two speeds, ``A(Omega) = A_0 + Omega A_1``) and the controller ``C``
(:func:`twin.analysis.closedloop.controller`) by the loop algebra, ``z = [y_sen; i_f] = P_u u``,
``u = C [y_sen + n; i_f]``: ``S = I + [I 0] (I - P_u C)^{-1} P_u C_y``. ``tests/test_comp_stability.py``
checks it against python-control's interconnected closed loop (:func:`closedloop.closed_loop`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.checks import num
from twin.errors import InputError


@dataclass
class NotchStability:
    """The criterion per speed for one parameter set."""
    speeds_rpm: np.ndarray
    eig: np.ndarray                 # (nspeed, 4) complex eigenvalues of E G(j Omega)
    mode: str

    @property
    def phase_margin_deg(self) -> np.ndarray:
        """``90 - max |arg lambda|`` per speed (deg); negative: unstable."""
        return 90.0 - np.degrees(np.abs(np.angle(self.eig))).max(axis=1)

    def rate_per_s(self, k_per_s: float) -> np.ndarray:
        """Slowest convergence rate ``(k/2) min Re lambda`` per speed (1/s) for a gain ``k``."""
        return 0.5 * k_per_s * self.eig.real.min(axis=1)


class _FrequencyModel:
    """``S(j Omega)`` at any speed from a plant affine in ``Omega`` (see module docstring)."""

    def __init__(self, rig, ps):
        from twin.analysis.closedloop import controller
        from twin.analysis.linear import mechanics, plant
        ib = ps.plant_bias
        mech = mechanics(rig, with_stator=True, bias_current_a=ib, include_pmsm=True)
        p0 = plant(rig, speed_rad_s=0.0, bias_current_a=ib, mech=mech)
        p1 = plant(rig, speed_rad_s=1000.0, bias_current_a=ib, mech=mech)
        u_in = [p0.input_labels.index(f"u_set[{i}]") for i in range(4)]
        z_out = ([p0.output_labels.index(f"y_sen[{i}]") for i in range(4)]
                 + [p0.output_labels.index(f"i_f[{i}]") for i in range(4)])
        self.A0, self.A1 = p0.A, (p1.A - p0.A) / 1000.0
        self.B, self.C, self.D = p0.B[:, u_in], p0.C[z_out], p0.D[np.ix_(z_out, u_in)]
        c = controller(ps)
        self.cA, self.cB, self.cC, self.cD = c.A, c.B, c.C, c.D

    def closed_loop_poles(self, omega: float, mode: str, k, xi) -> np.ndarray:
        """Poles of the closed loop with the notch at ``omega`` (exact: LTI at a fixed speed).

        ``k``, ``xi`` per channel (4). Per channel the notch ``x1' = x2``, ``x2' = -Omega^2 x1 + e``,
        ``y_hat = k (-Omega sin xi x1 + cos xi x2)``; ``y_meas = y_sen - y_hat``; ``e = y_meas``
        (force-free) or ``y_sen`` (runout).
        """
        if np.any(self.D):
            raise ValueError("plant outputs with a direct feedthrough are not supported")
        A = self.A0 + omega * self.A1
        npl, nc = A.shape[0], self.cA.shape[0]
        Cy, Ci = self.C[:4], self.C[4:]
        An = np.zeros((8, 8))
        Bn = np.zeros((8, 4))
        Cn = np.zeros((4, 8))
        for ch in range(4):
            An[2 * ch, 2 * ch + 1] = 1.0
            An[2 * ch + 1, 2 * ch] = -omega * omega
            Bn[2 * ch + 1, ch] = 1.0
            Cn[ch, 2 * ch] = -k[ch] * omega * math.sin(xi[ch])
            Cn[ch, 2 * ch + 1] = k[ch] * math.cos(xi[ch])
        Dcy, Dci = self.cD[:, :4], self.cD[:, 4:]
        Bcy, Bci = self.cB[:, :4], self.cB[:, 4:]
        # u = Cc xc + Dcy (Cy xp - Cn xn) + Dci Ci xp
        u_p = Dcy @ Cy + Dci @ Ci
        big = np.zeros((npl + nc + 8, npl + nc + 8))
        P, Q = slice(0, npl), slice(npl, npl + nc)
        R = slice(npl + nc, npl + nc + 8)
        big[P, P] = A + self.B @ u_p
        big[P, Q] = self.B @ self.cC
        big[P, R] = -self.B @ Dcy @ Cn
        big[Q, P] = Bcy @ Cy + Bci @ Ci
        big[Q, Q] = self.cA
        big[Q, R] = -Bcy @ Cn
        big[R, P] = Bn @ Cy
        big[R, R] = An - (Bn @ Cn if mode == "force_free" else 0.0)
        import scipy.linalg as sla
        return sla.eigvals(big, check_finite=False)

    def sensitivity(self, omega: float) -> np.ndarray:
        """The 4 x 4 input sensitivity ``S(j omega)`` at spin speed ``omega`` (rad/s), evaluated at ``s = j omega``."""
        s = 1j * omega
        A = self.A0 + omega * self.A1
        Pu = self.C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, self.B) + self.D            # (8, 4)
        Cf = self.cC @ np.linalg.solve(s * np.eye(self.cA.shape[0]) - self.cA, self.cB) + self.cD  # (4, 8)
        z = np.linalg.solve(np.eye(8) - Pu @ Cf, Pu @ Cf[:, :4])                               # per unit n
        return np.eye(4) + z[:4]


def notch_stability(rig, ps, speeds_rpm) -> NotchStability:
    """The criterion of the module docstring for parameter set ``ps`` (its compensation) at ``speeds_rpm``."""
    comp = ps.compensation
    fm_ = _FrequencyModel(rig, ps)
    xi = [math.radians(comp.upper.phase_deg)] * 2 + [math.radians(comp.lower.phase_deg)] * 2
    k = [max(comp.upper.gain_per_s, 1e-9)] * 2 + [max(comp.lower.gain_per_s, 1e-9)] * 2
    KE = np.diag(np.array(k) * np.exp(1j * np.array(xi)))
    eig = []
    for rpm in np.asarray(speeds_rpm, float):
        S = fm_.sensitivity(rpm * math.pi / 30)
        G = S if comp.mode == "force_free" else S - np.eye(4)
        lam = np.linalg.eigvals(KE @ G)
        eig.append(lam / max(k))  # normalised: the sign of Re is the criterion, k scales the rate
    return NotchStability(np.asarray(speeds_rpm, float), np.array(eig), comp.mode)


#: speed step of the check over a set's speed range (rpm)
CHECK_STEP_RPM = 100.0


@dataclass
class NotchPoles:
    """Exact closed-loop poles with and without the notch, per speed (the refusal's basis)."""
    speeds_rpm: np.ndarray
    max_re_with: np.ndarray         # (nspeed,) largest pole real part with the notch (1/s)
    max_re_without: np.ndarray      # (nspeed,) the same without it
    slowest_near_1x: np.ndarray     # (nspeed,) largest real part of the poles within 600 rad/s of +-j Omega

    @property
    def destabilised(self) -> np.ndarray:
        """Speeds (indices) at which the loop is stable without the notch and unstable with it."""
        return np.nonzero((self.max_re_with >= 0.0) & (self.max_re_without < 0.0))[0]


def notch_poles(rig, ps, speeds_rpm, model: _FrequencyModel | None = None) -> NotchPoles:
    """:class:`NotchPoles` of parameter set ``ps`` (its compensation registers) at ``speeds_rpm``."""
    comp = ps.compensation
    fm_ = model or _FrequencyModel(rig, ps)
    xi = [math.radians(comp.upper.phase_deg)] * 2 + [math.radians(comp.lower.phase_deg)] * 2
    k = [comp.upper.gain_per_s] * 2 + [comp.lower.gain_per_s] * 2
    w_, wo, near = [], [], []
    for rpm in np.asarray(speeds_rpm, float):
        om = rpm * math.pi / 30
        p = fm_.closed_loop_poles(om, comp.mode, k, xi)
        p0 = fm_.closed_loop_poles(om, comp.mode, [0.0] * 4, xi)
        w_.append(p.real.max())
        # the notch's own states without gain: a pair at +-j Omega per channel, not the loop's
        p0 = p0[np.abs(np.abs(p0.imag) - om) > 1e-6 * max(om, 1.0)] if om > 0 else p0
        wo.append(p0.real.max())
        sel = np.abs(np.abs(p.imag) - om) < 600.0
        near.append(p[sel].real.max() if sel.any() else -np.inf)
    return NotchPoles(np.asarray(speeds_rpm, float), np.array(w_), np.array(wo), np.array(near))


def require_notch_stability(rig, scn) -> None:
    """Refuse a scenario with a compensated set whose notch destabilises the loop at a speed it is used at.

    Each set with the compensation on is checked every :data:`CHECK_STEP_RPM` over the speed range
    the scenario runs it (:meth:`twin.inputs.scenario.Scenario.controller_speed_ranges`), by the
    exact closed-loop poles with the notch (:func:`notch_poles`); the message also gives the
    first-order phase of :func:`notch_stability` there.

    Raises
    ------
    InputError
        Naming the parameter file, the first failing speed, the largest pole real part and the mode.
    """
    from firmware_model.params import load_params
    for ctrl, lo, hi in scn.controller_speed_ranges():
        ps = load_params(ctrl)
        if not ps.compensation.enabled:
            continue
        lo_rpm, hi_rpm = (w * 30 / math.pi for w in (lo, hi))
        n = max(2, int(math.ceil((hi_rpm - lo_rpm) / CHECK_STEP_RPM)) + 1)
        speeds = np.linspace(max(lo_rpm, 1.0), max(hi_rpm, 1.0), n)
        model = _FrequencyModel(rig, ps)
        poles = notch_poles(rig, ps, speeds, model)
        bad = poles.destabilised
        if bad.size:
            j = int(bad[0])
            st = notch_stability(rig, ps, speeds[j:j + 1])
            worst = float(np.degrees(np.abs(np.angle(st.eig[0]))).max())
            raise InputError(str(ctrl), "compensation",
                             f"the {ps.compensation.mode} notch makes the loop unstable at "
                             f"{num(round(float(speeds[j]), 1))} rpm on rig {rig.name} (largest pole real part "
                             f"{poles.max_re_with[j]:+.3g} 1/s, {poles.max_re_without[j]:+.3g} without it; first-order "
                             f"phase max |arg eig(E G)| = {worst:.1f} deg, < 90 required): change "
                             f"compensation.upper/lower.phase_deg or gain_per_s, or switch the compensation on "
                             f"elsewhere; scenario {scn.name} uses this set from {num(round(lo_rpm, 1))} to "
                             f"{num(round(hi_rpm, 1))} rpm")
