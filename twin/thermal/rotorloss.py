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
from pathlib import Path

import numpy as np
from numba import njit

from twin.jitcache import invalidate_if_changed
# the network's own pole and pass helpers (inlined), the same equations as amb_pole_flux_density
from twin.magnetics.network import AMB_EXTRAPOLATE_STEP, _network, _poles, _sat_poles
from twin.magnetics.spec import AMB_INV_BSAT_PER_T, AMB_NPOLE

# the meter's kernel inlines the network: recompile it when the network changes
_MAG = Path(__file__).resolve().parents[1] / "magnetics"
invalidate_if_changed(__file__, [str(_MAG / f) for f in ("network.py", "spec.py", "simd.py")])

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


#: columns of a meter sample row (the state at the tick it samples): control currents upper x, y,
#: lower x, y (A), rotor minus stator at the AMBs upper x, y, lower x, y (m), spin speed (rad/s), bias of
#: the upper and of the lower bearing (A); the simulator's kernel writes these rows itself every
#: DECIMATION-th tick (twin.sim.state.METER_COLS)
NCOLS = 11


@njit(cache=True, inline="always")
def _pole_fluxes(p, dx, dy, ic_x, ic_y, i_b, out):
    """Pole flux densities (T) into ``out`` (8,): :func:`twin.magnetics.network.amb_pole_flux_density`
    with its Newton iteration stopped as the kernel's force does (``AMB_EXTRAPOLATE_STEP``: the last
    step taken, the pass after it left out), so one or two network passes instead of three to five;
    the flux densities differ from the converged ones by the square of that step (below 1e-8)."""
    a, m = _poles(p, dx, dy, ic_x, ic_y, i_b)
    v = _network(p, a, m, AMB_EXTRAPOLATE_STEP)[0]
    bs, _ = _sat_poles(a, m, v, p[AMB_INV_BSAT_PER_T])
    for k in range(AMB_NPOLE):
        out[k] = bs[k]


