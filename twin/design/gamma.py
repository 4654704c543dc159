"""``Gamma(Omega)`` of Eq. 23 over the speed range, for any controller.

``Gamma(Omega) = max(||G_zw(s, Omega)||_inf, max_i ||W_S,ii S_ii(s, Omega)||_inf)`` at
300 equally spaced speeds in 0-500 Hz (0-30,000 rpm) as in the paper. Each norm is the
peak of ``sigma_max`` on the design grid (:func:`twin.design.objective.design_grid`),
refined around the largest grid point by a finer local grid (the grid underestimates a
peak by at most the refinement's spacing) and by points around every lightly damped
open- and closed-loop pole (:func:`twin.design.objective.resonance_points`); a speed whose closed loop is not stable has
``Gamma = inf``. The exact norm (:func:`twin.design.lft.hinf_norm`) is used for the design
speeds, not here: 300 Hamiltonian evaluations would take minutes, the grid takes seconds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.design import structure as S
from twin.design.objective import (RPM, STABILITY_MARGIN, System, _Batch, design_grid, resonance_points,
                                   system_blocks)
from twin.design.lft import loop_matrix, spectral_abscissa
from twin.design.plant import PlantModel

SPEEDS_RPM = np.linspace(0.0, 30_000.0, 300)


@dataclass
class GammaCurve:
    """Per speed: ``G_norm``, ``S_weighted`` (largest diagonal ``|W_S S_ii|``), ``Gamma``; ``inf`` where unstable."""
    speeds_rpm: np.ndarray
    G_norm: np.ndarray
    S_weighted: np.ndarray
    S_weighted_channels: np.ndarray     # (nspeed, 4)

    @property
    def Gamma(self) -> np.ndarray:
        return np.maximum(self.G_norm, self.S_weighted)

    @property
    def Gamma_max(self) -> float:
        return float(self.Gamma.max())

    @property
    def Gamma_min(self) -> float:
        return float(self.Gamma.min())


def _peak(pm, kind, rpm, theta, st, extra, diag=False):
    """Grid peak of one system at one speed, refined locally; ``diag``: per-channel ``|H_ii|`` peaks."""
    f = design_grid(kind, rpm, extra)

    def sig(freqs):
        b = _Batch([System(kind, rpm, freqs, system_blocks(pm, kind, rpm, freqs))])
        if not diag:
            return b.values(theta, st)[0][:, None]
        K = S.controller_response(theta, st, b.s)
        Q = np.linalg.inv(np.eye(8)[None] - b.P_yu @ K)
        H = b.P_zw + b.P_zu @ (K @ Q @ b.P_yw)
        return np.abs(np.einsum("kii->ki", H))

    v = sig(f)
    out = np.empty(v.shape[1])
    for c in range(v.shape[1]):
        j = int(np.argmax(v[:, c]))
        lo, hi = f[max(j - 1, 0)], f[min(j + 1, len(f) - 1)]
        fine = np.geomspace(lo, hi, 17) if lo > 0 else np.linspace(lo, hi, 17)
        out[c] = max(v[j, c], sig(fine)[:, c].max())
    return out


def gamma_curve(pm: PlantModel, theta: np.ndarray, st: S.Structure, speeds_rpm=SPEEDS_RPM,
                *, progress=None) -> GammaCurve:
    """``Gamma(Omega)`` (Eq. 23) of one controller; ``progress(done, total)`` after each speed."""
    speeds = np.asarray(speeds_rpm, float)
    A0, A1, B, C = pm.loop_matrices()
    K = S.controller_ss(theta, st)
    g = np.full(len(speeds), np.inf)
    sw = np.full((len(speeds), 4), np.inf)
    for k, rpm in enumerate(speeds):
        A = A0 + rpm * RPM * A1
        Acl = loop_matrix(A, B, C, *K)
        if spectral_abscissa(Acl) < STABILITY_MARGIN:
            extra = np.concatenate([resonance_points(A), resonance_points(Acl)])
            g[k] = _peak(pm, "G", rpm, theta, st, extra)[0]
            sw[k] = _peak(pm, "S", rpm, theta, st, extra, diag=True)
        if progress:
            progress(k + 1, len(speeds))
    return GammaCurve(speeds, g, sw.max(axis=1), sw)
