"""``Gamma(Omega)`` of Eq. 23 over the speed range, for any controller.

``Gamma(Omega) = max(||G_zw(s, Omega)||_inf, max_i ||W_S,ii S_ii(s, Omega)||_inf)`` at
300 equally spaced speeds in 0-500 Hz (0-30,000 rpm) as in the paper. Each norm is the
peak of ``sigma_max`` on the design grid (:func:`twin.design.objective.design_grid`),
refined around the largest grid point by a finer local grid (the grid underestimates a
peak by at most the refinement's spacing) and by points around every lightly damped
closed-loop pole (:func:`twin.design.objective.resonance_points`); a speed whose closed loop is not stable has
``Gamma = inf``. The exact norm (:func:`twin.design.lft.hinf_norm`) is used for the design
speeds, not here: 300 Hamiltonian evaluations would take minutes, the grid takes seconds.

Peaks narrower than the scan's spacing (about 100 rpm; the crossing near 21,970 rpm is a few rpm
wide) fall between the 300 speeds: every local maximum of the scan is refined in speed by a
golden-section search inside its bracket (:func:`refine_maxima`), and the refined speeds join the
curve, so ``Gamma_max`` is the maximum over the continuous range (0-30,000 rpm).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.design import structure as S
from twin.design import weights as W
from twin.design.objective import RPM, STABILITY_MARGIN, Batch, System, design_grid, resonance_points, sigma_max_pruned
from twin.design.lft import eigenvalues, loop_matrix
from twin.design.plant import PlantModel

SPEEDS_RPM = np.linspace(0.0, 30_000.0, 300)
#: the golden-section search in speed stops at an interval of this width (rpm)
SPEED_XTOL_RPM = 0.05


@dataclass
class GammaCurve:
    """Per speed: ``G_norm``, ``S_weighted`` (largest diagonal ``|W_S S_ii|``), ``Gamma``; ``inf`` where unstable."""
    speeds_rpm: np.ndarray
    G_norm: np.ndarray
    S_weighted: np.ndarray
    S_weighted_channels: np.ndarray     # (nspeed, 4)
    S_full: np.ndarray | None = None    # (nspeed,) ||W_S S||_inf of the full 4 x 4 matrix (not in Gamma)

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
    """``sigma_max(G_zw)`` (nf,), ``|W_S S_ii|`` (nf, 4) and ``sigma_max(W_S S)`` (nf,) at the frequencies ``f`` (one
    plant evaluation); the two ``sigma_max`` are computed only where they may reach their maximum, ``-inf`` elsewhere."""
    f = np.asarray(f, float)
    raw = pm.frequency_response(rpm * RPM, f)
    fb = pm.compensated(raw, rpm * RPM)
    sig, (_, Q, _, _) = Batch([System("G", rpm, f, fb)]).values(theta, st, within=0.0)
    if fb is not raw:       # with the notch, (I - F P K)^-1 is not the sensitivity at the sensor: close P_W,S
        sb = pm.compensated(pm.sensitivity_response(raw.P_yu, raw.s), rpm * RPM)
        sf, (_, _, _, H) = Batch([System("S", rpm, f, sb)]).values(theta, st)
        return sig, np.abs(np.einsum("kii->ki", H)), sf
    ws = np.abs(W.w_sensitivity(pm.spec).at(fb.s))
    return sig, np.abs(np.einsum("kii->ki", Q[:, :4, :4])) * ws[:, None], sigma_max_pruned(Q[:, :4, :4], scale=ws)


def _peaks(pm, rpm, theta, st, extra):
    """Grid peaks of ``G_zw`` and of each ``W_S S_ii`` at one speed, refined around the largest points."""
    f = design_grid("G", rpm, extra)
    g, sii, sf = _norms(pm, rpm, f, theta, st)
    cols = np.column_stack([g, sii, sf])
    top = np.argmax(cols, axis=0)
    fine = np.concatenate([np.geomspace(f[max(j - 1, 0)], f[min(j + 1, len(f) - 1)], 17) for j in top])
    g2, s2, sf2 = _norms(pm, rpm, fine, theta, st)
    return max(g.max(), g2.max()), np.maximum(sii.max(axis=0), s2.max(axis=0)), max(sf.max(), sf2.max())


def golden_max(fun, a: float, b: float, *, xtol: float, fa=None, fb=None, max_eval: int = 60):
    """Largest value of ``fun`` on ``[a, b]`` by golden-section search (Kiefer 1953; Press et al.,
    *Numerical Recipes*, 3rd ed., Section 10.2), to an interval of ``xtol``; the ends count too.

    Returns ``(x, f(x), evaluations)``. For a unimodal ``fun`` the interval shrinks by 0.618 per
    evaluation around the maximum; otherwise a local maximum inside the bracket is found.
    """
    r = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - r * (b - a), a + r * (b - a)
    fc, fd = fun(c), fun(d)
    n = 2
    best = max([(fc, c), (fd, d)] + [(v, x) for v, x in ((fa, a), (fb, b)) if v is not None])
    while b - a > xtol and n < max_eval:
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - r * (b - a)
            fc = fun(c)
            best = max(best, (fc, c))
        else:
            a, c, fc = c, d, fd
            d = a + r * (b - a)
            fd = fun(d)
            best = max(best, (fd, d))
        n += 1
    return best[1], best[0], n


def refine_maxima(fun, speeds: np.ndarray, values: np.ndarray, *, xtol_rpm: float = SPEED_XTOL_RPM):
    """Golden-section search (:func:`golden_max`) around every local maximum of a scan ``values(speeds)``.

    Each finite local maximum ``k`` is bracketed by its neighbours ``[speeds[k-1], speeds[k+1]]`` (at
    an end of the range, the end and its neighbour); a peak narrower than the scan's spacing shows as
    a local maximum of the scan next to it and is found inside that bracket. Returns ``[(speed, value)]``
    of the refined maxima (the ends of the range are not left).
    """
    v = np.where(np.isfinite(values), values, -np.inf)
    n = len(speeds)
    out = []
    for k in range(n):
        if not np.isfinite(values[k]):
            continue
        left = v[k - 1] if k > 0 else -np.inf
        right = v[k + 1] if k < n - 1 else -np.inf
        if v[k] < left or v[k] < right or n < 2:
            continue
        a, b = speeds[max(k - 1, 0)], speeds[min(k + 1, n - 1)]
        x, f, _ = golden_max(fun, a, b, xtol=xtol_rpm)
        out.append((x, f))
    return out


def gamma_at(pm: PlantModel, theta, st, rpm: float, loop=None):
    """``(||G_zw||, |W_S S_ii| (4,), ||W_S S||)`` at one speed, all ``inf`` where the closed loop is not stable."""
    A, B, C = pm.loop_at(rpm * RPM, loop)
    lam = eigenvalues(loop_matrix(A, B, C, *S.controller_ss(theta, st)))
    if lam.real.max() >= STABILITY_MARGIN:
        return np.inf, np.full(4, np.inf), np.inf
    return _peaks(pm, rpm, theta, st, resonance_points(lam))


def gamma_curve(pm: PlantModel, theta: np.ndarray, st: S.Structure, speeds_rpm=SPEEDS_RPM,
                *, progress=None, refine: bool = True) -> GammaCurve:
    """``Gamma(Omega)`` (Eq. 23) of one controller; ``progress(done, total)`` after each speed.

    ``refine``: every local maximum of the scan is refined in speed (:func:`refine_maxima`) and the
    refined speeds join the curve (sorted), so ``Gamma_max`` is the maximum over the continuous range
    (to the search's ``xtol``: the value to well below 0.1 % for a peak wider than a few rpm).
    """
    speeds = np.asarray(speeds_rpm, float)
    loop = pm.loop_matrices()
    g = np.full(len(speeds), np.inf)
    sw = np.full((len(speeds), 4), np.inf)
    sf = np.full(len(speeds), np.inf)
    for k, rpm in enumerate(speeds):
        g[k], sw[k], sf[k] = gamma_at(pm, theta, st, rpm, loop)
        if progress:
            progress(k + 1, len(speeds))
    if refine and len(speeds) > 1:
        memo = {}

        def fun(rpm):
            memo[rpm] = gamma_at(pm, theta, st, rpm, loop)
            return max(memo[rpm][0], memo[rpm][1].max())
        found = refine_maxima(fun, speeds, np.maximum(g, sw.max(axis=1)))
        new = sorted({x for x, _ in found} - set(speeds.tolist()))
        if new:
            speeds = np.r_[speeds, new]
            g = np.r_[g, [memo[x][0] for x in new]]
            sw = np.vstack([sw, [memo[x][1] for x in new]])
            sf = np.r_[sf, [memo[x][2] for x in new]]
            order = np.argsort(speeds, kind="stable")
            speeds, g, sw, sf = speeds[order], g[order], sw[order], sf[order]
    return GammaCurve(speeds, g, sw.max(axis=1), sw, sf)
