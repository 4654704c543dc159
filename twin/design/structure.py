"""The controller structure of the paper's Fig. 10A as 22 tunable parameters.

Per radial direction (x and y share every parameter, paper Section 3.2), with
``y_u, y_l`` the measured positions and ``i_u, i_l`` the filtered currents::

    I*_u = -(C_uu y_u + C_ul y_l)        I*_l = -(C_lu y_u + C_ll y_l)
    u_u  = C_I,u (I*_u - i_u)            u_l  = C_I,l (I*_l - i_l)

* ``C_uu, C_ll(s) = [Kp + Ki/s + Kd s w_d/(s + w_d)] w_lp/(s + w_lp)`` (5 parameters each),
* ``C_ul, C_lu(s) = (Kp + Kd s) w/(s + w)`` (3 each; Kp, Kd of any sign),
* ``C_I(s) = (Kp + Ki/s) w/(s + w)`` or without the low-pass (3 each).

That is the firmware's structure (``firmware_model/DATAPATH.md``); ``u = K y`` with
``K = -C`` (4 x 8, channels ``[upper_x, upper_y, lower_x, lower_y]``, inputs ``y[0..3]``
positions and ``y[4..7]`` currents).

Bounds (paper Section 3.2 and what the firmware accepts, ``firmware_model.params``):
decentral and current gains positive, position ``Ki >= 1e3 A/(m s)`` (the minimum
integral action "to lift the rotor"), current ``Ki >= 1 V/(A s)``, every cut-off in
[10 Hz, 15 kHz]; coupling gains of any sign. The optimiser works on ``x``: the
natural logarithm of a positive parameter, a coupling gain divided by its scale.

:func:`controller_response` evaluates ``K(s)`` in closed form, either the continuous
controller or the firmware's Tustin realisation at ``z = e^{s T}`` (``dt_s`` given);
:func:`controller_ss` realises the continuous one as a minimal state space (24 states,
18 with both current low-passes off).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from firmware_model import params as fp

TWO_PI = 2.0 * np.pi

#: (name, kind, lower, upper); kind "log" (positive, x = ln p) or a scale for "lin" (x = p/scale)
PARAMETERS = (
    ("position.upper.kp_a_per_m", "log", 1.0e2, 3.0e5),
    ("position.upper.ki_a_per_m_s", "log", fp.POS_KI_MIN, 1.0e7),
    ("position.upper.kd_a_s_per_m", "log", 1.0e-1, 5.0e2),
    ("position.upper.d_lowpass_hz", "log", fp.LOWPASS_MIN_HZ, fp.LOWPASS_MAX_HZ),
    ("position.upper.lowpass_hz", "log", fp.LOWPASS_MIN_HZ, fp.LOWPASS_MAX_HZ),
    ("position.lower.kp_a_per_m", "log", 1.0e2, 3.0e5),
    ("position.lower.ki_a_per_m_s", "log", fp.POS_KI_MIN, 1.0e7),
    ("position.lower.kd_a_s_per_m", "log", 1.0e-1, 5.0e2),
    ("position.lower.d_lowpass_hz", "log", fp.LOWPASS_MIN_HZ, fp.LOWPASS_MAX_HZ),
    ("position.lower.lowpass_hz", "log", fp.LOWPASS_MIN_HZ, fp.LOWPASS_MAX_HZ),
    ("coupling.upper_from_lower.kp_a_per_m", 1.0e4, -2.0e5, 2.0e5),
    ("coupling.upper_from_lower.kd_a_s_per_m", 10.0, -2.0e2, 2.0e2),
    ("coupling.upper_from_lower.lowpass_hz", "log", fp.LOWPASS_MIN_HZ, fp.LOWPASS_MAX_HZ),
    ("coupling.lower_from_upper.kp_a_per_m", 1.0e4, -2.0e5, 2.0e5),
    ("coupling.lower_from_upper.kd_a_s_per_m", 10.0, -2.0e2, 2.0e2),
    ("coupling.lower_from_upper.lowpass_hz", "log", fp.LOWPASS_MIN_HZ, fp.LOWPASS_MAX_HZ),
    ("current.upper.kp_v_per_a", "log", 1.0, 2.0e3),
    ("current.upper.ki_v_per_a_s", "log", fp.CUR_KI_MIN, 2.0e6),
    ("current.upper.lowpass_hz", "log", fp.LOWPASS_MIN_HZ, fp.LOWPASS_MAX_HZ),
    ("current.lower.kp_v_per_a", "log", 1.0, 2.0e3),
    ("current.lower.ki_v_per_a_s", "log", fp.CUR_KI_MIN, 2.0e6),
    ("current.lower.lowpass_hz", "log", fp.LOWPASS_MIN_HZ, fp.LOWPASS_MAX_HZ),
)
NAMES = tuple(p[0] for p in PARAMETERS)
N_PARAMS = len(PARAMETERS)
#: indices of the two current low-pass cut-offs (inactive while that low-pass is off)
CURRENT_LP = (18, 21)
_IS_LOG = np.array([p[1] == "log" for p in PARAMETERS])
_SCALE = np.array([1.0 if p[1] == "log" else p[1] for p in PARAMETERS])
LOWER = np.array([p[2] for p in PARAMETERS])
UPPER = np.array([p[3] for p in PARAMETERS])


@dataclass(frozen=True)
class Structure:
    """What is fixed in a design: the bias current and which current low-passes are in use."""
    bias_current_a: float
    current_lowpass: tuple[bool, bool] = (True, True)

    def active(self) -> np.ndarray:
        """``(22,)`` bool: parameters the optimiser may move."""
        a = np.ones(N_PARAMS, bool)
        for k, on in zip(CURRENT_LP, self.current_lowpass):
            a[k] = on
        return a


def to_x(theta: np.ndarray) -> np.ndarray:
    """Optimiser variables from physical parameters."""
    theta = np.asarray(theta, float)
    return np.where(_IS_LOG, np.log(np.where(_IS_LOG, theta, 1.0)), theta / _SCALE)


def to_theta(x: np.ndarray) -> np.ndarray:
    """Physical parameters from optimiser variables."""
    x = np.asarray(x, float)
    return np.where(_IS_LOG, np.exp(np.where(_IS_LOG, x, 0.0)), x * _SCALE)


def dtheta_dx(theta: np.ndarray) -> np.ndarray:
    """``d theta / d x`` (diagonal)."""
    return np.where(_IS_LOG, theta, _SCALE)


def x_bounds() -> list[tuple[float, float]]:
    """Bounds on ``x`` (for ``scipy.optimize``)."""
    return list(zip(to_x(LOWER), to_x(UPPER)))


def from_params(ps: fp.ParameterSet) -> tuple[np.ndarray, Structure]:
    """``(theta, structure)`` of a firmware parameter set; values clipped into the design bounds."""
    p = ps
    theta = np.array([
        p.pos_upper.kp_a_per_m, p.pos_upper.ki_a_per_m_s, p.pos_upper.kd_a_s_per_m,
        p.pos_upper.d_lowpass_hz, p.pos_upper.lowpass_hz,
        p.pos_lower.kp_a_per_m, p.pos_lower.ki_a_per_m_s, p.pos_lower.kd_a_s_per_m,
        p.pos_lower.d_lowpass_hz, p.pos_lower.lowpass_hz,
        p.cpl_upper_from_lower.kp_a_per_m, p.cpl_upper_from_lower.kd_a_s_per_m,
        p.cpl_upper_from_lower.lowpass_hz,
        p.cpl_lower_from_upper.kp_a_per_m, p.cpl_lower_from_upper.kd_a_s_per_m,
        p.cpl_lower_from_upper.lowpass_hz,
        p.cur_upper.kp_v_per_a, p.cur_upper.ki_v_per_a_s, p.cur_upper.lowpass_hz,
        p.cur_lower.kp_v_per_a, p.cur_lower.ki_v_per_a_s, p.cur_lower.lowpass_hz])
    st = Structure(p.bias_current_a, (p.cur_upper.lowpass_enabled, p.cur_lower.lowpass_enabled))
    return np.clip(theta, LOWER, UPPER), st


def to_params(theta: np.ndarray, st: Structure, *, name: str, source: str = "<design>") -> fp.ParameterSet:
    """A ``firmware_model`` parameter set from physical parameters."""
    t = [float(v) for v in theta]
    return fp.ParameterSet(
        name=name, source=source, bias_current_a=st.bias_current_a, command_limit_a=st.bias_current_a,
        pos_upper=fp.PositionPid(*t[0:5]), pos_lower=fp.PositionPid(*t[5:10]),
        cpl_upper_from_lower=fp.CouplingPd(*t[10:13]), cpl_lower_from_upper=fp.CouplingPd(*t[13:16]),
        cur_upper=fp.CurrentPi(t[16], t[17], st.current_lowpass[0], t[18]),
        cur_lower=fp.CurrentPi(t[19], t[20], st.current_lowpass[1], t[21]))


def with_lowpass(st: Structure, which: int, on: bool) -> Structure:
    """The structure with current low-pass ``which`` (0 upper, 1 lower) switched."""
    lp = list(st.current_lowpass)
    lp[which] = on
    return replace(st, current_lowpass=tuple(lp))


# ------------------------------------------------------------------ sections --

class _Sections:
    """First-order sections at ``s``: continuous, or Tustin (pre-warped) at ``z = e^{s T}``."""

    def __init__(self, s: np.ndarray, dt_s: float | None):
        self.s = np.asarray(s, complex)
        self.dt = dt_s
        self.zi = None if dt_s is None else np.exp(-self.s * dt_s)       # z^-1

    def lp(self, f_hz):
        """Low-pass ``w/(s + w)`` and its derivative with respect to ``ln f``."""
        if self.dt is None:
            w = TWO_PI * f_hz
            v = w / (self.s + w)
            return v, v * self.s / (self.s + w)
        a = fp.tustin_alpha(f_hz, self.dt)
        zi = self.zi
        den = 1.0 + (2 * a - 1) * zi
        v = a * (1 + zi) / den
        dv_da = ((1 + zi) * den - a * (1 + zi) * 2 * zi) / den ** 2
        # alpha = 1/(1 + cot(pi f T)): d alpha / d ln f = alpha^2 pi f T / sin^2(pi f T)
        u = np.pi * f_hz * self.dt
        return v, dv_da * a * a * u / np.sin(u) ** 2

    def integ(self):
        """Integrator ``1/s`` (Tustin: ``T/2 (1 + z^-1)/(1 - z^-1)``)."""
        if self.dt is None:
            return 1.0 / self.s
        return self.dt / 2 * (1 + self.zi) / (1 - self.zi)


def _blocks(theta, st: Structure, sec: _Sections):
    """SISO blocks and their derivatives w.r.t. the physical parameters (log ones per ln p)."""
    t = theta
    one = np.ones_like(sec.s)
    out = {}
    for key, o in (("uu", 0), ("ll", 5)):
        kp, ki, kd, fd, fl = t[o:o + 5]
        lpd, dlpd = sec.lp(fd)
        lpo, dlpo = sec.lp(fl)
        wd = TWO_PI * fd
        hp = wd * (1 - lpd)                                   # s w_d/(s + w_d)
        inner = kp + ki * sec.integ() + kd * hp
        out[key] = (inner * lpo, [lpo, sec.integ() * lpo, hp * lpo,
                                  kd * (hp - wd * dlpd) * lpo, inner * dlpo])
    for key, o in (("ul", 10), ("lu", 13)):
        kp, kd, f = t[o:o + 3]
        lp, dlp = sec.lp(f)
        w = TWO_PI * f
        hp = w * (1 - lp)
        out[key] = (kp * lp + kd * hp, [lp, hp, kp * dlp + kd * (hp - w * dlp)])
    for key, o, on in (("iu", 16, st.current_lowpass[0]), ("il", 19, st.current_lowpass[1])):
        kp, ki, f = t[o:o + 3]
        inner = kp + ki * sec.integ()
        if on:
            lp, dlp = sec.lp(f)
        else:
            lp, dlp = one, 0 * one
        out[key] = (inner * lp, [lp, sec.integ() * lp, inner * dlp])
    return out


def controller_response(theta: np.ndarray, st: Structure, s: np.ndarray, *, dt_s: float | None = None):
    """``K(s)`` (nf, 4, 8), ``u = K y``; ``dt_s``: the firmware's Tustin realisation at ``z = e^{s dt}``."""
    b = _blocks(theta, st, _Sections(s, dt_s))
    nf = len(np.atleast_1d(s))
    K = np.zeros((nf, 4, 8), complex)
    ciu, cil = b["iu"][0], b["il"][0]
    for a in range(2):
        u, l = a, 2 + a
        K[:, u, u] = -ciu * b["uu"][0]
        K[:, u, l] = -ciu * b["ul"][0]
        K[:, u, 4 + u] = -ciu
        K[:, l, u] = -cil * b["lu"][0]
        K[:, l, l] = -cil * b["ll"][0]
        K[:, l, 4 + l] = -cil
    return K


