"""Timoshenko beam finite elements for a rotating shaft, and their assembly.

Conventions (Nelson & McVaugh 1976; Friswell et al., *Dynamics of Rotating
Machines*, 2010, ch. 5; docs/physics.md section 2):

* z is the shaft axis; spin Omega > 0 about +z turns x towards y.
* Every node has 4 DOFs ordered as the paper's Eq. (1):
  ``[x, phi_y, y, phi_x]`` with ``phi_y = dx/dz`` and ``phi_x = -dy/dz``.
* Equation of motion ``M q'' + (D + Omega G) q' + K q = F``; ``G`` is the
  gyroscopic matrix per unit spin speed (skew-symmetric, N m s / rad per
  rad/s, i.e. kg m^2 for rotational DOFs).

All quantities are SI (m, kg, Pa, N/m, kg m^2).
"""
from __future__ import annotations

import numpy as np

NDOF_NODE = 4
# y-plane DOFs [y, phi_x] relate to the x-plane form [y, dy/dz] by this sign flip
_T = np.diag([1.0, -1.0, 1.0, -1.0])
# per-node positions of the x-plane [x, phi_y] and y-plane [y, phi_x] DOFs
X_PLANE = (0, 1)
Y_PLANE = (2, 3)


def section_properties(outer_diameter_m: float, inner_diameter_m: float):
    """Area (m^2) and second moment of area (m^4) of a hollow circle."""
    do, di = outer_diameter_m, inner_diameter_m
    area = np.pi / 4.0 * (do**2 - di**2)
    inertia = np.pi / 64.0 * (do**4 - di**4)
    return area, inertia


def cowper_shear_factor(poisson: float, outer_diameter_m: float, inner_diameter_m: float) -> float:
    """Cowper's shear coefficient kappa for a hollow circular section.

    ``kappa = 6(1+nu)(1+m^2)^2 / [(7+6nu)(1+m^2)^2 + (20+12nu) m^2]``, m = d_i/d_o
    (Cowper 1966; Hutchinson 2001 discusses alternatives).
    """
    m2 = (inner_diameter_m / outer_diameter_m) ** 2
    return 6 * (1 + poisson) * (1 + m2) ** 2 / ((7 + 6 * poisson) * (1 + m2) ** 2 + (20 + 12 * poisson) * m2)


def beam_plane_matrices(length_m, youngs_pa, shear_pa, density_kg_m3, outer_d_m, inner_d_m,
                        added_mass_per_length_kg_m=0.0, added_inertia_per_length_kg_m=0.0):
    """Bending stiffness, translational and rotary mass of one Timoshenko element in the x-z plane.

    DOFs ``[x1, phi_y1, x2, phi_y2]``. Stiffness with shear parameter
    ``Phi = 12 E I / (kappa G A L^2)``; consistent mass with rotary inertia
    (Friswell et al. 2010, eqs. 5.106-5.110; docs/physics.md 2.1).

    A mass without stiffness carried by the element (laminations, magnets,
    segments) is added as extra translational mass per length (kg/m) and
    extra diametral rotary inertia per length (kg m), using the same shape
    functions as the structural section.

    Returns
    -------
    K, MT, MR : ndarray, each (4, 4)
        Stiffness (N/m, N, N m), translational and rotary consistent mass.
        The polar rotary matrix for the gyroscopic term is ``2 * MR`` of the
        structural part plus the added parts' polar share (see :func:`element_matrices`).
    """
    L = length_m
    area, inertia = section_properties(outer_d_m, inner_d_m)
    nu = youngs_pa / (2.0 * shear_pa) - 1.0
    kappa = cowper_shear_factor(nu, outer_d_m, inner_d_m)
    phi = 12.0 * youngs_pa * inertia / (kappa * shear_pa * area * L**2)

    K = youngs_pa * inertia / ((1 + phi) * L**3) * np.array([
        [12, 6 * L, -12, 6 * L],
        [6 * L, (4 + phi) * L**2, -6 * L, (2 - phi) * L**2],
        [-12, -6 * L, 12, -6 * L],
        [6 * L, (2 - phi) * L**2, -6 * L, (4 + phi) * L**2]])

    m1 = 156 + 294 * phi + 140 * phi**2
    m2 = (22 + 38.5 * phi + 17.5 * phi**2) * L
    m3 = 54 + 126 * phi + 70 * phi**2
    m4 = (13 + 31.5 * phi + 17.5 * phi**2) * L
    m5 = (4 + 7 * phi + 3.5 * phi**2) * L**2
    m6 = (3 + 7 * phi + 3.5 * phi**2) * L**2
    shape_t = 1.0 / (420 * (1 + phi) ** 2) * np.array([
        [m1, m2, m3, -m4],
        [m2, m5, m4, -m6],
        [m3, m4, m1, -m2],
        [-m4, -m6, -m2, m5]])
    r2 = (3 - 15 * phi) * L
    r3 = (4 + 5 * phi + 10 * phi**2) * L**2
    r4 = (-1 - 5 * phi + 5 * phi**2) * L**2
    shape_r = 1.0 / (30 * L * (1 + phi) ** 2) * np.array([
        [36, r2, -36, r2],
        [r2, r3, -r2, r4],
        [-36, -r2, 36, -r2],
        [r2, r4, -r2, r3]])
    MT = (density_kg_m3 * area + added_mass_per_length_kg_m) * L * shape_t
    MR = (density_kg_m3 * inertia + added_inertia_per_length_kg_m) * shape_r
    return K, MT, MR


