"""``Gamma(Omega)`` of Eq. 23 over the speed range, for any controller.

``Gamma(Omega) = max(||G_zw(s, Omega)||_inf, max_i ||W_S,ii S_ii(s, Omega)||_inf)`` at
300 equally spaced speeds in 0-500 Hz (0-30,000 rpm) as in the paper. Each norm is the
peak of ``sigma_max`` on the design grid (:func:`twin.design.objective.design_grid`),
refined around the largest grid point by a finer local grid (the grid underestimates a
peak by at most the refinement's spacing) and by points around every lightly damped
closed-loop pole (:func:`twin.design.objective.resonance_points`); a speed whose closed loop is not stable has
``Gamma = inf``. The exact norm (:func:`twin.design.lft.hinf_norm`) is used for the design
speeds, not here: 300 Hamiltonian evaluations would take minutes, the grid takes seconds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.design import structure as S
from twin.design import weights as W
from twin.design.objective import RPM, STABILITY_MARGIN, Batch, System, design_grid, resonance_points
from twin.design.lft import eigenvalues, loop_matrix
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


def _norms(pm, rpm, f, theta, st):
    """``sigma_max(G_zw)`` (nf,) and ``|W_S S_ii|`` (nf, 4) at the frequencies ``f`` (one plant evaluation)."""
    fb = pm.frequency_response(rpm * RPM, f)
    sig, (_, Q, _, _) = Batch([System("G", rpm, np.asarray(f, float), fb)]).values(theta, st)
    ws = np.abs(W.w_sensitivity(pm.spec).at(fb.s))
    return sig, np.abs(np.einsum("kii->ki", Q[:, :4, :4])) * ws[:, None]


def _peaks(pm, rpm, theta, st, extra):
    """Grid peaks of ``G_zw`` and of each ``W_S S_ii`` at one speed, refined around the largest points."""
    f = design_grid("G", rpm, extra)
    g, sii = _norms(pm, rpm, f, theta, st)
    cols = np.column_stack([g, sii])
    top = np.argmax(cols, axis=0)
    fine = np.concatenate([np.geomspace(f[max(j - 1, 0)], f[min(j + 1, len(f) - 1)], 17) for j in top])
    g2, s2 = _norms(pm, rpm, fine, theta, st)
    return max(g.max(), g2.max()), np.maximum(sii.max(axis=0), s2.max(axis=0))


def gamma_curve(pm: PlantModel, theta: np.ndarray, st: S.Structure, speeds_rpm=SPEEDS_RPM,
                *, progress=None) -> GammaCurve:
    """``Gamma(Omega)`` (Eq. 23) of one controller; ``progress(done, total)`` after each speed."""
    speeds = np.asarray(speeds_rpm, float)
    A0, A1, B, C = pm.loop_matrices()
    K = S.controller_ss(theta, st)
    g = np.full(len(speeds), np.inf)
    sw = np.full((len(speeds), 4), np.inf)
    for k, rpm in enumerate(speeds):
        lam = eigenvalues(loop_matrix(A0 + rpm * RPM * A1, B, C, *K))
        if lam.real.max() < STABILITY_MARGIN:
            g[k], sw[k] = _peaks(pm, rpm, theta, st, resonance_points(lam))
        if progress:
            progress(k + 1, len(speeds))
    return GammaCurve(speeds, g, sw.max(axis=1), sw)
