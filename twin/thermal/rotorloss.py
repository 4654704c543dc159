"""AMB rotor losses of the running twin, from its own per-pole fluxes (numba; SI: W, T, rad, s).

The time-domain counterpart of :func:`twin.thermal.losses.amb_rotor_density_per_hz`.
Each tick the reluctance network gives the 8 pole flux densities of a bearing
from the twin's control currents, rotor deflection at the bearing and bias
(:func:`twin.magnetics.network.amb_pole_flux_density`). ``M`` material points,
equally spaced round the rotor lamination, turn with the rotor; the flux
density a point sees is the stator pattern of :func:`twin.thermal.losses.rotor_waveform`
(``B_p`` under pole ``p``, zero at each slot centre, linear between) at its
angle. Over a tick the point's path is walked corner by corner, the pole fluxes
interpolated linearly in time, so the piecewise-linear waveform is followed
exactly: eddy ``k_c/(2 pi^2) sum dB^2/dt`` and excess ``k_e/C_e sum |dB|^1.5 / dt^0.5``
per piece, hysteresis ``k_h/2 (dB/2)^alpha`` per half cycle between reversals
(half-cycle counting, which for the N S S N pattern counts the same loops as
rainflow). At a held speed with constant currents this is the loss map exactly;
the synchronous (1x) part of the control flux, which turns with the rotor, costs
nothing, as it should.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from twin.magnetics.network import amb_pole_flux_density

N_POINTS = 4             # material points round the lamination (a quarter turn apart)
DECIMATION = 8           # the pole fluxes every 8th tick (5 kHz; the path between is walked exactly)
#: state per bearing and point: u (angle from the first corner), segment index, B_prev, B_ext, dir
NSTATE = 5
#: coefficient array: k_h, alpha, k_c / (2 pi^2), k_e / C_e, factor x lamination mass upper, lower (kg)
NCOEF = 6


def corner_angles(slot_fraction: float) -> np.ndarray:
    """The 24 corners of the stator pattern (rad from the first, rising, in [0, 2 pi))."""
    pitch = math.pi / 4
    half = 0.5 * (1.0 - slot_fraction) * pitch
    a = []
    for p in range(8):
        c = -math.pi / 8 + p * pitch
        a += [c - half, c + half, c + 0.5 * pitch]
    a = np.asarray(a)
    return a - a[0]


def coefficients(lp, lam_mass_upper_kg: float, lam_mass_lower_kg: float) -> np.ndarray:
    """The kernel's coefficient array from ``[losses]`` and the lamination masses."""
    from twin.thermal.losses import C_EXCESS
    return np.array([lp.steinmetz_kh_w_per_kg, lp.steinmetz_alpha, lp.eddy_kc_w_per_kg / (2 * math.pi ** 2),
                     lp.excess_ke_w_per_kg / C_EXCESS, lp.amb_rotor_loss_factor * lam_mass_upper_kg,
                     lp.amb_rotor_loss_factor * lam_mass_lower_kg])


def new_state() -> np.ndarray:
    """State at the start of a run: points equally spaced, no history."""
    st = np.zeros((2, N_POINTS, NSTATE))
    st[:, :, 0] = 2 * math.pi * np.arange(N_POINTS) / N_POINTS
    st[:, :, 1] = -1.0   # segment index not yet known
    return st


@njit(cache=True, inline="always")
def _corner_values(b, v):
    for p in range(8):
        v[3 * p] = b[p]
        v[3 * p + 1] = b[p]
        v[3 * p + 2] = 0.0


@njit(cache=True)
def _segment(corners, u):
    k = 0
    while k < 23 and corners[k + 1] <= u:
        k += 1
    return k


@njit(cache=True)
def _value(corners, v, k, u):
    """B at angle u inside segment k (corner k to k+1, cyclic)."""
    a = corners[k]
    b = corners[k + 1] if k < 23 else 2 * math.pi
    vb = v[k + 1] if k < 23 else v[0]
    s = (u - a) / (b - a)
    return v[k] + s * (vb - v[k])


@njit(cache=True, inline="always")
def _visit(st, value, coef, acc):
    """Reversal bookkeeping of one new waveform value; adds the hysteresis energy (J/kg) to acc[0]."""
    d = value - st[2]
    if d == 0.0:
        return
    sd = 1.0 if d > 0 else -1.0
    if st[4] != 0.0 and sd != st[4]:
        x = 0.5 * abs(st[2] - st[3])
        acc[0] += 0.5 * coef[0] * (x * x if coef[1] == 2.0 else x ** coef[1])
        st[3] = st[2]
    st[4] = sd
    st[2] = value