def element_matrices(length_m, youngs_pa, shear_pa, density_kg_m3, outer_d_m, inner_d_m,
                     added_mass_per_length_kg_m=0.0, added_inertia_per_length_kg_m=0.0):
    """8x8 M, K, G of a rotating Timoshenko element, DOFs ``[x, phi_y, y, phi_x]`` at both nodes.

    The y-z plane uses ``T (.) T`` with ``T = diag(1, -1, 1, -1)`` because
    ``phi_x = -dy/dz``. The gyroscopic blocks are ``G_xy = P T`` and
    ``G_yx = -T P`` with the polar rotary matrix ``P = 2 M_R`` (polar
    inertia of a thin slice = 2 x diametral). Derivation: the kinetic
    energy term ``Omega I_p' phi_x' phi_y`` with ``phi_y = N' q_x`` and
    ``phi_x = -N' T q_y`` (docs/physics.md 2.2).

    Returns
    -------
    M, K, G : ndarray, each (8, 8)
    """
    k, mt, mr = beam_plane_matrices(length_m, youngs_pa, shear_pa, density_kg_m3, outer_d_m,
                                    inner_d_m, added_mass_per_length_kg_m, added_inertia_per_length_kg_m)
    p = 2.0 * mr
    ix = [0, 1, 4, 5]  # x-plane DOFs of the two nodes in the 8-DOF element
    iy = [2, 3, 6, 7]
    M = np.zeros((8, 8))
    K = np.zeros((8, 8))
    G = np.zeros((8, 8))
    M[np.ix_(ix, ix)] = mt + mr
    M[np.ix_(iy, iy)] = _T @ (mt + mr) @ _T
    K[np.ix_(ix, ix)] = k
    K[np.ix_(iy, iy)] = _T @ k @ _T
    G[np.ix_(ix, iy)] = p @ _T
    G[np.ix_(iy, ix)] = -_T @ p
    return M, K, G


def disk_matrices(mass_kg: float, polar_inertia_kg_m2: float, diametral_inertia_kg_m2: float):
    """4x4 M and G of a rigid disk at a node, DOFs ``[x, phi_y, y, phi_x]``.

    Euler's equations ``I_d phi_x'' + I_p Omega phi_y' = M_x`` and
    ``I_d phi_y'' - I_p Omega phi_x' = M_y`` give ``G[phi_x, phi_y] = +I_p``,
    ``G[phi_y, phi_x] = -I_p`` (Friswell et al. 2010, eq. 5.38).
    """
    M = np.diag([mass_kg, diametral_inertia_kg_m2, mass_kg, diametral_inertia_kg_m2])
    G = np.zeros((4, 4))
    G[3, 1] = polar_inertia_kg_m2
    G[1, 3] = -polar_inertia_kg_m2
    return M, G


def assemble(elements, disks, nnodes):
    """Assemble global M, K, G (each ``(4 nnodes, 4 nnodes)``).

    Parameters
    ----------
    elements : sequence of (node_left, M8, K8, G8)
    disks : sequence of (node, M4, G4)
    nnodes : int
    """
    n = NDOF_NODE * nnodes
    M = np.zeros((n, n))
    K = np.zeros((n, n))
    G = np.zeros((n, n))
    for node, me, ke, ge in elements:
        sl = slice(NDOF_NODE * node, NDOF_NODE * node + 8)
        M[sl, sl] += me
        K[sl, sl] += ke
        G[sl, sl] += ge
    for node, md, gd in disks:
        sl = slice(NDOF_NODE * node, NDOF_NODE * node + 4)
        M[sl, sl] += md
        G[sl, sl] += gd
    return M, K, G
