"""The design objective of Eq. 22 on frequency grids, with its gradient.

``f(theta) = max_j || H_j(theta) ||_inf`` over the included systems ``H_j = G_zw(s, Omega_j)``
(set G) and ``W_S S(s, Omega_j)`` (set S), every one the lower LFT of its plant's frequency
response with the controller ``K(j w, theta)`` (:mod:`twin.design.structure`)::

    H = P_zw + P_zu K Q P_yw,     Q = (I - P_yu K)^-1

``P_W(j w)`` does not depend on the controller, so it is computed once per system and
frequency (:class:`twin.design.plant.PlantModel`) and an evaluation costs one 8 x 8 solve
and one singular-value decomposition per frequency point. The derivative of the largest
singular value at a point with singular vectors ``u, v`` is ``Re(u^H dH v)`` with
``dH = L dK R``, ``L = P_zu (I - K P_yu)^-1``, ``R = Q P_yw`` (valid where the largest
singular value is simple; Boyd & Barratt, *Linear Controller Design*, 1991, Ch. 14).

The grids are logarithmic from 0.1 Hz to 30 kHz (30 points per decade), plus 1e-5, 1e-3
and 0.01 Hz for the low-frequency end (``s = 0`` is a controller pole) plus, for
``G_zw`` at a speed, a dense band of +-3 % around the unbalance frequency; frequencies
where the exact norm (:func:`twin.design.lft.hinf_norm`) found a peak the grid missed
are added by :meth:`Problem.add_frequencies`. The frequency-domain values are only
meaningful for a stabilising controller: :meth:`Problem.abscissa` gives the closed-loop
spectral abscissa at every design speed from ``A(Omega) = A0 + Omega A1``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.design import structure as S
from twin.design.lft import eigenvalues, loop_matrix, spectral_abscissa
from twin.design.plant import FrequencyBlocks, PlantModel

RPM = np.pi / 30.0
BASE_GRID_HZ = np.concatenate([[1e-5, 1e-3, 1e-2],
                               np.geomspace(0.1, 30.0e3, int(round(30 * np.log10(30.0e3 / 0.1))) + 1)])
#: the lowest grid frequency (Hz): ``s = 0`` itself is a pole of the controller (integrators)
F_MIN_HZ = 1e-5
#: a closed loop counts as stable when every pole has real part below this (1/s)
STABILITY_MARGIN = -1.0e-3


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


@dataclass
class System:
    """One included system: ``kind`` "G" (``G_zw``) or "S" (``W_S S``) at ``speed_rpm``."""
    kind: str
    speed_rpm: float
    freqs_hz: np.ndarray
    blocks: FrequencyBlocks


def system_blocks(pm: PlantModel, kind: str, speed_rpm: float, freqs_hz: np.ndarray) -> FrequencyBlocks:
    """Frequency response of the plant a system is closed on (``P_W`` or ``P_W,S``)."""
    fb = pm.frequency_response(speed_rpm * RPM, freqs_hz)
    return fb if kind == "G" else pm.sensitivity_response(fb.P_yu, fb.s)


class _Batch:
    """All systems of one kind stacked along the frequency axis."""

    def __init__(self, systems: list[System]):
        self.systems = systems
        self.owner = np.concatenate([np.full(len(s.freqs_hz), k) for k, s in enumerate(systems)]) \
            if systems else np.zeros(0, int)
        cat = (lambda name: np.concatenate([getattr(s.blocks, name) for s in systems])) if systems else None
        self.empty = not systems
        if systems:
            self.s, self.P_zw, self.P_zu = cat("s"), cat("P_zw"), cat("P_zu")
            self.P_yw, self.P_yu = cat("P_yw"), cat("P_yu")

    def values(self, theta, st, *, dt_s: float | None = None):
        """``sigma_max`` per point and the intermediate products :meth:`gradient` needs.

        ``dt_s``: with the firmware's Tustin controller at that tick instead of the continuous one.
        """
        K = S.controller_response(theta, st, self.s, dt_s=dt_s)
        Q = np.linalg.inv(np.eye(8)[None] - self.P_yu @ K)
        R = Q @ self.P_yw
        H = self.P_zw + self.P_zu @ (K @ R)
        return np.linalg.svd(H, compute_uv=False)[:, 0], (K, Q, R, H)

    def gradient(self, theta, st, c, cache) -> np.ndarray:
        """``sum_k c_k d sigma_k / d x`` (22,) for point weights ``c``."""
        K, Q, R, H = cache
        idx = np.nonzero(c > 1e-12 * c.max())[0]
        U, _, Vh = np.linalg.svd(H[idx])
        u1, v1 = U[:, :, 0], Vh[:, 0, :].conj()
        P_zu = self.P_zu[idx]
        L = P_zu + P_zu @ K[idx] @ Q[idx] @ self.P_yu[idx]
        ell = np.einsum("kza,kz->ka", L.conj(), u1)          # L^H u
        r = np.einsum("kbw,kw->kb", R[idx], v1)               # R v
        M = ell.conj()[:, :, None] * r[:, None, :]
        return S.controller_gradient(theta, st, self.s[idx], M) @ c[idx]


class Problem:
    """Eq. 22 for one bias current and the speed sets ``G`` and ``S`` (rpm)."""

    def __init__(self, pm: PlantModel, speeds_G_rpm, speeds_S_rpm, st: S.Structure,
                 extra_hz: dict | None = None, theta: np.ndarray | None = None):
        self.pm, self.st = pm, st
        self.extra = {} if extra_hz is None else {k: list(v) for k, v in extra_hz.items()}
        self.speeds = {"G": sorted(set(float(v) for v in speeds_G_rpm)),
                       "S": sorted(set(float(v) for v in speeds_S_rpm))}
        self.A0, self.A1, self.B, self.C = pm.loop_matrices()
        self.resonances = {rpm: np.zeros(0) for rpm in self.stability_speeds_rpm}
        self.refresh(theta)
        self.evaluations = 0

    def refresh(self, theta: np.ndarray | None) -> None:
        """Add grid points at the lightly damped closed-loop poles of ``theta`` (open loop if None).

        The optimiser moves the closed-loop resonances; a grid fixed at the start would let
        it hide a peak between grid points, so every optimisation stage refreshes the grid.
        """
        for rpm in self.stability_speeds_rpm:
            A = self.A0 + rpm * RPM * self.A1
            if theta is not None:
                A = loop_matrix(A, self.B, self.C, *S.controller_ss(theta, self.st))
            new = resonance_points(eigenvalues(A))
            self.resonances[rpm] = np.unique(np.round(np.concatenate([self.resonances[rpm], new]), 6))
        self._build()

    def _build(self):
        self.systems = []
        for kind in ("G", "S"):
            for rpm in self.speeds[kind]:
                f = design_grid(kind, rpm, np.concatenate([self.extra.get((kind, rpm), []),
                                                           self.resonances[rpm]]))
                self.systems.append(System(kind, rpm, f, system_blocks(self.pm, kind, rpm, f)))
        self.batches = [_Batch([s for s in self.systems if s.kind == k]) for k in ("G", "S")]

    def add_frequencies(self, kind: str, speed_rpm: float, freqs_hz) -> None:
        """Add grid points to one system (where the exact norm found a peak between points)."""
        self.extra.setdefault((kind, float(speed_rpm)), []).extend(max(float(f), F_MIN_HZ) for f in freqs_hz)
        self._build()

    @property
    def stability_speeds_rpm(self):
        return sorted(set(self.speeds["G"]) | set(self.speeds["S"]))

    def abscissa(self, theta, st: S.Structure | None = None) -> np.ndarray:
        """Closed-loop spectral abscissa (1/s) at every design speed."""
        K = S.controller_ss(theta, st or self.st)
        return np.array([spectral_abscissa(loop_matrix(self.A0 + rpm * RPM * self.A1, self.B, self.C, *K))
                         for rpm in self.stability_speeds_rpm])

    def stable(self, theta, st: S.Structure | None = None) -> bool:
        return bool(np.all(self.abscissa(theta, st) < STABILITY_MARGIN))

    def peaks(self, theta, st: S.Structure | None = None):
        """Per system: ``(grid peak of sigma_max, its frequency in Hz)``, in ``self.systems`` order."""
        st = st or self.st
        out = []
        for b in self.batches:
            if b.empty:
                continue
            sig, _ = b.values(theta, st)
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
        evals = [(b, *b.values(theta, self.st)) for b in self.batches if not b.empty]
        m = max(sig.max() for _, sig, _ in evals)
        z = sum(np.exp(p * (sig - m)).sum() for _, sig, _ in evals)
        g = np.zeros_like(x)
        for b, sig, cache in evals:
            g += b.gradient(theta, self.st, np.exp(p * (sig - m)) / z, cache)
        g[~self.st.active()] = 0.0
        return float(m + np.log(z) / p), g
