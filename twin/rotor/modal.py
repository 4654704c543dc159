"""Modal reduction of the rotor in a basis that stays valid as supports and speed change.

Basis (Rayleigh-Ritz; docs/physics.md 2.5, after ROSS's PseudoModal and the
"modal truncation augmentation" of Dickens, Nakagawa & Wittbrodt 1997):

1. Undamped, non-rotating modes of the rotor on its reference supports
   ``(K + K_ref, M)`` up to the cut-off (paper Section 2.1: 5 kHz), solved in
   the x-z plane and mapped onto the y-z plane, so that x/y pairs are clean.
2. Static residual vectors ``(K + K_ref)^-1 f_j`` for unit forces at the
   nodes where forces that change with the operating point act (AMBs, PMSM,
   touchdown bearings, supports). They keep the basis exact in the static
   limit when the AMB stiffness (``k_x`` of the bias current, a controller)
   or the PMSM's negative stiffness replaces the reference springs.
3. Both are orthonormalised together (``V^T M V = I``, ``V^T K_ref V``
   diagonal); the residual directions become Ritz vectors above the cut-off.

The gyroscopic matrix is projected exactly, ``G_r = V^T G V`` (skew), so the
speed enters the reduced model as ``Omega G_r`` without any re-derivation.
Modal damping is diagonal in the first ``nmodes`` coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from twin.rotor.structure import plane_modes


@dataclass(frozen=True)
class RotorBasis:
    """Reduction basis of the rotor, ``q_r = V eta``.

    Attributes
    ----------
    V : ndarray (n_rotor, m)
        Mass-orthonormal Ritz vectors, x-plane and y-plane alternating
        (pair k is columns 2k, 2k+1).
    omega_ref_rad_s : ndarray (m,)
        Their frequencies on the reference supports.
    n_modes : int
        Columns that are true eigenmodes below the cut-off (the rest are residual vectors).
    """
    V: np.ndarray
    omega_ref_rad_s: np.ndarray
    n_modes: int


def rotor_basis(M: np.ndarray, K_ref: np.ndarray, *, cutoff_hz: float,
                residual_nodes: tuple[int, ...] = ()) -> RotorBasis:
    """Build the reduction basis of an isotropic rotor.

    Parameters
    ----------
    M, K_ref : ndarray (n, n)
        Rotor mass and stiffness including the reference supports.
    cutoff_hz : float
        Modes above this frequency are dropped.
    residual_nodes : tuple of int
        Nodes at which a static residual vector is added (per plane).
    """
    n = M.shape[0]
    w, px, py = plane_modes(M, K_ref)
    keep = w <= 2 * np.pi * cutoff_hz
    n_modes = int(keep.sum())
    # x-plane subspace: modes plus residual vectors, orthonormalised in the x-plane
    ix = np.sort(np.r_[np.arange(0, n, 4), np.arange(1, n, 4)])
    Mx, Kx = M[np.ix_(ix, ix)], K_ref[np.ix_(ix, ix)]
    vecs = [px[ix][:, keep]]
    if residual_nodes:
        F = np.zeros((len(ix), len(residual_nodes)))
        for j, node in enumerate(residual_nodes):
            F[2 * node, j] = 1.0  # x force at the node (x-plane DOFs are [x, phi_y] per node)
        vecs.append(sla.solve(Kx, F, assume_a="sym"))
    Vx = np.hstack(vecs)
    # Rayleigh-Ritz in the span: M-orthonormal, K_ref-diagonal
    q, _ = np.linalg.qr(Vx)
    kr = q.T @ Kx @ q
    mr = q.T @ Mx @ q
    w2, z = sla.eigh(kr, mr)
    Vx = q @ z
    omega = np.sqrt(np.clip(w2, 0, None))
    m = Vx.shape[1]
    V = np.zeros((n, 2 * m))
    iy = np.sort(np.r_[np.arange(2, n, 4), np.arange(3, n, 4)])
    sign = np.where(ix % 4 == 1, -1.0, 1.0)  # phi_y -> -phi_x on the y-plane
    V[ix, 0::2] = Vx
    V[iy, 1::2] = Vx * sign[:, None]
    return RotorBasis(V, np.repeat(omega, 2), n_modes)


def reduced_damping(basis: RotorBasis, ratios: np.ndarray) -> np.ndarray:
    """Diagonal modal damping ``diag(2 zeta_i omega_i)`` for the basis's pairs.

    ``ratios`` gives zeta per pair (length ``m/2``).
    """
    z = np.repeat(np.asarray(ratios, dtype=float), 2)
    return np.diag(2.0 * z * basis.omega_ref_rad_s)


def project(T: np.ndarray, *mats: np.ndarray) -> list[np.ndarray]:
    """``T^T A T`` for each matrix (Galerkin projection onto the columns of ``T``)."""
    return [T.T @ a @ T for a in mats]
