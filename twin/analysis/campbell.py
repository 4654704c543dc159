"""Campbell diagrams: damped natural frequencies over spin speed.

For each speed the quadratic eigenproblem of
``M q'' + (D + Omega G) q' + K q = 0`` is solved in first-order form
(Friswell et al. 2010, sec. 3.6). Each eigenvalue ``lambda = -zeta w_n +/- j w_d``
gives the damped natural frequency ``w_d / 2 pi`` (Hz) and the damping
ratio ``zeta = -Re(lambda)/|lambda|``. The whirl direction follows from the
eigenvector's translations ``X, Y`` (x and y at each rotor node): the orbit
``x + j y`` splits into a forward part of amplitude ``|X + jY|/2`` (turning
with the spin, x towards y) and a backward part ``|X - jY|/2``; the larger
one, summed over the nodes, names the whirl.

Branches are tracked from speed to speed by eigenvector correlation
(modal assurance criterion), and critical speeds are where a forward branch
crosses the synchronous ``1x`` line (docs/physics.md 2.3; paper Section 2.1).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from twin import units


@dataclass(frozen=True)
class Mode:
    """One damped mode at one speed."""
    frequency_hz: float
    whirl: str            # "forward" | "backward"
    damping_ratio: float


@dataclass
class CampbellResult:
    """Modes per speed, sorted by frequency, with tracked branches and critical speeds."""
    speeds_rpm: np.ndarray                      # (nspeed,)
    modes: list[list[Mode]]                     # per speed
    branches_hz: np.ndarray                     # (nbranch, nspeed) tracked frequencies
    branch_whirl: np.ndarray                    # (nbranch, nspeed) +1 forward, -1 backward
    critical_speeds_rpm: list[float] = field(default_factory=list)

    def to_json(self) -> dict:
        """The JSON form (``twin campbell --json``): speeds and, per speed, modes sorted by frequency."""
        return {
            "speeds_rpm": [float(s) for s in self.speeds_rpm],
            "modes": [[{"frequency_hz": m.frequency_hz, "whirl": m.whirl, "damping_ratio": m.damping_ratio}
                       for m in ms] for ms in self.modes],
            "critical_speeds_rpm": [float(c) for c in self.critical_speeds_rpm],
        }


def state_matrix(M, D, K, G, omega_rad_s):
    """First-order system matrix ``A`` for ``x = [q, q']`` at spin speed ``omega_rad_s``."""
    n = M.shape[0]
    minv = np.linalg.inv(M)
    return np.block([[np.zeros((n, n)), np.eye(n)],
                     [-minv @ K, -minv @ (D + omega_rad_s * G)]])


def damped_modes(A, Cx, Cy, fmax_hz, min_participation=0.0):
    """Eigen-analysis of ``A`` keeping oscillatory modes up to ``fmax_hz``.

    ``Cx``, ``Cy`` (each ``(k, nstate)``) give the rotor's x and y
    translations from a state vector. Returns frequencies (Hz), damping
    ratios, whirl (+1/-1) and the translational eigenvector parts used for
    tracking, all sorted by frequency. With ``min_participation > 0``, modes
    whose rotor translations are below that share of the largest such share
    are left out (controller and filter modes of a closed loop).
    """
    lam, vec = sla.eig(A)
    keep = (lam.imag > 1e-6) & (lam.imag / (2 * np.pi) <= fmax_hz)
    if min_participation > 0.0:
        part = np.sqrt(np.sum(np.abs(Cx @ vec) ** 2 + np.abs(Cy @ vec) ** 2, axis=0)) / np.linalg.norm(vec, axis=0)
        keep &= part >= min_participation * part[keep].max()
    lam, vec = lam[keep], vec[:, keep]
    order = np.argsort(lam.imag)
    lam, vec = lam[order], vec[:, order]
    X = Cx @ vec
    Y = Cy @ vec
    fwd = np.sum(np.abs(X + 1j * Y) ** 2, axis=0)
    bwd = np.sum(np.abs(X - 1j * Y) ** 2, axis=0)
    whirl = np.where(fwd >= bwd, 1, -1)
    freq = lam.imag / (2 * np.pi)
    zeta = -lam.real / np.abs(lam)
    shapes = np.vstack([X, Y])
    shapes = shapes / np.linalg.norm(shapes, axis=0, keepdims=True)
    return freq, zeta, whirl, shapes


def campbell(system_at, speeds_rad_s, Cx, Cy, *, fmax_hz=2000.0, min_participation=0.0):
    """Campbell analysis of a linear rotor system.

    Parameters
    ----------
    system_at : callable
        ``system_at(omega_rad_s) -> A`` first-order state matrix at a speed.
    speeds_rad_s : array (nspeed,)
    Cx, Cy : ndarray (k, nstate)
        Rotor x and y translations at the nodes from the state (for whirl and tracking).
    fmax_hz : float
        Highest damped frequency reported (Hz).
    """
    speeds = np.asarray(speeds_rad_s, dtype=float)
    per_speed = [damped_modes(system_at(w), Cx, Cy, fmax_hz, min_participation) for w in speeds]
    modes = [[Mode(float(f), "forward" if wh > 0 else "backward", float(z))
              for f, z, wh in zip(fr, ze, whs)] for fr, ze, whs, _ in per_speed]
    branches, whirls = _track(per_speed)
    if speeds[0] == 0.0 and len(speeds) > 1:
        # at standstill each pair is degenerate and its whirl undefined: name it after its branch
        whirls[:, 0] = whirls[:, 1]
        modes[0] = [Mode(m.frequency_hz, "forward" if w > 0 else "backward", m.damping_ratio)
                    for m, w in zip(modes[0], list(whirls[:, 0]) + [1] * (len(modes[0]) - len(whirls)))]
    crit = critical_speeds(speeds, branches, whirls)
    return CampbellResult(units.rad_s_to_rpm(speeds), modes, branches, whirls, crit)


def _track(per_speed):
    """Follow branches across speeds by the best eigenvector correlation (MAC)."""
    nb = min(len(p[0]) for p in per_speed)
    f0, _, w0, s0 = per_speed[0]
    branches = np.full((nb, len(per_speed)), np.nan)
    whirls = np.zeros((nb, len(per_speed)), dtype=int)
    branches[:, 0], whirls[:, 0] = f0[:nb], w0[:nb]
    prev = s0[:, :nb]
    prev_f = f0[:nb]
    for k in range(1, len(per_speed)):
        f, _, w, s = per_speed[k]
        mac = np.abs(prev.conj().T @ s) ** 2  # (nb, m), shapes are unit norm
        # penalise frequency jumps so near-identical shapes of distant modes do not swap
        rel = np.abs(f[None, :] - prev_f[:, None]) / np.maximum(prev_f[:, None], 1.0)
        score = mac - 0.5 * np.minimum(rel, 1.0)
        taken = set()
        for b in np.argsort(-score.max(axis=1)):
            for j in np.argsort(-score[b]):
                if j not in taken:
                    taken.add(j)
                    branches[b, k], whirls[b, k] = f[j], w[j]
                    prev[:, b] = s[:, j]
                    prev_f[b] = f[j]
                    break
    order = np.argsort(branches[:, 0], kind="stable")
    return branches[order], whirls[order]


def critical_speeds(speeds_rad_s, branches_hz, whirls):
    """Speeds (rpm) where a forward branch meets the 1x line, by linear interpolation."""
    sync_hz = np.asarray(speeds_rad_s) / (2 * np.pi)
    out = []
    for f, w in zip(branches_hz, whirls):
        g = f - sync_hz
        for k in range(len(g) - 1):
            if w[k + 1] > 0 and g[k] > 0 >= g[k + 1]:
                t = g[k] / (g[k] - g[k + 1])
                out.append(float(units.rad_s_to_rpm(speeds_rad_s[k] + t * (speeds_rad_s[k + 1] - speeds_rad_s[k]))))
    return sorted(out)


def run_campbell(rig, speeds_rpm, *, amb_spring_n_per_m=None, with_stator=False, include_pmsm=False,
                 reduced=True, fmax_hz=2000.0):
    """Campbell analysis of a rig with its AMBs as springs (or its linear supports).

    Returns
    -------
    twin.analysis.campbell.CampbellResult
    """
    from twin.analysis.linear import mechanics

    if rig.is_full and amb_spring_n_per_m is None:
        amb_spring_n_per_m = rig.reference_support_stiffness_n_per_m
    mech = mechanics(rig, with_stator=with_stator, amb_spring_n_per_m=amb_spring_n_per_m if rig.is_full else None,
                     include_pmsm=include_pmsm, reduced=reduced)
    cx, cy = mech.rotor_translations()
    cx = np.hstack([cx, np.zeros_like(cx)])
    cy = np.hstack([cy, np.zeros_like(cy)])
    return campbell(mech.state_matrix, units.rpm_to_rad_s(np.asarray(speeds_rpm, float)), cx, cy,
                    fmax_hz=fmax_hz)
