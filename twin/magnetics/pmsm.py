"""PMSM negative radial stiffness (paper Section 2.3, Eqs. 4-6).

The rotor's permanent magnets pull it towards the stator when it is off
centre: a negative stiffness ``k_x,PMSM`` (N/m), split evenly between the
two PMSM nodes (Eq. 6) and acting on the rotor-minus-stator deflection.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from twin.magnetics.spec import MU0
from twin.tomlread import Table


@dataclass(frozen=True)
class PmsmSpec:
    """Permanent-magnet motor geometry for its negative radial stiffness.

    Parameters
    ----------
    airgap_radius_m : float
        r_P, inner radius of the motor stator (m), paper Eq. (4).
    active_length_m : float
        l_Fe, active length of the motor stator (m).
    magnetic_gap_m : float
        l_L, magnetic air gap (mechanical gap plus sleeve) (m).
    magnet_thickness_m : float
        h_Mag, radial magnet thickness (m).
    remanence_t : float
        B_R of the magnets (T).
    magnet_relative_permeability : float
        mu_r of the magnets (-).
    """

    airgap_radius_m: float
    active_length_m: float
    magnetic_gap_m: float
    magnet_thickness_m: float
    remanence_t: float
    magnet_relative_permeability: float

    def __post_init__(self):
        for name in ("airgap_radius_m", "active_length_m", "magnetic_gap_m",
                     "magnet_thickness_m", "remanence_t"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PmsmSpec.{name} = {getattr(self, name)!r} must be > 0")
        if not self.magnet_relative_permeability >= 1:
            raise ValueError("PmsmSpec.magnet_relative_permeability must be >= 1")

    @classmethod
    def reference(cls) -> "PmsmSpec":
        """The PMSM of docs/physics.md 5.3 [est]: B = 0.835 T, k = -1.1e6 N/m."""
        return cls(
            airgap_radius_m=0.040,            # docs/physics.md 5.3: 30 kW at 15 krpm needs ~24 kPa shear
            active_length_m=0.080,            # docs/physics.md 5.3
            magnetic_gap_m=2.5e-3,            # docs/physics.md 5.3: mechanical gap + CFRP sleeve
            magnet_thickness_m=6e-3,          # docs/physics.md 5.3: NdFeB
            remanence_t=1.2,                  # docs/physics.md 5.3: NdFeB
            magnet_relative_permeability=1.05,  # docs/physics.md 5.3: NdFeB
        )

    @classmethod
    def from_table(cls, t: Table) -> "PmsmSpec":
        """Read a ``[pmsm]`` rig-file table; every key is required.

        Raises
        ------
        InputError
            Naming file, key and allowed range, for a bad or unknown key.
        """
        spec = cls(
            airgap_radius_m=t.number("airgap_radius_m", lo=0, hi=1, lo_open=True),
            active_length_m=t.number("active_length_m", lo=0, hi=2, lo_open=True),
            magnetic_gap_m=t.number("magnetic_gap_m", lo=0, hi=0.05, lo_open=True),
            magnet_thickness_m=t.number("magnet_thickness_m", lo=0, hi=0.1, lo_open=True),
            remanence_t=t.number("remanence_t", lo=0, hi=2, lo_open=True),
            magnet_relative_permeability=t.number("magnet_relative_permeability", lo=1, hi=10),
        )
        t.done()
        return spec


def pmsm_airgap_flux_density_t(spec: PmsmSpec) -> float:
    """Air-gap flux density ``B_L = B_R / (1 + l_L mu_r / h_Mag)`` (T), paper Eq. (5).

    Parameters
    ----------
    spec : PmsmSpec
        The motor.

    Returns
    -------
    float
        B_L (T).
    """
    return spec.remanence_t / (
        1.0 + spec.magnetic_gap_m * spec.magnet_relative_permeability / spec.magnet_thickness_m)


def pmsm_negative_stiffness_n_per_m(spec: PmsmSpec) -> float:
    """Radial stiffness ``k_x = -pi r_P l_Fe B_L^2 / (2 mu0 l_L)`` (N/m), paper Eq. (4).

    Sign as in the paper: the force on the rotor is ``F = -k_x dq`` with
    ``k_x < 0`` (pulls the rotor off centre). Paper Eq. (6) spreads it evenly
    over the two PMSM nodes: each node gets ``F_i = -(k_x / 2) dq_i``, i.e. a
    spring of ``k_x / 2`` per node and direction (dq_i rotor minus stator).

    Parameters
    ----------
    spec : PmsmSpec
        The motor.

    Returns
    -------
    float
        k_x (N/m), negative; the whole motor, not per node.
    """
    b = pmsm_airgap_flux_density_t(spec)
    return -math.pi * spec.airgap_radius_m * spec.active_length_m * b ** 2 / (
        2.0 * MU0 * spec.magnetic_gap_m)