def controller_gradient(theta: np.ndarray, st: Structure, s: np.ndarray, M: np.ndarray, *,
                        dt_s: float | None = None) -> np.ndarray:
    """``Re sum_ab M_ab dK_ab/dx_i`` for every parameter: ``(22, nf)``.

    ``M`` (nf, 4, 8) is the sensitivity of a real scalar to ``K`` (``d phi = Re sum M dK``);
    derivatives are with respect to the optimiser variables ``x`` (see :func:`to_x`);
    ``dt_s``: of the Tustin realisation (as :func:`controller_response`).
    """
    b = _blocks(theta, st, _Sections(s, dt_s))
    ciu, cil = b["iu"][0], b["il"][0]
    g = np.zeros((N_PARAMS, M.shape[0]))
    ax = (0, 1)
    Mu = {k: sum(M[:, a, c(a)] for a in ax) for k, c in (("uu", lambda a: a), ("ul", lambda a: 2 + a),
                                                          ("iu", lambda a: 4 + a))}
    Ml = {k: sum(M[:, 2 + a, c(a)] for a in ax) for k, c in (("lu", lambda a: a), ("ll", lambda a: 2 + a),
                                                              ("il", lambda a: 6 + a))}
    for key, o, ci, Mk in (("uu", 0, ciu, Mu["uu"]), ("ll", 5, cil, Ml["ll"])):
        for j, d in enumerate(b[key][1]):
            g[o + j] = np.real(-ci * d * Mk)
    for key, o, ci, Mk in (("ul", 10, ciu, Mu["ul"]), ("lu", 13, cil, Ml["lu"])):
        for j, d in enumerate(b[key][1]):
            g[o + j] = np.real(-ci * d * Mk)
    for key, o, Mrow in (("iu", 16, (b["uu"][0] * Mu["uu"] + b["ul"][0] * Mu["ul"] + Mu["iu"])),
                         ("il", 19, (b["lu"][0] * Ml["lu"] + b["ll"][0] * Ml["ll"] + Ml["il"]))):
        for j, d in enumerate(b[key][1]):
            g[o + j] = np.real(-d * Mrow)
    return _chain(g, theta)