@njit(cache=True, nogil=True)
def rotor_loss_samples(amb_p, coef, corners, rows, dts, state, v0, v1, bpole, out):
    """AMB rotor loss (W) of both bearings for each sample row of a block, written to ``out`` (n, 2).

    ``rows`` (n, NCOLS) the state at each sample (see :data:`NCOLS`); ``dts`` (n,) the time each
    sample stands for (s), over which the pole fluxes are interpolated linearly to the next sample;
    ``state`` from :func:`new_state`, carried over blocks (the pole fluxes of the previous sample in
    ``v0`` (2, 24) as corner values). ``v1`` (24,), ``bpole`` (8,) scratch.

    Per material point and sample the path over the corners passed is walked exactly: a piece of
    length ``h`` with change ``dB`` adds ``dB^2 / h`` (eddy) and ``|dB|^1.5 / h^0.5`` (excess), a
    reversal of the waveform's direction closes a half cycle of amplitude ``x`` (``k_h/2 x^alpha``).
    """
    n = dts.shape[0]
    npt = state.shape[1]
    kh_half = 0.5 * coef[0]
    alpha = coef[1]
    two_pi = 2 * math.pi
    for t in range(n):
        dt = dts[t]
        w = rows[t, 8]
        du = w * dt
        for b in range(2):
            _pole_fluxes(amb_p, rows[t, 4 + 2 * b], rows[t, 5 + 2 * b], rows[t, 2 * b], rows[t, 2 * b + 1],
                         rows[t, 9 + b], bpole)
            for p in range(8):
                v1[3 * p] = bpole[p]
                v1[3 * p + 1] = bpole[p]
                v1[3 * p + 2] = 0.0
            e_c = 0.0
            e_e = 0.0
            e_h = 0.0
            for mp in range(npt):
                u = state[b, mp, 0]
                if state[b, mp, 1] < 0:          # first sample: start on the waveform, no history
                    k = 0
                    while k < 23 and corners[k + 1] <= u:
                        k += 1
                    ca = corners[k]
                    cb = corners[k + 1] if k < 23 else two_pi
                    vb = v1[k + 1] if k < 23 else v1[0]
                    val = v1[k] + (u - ca) / (cb - ca) * (vb - v1[k])
                    state[b, mp, 1] = k
                    state[b, mp, 2] = val
                    state[b, mp, 3] = val
                    state[b, mp, 4] = 0.0
                    continue
                k = int(state[b, mp, 1])
                b_last = state[b, mp, 2]      # the waveform's last visited value
                b_ext = state[b, mp, 3]       # its last extreme
                sdir = state[b, mp, 4]        # its direction (+-1, 0 before the first move)
                remaining = du
                s_done = 0.0
                b_prev_t = b_last
                t_prev = 0.0
                last = False
                while True:
                    end = corners[k + 1] if k < 23 else two_pi
                    if u + remaining < end or remaining <= 0.0:
                        # the rest of the sample inside segment k: the value where the point ends
                        last = True
                        u += remaining
                        if u >= two_pi:
                            u -= two_pi
                        ca = corners[k]
                        cb = corners[k + 1] if k < 23 else two_pi
                        vb = v1[k + 1] if k < 23 else v1[0]
                        val = v1[k] + (u - ca) / (cb - ca) * (vb - v1[k])
                        h = dt - t_prev
                    else:
                        step = end - u
                        s_done += step / du
                        kk = k + 1 if k < 23 else 0
                        val = (1.0 - s_done) * v0[b, kk] + s_done * v1[kk]
                        t_now = s_done * dt
                        h = t_now - t_prev
                        t_prev = t_now
                        remaining -= step
                        u = end if k < 23 else 0.0
                        k = kk
                    dbv = val - b_prev_t
                    if h > 0:
                        e_c += dbv * dbv / h
                        e_e += abs(dbv) * math.sqrt(abs(dbv) / h)
                    b_prev_t = val
                    # reversal bookkeeping (half-cycle counting)
                    d = val - b_last
                    if d != 0.0:
                        sd = 1.0 if d > 0 else -1.0
                        if sdir != 0.0 and sd != sdir:
                            x = 0.5 * abs(b_last - b_ext)
                            e_h += kh_half * (x * x if alpha == 2.0 else x ** alpha)
                            b_ext = b_last
                        sdir = sd
                        b_last = val
                    if last:
                        break
                state[b, mp, 0] = u
                state[b, mp, 1] = k
                state[b, mp, 2] = b_last
                state[b, mp, 3] = b_ext
                state[b, mp, 4] = sdir
            for q in range(24):
                v0[b, q] = v1[q]
            energy = (e_h + coef[2] * e_c + coef[3] * e_e) / npt     # J/kg, this sample, mean over points
            out[t, b] = coef[4 + b] * energy / dt


@njit(cache=True, nogil=True)
def _windows(p, w, steps, win, acc, res):
    """Window means of held samples: ``p`` (n, 2) W and ``w`` (n,) rad/s, each held for ``steps`` ticks;
    ``acc`` (4,) the unfinished window (ticks, sums) carried over blocks; finished windows of ``win``
    ticks go to ``res`` (rows: mean P upper, lower, mean speed). Returns their number."""
    nw = 0
    for j in range(steps.shape[0]):
        left = steps[j]
        while left > 0:
            take = min(left, win - int(acc[0]))
            acc[0] += take
            acc[1] += p[j, 0] * take
            acc[2] += p[j, 1] * take
            acc[3] += w[j] * take
            left -= take
            if int(acc[0]) == win:
                res[nw, 0] = acc[1] / win
                res[nw, 1] = acc[2] / win
                res[nw, 2] = acc[3] / win
                nw += 1
                acc[:] = 0.0
    return nw


