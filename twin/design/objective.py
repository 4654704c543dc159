"""The design objective of Eq. 22 on frequency grids, with its gradient.

``f(theta) = max_j || H_j(theta) ||_inf`` over the included systems ``H_j = G_zw(s, Omega_j)``
(set G) and ``W_S S(s, Omega_j)`` (set S), every one the lower LFT of its plant's frequency
response with the controller ``K(j w, theta)`` (:mod:`twin.design.structure`)::

    H = P_zw + P_zu K Q P_yw,     Q = (I - P_yu K)^-1

``P_W(j w)`` does not depend on the controller, so it is computed once per system and
frequency (:class:`twin.design.plant.PlantModel`) and an evaluation costs one 8 x 8 inverse
and one Hermitian eigenvalue problem per frequency point (:func:`sigma_max`), the gradient
two shifted solves at the points that carry weight (:func:`top_singular_vectors`). The derivative of the largest
singular value at a point with singular vectors ``u, v`` is ``Re(u^H dH v)`` with
``dH = L dK R``, ``L = P_zu (I - K P_yu)^-1``, ``R = Q P_yw`` (valid where the largest
singular value is simple; Boyd & Barratt, *Linear Controller Design*, 1991, Ch. 14).

The grids are logarithmic from 0.1 Hz to 30 kHz (30 points per decade), plus 1e-5, 1e-3
and 0.01 Hz for the low-frequency end (``s = 0`` is a controller pole) plus, for
``G_zw`` at a speed, a dense band of +-3 % around the unbalance frequency; frequencies
where the exact norm (:func:`twin.design.lft.hinf_norm`) found a peak the grid missed
are added by :meth:`Problem.add_frequencies`; on request (the trust method) one point at every
refined local maximum (:meth:`Problem.refine_peaks`). The frequency-domain values are only
meaningful for a stabilising controller: :meth:`Problem.abscissa` gives the closed-loop
spectral abscissa at every design speed from ``A(Omega) = A0 + Omega A1``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.design import structure as S
from twin.design import switches
from twin.design.lft import eigenvalues, loop_matrix
from twin.design.plant import FrequencyBlocks, PlantModel

RPM = np.pi / 30.0
BASE_GRID_HZ = np.concatenate([[1e-5, 1e-3, 1e-2],
                               np.geomspace(0.1, 30.0e3, int(round(30 * np.log10(30.0e3 / 0.1))) + 1)])
#: the lowest grid frequency (Hz): ``s = 0`` itself is a pole of the controller (integrators)
F_MIN_HZ = 1e-5
#: controllers whose closed-loop poles :meth:`Problem.poles` keeps (the trust method's iterate and its trial)
POLES_KEPT = 2
#: a closed loop counts as stable when every pole has real part below this (1/s)
STABILITY_MARGIN = -1.0e-3
#: in the smoothed maximum, a point with less than ``exp(-NEGLIGIBLE_LOG_WEIGHT)`` of the
#: largest point's weight is left out (value and gradient change by < 3e-4 relatively at 3,000 points)
NEGLIGIBLE_LOG_WEIGHT = 16.0
#: parabolas on fresh points per refined peak (:meth:`Problem.refine_peaks`)
PEAK_STAGES = switches.value("TWIN_PEAK_STAGES")


def resonance_points(lam: np.ndarray, *, zeta_max: float = 0.15, fmax_hz: float = 20.0e3) -> np.ndarray:
    """Grid points (Hz) around every lightly damped pole ``lam``: ``f_d (1 + c k)``, ``c = min(zeta, 0.03)/2``, k = -3..3.

    A pole with damping ``zeta`` has a resonance peak of relative half-power width ``~2 zeta``;
    a grid of fixed density misses a peak narrower than its spacing (the stator's housing
    tilt at 283 Hz has ``zeta ~ 1e-3``) and underestimates a broader one by a few per cent
    (measured: 5 % at a 58 Hz rotor mode); these points put every such peak on the grid.
    """
    lam = lam[lam.imag > 0]
    wn = np.abs(lam)
    zeta = -lam.real / np.maximum(wn, 1e-30)
    keep = (zeta < zeta_max) & (lam.imag < 2 * np.pi * fmax_hz) & (lam.imag > 2 * np.pi * 0.05)
    fd, c = lam.imag[keep] / (2 * np.pi), 0.5 * np.clip(zeta[keep], 1e-6, 0.03)
    return (fd[:, None] * (1.0 + c[:, None] * np.arange(-3, 4)[None, :])).ravel()


def design_grid(kind: str, speed_rpm: float, extra_hz=()) -> np.ndarray:
    """Frequency grid (Hz) of one system: the base grid, the unbalance band, extra points."""
    parts = [BASE_GRID_HZ, np.asarray(extra_hz, float)]
    if kind == "G" and speed_rpm > 0:
        parts.append(speed_rpm / 60.0 * (1.0 + np.linspace(-0.03, 0.03, 21)))
    return np.unique(np.concatenate(parts))


#: how the ``W_S S`` systems enter Eq. 22 (``--s-objective``): the paper's full matrix, or its diagonal
S_OBJECTIVES = ("full", "diagonal")
#: the default bound on the full ``||W_S S||`` with the diagonal objective: the largest value the
#: paper's designs showed (Section 3.2: "never exceeded 1.6")
S_FULL_BOUND = 1.6


@dataclass
class System:
    """One included system: ``kind`` "G" (``G_zw``) or "S" (``W_S S``) at ``speed_rpm``.

    ``dt_s``: closed with the firmware's Tustin controller at that tick (grid below the
    Nyquist frequency) instead of the continuous one. ``mode`` (S only): "full" (``sigma_max``
    of ``W_S S``, Eq. 22), "diagonal" (``max_i |W_S S_ii|``, the Eq. 23 criterion) or "bound"
    (``sigma_max(W_S S) / bound``: the full matrix within ``bound`` whenever gamma <= 1).
    """
    kind: str
    speed_rpm: float
    freqs_hz: np.ndarray
    blocks: FrequencyBlocks
    dt_s: float | None = None
    mode: str = "full"
    bound: float = 1.0


def system_blocks(pm: PlantModel, kind: str, speed_rpm: float, freqs_hz: np.ndarray) -> FrequencyBlocks:
    """Frequency response of the plant a system is closed on (``P_W`` or ``P_W,S``), with the notch where it is on."""
    fb = pm.frequency_response(speed_rpm * RPM, freqs_hz)
    return pm.compensated(fb if kind == "G" else pm.sensitivity_response(fb.P_yu, fb.s), speed_rpm * RPM)


class Batch:
    """All systems of one kind and controller realisation stacked along the frequency axis."""

    def __init__(self, systems: list[System]):
        self.systems = systems
        self.dt_s = systems[0].dt_s if systems else None
        self.diagonal = bool(systems) and systems[0].mode == "diagonal"
        self.owner = np.concatenate([np.full(len(s.freqs_hz), k) for k, s in enumerate(systems)]) \
            if systems else np.zeros(0, int)
        cat = (lambda name: np.concatenate([getattr(s.blocks, name) for s in systems])) if systems else None
        self.empty = not systems
        if systems:
            self.s, self.P_zw, self.P_zu = cat("s"), cat("P_zw"), cat("P_zu")
            self.P_yw, self.P_yu = cat("P_yw"), cat("P_yu")

    def values(self, theta, st, *, below: float | None = None, within: float | None = None,
               per_system: bool = False):
        """``sigma_max`` per point and the intermediate products :meth:`gradient` needs.

        ``below``: points certain to lie more than ``below`` under the largest ``sigma_max`` get ``-inf``
        instead of an eigenvalue problem, by the bounds ``max(|h_ij|, ||H||_F / sqrt(min(rows, cols))) <=
        sigma_max <= ||H||_F`` (Golub & Van Loan, *Matrix Computations*, 2013, Section 2.3.2). The
        smoothed objective (:meth:`Problem.smooth`) and the epigraph methods' values use it.
        ``within``: points certain to lie under ``(1 - within)`` times the largest ``sigma_max`` of the
        batch (``per_system``: of each system) get ``-inf``, by the tighter bounds of
        :func:`sigma_max_pruned`; a maximum, its location and every value above that fraction are those
        of the unpruned evaluation (the speed scan's maxima and the refined peaks' search use it).
        The smoothed objective keeps the looser bounds on purpose: its log-sum-exp includes every point
        computed, so a tighter bound drops terms below ``exp(-NEGLIGIBLE_LOG_WEIGHT)`` and changes the
        designs in their last digits (measured: the dense 4.3 A design 1.07719 against 1.07721, another
        path of the optimiser), which would leave the shipped Fig. 12 no longer the output of its command.
        """
        K = S.controller_response(theta, st, self.s, dt_s=self.dt_s)
        Q = np.linalg.inv(np.eye(8)[None] - self.P_yu @ K)
        R = Q @ self.P_yw
        H = self.P_zw + self.P_zu @ (K @ R)
        if self.diagonal:
            return np.abs(np.einsum("kii->ki", H)).max(axis=1), (K, Q, R, H)
        if within is not None:
            return sigma_max_pruned(H, within=within, owner=self.owner if per_system else None), (K, Q, R, H)
        if below is None:
            return sigma_max(H), (K, Q, R, H)
        a2 = H.real ** 2 + H.imag ** 2
        fro = np.sqrt(a2.sum(axis=(1, 2)))
        lower = max(np.sqrt(a2.max()), fro.max() / np.sqrt(min(H.shape[1:])))
        sig = np.full(len(H), -np.inf)
        idx = np.nonzero(fro >= lower - below)[0]
        sig[idx] = sigma_max(H[idx])
        return sig, (K, Q, R, H)

    def take(self, idx: np.ndarray) -> "Batch":
        """The same batch restricted to the points ``idx`` (for the active points of the epigraph method)."""
        sub = Batch.__new__(Batch)
        sub.systems, sub.dt_s, sub.owner, sub.empty = self.systems, self.dt_s, self.owner[idx], len(idx) == 0
        sub.diagonal = self.diagonal
        for name in ("s", "P_zw", "P_zu", "P_yw", "P_yu"):
            setattr(sub, name, getattr(self, name)[idx])
        return sub

    def gradient(self, theta, st, c, sig, cache) -> np.ndarray:
        """``sum_k c_k d sigma_k / d x`` (22,) for point weights ``c``."""
        idx = np.nonzero(c > np.exp(-NEGLIGIBLE_LOG_WEIGHT) * c.max())[0]
        return self.point_gradients(theta, st, sig, cache, idx) @ c[idx]

    def point_gradients(self, theta, st, sig, cache, idx) -> np.ndarray:
        """``d sigma_k / d x`` (22, len(idx)) at the points ``idx`` (where ``sigma_k`` is simple, see the module)."""
        K, Q, R, H = cache
        if self.diagonal:                   # d|h_ii| = Re(conj(h_ii)/|h_ii| dh_ii): u = e_i h_ii/|h_ii|, v = e_i
            d = np.einsum("kii->ki", H[idx])
            i = np.argmax(np.abs(d), axis=1)
            u1 = np.zeros(H[idx].shape[:2], complex)
            v1 = np.zeros((len(idx), H.shape[2]), complex)
            r_ = np.arange(len(idx))
            u1[r_, i] = d[r_, i] / np.maximum(np.abs(d[r_, i]), 1e-300)
            v1[r_, i] = 1.0
        else:
            u1, v1 = top_singular_vectors(H[idx], sig[idx])
        P_zu = self.P_zu[idx]
        L = P_zu + P_zu @ K[idx] @ Q[idx] @ self.P_yu[idx]
        ell = np.einsum("kza,kz->ka", L.conj(), u1)          # L^H u
        r = np.einsum("kbw,kw->kb", R[idx], v1)               # R v
        M = ell.conj()[:, :, None] * r[:, None, :]
        return S.controller_gradient(theta, st, self.s[idx], M, dt_s=self.dt_s)


def gram(H: np.ndarray) -> np.ndarray:
    """``H H^H`` or ``H^H H`` of each ``H[k]``, whichever is smaller: its largest eigenvalue is ``sigma_max^2``."""
    Hh = H if H.shape[1] <= H.shape[2] else H.conj().transpose(0, 2, 1)
    return Hh @ Hh.conj().transpose(0, 2, 1)


def sigma_from_gram(M: np.ndarray) -> np.ndarray:
    """``sqrt(lambda_max(M[k]))`` of Gram matrices (:func:`gram`)."""
    return np.sqrt(np.maximum(np.linalg.eigvalsh(M)[:, -1], 0.0))


def sigma_max(H: np.ndarray) -> np.ndarray:
    """Largest singular value of each ``H[k]``: ``sqrt(lambda_max(H H^H))`` (1.5x faster than an SVD here)."""
    return sigma_from_gram(gram(H))


def sigma_max_pruned(H: np.ndarray, *, within: float = 0.0, owner=None, scale=None) -> np.ndarray:
    """``sigma_max(H[k]) * scale[k]`` where it may reach ``(1 - within) L``, ``-inf`` elsewhere.

    ``L`` is a lower bound on the largest value (of each group of ``owner``, or of all points): ``sigma_max`` at
    the point of the largest upper bound ``sigma_max <= (sum_i sigma_i^4)^(1/4) = ||H H^H||_F^(1/2)`` (the
    Schatten-4 norm, tighter than the Frobenius norm; Golub & Van Loan, *Matrix Computations*, 2013, Section
    2.3.2). A point computed gets exactly the value :func:`sigma_max` gives it (the same Gram matrix and
    eigenvalue problem), so a maximum, its location and every value above the threshold are those of the unpruned
    evaluation. On a designed controller (flat ``sigma_max``) this leaves 15-25 % of the points for a maximum
    (``within = 0``) and about 75 % within half of it.
    """
    M = gram(H)
    sc = np.ones(len(H)) if scale is None else np.asarray(scale, float)
    flat = M.view(float).reshape(len(M), -1)
    upper = np.sqrt(np.sqrt(np.einsum("ki,ki->k", flat, flat))) * sc
    sig = np.full(len(H), -np.inf)
    groups = [np.arange(len(H))] if owner is None else [np.nonzero(owner == g)[0] for g in np.unique(owner)]
    keep = []
    for idx in groups:
        if not len(idx):
            continue
        top = idx[int(np.argmax(upper[idx]))]
        sig[top] = sigma_from_gram(M[top:top + 1])[0] * sc[top]
        cand = idx[upper[idx] >= (1.0 - within) * sig[top]]
        keep.append(cand[cand != top])
    keep = np.concatenate(keep) if keep else np.zeros(0, int)
    if len(keep):
        sig[keep] = sigma_from_gram(M[keep]) * sc[keep]
    return sig


def top_singular_vectors(H: np.ndarray, sig: np.ndarray):
    """Unit ``u, v`` with ``H v = sigma u`` for the largest singular value ``sig`` of each ``H[k]``.

    Two steps of inverse iteration on ``H H^H`` shifted to just above ``sigma^2`` (Golub &
    Van Loan, *Matrix Computations*, Section 7.6.1): the shift makes the step a contraction
    by ``~1e-10`` toward ``u``, about 7x cheaper than a full SVD. ``v = H^H u / sigma``.
    Where the shifted matrix is singular to working precision, the SVD is used instead.
    """
    G = H @ H.conj().transpose(0, 2, 1)
    shift = (sig * sig * (1.0 + 1e-10) + 1e-300)[:, None, None] * np.eye(H.shape[1])[None]
    try:
        x = G.sum(axis=2)[:, :, None]                        # one power step from the ones vector
        for _ in range(2):
            x = np.linalg.solve(G - shift, x / np.linalg.norm(x, axis=1, keepdims=True))
        u = x[:, :, 0] / np.linalg.norm(x[:, :, 0], axis=1, keepdims=True)
    except np.linalg.LinAlgError:
        U = np.linalg.svd(H)[0]
        u = U[:, :, 0]
    v = np.einsum("kzw,kz->kw", H.conj(), u) / np.maximum(sig, 1e-300)[:, None]
    return u, v


class Problem:
    """Eq. 22 for one bias current and the speed sets ``G`` and ``S`` (rpm)."""

    def __init__(self, pm: PlantModel, speeds_G_rpm, speeds_S_rpm, st: S.Structure,
                 extra_hz: dict | None = None, theta: np.ndarray | None = None,
                 firmware_dt_s: float | None = None, s_objective: str = "full", s_bound: float = S_FULL_BOUND):
        if s_objective not in S_OBJECTIVES:
            raise ValueError(f"s_objective {s_objective!r}: one of {S_OBJECTIVES}")
        self.pm, self.st = pm, st
        self.s_objective, self.s_bound = s_objective, float(s_bound)
        self.firmware_dt_s = firmware_dt_s
        self.extra = {} if extra_hz is None else {k: list(v) for k, v in extra_hz.items()}
        self.speeds = {"G": sorted(set(float(v) for v in speeds_G_rpm)),
                       "S": sorted(set(float(v) for v in speeds_S_rpm))}
        self.loop = pm.loop_matrices()
        self.resonances = {rpm: np.zeros(0) for rpm in self.stability_speeds_rpm}
        self.peak_hz = {}
        self._cache = {}
        self._poles_kept = {}
        self.systems = []
        self.refresh(theta)
        self.evaluations = 0

    def refresh(self, theta: np.ndarray | None, *, peaks: bool = False) -> None:
        """Put grid points at the lightly damped closed-loop poles of ``theta`` (open loop if None).

        ``peaks``: also at the local maxima of ``sigma_max`` found by :meth:`refine_peaks` (the
        epigraph method's points; replaced on every refresh).

        The optimiser moves the closed-loop resonances; a grid fixed at the start would let
        it hide a peak between grid points, so every optimisation stage refreshes the grid.
        The points of the previous refresh are dropped: kept, they made the grid of a
        design with five starts grow to 3x its size and the evaluations 3x slower.
        """
        for rpm, lam in zip(self.stability_speeds_rpm, self.poles(theta)):
            self.resonances[rpm] = np.unique(np.round(resonance_points(lam), 6))
        self.peak_hz = {}
        self._build()
        if peaks and theta is not None:     # located on the grid of theta alone: gamma a function of theta
            self.peak_hz = self.refine_peaks(theta)
            self._build()

    def grid_state(self):
        """The grid a :meth:`refresh` put (resonance and peak points, systems); :meth:`restore_grid` puts it back.

        The grid is a function of ``theta`` alone (see :meth:`refine_peaks`), so an optimiser that returns to
        an earlier iterate restores its grid instead of refreshing again (the trust method after a rejected
        trial, :func:`twin.design.optimize.trust_pass`).
        """
        return (dict(self.resonances), self.peak_hz, self._new_points, self.systems, self.batches,
                {k: len(v) for k, v in self.extra.items()}, self.firmware_dt_s)

    def restore_grid(self, state) -> None:
        res, self.peak_hz, self._new_points, self.systems, self.batches, extra, dt = state
        if extra != {k: len(v) for k, v in self.extra.items()} or dt != self.firmware_dt_s:
            raise ValueError("restore_grid: the problem's extra points or Tustin loops changed since the snapshot")
        self.resonances = dict(res)

    def refine_peaks(self, theta, *, width: float = 0.3, stages: int = PEAK_STAGES) -> dict:
        """One frequency (Hz) per local maximum of every system's ``sigma_max`` above ``(1 - width)`` gamma.

        The vertex of the parabola in ``ln f`` through the grid's local maximum and its two
        neighbours, kept within their bracket, then ``stages`` further parabolas, each through
        three new points around the last vertex (1/8, 1/64, .. of the bracket apart): successive
        parabolic interpolation (Brent, *Algorithms for Minimization without Derivatives*, 1973,
        Ch. 5). :meth:`refresh` locates the maxima on the grid of ``theta`` without earlier peak
        points, so the refined grid, and gamma on it, depend on ``theta`` alone. Measured on the
        shipped 4.3 A set at 0 and 31,000 rpm: grid gamma within 3e-8 of the exact norm (the plain
        grid 0.46 % below it). One point per peak, so the active points of the epigraph methods are
        not near-parallel constraints (three points per peak made SLSQP's QP ill-conditioned).
        """
        # points certain to lie under the floor are not computed: they cannot be maxima above it, and
        # the parabolas' neighbours among them are computed below
        sigs = [(b, *b.values(theta, self.st, within=width)) for b in self.batches if not b.empty]
        gamma = max(sig.max() for _, sig, _ in sigs)
        floor = gamma * (1 - width)
        out = {}
        for b, sig, cache in sigs:
            for k, sys in enumerate(b.systems):
                at = np.nonzero(b.owner == k)[0]
                v = sig[at]
                f = sys.freqs_hz
                if len(v) < 3 or v.max() < floor:
                    continue
                left, right = np.r_[-np.inf, v[:-1]], np.r_[v[1:], -np.inf]
                js = np.nonzero((v >= left) & (v >= right) & (v >= floor))[0]
                js = js[(js > 0) & (js < len(v) - 1)]
                if len(js) == 0:
                    continue
                nb = np.unique(np.r_[js - 1, js + 1])
                nb = nb[~np.isfinite(v[nb])]
                if len(nb):
                    H = cache[3]                    # (K, Q, R, H) of Batch.values
                    v[nb] = sigma_max(H[at[nb]])
                a, c = np.log(f[js - 1]), np.log(f[js + 1])
                m = np.log(f[js])
                ya, ym, yc = v[js - 1], v[js], v[js + 1]
                num = (m - a) ** 2 * (ym - yc) - (m - c) ** 2 * (ym - ya)
                den = (m - a) * (ym - yc) - (m - c) * (ym - ya)
                with np.errstate(all="ignore"):
                    u = np.where(np.abs(den) > 0, m - 0.5 * num / den, m)
                u = np.clip(np.nan_to_num(u, nan=m), a, c)
                # further parabolas on three fresh points around the last vertex, 1/8, 1/64 .. of the bracket apart
                h = np.maximum((c - a) / 8.0, 1e-9)
                for _ in range(stages):
                    trio = u[:, None] + h[:, None] * np.array([-1.0, 0.0, 1.0])[None]
                    ft = np.exp(trio).ravel()
                    fb = system_blocks(self.pm, sys.kind, sys.speed_rpm, ft)
                    if sys.mode == "bound":
                        fb = FrequencyBlocks(fb.s, fb.P_zw / sys.bound, fb.P_zu / sys.bound, fb.P_yw, fb.P_yu)
                    vt = Batch([System(sys.kind, sys.speed_rpm, ft, fb, sys.dt_s, sys.mode, sys.bound)]
                               ).values(theta, self.st)[0].reshape(trio.shape)
                    y0, y1, y2 = vt[:, 0], vt[:, 1], vt[:, 2]
                    den2 = y0 - 2 * y1 + y2
                    with np.errstate(all="ignore"):
                        w = np.where(den2 < 0, u + 0.5 * h * (y0 - y2) / den2,
                                     trio[np.arange(len(u)), np.argmax(vt, 1)])
                    u = np.clip(np.where(np.isfinite(w), w, u), u - h, u + h)
                    h = h / 8.0
                out.setdefault((sys.kind, sys.speed_rpm), []).extend(np.exp(u).tolist())
        return out

    def _blocks(self, kind: str, rpm: float):
        """One system's grid and plant response; the part that no refresh changes is computed once.

        The base grid, the unbalance band and the exact norm's points (:func:`design_grid`) are kept
        per system; only the resonance and peak points of the last refresh are new (measured at
        4.3 A: the plant responses were 15 % of a design's time before).
        """
        extra = self.extra.get((kind, rpm), [])
        key = (kind, rpm, len(extra))
        if key not in self._cache:
            f0 = design_grid(kind, rpm, extra)
            self._cache[key] = (f0, system_blocks(self.pm, kind, rpm, f0))
        f0, fb0 = self._cache[key]
        new = np.setdiff1d(np.concatenate([self.resonances[rpm], self.peak_hz.get((kind, rpm), [])]), f0)
        if len(new) == 0:
            return f0, fb0
        fu, pu = self._new_points[rpm]               # the plant at this speed's new points, G and S alike
        j = np.searchsorted(fu, new)
        fb1 = FrequencyBlocks(*(getattr(pu, n)[j] for n in ("s", "P_zw", "P_zu", "P_yw", "P_yu")))
        if kind == "S":
            fb1 = self.pm.sensitivity_response(fb1.P_yu, fb1.s)
        fb1 = self.pm.compensated(fb1, rpm * RPM)
        f = np.concatenate([f0, new])
        order = np.argsort(f, kind="stable")
        return f[order], FrequencyBlocks(*(np.concatenate([getattr(fb0, n), getattr(fb1, n)])[order]
                                           for n in ("s", "P_zw", "P_zu", "P_yw", "P_yu")))

    def _build(self):
        old = getattr(self, "_new_points", {})
        self._new_points = {}
        names = ("s", "P_zw", "P_zu", "P_yw", "P_yu")
        for rpm in self.stability_speeds_rpm:
            fu = np.unique(np.concatenate([self.resonances[rpm]] + [self.peak_hz.get((k, rpm), []) for k in "GS"]))
            if not len(fu):
                continue
            fp, pp = old.get(rpm, (np.zeros(0), None))     # the last build's points are not computed again
            miss = np.setdiff1d(fu, fp)
            if len(miss) == len(fu):
                self._new_points[rpm] = (fu, self.pm.frequency_response(rpm * RPM, fu))
                continue
            f_all = np.concatenate([fp, miss])
            parts = [pp] + ([self.pm.frequency_response(rpm * RPM, miss)] if len(miss) else [])
            blocks = [np.concatenate([getattr(q, n) for q in parts]) for n in names]
            order = np.argsort(f_all, kind="stable")
            j = order[np.searchsorted(f_all[order], fu)]
            self._new_points[rpm] = (fu, FrequencyBlocks(*(b[j] for b in blocks)))
        self.systems = []
        for kind in ("G", "S"):
            for rpm in self.speeds[kind]:
                f, fb = self._blocks(kind, rpm)
                if kind == "G" or self.s_objective == "full":
                    self.systems.append(System(kind, rpm, f, fb))
                else:
                    self.systems.append(System(kind, rpm, f, fb, mode="diagonal"))
                    scaled = FrequencyBlocks(fb.s, fb.P_zw / self.s_bound, fb.P_zu / self.s_bound, fb.P_yw, fb.P_yu)
                    self.systems.append(System(kind, rpm, f, scaled, mode="bound", bound=self.s_bound))
        if self.firmware_dt_s is not None:
            for sys in list(self.systems):
                keep = sys.freqs_hz < 0.5 / self.firmware_dt_s
                blocks = FrequencyBlocks(*(getattr(sys.blocks, n)[keep] for n in ("s", "P_zw", "P_zu", "P_yw", "P_yu")))
                self.systems.append(System(sys.kind, sys.speed_rpm, sys.freqs_hz[keep], blocks, self.firmware_dt_s,
                                           sys.mode, sys.bound))
        groups = {}
        for sys in self.systems:
            groups.setdefault((sys.kind, sys.mode, sys.dt_s), []).append(sys)
        self.batches = [Batch(g) for g in groups.values()]
        self.systems = [sys for g in groups.values() for sys in g]

    def include_firmware_controller(self, dt_s: float | None) -> None:
        """Also close every system with the firmware's Tustin controller at tick ``dt_s`` (None: no longer).

        Eq. 22 then takes the largest norm over both realisations, so gamma bounds the
        loop the firmware runs as well as the continuous one the exact norm confirms.
        """
        self.firmware_dt_s = dt_s
        self._build()
    def add_frequencies(self, kind: str, speed_rpm: float, freqs_hz) -> None:
        """Add grid points to one system (where the exact norm found a peak between points)."""
        self.extra.setdefault((kind, float(speed_rpm)), []).extend(max(float(f), F_MIN_HZ) for f in freqs_hz)
        self._build()

    @property
    def stability_speeds_rpm(self):
        return sorted(set(self.speeds["G"]) | set(self.speeds["S"]))

    def poles(self, theta, st: S.Structure | None = None) -> list:
        """Closed-loop poles at every design speed (open loop for ``theta`` None).

        The last :data:`POLES_KEPT` controllers' are kept: the stability check and the refresh at the same
        ``theta`` share one eigenvalue problem per speed (the largest cost of an evaluation at several
        speeds), and the trust method's return to its iterate after a rejected trial finds them again.
        """
        st = st or self.st
        key = (None if theta is None else np.asarray(theta, float).tobytes(), st, tuple(self.stability_speeds_rpm))
        kept = self._poles_kept
        if key in kept:
            kept[key] = kept.pop(key)                   # the most recently used last
            return kept[key]
        K = None if theta is None else S.controller_ss(theta, st)
        out = []
        for rpm in self.stability_speeds_rpm:
            A, B, C = self.pm.loop_at(rpm * RPM, self.loop)
            out.append(eigenvalues(A if K is None else loop_matrix(A, B, C, *K)))
        kept[key] = out
        while len(kept) > POLES_KEPT:
            kept.pop(next(iter(kept)))
        return out

    def abscissa(self, theta, st: S.Structure | None = None) -> np.ndarray:
        """Closed-loop spectral abscissa (1/s) at every design speed."""
        return np.array([float(np.max(lam.real)) for lam in self.poles(theta, st)])

    def stable(self, theta, st: S.Structure | None = None) -> bool:
        return bool(np.all(self.abscissa(theta, st) < STABILITY_MARGIN))

    def peaks(self, theta, st: S.Structure | None = None):
        """Per system: ``(grid peak of sigma_max, its frequency in Hz)``, in ``self.systems`` order.

        The stability check (:meth:`abscissa`) is of the continuous controller.
        """
        st = st or self.st
        out = []
        for b in self.batches:
            if b.empty:
                continue
            sig, _ = b.values(theta, st, within=0.0, per_system=True)
            for k, sys in enumerate(b.systems):
                m = b.owner == k
                j = int(np.argmax(sig[m]))
                out.append((float(sig[m][j]), float(sys.freqs_hz[j])))
        return out

    def value(self, theta, st: S.Structure | None = None) -> float:
        """``max_j`` grid peak (the objective), ``inf`` for a controller that does not stabilise."""
        if not self.stable(theta, st):
            return np.inf
        return max(p for p, _ in self.peaks(theta, st))

    def smooth(self, x, p: float):
        """Log-sum-exp of ``sigma`` over every grid point, sharpness ``p``, and its gradient in ``x``.

        ``f = m + ln(sum exp(p (sigma - m)))/p``, ``m = max sigma``: within ``ln(N)/p`` of the
        maximum, smooth, and its gradient weights the points by their softmax share. A
        controller that does not stabilise every design speed returns ``(inf, 0)``.
        """
        self.evaluations += 1
        theta = S.to_theta(x)
        if not self.stable(theta):
            return np.inf, np.zeros_like(x)
        below = NEGLIGIBLE_LOG_WEIGHT / p
        evals = [(b, *b.values(theta, self.st, below=below)) for b in self.batches if not b.empty]
        m = max(sig.max() for _, sig, _ in evals)
        z = sum(np.exp(p * (sig - m)).sum() for _, sig, _ in evals)
        g = np.zeros_like(x)
        for b, sig, cache in evals:
            g += b.gradient(theta, self.st, np.exp(p * (sig - m)) / z, sig, cache)
        g[~self.st.active()] = 0.0
        return float(m + np.log(z) / p), g
