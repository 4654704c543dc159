"""Temperatures over fatigue cycles: cycle-averaged losses, integration over cycles, periodic steady state.

A cycle (paper Section 4): ramp ``Omega_lo -> Omega_hi`` in ``t_up`` (10 s), hold ``t_30k``,
ramp back in ``t_down`` (10 s), hold ``t_15k``. The losses change within a cycle
(speed, and the PMSM drive torque ``J_p dOmega/dt`` on the ramps), the rotor's thermal
time constants are hours: so the cycles are integrated with the losses averaged
over one cycle (Gauss-Legendre on the ramps, exact on the holds), a few
trapezoidal steps per cycle; the periodic steady state is found directly by Newton
on the one-cycle map ``T_{k+1} = Phi(T_k)`` (finite-difference Jacobian). Both are
checked against brute force (integrating cycles until they repeat, and the
time-resolved losses within the cycle) in ``tests/thermal``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.thermal.losses import COMPONENTS
from twin.thermal.network import KELVIN, net_args, run_cycles, steady_state

_GAUSS = np.polynomial.legendre.leggauss(24)


@dataclass(frozen=True)
class CycleTimes:
    """One fatigue cycle (SI: rad/s, s)."""
    low_rad_s: float
    high_rad_s: float
    ramp_up_s: float
    hold_high_s: float
    ramp_down_s: float
    hold_low_s: float

    @property
    def cycle_s(self) -> float:
        return self.ramp_up_s + self.hold_high_s + self.ramp_down_s + self.hold_low_s

    def segments(self) -> list[tuple[float, float, float]]:
        """``(duration s, Omega at start, Omega at end)`` of its four parts (zero-length holds dropped)."""
        parts = ((self.ramp_up_s, self.low_rad_s, self.high_rad_s), (self.hold_high_s, self.high_rad_s, self.high_rad_s),
                 (self.ramp_down_s, self.high_rad_s, self.low_rad_s), (self.hold_low_s, self.low_rad_s, self.low_rad_s))
        return [p for p in parts if p[0] > 0]

    @classmethod
    def paper(cls, t30k_s: float = 2.0, t15k_s: float = 2.0) -> "CycleTimes":
        """The paper's cycle: 15,000 <-> 30,000 rpm in 10 s ramps, holds ``t30k_s`` and ``t15k_s``."""
        return cls(15000 * math.pi / 30, 30000 * math.pi / 30, 10.0, t30k_s, 10.0, t15k_s)


def segment_mean_components(model, dur_s: float, w0: float, w1: float) -> np.ndarray:
    """Mean loss of every component (W) over a linear speed segment (Gauss-Legendre, 24 points)."""
    x, wts = _GAUSS
    w = 0.5 * (w0 + w1) + 0.5 * (w1 - w0) * x
    c = model.components_w(w, (w1 - w0) / dur_s)
    return c @ wts / 2.0


def cycle_mean_components(model, cyc: CycleTimes) -> np.ndarray:
    """Cycle-mean loss of every component (W), shape ``(len(model.names),)``: Gauss-Legendre (24 points) on
    the ramps, the hold speed on the holds, all in one call of the loss model."""
    x, wts = _GAUSS
    ws, dws, weights = [], [], []
    for dur, a, b in cyc.segments():
        if a == b:
            ws.append(np.array([a]))
            dws.append(np.array([0.0]))
            weights.append(np.array([dur]))
        else:
            ws.append(0.5 * (a + b) + 0.5 * (b - a) * x)
            dws.append(np.full(x.size, (b - a) / dur))
            weights.append(dur * wts / 2.0)
    c = model.components_w(np.concatenate(ws), np.concatenate(dws))
    return c @ np.concatenate(weights) / cyc.cycle_s


def averaged_steps(net, comp_mean_w: np.ndarray, cyc: CycleTimes, steps: int = 4):
    """Step arrays ``(pa, pb, dt)`` of one cycle with the cycle-mean losses, ``steps`` equal steps."""
    p = net.node_losses(comp_mean_w)
    pa = np.tile(p, (steps, 1))
    return pa, pa.copy(), np.full(steps, cyc.cycle_s / steps)


