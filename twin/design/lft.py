"""Closed loops in state space (paper Eq. 10), their stability and exact H-infinity norms.

With the generalized plant ``x' = A x + B1 w + B2 u``, ``z = C1 x + D11 w + D12 u``,
``y = C2 x + D21 w`` (no feedthrough from ``u`` to ``y``: the sensor chain and the coil
are strictly proper) and the controller ``xk' = Ak xk + Bk y``, ``u = Ck xk + Dk y``,
the lower LFT ``G_zw = F_l(P, K)`` has (Zhou, Doyle & Glover, *Robust and Optimal
Control*, 1996, Section 10.1)::

    A_cl = [[A + B2 Dk C2, B2 Ck], [Bk C2, Ak]]    B_cl = [[B1 + B2 Dk D21], [Bk D21]]
    C_cl = [C1 + D12 Dk C2, D12 Ck]                D_cl = D11 + D12 Dk D21

The exact H-infinity norm is computed by the Hamiltonian-based algorithm of Bruinsma &
Steinbuch (1990) (SLICOT ``AB13DD`` through ``control.linfnorm``); it is the H-infinity
norm only for a stable ``A_cl``, which :func:`hinf_norm` checks first.
"""
from __future__ import annotations

import control
import numpy as np
import scipy.linalg as sla


def loop_matrix(A, B, C, Ak, Bk, Ck, Dk) -> np.ndarray:
    """``A_cl`` of the loop ``x' = A x + B u``, ``y = C x``, ``u = K y``."""
    return np.block([[A + B @ Dk @ C, B @ Ck], [Bk @ C, Ak]])


def eigenvalues(A: np.ndarray) -> np.ndarray:
    """Eigenvalues of a closed-loop matrix.

    ``scipy.linalg.eigvals``, not numpy's: on these badly scaled matrices (entries from
    1e-15 to 1e16: metres, amperes and volts over ten decades of time constants) numpy's
    took 1.7 s for a 152 x 152 closed loop on the development machine and scipy's 16 ms.
    """
    return sla.eigvals(A, check_finite=False)


def spectral_abscissa(A: np.ndarray) -> float:
    """Largest real part of the eigenvalues (1/s); negative means stable."""
    return float(np.max(eigenvalues(A).real))


def lft(P: control.StateSpace, K, n_w: int, n_z: int) -> control.StateSpace:
    """Lower LFT ``F_l(P, K)``: ``P`` with inputs ``[w (n_w), u]``, outputs ``[z (n_z), y]``.

    ``K`` is ``(Ak, Bk, Ck, Dk)`` with ``u = K y``. The result keeps ``P``'s ``w``/``z`` names.
    """
    Ak, Bk, Ck, Dk = K
    A, B, C, D = P.A, P.B, P.C, P.D
    B1, B2 = B[:, :n_w], B[:, n_w:]
    C1, C2 = C[:n_z], C[n_z:]
    D11, D12, D21, D22 = D[:n_z, :n_w], D[:n_z, n_w:], D[n_z:, :n_w], D[n_z:, n_w:]
    if np.any(D22 != 0):
        raise ValueError("the plant has feedthrough from u to y; this LFT assumes none")
    Acl = np.block([[A + B2 @ Dk @ C2, B2 @ Ck], [Bk @ C2, Ak]])
    Bcl = np.vstack([B1 + B2 @ Dk @ D21, Bk @ D21])
    Ccl = np.hstack([C1 + D12 @ Dk @ C2, D12 @ Ck])
    Dcl = D11 + D12 @ Dk @ D21
    return control.ss(Acl, Bcl, Ccl, Dcl, inputs=P.input_labels[:n_w], outputs=P.output_labels[:n_z])


def _realisations(G: control.StateSpace, balanced: tuple):
    """``(A, B, C)`` of ``G`` in three realisations of the same transfer function, made as they are asked for:
    as given, ``balanced`` (a diagonal similarity, ``scipy.linalg.matrix_balance``) and balanced in real Schur
    form (an orthogonal similarity of the balanced one; of the unbalanced matrix it loses the transfer
    function: entries over 50 decades)."""
    yield G.A, G.B, G.C
    yield balanced
    A, B, C = balanced
    T, Q = sla.schur(A, output="real")
    yield T, Q.T @ B, C @ Q


def _sigma_at(A, B, C, D, w: float) -> float:
    """``sigma_max(C (jw I - A)^-1 B + D)`` (one linear solve)."""
    H = C @ np.linalg.solve(1j * w * np.eye(len(A)) - A, B) + D
    return float(np.linalg.svd(H, compute_uv=False)[0])


#: AB13DD's peak must be ``sigma_max`` at its own frequency, on the balanced realisation, to this
#: relative accuracy (the check that rejects a realisation that lost the transfer function)
PEAK_CHECK_RTOL = 1e-5


def hinf_norm(G: control.StateSpace, *, tol: float = 1e-7) -> tuple[float, float]:
    """``(||G||_inf, peak frequency in Hz)``, exact (Hamiltonian bisection, SLICOT AB13DD).

    AB13DD's eigenvalue iteration may not converge on these badly scaled loops (entries from 1e-35
    to 1e16). Measured on a 232-state loop of the diagonal sweep at 3.3 A: with one BLAS thread the
    realisation as given and the balanced one both failed, the balanced one in real Schur form gave the
    peak a dense frequency scan gives (0.899203); with two threads the balanced one already worked.
    So the realisations of :func:`_realisations` are tried in turn, and a result counts only where
    ``sigma_max`` on the balanced realisation at the returned frequency confirms the returned peak
    (:data:`PEAK_CHECK_RTOL`).

    Raises
    ------
    ValueError
        If ``G`` is not stable (its H-infinity norm is infinite).
    """
    alpha = spectral_abscissa(G.A)
    if alpha >= 0:
        raise ValueError(f"the closed loop is unstable (pole with real part {alpha:.3g} 1/s)")
    Ab, (sc, _) = sla.matrix_balance(G.A, permute=False, separate=True)
    Bb, Cb = G.B / sc[:, None], G.C * sc[None, :]
    failures = []
    for k, (A, B, C) in enumerate(_realisations(G, (Ab, Bb, Cb))):
        try:
            gpeak, wpeak = control.linfnorm(control.ss(A, B, C, G.D), tol)
        except Exception as e:      # AB13DD's QR/QZ step did not converge: the next realisation
            failures.append(f"realisation {k}: {str(e).strip().splitlines()[0]}")
            continue
        gpeak, wpeak = float(gpeak), float(wpeak)
        if np.isfinite(wpeak):
            direct = _sigma_at(Ab, Bb, Cb, G.D, wpeak)
            if abs(direct - gpeak) > PEAK_CHECK_RTOL * max(gpeak, 1e-300):
                failures.append(f"realisation {k}: peak {gpeak:.6g} not confirmed ({direct:.6g} there)")
                continue
        return gpeak, wpeak / (2 * np.pi)
    raise ArithmeticError("no exact H-infinity norm: " + "; ".join(failures))