@njit(cache=True)
def rotor_loss_ticks(amb_p, coef, corners, ic, defl, omega, i_b, dts, state, v0, v1, bpole, out):
    """AMB rotor loss (W) of both bearings for each tick of a block, written to ``out`` (n, 2).

    ``ic`` (n, 4) control currents upper x, y, lower x, y (A); ``defl`` (n, 4) rotor minus stator
    at the bearings (m); ``omega`` (n,) spin speed (rad/s); ``i_b`` (n,) bias (A); ``dts`` (n,) the
    length of each step (s); ``state`` from
    :func:`new_state`, carried over blocks (the pole fluxes of the previous tick in ``state`` too:
    ``v0`` (2, 24) holds them as corner values). ``v1`` (24,), ``bpole`` (8,) scratch.
    """
    n = omega.shape[0]
    npt = state.shape[1]
    acc = np.zeros(1)
    two_pi = 2 * math.pi
    for t in range(n):
        dt = dts[t]
        for b in range(2):
            amb_pole_flux_density(amb_p, defl[t, 2 * b], defl[t, 2 * b + 1], ic[t, 2 * b], ic[t, 2 * b + 1],
                                  i_b[t], bpole)
            _corner_values(bpole, v1)
            du = omega[t] * dt
            e_c = 0.0
            e_e = 0.0
            acc[0] = 0.0
            for m in range(npt):
                st = state[b, m]
                u = st[0]
                if st[1] < 0:          # first tick: start on the waveform, no history
                    k = _segment(corners, u)
                    st[1] = k
                    st[2] = _value(corners, v1, k, u)
                    st[3] = st[2]
                    st[4] = 0.0
                    continue
                k = int(st[1])
                remaining = du
                s_done = 0.0
                b_prev_t = st[2]
                t_prev = 0.0
                # walk the corners passed in this tick
                while True:
                    end = corners[k + 1] if k < 23 else two_pi
                    if u + remaining < end or remaining <= 0.0:
                        break
                    step = end - u
                    s_done += step / du
                    kk = k + 1 if k < 23 else 0
                    val = (1.0 - s_done) * v0[b, kk] + s_done * v1[kk]
                    h = s_done * dt - t_prev
                    dbv = val - b_prev_t
                    if h > 0:
                        e_c += dbv * dbv / h
                        e_e += abs(dbv) * math.sqrt(abs(dbv) / h)
                    _visit(st, val, coef, acc)
                    b_prev_t = val
                    t_prev = s_done * dt
                    remaining -= step
                    u = end if k < 23 else 0.0
                    k = kk
                u += remaining
                if u >= two_pi:
                    u -= two_pi
                val = _value(corners, v1, k, u)
                h = dt - t_prev
                dbv = val - b_prev_t
                if h > 0:
                    e_c += dbv * dbv / h
                    e_e += abs(dbv) * math.sqrt(abs(dbv) / h)
                _visit(st, val, coef, acc)
                st[0] = u
                st[1] = k
            for q in range(24):
                v0[b, q] = v1[q]
            energy = (acc[0] + coef[2] * e_c + coef[3] * e_e) / npt     # J/kg, this tick, mean over points
            out[t, b] = coef[4 + b] * energy / dt