def resolved_steps(net, model, segments, dt_max_s: float):
    """Step arrays with the time-resolved losses: each step ``<= dt_max_s`` within one linear speed
    segment, its losses those at its midpoint (the midpoint rule for the loss integral)."""
    pa, dts = [], []
    for dur, a, b in segments:
        k = max(1, int(math.ceil(dur / dt_max_s - 1e-9)))
        h = dur / k
        mid = a + (b - a) * (np.arange(k) + 0.5) / k
        comp = model.components_w(mid, (b - a) / dur)
        pa.append(net.node_losses(comp))
        dts.append(np.full(k, h))
    pa = np.concatenate(pa)
    return pa, pa.copy(), np.concatenate(dts)


#: cycles between two updates of the temperature-dependent losses in :func:`simulate` (~8 min of 24 s cycles,
#: against rotor time constants of hours)
FEEDBACK_CYCLES = 20


def component_temps_c(net, t_k: np.ndarray) -> np.ndarray:
    """Temperature (deg C) of the node each loss component heats, :data:`COMPONENTS` order."""
    return np.asarray(t_k)[net.component_node[:len(COMPONENTS)]] - KELVIN


def steady_with_feedback(net, model, cyc: CycleTimes, t_guess_k=None, iters: int = 12, tol_w: float = 1e-5):
    """Steady state (K) of the cycle-mean losses with the losses at its own temperatures (fixed point:
    the temperature coefficients are small, it contracts by ~0.1 per pass). Returns ``(T, model at T)``."""
    t = np.full(net.n, net.ambient_k + 50.0) if t_guess_k is None else np.asarray(t_guess_k, dtype=float)
    m = model
    p_old = None
    for _ in range(iters):
        p = net.node_losses(cycle_mean_components(m, cyc))
        t = steady_state(p, t, *net_args(net)[1:])
        m = model.at_temperatures(component_temps_c(net, t))
        if p_old is not None and np.max(np.abs(p - p_old)) < tol_w:
            break
        p_old = p
    return t, m


def integrate(net, t_start_k: np.ndarray, steps, ncycles: int):
    """Temperatures (K) at the end of each of ``ncycles`` cycles and the energy in/out per cycle (J)."""
    pa, pb, dt = steps
    return run_cycles(np.asarray(t_start_k, dtype=float), pa, pb, dt, int(ncycles), *net_args(net))


def one_cycle_map(net, steps, t_k: np.ndarray) -> np.ndarray:
    """``Phi(T)``: the temperatures (K) one cycle after ``T``."""
    return integrate(net, t_k, steps, 1)[0][1]


def periodic_steady_state(net, steps, t_guess_k=None, tol_k: float = 1e-9, max_iter: int = 30):
    """The periodic steady state: ``T = Phi(T)`` by Newton with a finite-difference Jacobian of ``Phi``.

    Returns ``(T (K), Newton iterations)``. The first guess is the steady state of the
    cycle-mean losses (the same thing when the losses are averaged).
    """
    pa, pb, dt = steps
    n = net.n
    if t_guess_k is None:
        p_mean = (0.5 * (pa + pb) * dt[:, None]).sum(axis=0) / dt.sum()
        t_guess_k = steady_state(p_mean, np.full(n, net.ambient_k + 50.0), *net_args(net)[1:])
    t = np.asarray(t_guess_k, dtype=float).copy()
    h = 1e-3
    for it in range(1, max_iter + 1):
        r = one_cycle_map(net, steps, t) - t
        jac = np.empty((n, n))
        for j in range(n):
            tp = t.copy()
            tp[j] += h
            jac[:, j] = (one_cycle_map(net, steps, tp) - tp - r) / h
        d = np.linalg.solve(jac, -r)
        t += d
        if np.max(np.abs(d)) < tol_k:
            return t, it
    raise RuntimeError("periodic steady state: Newton on the one-cycle map did not converge")


def integrate_until_repeat(net, steps, t_start_k, tol_k: float = 1e-7, chunk: int = 2000,
                           max_cycles: int = 2_000_000):
    """Brute force: integrate cycles until one cycle changes no temperature by more than ``tol_k``.

    Returns ``(T (K), cycles integrated)``.
    """
    t = np.asarray(t_start_k, dtype=float)
    done = 0
    while done < max_cycles:
        hist = integrate(net, t, steps, chunk)[0]
        d = np.max(np.abs(np.diff(hist, axis=0)), axis=1)
        hit = np.nonzero(d < tol_k)[0]
        if hit.size:
            return hist[hit[0] + 1], done + hit[0] + 1
        t = hist[-1]
        done += chunk
    raise RuntimeError("cycles did not repeat")


