"""The AMB's coil electrics from the network: control channel inductance L and back-EMF
constant k_ind (paper Eq. 3), and the bias winding's flux linkage (docs/physics.md 1.3).
"""
from __future__ import annotations

import numpy as np

from twin.magnetics.spec import (AMB_NPOLE, AMB_POLE_AREA_M2, AMB_POLE_SIGN, AMB_TURNS_PER_POLE, AmbSpec,
                                 compile_amb)
from twin.magnetics.network import amb_flux_linkage, amb_pole_flux_density
from twin.magnetics.linearise import _steps


def _coil_derivatives(spec: AmbSpec, i_b: float) -> tuple[float, float]:
    p = compile_amb(spec)
    hx, hi = _steps(p, i_b)
    dpsi_di = (amb_flux_linkage(p, 0.0, 0.0, hi, 0.0, i_b)[0]
               - amb_flux_linkage(p, 0.0, 0.0, -hi, 0.0, i_b)[0]) / (2.0 * hi)
    dpsi_dx = (amb_flux_linkage(p, hx, 0.0, 0.0, 0.0, i_b)[0]
               - amb_flux_linkage(p, -hx, 0.0, 0.0, 0.0, i_b)[0]) / (2.0 * hx)
    return dpsi_di, dpsi_dx


def coil_inductance_h(spec: AmbSpec, i_b: float) -> float:
    """Inductance L of one control channel at the centre, paper Eq. (3) (H).

    ``L = dpsi/dI_c + L_leak`` of the series control winding of one axis
    (both horseshoe coils) from the network. Ideal bearing:
    ``L = mu0 N^2 A / g0 = 2 L0`` with ``L0 = mu0 N^2 A / (2 g0)`` of one
    horseshoe coil (docs/physics.md 1.4, channel form); the iron adds
    ``l_fe / (2 mu_r)`` to g0. Saturation lowers L (the incremental pole
    permeance falls with the slope of the B limit) so L drops with I_B at
    high bias. The bias winding is decoupled at the centre.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        L (H).
    """
    return _coil_derivatives(spec, i_b)[0] + spec.leakage_inductance_h


def coil_back_emf_constant_v_s_per_m(spec: AmbSpec, i_b: float) -> float:
    """Motional back-EMF constant k_ind of one control channel, paper Eq. (3) (V s/m).

    ``k_ind = eps_F dpsi/dx`` at the centre from the network. By power
    reciprocity (co-energy) k_ind = k_i in the unsaturated case, which is
    why the force derating eps_F is applied here too; under saturation the
    lumped B limit is not derived from a co-energy and k_ind, k_i differ by
    a few per cent.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        k_ind (V s/m).
    """
    return spec.force_derating * _coil_derivatives(spec, i_b)[1]


def bias_flux_linkage_v_s(spec: AmbSpec, i_b: float) -> float:
    """Flux linkage of a bearing's bias winding at the centre, no control current (V s).

    The four horseshoe bias coils in series: ``psi_B = sum_p (N/2) s_p A B_p``
    (docs/physics.md 1.3, last line) from the network with iron and saturation.
    ``psi_B / I_B`` is the bias winding's inductance (ideal bearing:
    ``2 mu0 N^2 A / g0``, twice a control channel's). At the centre the bias
    winding is decoupled from both control channels.

    Parameters
    ----------
    spec : AmbSpec
        The bearing.
    i_b : float
        Bias current (A).

    Returns
    -------
    float
        psi_B (V s).
    """
    p = compile_amb(spec)
    b = np.zeros(AMB_NPOLE)
    amb_pole_flux_density(p, 0.0, 0.0, 0.0, 0.0, float(i_b), b)
    return float(p[AMB_TURNS_PER_POLE] * p[AMB_POLE_AREA_M2]
                 * np.sum(p[AMB_POLE_SIGN:AMB_POLE_SIGN + AMB_NPOLE] * b))