class RotorLossMeter:
    """Runs :func:`rotor_loss_ticks` over the simulator's blocks and bins the losses over speed.

    The summary (:meth:`summary`) holds, per AMB and per speed bin, the mean loss (energy over
    time) and the largest mean over a window of ``window_ticks`` (the run's envelope window).
    """

    def __init__(self, amb_params: np.ndarray, lp, lam_mass_upper_kg: float, lam_mass_lower_kg: float, dt_s: float,
                 *, bin_rpm: float = 500.0, window_ticks: int = 400):
        self.p = np.asarray(amb_params, dtype=float)
        self.coef = coefficients(lp, lam_mass_upper_kg, lam_mass_lower_kg)
        self.corners = corner_angles(lp.amb_slot_fraction)
        self.dt = dt_s
        self.state = new_state()
        self.v0 = np.zeros((2, 24))
        self.v1 = np.zeros(24)
        self.bp = np.zeros(8)
        self.bin_rpm = bin_rpm
        self.win = max(1, int(window_ticks))
        self.energy = {}      # bin -> [E_upper, E_lower, time]
        self.peak = {}        # bin -> [max window mean upper, lower]
        self.tail = np.zeros((0, 3))   # (P_u, P_l, omega) of an unfinished window

    @classmethod
    def for_rig(cls, rig, dt_s: float, *, window_ticks: int = 400):
        """A meter for a rig with ``[losses]``, or ``None`` if it has none."""
        from twin.magnetics.spec import compile_amb
        from twin.thermal.losses import lamination_mass_kg
        from twin.thermal.params import load_losses
        lp = load_losses(rig.source)
        if lp is None or rig.amb is None:
            return None
        return cls(compile_amb(rig.amb), lp, lamination_mass_kg(rig, "amb_upper", lp.amb_stack_length_m),
                   lamination_mass_kg(rig, "amb_lower", lp.amb_stack_length_m), dt_s, window_ticks=window_ticks)

    def block(self, ic: np.ndarray, defl_amb: np.ndarray, omega: np.ndarray, i_b: np.ndarray, out: np.ndarray) -> None:
        """Losses (W) of a block's ticks into ``out`` (n, 2): computed every :data:`DECIMATION` th tick
        (the pole fluxes there, the path since the last one walked exactly), held in between."""
        n = omega.shape[0]
        if n == 0:
            return
        idx = np.arange(0, n, DECIMATION)
        res = np.zeros((idx.size, 2))
        # each sample stands for the ticks up to the next one
        steps = np.diff(np.append(idx, n))
        rotor_loss_ticks(self.p, self.coef, self.corners, np.ascontiguousarray(ic[idx]),
                         np.ascontiguousarray(defl_amb[idx]), np.ascontiguousarray(omega[idx]),
                         np.ascontiguousarray(i_b[idx]), steps * self.dt, self.state, self.v0, self.v1, self.bp, res)
        out[:n] = np.repeat(res, steps, axis=0)
        self._bin(out[:n], omega)

    def _bin(self, p: np.ndarray, omega: np.ndarray) -> None:
        rpm = np.abs(omega) * 60.0 / (2 * math.pi)
        b = np.floor(rpm / self.bin_rpm + 0.5).astype(np.int64)     # bins centred on multiples of bin_rpm
        for k in np.unique(b):
            sel = b == k
            e = self.energy.setdefault(int(k), [0.0, 0.0, 0.0])
            e[0] += float(p[sel, 0].sum()) * self.dt
            e[1] += float(p[sel, 1].sum()) * self.dt
            e[2] += float(sel.sum()) * self.dt
        buf = np.vstack([self.tail, np.column_stack([p, omega])])
        nw = buf.shape[0] // self.win
        if nw:
            w = buf[:nw * self.win].reshape(nw, self.win, 3).mean(axis=1)
            wb = np.floor(np.abs(w[:, 2]) * 60.0 / (2 * math.pi) / self.bin_rpm + 0.5).astype(np.int64)
            for (pu, pl, _), k in zip(w, wb):
                pk = self.peak.setdefault(int(k), [0.0, 0.0])
                pk[0] = max(pk[0], pu)
                pk[1] = max(pk[1], pl)
        self.tail = buf[nw * self.win:]

    def summary(self) -> dict:
        """``amb_rotor_loss_w`` of the run summary."""
        keys = sorted(self.energy)
        out = {"speed_bin_rpm": self.bin_rpm, "speeds_rpm": [k * self.bin_rpm for k in keys],
               "window_s": self.win * self.dt,
               "note": "AMB rotor remagnetisation loss from the run's own pole fluxes (twin.thermal.rotorloss): "
                       "mean = energy / time in the speed bin, max = largest mean over one window"}
        tot = np.zeros(3)
        for b, side in enumerate(("upper", "lower")):
            out[side] = {"mean": [self.energy[k][b] / self.energy[k][2] if self.energy[k][2] > 0 else 0.0
                                  for k in keys],
                         "max": [float(self.peak.get(k, [math.nan, math.nan])[b]) for k in keys]}
        for k in keys:
            tot += self.energy[k]
        out["run_mean_upper"] = float(tot[0] / tot[2]) if tot[2] > 0 else 0.0
        out["run_mean_lower"] = float(tot[1] / tot[2]) if tot[2] > 0 else 0.0
        return out