def _chain(g: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rows of ``g`` are per ``ln p`` for cut-offs and per ``p`` for gains: convert all to per ``x``."""
    out = g.copy()
    per_p = np.ones(N_PARAMS, bool)
    per_p[[3, 4, 8, 9, 12, 15, 18, 21]] = False          # cut-off derivatives are already per ln f
    out[per_p] *= dtheta_dx(theta)[per_p][:, None]
    return out


def controller_ss(theta: np.ndarray, st: Structure):
    """Minimal continuous realisation ``(A, B, C, D)`` of ``K``: inputs ``y[0..7]``, outputs ``u[0..3]``."""
    t = theta

    def pid(o):
        kp, ki, kd, fd, fl = t[o:o + 5]
        wd, wl = TWO_PI * fd, TWO_PI * fl
        return (np.array([[0, 0, 0], [0, -wd, 0], [ki * wl, -kd * wd * wl, -wl]]),
                np.array([[1.0], [wd], [wl * (kp + kd * wd)]]), np.array([[0, 0, 1.0]]), np.zeros((1, 1)))

    def pd(o):
        kp, kd, f = t[o:o + 3]
        w = TWO_PI * f
        return np.array([[-w]]), np.array([[w]]), np.array([[kp - kd * w]]), np.array([[kd * w]])

    def pi(o, on):
        kp, ki, f = t[o:o + 3]
        if not on:
            return np.zeros((1, 1)), np.ones((1, 1)), np.array([[ki]]), np.array([[kp]])
        w = TWO_PI * f
        return (np.array([[0, 0], [ki * w, -w]]), np.array([[1.0], [kp * w]]), np.array([[0, 1.0]]),
                np.zeros((1, 1)))

    chans = []   # (A, B (n x 8), C (1 x n), D (1 x 8)) per output channel
    for ch in range(4):
        upper = ch < 2
        a = ch % 2
        own, other = (a, 2 + a) if upper else (2 + a, a)
        Ap, Bp, Cp, Dp = pid(0 if upper else 5)
        Ac, Bc, Cc, Dc = pd(10 if upper else 13)
        Ai, Bi, Ci, Di = pi(16 if upper else 19, st.current_lowpass[0 if upper else 1])
        npid, npd = Ap.shape[0], Ac.shape[0]
        Apos = np.block([[Ap, np.zeros((npid, npd))], [np.zeros((npd, npid)), Ac]])
        Bpos = np.zeros((npid + npd, 8))
        Bpos[:npid, own] = Bp[:, 0]
        Bpos[npid:, other] = Bc[:, 0]
        Cpos = -np.hstack([Cp, Cc])
        Dpos = np.zeros((1, 8))
        Dpos[0, other] = -Dc[0, 0]
        Dpos[0, 4 + ch] = -1.0
        nps, ni = Apos.shape[0], Ai.shape[0]
        A = np.block([[Apos, np.zeros((nps, ni))], [Bi @ Cpos, Ai]])
        B = np.vstack([Bpos, Bi @ Dpos])
        C = np.hstack([Di @ Cpos, Ci])
        D = Di @ Dpos
        chans.append((A, B, C, D))
    n = sum(c[0].shape[0] for c in chans)
    A = np.zeros((n, n))
    B = np.zeros((n, 8))
    C = np.zeros((4, n))
    D = np.zeros((4, 8))
    k = 0
    for ch, (a_, b_, c_, d_) in enumerate(chans):
        m = a_.shape[0]
        A[k:k + m, k:k + m] = a_
        B[k:k + m] = b_
        C[ch, k:k + m] = c_[0]
        D[ch] = d_[0]
        k += m
    return A, B, C, D