def cycles_to_limit(upper_c: np.ndarray, limit_c: float) -> float | None:
    """Cycles until the upper rotor temperature first reaches ``limit_c``, linearly interpolated between
    cycle ends (fractional; ``None`` if never). ``upper_c[0]`` is the start of cycling."""
    above = np.nonzero(upper_c >= limit_c)[0]
    if above.size == 0:
        return None
    k = int(above[0])
    if k == 0:
        return 0.0
    a, b = upper_c[k - 1], upper_c[k]
    return k - 1 + (limit_c - a) / (b - a)


@dataclass
class CycleResult:
    """Temperatures (deg C) per cycle and the steady state of one bias and cycle."""
    names: tuple
    cycles: np.ndarray
    time_s: np.ndarray
    temps_c: np.ndarray            # (ncycles + 1, n), row 0 the start of cycling
    steady_c: np.ndarray           # (n,) periodic steady state
    comp_mean_w: np.ndarray
    upper: int
    lower: int
    prefix_s: float
    e_in_j: np.ndarray
    e_out_j: np.ndarray

    @property
    def upper_c(self) -> np.ndarray:
        return self.temps_c[:, self.upper]

    @property
    def lower_c(self) -> np.ndarray:
        return self.temps_c[:, self.lower]


def simulate(net, model_at, cyc: CycleTimes, ncycles: int, *, prefix=(), start_c: float | None = None,
             steps_per_cycle: int = 4) -> CycleResult:
    """Integrate a fatigue test: the ``prefix`` speed segments (``(dur, w0, w1, i_b)``, time-resolved,
    steps <= 1 s) then ``ncycles`` cycles with the cycle-mean losses, from ``start_c`` (default ambient).

    ``model_at(i_b)`` returns the :class:`twin.thermal.losses.LossModel` of a bias; the cycles run
    at ``model_at(None)``, the cycling bias.
    """
    t = np.full(net.n, net.ambient_k if start_c is None else start_c + KELVIN)
    prefix_s = 0.0
    for dur, a, b, i_b in prefix:
        st = resolved_steps(net, model_at(i_b), [(dur, a, b)], 1.0)
        t = integrate(net, t, st, 1)[0][1]
        prefix_s += dur
    model = model_at(None)
    # the cycles in chunks of FEEDBACK_CYCLES, the losses at the temperatures of each chunk's start
    hist_parts, e_in, e_out = [t[None, :]], [], []
    done = 0
    while done < ncycles:
        k = min(FEEDBACK_CYCLES, ncycles - done)
        m = model.at_temperatures(component_temps_c(net, t))
        steps = averaged_steps(net, cycle_mean_components(m, cyc), cyc, steps_per_cycle)
        h, a, b = integrate(net, t, steps, k)
        hist_parts.append(h[1:])
        e_in.append(a)
        e_out.append(b)
        t = h[-1]
        done += k
    hist = np.vstack(hist_parts)
    e_in = np.concatenate(e_in) if e_in else np.zeros(0)
    e_out = np.concatenate(e_out) if e_out else np.zeros(0)
    t_ss, m_ss = steady_with_feedback(net, model, cyc)
    comp = cycle_mean_components(m_ss, cyc)
    steady, _ = periodic_steady_state(net, averaged_steps(net, comp, cyc, steps_per_cycle), t_ss)
    cycles = np.arange(ncycles + 1)
    return CycleResult(names=net.names, cycles=cycles, time_s=prefix_s + cycles * cyc.cycle_s,
                       temps_c=hist - KELVIN, steady_c=steady - KELVIN, comp_mean_w=comp, upper=net.upper,
                       lower=net.lower, prefix_s=prefix_s, e_in_j=e_in, e_out_j=e_out)


def steady_upper_c(net, model, cyc: CycleTimes) -> float:
    """Periodic steady state of the upper rotor position (deg C) with the cycle-mean losses at their own
    temperatures (:func:`steady_with_feedback`)."""
    t, _ = steady_with_feedback(net, model, cyc)
    return float(t[net.upper] - KELVIN)