class RotorLossMeter:
    """Runs :func:`rotor_loss_samples` over the simulator's blocks and bins the losses over speed.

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
        self.wacc = np.zeros(4)        # the unfinished window: ticks, sums of P_u, P_l, omega
        self.decimation = DECIMATION   # the ticks per sample row (the kernel's twin.sim.state.METER_EVERY)

    @classmethod
    def for_rig(cls, rig, dt_s: float, *, window_ticks: int = 400):
        """A meter for a rig with ``[losses]``, or ``None`` if it has none."""
        from twin.magnetics.spec import compile_amb
        from twin.thermal.losses import lamination_mass_kg
        from twin.thermal.params import load_losses
        lp = load_losses(rig.source)
        if lp is None or rig.amb is None:
            return None
        # the surface waveform over the whole stack, scaled to the flux-depth model of the steady path
        # (twin.thermal.losses.meter_factor: one scalar per rig, at 2.4 A and 30,000 rpm)
        from twin.thermal.losses import meter_factor
        lp = lp.with_value("amb_rotor_loss_factor", meter_factor(rig, lp))
        return cls(compile_amb(rig.amb), lp, lamination_mass_kg(rig, "amb_upper", lp.amb_stack_length_m),
                   lamination_mass_kg(rig, "amb_lower", lp.amb_stack_length_m), dt_s, window_ticks=window_ticks)

    def block(self, ic: np.ndarray, defl_amb: np.ndarray, omega: np.ndarray, i_b: np.ndarray, out: np.ndarray) -> None:
        """Losses (W) of a block's ticks into ``out`` (n, 2): computed every :data:`DECIMATION` th tick
        (the pole fluxes there, the path since the last one walked exactly), held in between. ``i_b`` (n,)
        one bias for both bearings, or (n, 2) upper and lower."""
        n = omega.shape[0]
        if n == 0:
            return
        idx = np.arange(0, n, DECIMATION)
        rows = np.empty((idx.size, NCOLS))
        rows[:, 0:4] = ic[idx]
        rows[:, 4:8] = defl_amb[idx]
        rows[:, 8] = omega[idx]
        ib = np.asarray(i_b)[idx]
        rows[:, 9:11] = ib[:, None] if ib.ndim == 1 else ib
        self.samples(rows, n, out)

    def samples(self, rows: np.ndarray, n: int, out: np.ndarray | None = None) -> np.ndarray:
        """Losses of a block of ``n`` ticks from its sample rows (``rows`` (ceil(n / DECIMATION), NCOLS),
        the state at block ticks 0, DECIMATION, 2 DECIMATION, ...: what the kernel writes). Each sample
        stands for the ticks up to the next one; with ``out`` (n, 2) the held per-tick losses (W) are
        written there too (the log's ``amb_rotor_loss``). Returns the per-sample losses (ns, 2)."""
        ns = (n + DECIMATION - 1) // DECIMATION
        steps = np.full(ns, DECIMATION, np.int64)
        if ns:
            steps[-1] = n - DECIMATION * (ns - 1)
        rows = np.ascontiguousarray(rows[:ns])
        res = np.empty((ns, 2))
        rotor_loss_samples(self.p, self.coef, self.corners, rows, steps * self.dt, self.state, self.v0, self.v1,
                           self.bp, res)
        if out is not None:
            out[:n] = np.repeat(res, steps, axis=0)
        self._bin(res, rows[:, 8], steps)
        return res

    def _bin(self, p: np.ndarray, omega: np.ndarray, steps: np.ndarray) -> None:
        """Energy and time per speed bin, and the window means, of held samples (each sample's
        speed stands for its ticks: a bin boundary is placed to within DECIMATION - 1 ticks)."""
        rpm = np.abs(omega) * 60.0 / (2 * math.pi)
        b = np.floor(rpm / self.bin_rpm + 0.5).astype(np.int64)     # bins centred on multiples of bin_rpm
        t = steps * self.dt
        lo = int(b.min())
        eu = np.bincount(b - lo, weights=p[:, 0] * t)
        el = np.bincount(b - lo, weights=p[:, 1] * t)
        et = np.bincount(b - lo, weights=t)
        for j in np.flatnonzero(et):
            e = self.energy.setdefault(lo + int(j), [0.0, 0.0, 0.0])
            e[0] += float(eu[j])
            e[1] += float(el[j])
            e[2] += float(et[j])
        res = np.empty((int(steps.sum()) // self.win + 1, 3))
        nw = _windows(p, omega, steps, self.win, self.wacc, res)
        if nw:
            wb = np.floor(np.abs(res[:nw, 2]) * 60.0 / (2 * math.pi) / self.bin_rpm + 0.5).astype(np.int64)
            for (pu, pl, _), k in zip(res[:nw], wb):
                pk = self.peak.setdefault(int(k), [0.0, 0.0])
                pk[0] = max(pk[0], pu)
                pk[1] = max(pk[1], pl)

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
