"""The AMB's linearisation and force limits: k_i, k_x (paper Eq. 2) from the network, their
textbook closed forms (Schweitzer & Maslen 2009, Ch. 4; docs/physics.md 1.2), and the largest force.
"""
from __future__ import annotations

import math

import numpy as np

from twin.magnetics.spec import AMB_GAP_M, MU0, AmbSpec, compile_amb
from twin.magnetics.network import amb_force_converged


def _params(spec_or_p) -> np.ndarray:
    if isinstance(spec_or_p, AmbSpec):
        return compile_amb(spec_or_p)
    return np.asarray(spec_or_p, dtype=np.float64)


def _steps(p: np.ndarray, i_b: float) -> tuple[float, float]:
    # central-difference steps: 1e-4 g0 keeps the O(h^2) truncation at 1e-8
    # relative and the cancellation error (F ~ 1e3 N, dF ~ 0.1 N) at 1e-12;
    # 1e-4 I_B (at least 1e-4 A) likewise for the current
    return 1e-4 * p[AMB_GAP_M], 1e-4 * max(abs(i_b), 1.0)


def amb_linearisation(spec_or_p, i_b: float) -> tuple[float, float]:
    """k_i and k_x of paper Eq. (2) from the nonlinear network at the centre.

    ``F ~ k_i I_c - k_x dq``, ``k_i = dF_x/dI_c``, ``k_x = -dF_x/d(dx)`` at
    ``dx = dy = I_c = 0`` by central differences (steps 1e-4 g0 and
    1e-4 max(I_B, 1 A)); includes iron, saturation and derating.

    Parameters
    ----------
    spec_or_p : AmbSpec or numpy.ndarray
        The bearing or its compiled parameters.
    i_b : float
        Bias current (A).

    Returns
    -------
    k_i : float
        Current gain (N/A), positive.
    k_x : float
        Stiffness coefficient (N/m), negative (destabilising).
    """
    p = _params(spec_or_p)
    hx, hi = _steps(p, i_b)
    fp = amb_force_converged(p, 0.0, 0.0, hi, 0.0, i_b)[0]
    fm = amb_force_converged(p, 0.0, 0.0, -hi, 0.0, i_b)[0]
    k_i = (fp - fm) / (2.0 * hi)
    fp = amb_force_converged(p, hx, 0.0, 0.0, 0.0, i_b)[0]
    fm = amb_force_converged(p, -hx, 0.0, 0.0, 0.0, i_b)[0]
    k_x = -(fp - fm) / (2.0 * hx)
    return k_i, k_x


def amb_force_constant_n_m2_per_a2(spec: AmbSpec) -> float:
    """Horseshoe force constant ``k = mu0 N^2 A cos(alpha) / 4`` (N m^2/A^2).

    docs/physics.md 1.1; Schweitzer & Maslen 2009, Ch. 4 (ROSS cites p. 343).

    Parameters
    ----------
    spec : AmbSpec
        The bearing (iron, saturation and derating are not used).

    Returns
    -------
    float
        k (N m^2/A^2); one horseshoe gives ``F = k I^2 / g^2``.
    """
    return MU0 * spec.turns_per_horseshoe ** 2 * spec.pole_area_m2 * \
        math.cos(spec.pole_half_angle_rad) / 4.0


def amb_ideal_current_gain_n_per_a(spec: AmbSpec, i_b: float) -> float:
    """Textbook current gain ``k_i = 4 k I_B / g0^2`` (N/A).

    Ideal bearing (no iron, saturation or derating); docs/physics.md 1.2,
    Schweitzer & Maslen 2009, Ch. 4. The network gives exactly this.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        k_i (N/A).
    """
    return 4.0 * amb_force_constant_n_m2_per_a2(spec) * i_b / spec.air_gap_m ** 2


def amb_ideal_stiffness_n_per_m(spec: AmbSpec, i_b: float) -> float:
    """Textbook stiffness coefficient ``k_x = -4 k I_B^2 / g0^3`` (N/m).

    Ideal opposing horseshoe pair with the gap closing by the full dx and the
    other axis ignored; docs/physics.md 1.2, Schweitzer & Maslen 2009, Ch. 4,
    ROSS ``MagneticBearingElement``. The 8-pole network gives
    :func:`amb_network_stiffness_n_per_m`, 1/cos(alpha) times this.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        k_x (N/m), negative.
    """
    return -4.0 * amb_force_constant_n_m2_per_a2(spec) * i_b ** 2 / spec.air_gap_m ** 3


def amb_network_stiffness_n_per_m(spec: AmbSpec, i_b: float) -> float:
    """Ideal 8-pole network stiffness ``k_x = -mu0 N^2 A I_B^2 / g0^3`` (N/m).

    Derivation (module docstring): at the centre ``V`` is second order in
    the displacement, so each pole acts alone with
    ``dF_p/dx = mu0 A Theta_p^2 cos(theta_p) / g0^3``; summing
    ``Theta_p^2 cos^2(theta_p)`` over the 8 poles gives ``N^2 I_B^2`` (the
    y-horseshoes contribute the sin^2(alpha) share). Equals
    ``-4 k I_B^2 / (g0^3 cos(alpha))``; isotropic in x and y.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        k_x (N/m), negative.
    """
    return -MU0 * spec.turns_per_horseshoe ** 2 * spec.pole_area_m2 * i_b ** 2 / \
        spec.air_gap_m ** 3


def amb_max_force_unsaturated_n(spec: AmbSpec, i_b: float) -> float:
    """DWS force limit without saturation, ``F_max = 4 k I_B^2 / g_eff^2 eps_F`` (N).

    At ``I_c = I_B`` (far horseshoe unexcited), ``g_eff = g0 + l_fe/(2 mu_r)``;
    equals ``k_i I_B`` for the ideal bearing. docs/physics.md 1.2.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        F_max (N).
    """
    g = spec.air_gap_m + spec.iron_path_length_m / (2.0 * spec.iron_relative_permeability)
    return spec.force_derating * 4.0 * amb_force_constant_n_m2_per_a2(spec) * i_b ** 2 / g ** 2


def amb_max_force_saturated_n(spec: AmbSpec) -> float:
    """Saturation-limited force ``F_sat = eps_F B_sat^2 A cos(alpha) / mu0`` (N).

    One horseshoe at B_sat, the opposite one at zero; docs/physics.md 1.2,
    Schweitzer & Maslen 2009, Ch. 4. The network approaches it only
    asymptotically (the B limit is smooth).

    Parameters
    ----------
    spec : AmbSpec
        The bearing.

    Returns
    -------
    float
        F_sat (N).
    """
    return spec.force_derating * spec.saturation_flux_density_t ** 2 * spec.pole_area_m2 * \
        math.cos(spec.pole_half_angle_rad) / MU0


def amb_max_force_n(spec_or_p, i_b: float) -> float:
    """Force of the nonlinear network at the centre with ``I_c = I_B`` (N).

    The DWS limit as the simulator sees it (iron, saturation, derating).

    Parameters
    ----------
    spec_or_p : AmbSpec or numpy.ndarray
        The bearing or its compiled parameters.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        Force (N).
    """
    return amb_force_converged(_params(spec_or_p), 0.0, 0.0, i_b, 0.0, i_b)[0]


