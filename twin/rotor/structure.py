"""Full-order structural matrices of rotor and stator, built once from a rig spec.

Rotor: ``M_r q_r'' + (D_r + Omega G_r) q_r' + K_r q_r = F_r`` (paper Eq. 1),
4 DOFs per node ``[x, phi_y, y, phi_x]``.

Stator: rigid bodies on spring elements (paper Section 2.1: the rig stands
on four springs combined to a translational spring ``4 k_h`` and a
rotational spring ``k_v l^2``; the spindle housing rocks on the soft
containment lid). Each body has the DOFs ``[x, phi_y, y, phi_x]`` of its
centre of gravity, so the point of a body at axial position z moves by
``x(z) = x + phi_y (z - z_cg)`` and ``y(z) = y - phi_x (z - z_cg)``.

Forces between rotor and stator (bearings, AMBs, PMSM, touchdown) act on
the relative deflection ``q_r - q_s`` at a location; the same selector
matrix maps a force pair back onto both structures.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from twin.errors import InputError
from twin.inputs.rig import RigSpec, RotorSpec, StatorSpec
from twin.rotor import fe


@dataclass(frozen=True)
class Structure:
    """Full-order matrices of the coupled rotor + stator system (SI).

    DOF vector ``q = [q_r (4 nnodes), q_s (4 nbodies)]``.
    """
    M: np.ndarray        # (n, n) kg, kg m^2
    K: np.ndarray        # (n, n) rotor + stator structure (no bearings)
    D: np.ndarray        # (n, n) modal damping of rotor + stator dashpots
    G: np.ndarray        # (n, n) gyroscopic matrix per rad/s of spin
    n_rotor: int         # number of rotor DOFs (4 nnodes)
    node_z_m: np.ndarray  # (nnodes,)
    body_names: tuple[str, ...]


def rotor_matrices(rotor: RotorSpec):
    """Assemble rotor M, K, G (each ``(4 nnodes, 4 nnodes)``) from the element and disk specs."""
    elems = []
    for i, e in enumerate(rotor.elements):
        m8, k8, g8 = fe.element_matrices(e.length_m, e.youngs_modulus_pa, e.shear_modulus_pa, e.density_kg_m3,
                                         e.outer_diameter_m, e.inner_diameter_m,
                                         e.added_mass_per_length_kg_m, e.added_inertia_per_length_kg_m)
        if e.added_polar_inertia_per_length_kg_m:
            # the added mass's polar inertia: G uses 2 x diametral of the structure; correct the added share
            _, _, mr_add = fe.beam_plane_matrices(e.length_m, e.youngs_modulus_pa, e.shear_modulus_pa, 0.0,
                                                  e.outer_diameter_m, e.inner_diameter_m, 0.0,
                                                  e.added_inertia_per_length_kg_m)
            p_fix = mr_add * (e.added_polar_inertia_per_length_kg_m / e.added_inertia_per_length_kg_m - 2.0)
            ix, iy = [0, 1, 4, 5], [2, 3, 6, 7]
            t = np.diag([1.0, -1.0, 1.0, -1.0])
            g8[np.ix_(ix, iy)] += p_fix @ t
            g8[np.ix_(iy, ix)] += -t @ p_fix
        elems.append((i, m8, k8, g8))
    disks = []
    for d in rotor.disks:
        md, gd = fe.disk_matrices(d.mass_kg, d.polar_inertia_kg_m2, d.diametral_inertia_kg_m2)
        disks.append((d.node, md, gd))
    return fe.assemble(elems, disks, rotor.nnodes)


def node_selector(n_dof: int, node: int) -> np.ndarray:
    """``(2, n_dof)`` matrix picking the x and y translations of a rotor node."""
    s = np.zeros((2, n_dof))
    s[0, 4 * node] = 1.0
    s[1, 4 * node + 2] = 1.0
    return s


def body_point_selector(n_bodies: int, body: int, z_m: float, cg_z_m: float) -> np.ndarray:
    """``(2, 4 n_bodies)`` matrix giving the x, y translation of a stator body's point at ``z_m``."""
    s = np.zeros((2, 4 * n_bodies))
    lever = z_m - cg_z_m
    s[0, 4 * body] = 1.0
    s[0, 4 * body + 1] = lever
    s[1, 4 * body + 2] = 1.0
    s[1, 4 * body + 3] = -lever
    return s


def body_tilt_selector(n_bodies: int, body: int) -> np.ndarray:
    """``(2, 4 n_bodies)`` matrix giving a body's tilts ``[phi_y, phi_x]``."""
    s = np.zeros((2, 4 * n_bodies))
    s[0, 4 * body + 1] = 1.0
    s[1, 4 * body + 3] = 1.0
    return s


def stator_matrices(stator: StatorSpec):
    """Mass, stiffness and damping of the rigid-body stator (each ``(4 nb, 4 nb)``)."""
    nb = len(stator.bodies)
    idx = {b.name: i for i, b in enumerate(stator.bodies)}
    M = np.zeros((4 * nb, 4 * nb))
    for i, b in enumerate(stator.bodies):
        M[4 * i:4 * i + 4, 4 * i:4 * i + 4] = np.diag([b.mass_kg, b.transverse_inertia_kg_m2] * 2)
    K = np.zeros_like(M)
    D = np.zeros_like(M)
    for s in stator.springs:
        trans = np.zeros((2, 4 * nb))
        tilt = np.zeros((2, 4 * nb))
        for sign, name in ((1.0, s.body_b), (-1.0, s.body_a)):
            if name == "ground":
                continue
            b = stator.bodies[idx[name]]
            trans += sign * body_point_selector(nb, idx[name], s.z_m, b.cg_z_m)
            tilt += sign * body_tilt_selector(nb, idx[name])
        K += s.stiffness_n_per_m * trans.T @ trans + s.rotational_stiffness_n_m_per_rad * tilt.T @ tilt
        D += s.damping_n_s_per_m * trans.T @ trans + s.rotational_damping_n_m_s_per_rad * tilt.T @ tilt
    return M, K, D


def stator_selector_for(rig: RigSpec, location: str) -> np.ndarray:
    """``(2, 4 nbodies)``: x, y of the stator point facing a rotor location."""
    st = rig.stator
    names = [b.name for b in st.bodies]
    body = st.attachment.get(location, st.default_body)
    i = names.index(body)
    z = rig.rotor.node_z_m[rig.rotor.locations[location]]
    return body_point_selector(len(names), i, z, st.bodies[i].cg_z_m)


def relative_selector(rig: RigSpec, location: str, n_rotor: int, with_stator: bool) -> np.ndarray:
    """``(2, n)`` matrix giving the relative deflection ``q_r - q_s`` (x, y) at a named location."""
    node = rig.rotor.locations[location]
    s_r = node_selector(n_rotor, node)
    if not with_stator or rig.stator is None:
        return s_r
    return np.hstack([s_r, -stator_selector_for(rig, location)])


def reference_modes(M: np.ndarray, K: np.ndarray, cutoff_hz: float | None = None):
    """Undamped, non-rotating modes of ``(K, M)``, mass-normalised, ascending.

    Returns
    -------
    omega_rad_s : ndarray (m,)
    phi : ndarray (n, m)
    """
    w2, phi = sla.eigh(K, M)
    w2 = np.clip(w2, 0.0, None)
    omega = np.sqrt(w2)
    if cutoff_hz is not None:
        keep = omega <= 2 * np.pi * cutoff_hz
        omega, phi = omega[keep], phi[:, keep]
    return omega, phi


def plane_modes(M: np.ndarray, K: np.ndarray):
    """Modes of the x-z plane of an isotropic rotor, returned as x and y mode pairs.

    Solving the x-plane alone avoids the arbitrary mixing of the degenerate
    x/y pairs; the y-plane mode is the same shape through ``phi_x = -dy/dz``.

    Returns
    -------
    omega_rad_s : ndarray (m,)
        Frequencies of the pairs, ascending.
    phi_x, phi_y : ndarray (n, m)
        Mass-normalised modes in the full 4-DOF space (x-plane and y-plane).
    """
    n = M.shape[0]
    ix = np.sort(np.r_[np.arange(0, n, 4), np.arange(1, n, 4)])
    iy = np.sort(np.r_[np.arange(2, n, 4), np.arange(3, n, 4)])
    w, v = reference_modes(M[np.ix_(ix, ix)], K[np.ix_(ix, ix)])
    phi_x = np.zeros((n, len(w)))
    phi_y = np.zeros((n, len(w)))
    phi_x[ix] = v
    sign = np.where(ix % 4 == 1, -1.0, 1.0)  # phi_y -> -phi_x when mapping the shape onto the y-plane
    phi_y[iy] = v * sign[:, None]
    return w, phi_x, phi_y


def modal_damping_matrix(M: np.ndarray, omega: np.ndarray, phi: np.ndarray, ratios: np.ndarray) -> np.ndarray:
    """Physical damping matrix giving modal damping ratios on mass-normalised modes.

    ``D = M Phi diag(2 zeta_i omega_i) Phi^T M`` (Friswell et al. 2010, sec. 2.5):
    it is diagonal, ``2 zeta_i omega_i``, in the modal coordinates of ``Phi``
    and zero on the M-orthogonal complement.
    """
    mp = M @ phi
    return mp @ np.diag(2.0 * ratios * omega) @ mp.T


def support_matrices(rig: RigSpec, n_rotor: int):
    """Stiffness and damping of the linear supports (rotor to ground), ``(n_rotor, n_rotor)``."""
    K = np.zeros((n_rotor, n_rotor))
    D = np.zeros((n_rotor, n_rotor))
    for s in rig.supports:
        sel = node_selector(n_rotor, s.node)
        K += s.stiffness_n_per_m * sel.T @ sel
        D += s.damping_n_s_per_m * sel.T @ sel
    return K, D


def rotor_damping(rig: RigSpec, M: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Rotor modal damping from the rig's ratios on its reference modes.

    Reference modes: the rotor on its linear supports, or, for a rig with
    magnetic bearings, on ``reference_support_stiffness_n_per_m`` springs at
    the AMB nodes (the paper's Fig. 3 setting). Ratio ``i`` applies to the
    ``i``-th mode pair; the default ratio to all further pairs.
    """
    rot = rig.rotor
    if not rot.modal_damping_ratios and rot.default_modal_damping_ratio == 0.0:
        return np.zeros_like(M)
    K_ref = K + reference_support_stiffness(rig, M.shape[0])
    w, px, py = plane_modes(M, K_ref)
    ratios = np.full(len(w), rot.default_modal_damping_ratio)
    n = min(len(w), len(rot.modal_damping_ratios))
    ratios[:n] = rot.modal_damping_ratios[:n]
    return (modal_damping_matrix(M, w, px, ratios) + modal_damping_matrix(M, w, py, ratios))


def rotor_stiffness_update(rig: RigSpec, M: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``K`` with the frequency of reference mode pair ``j`` multiplied by ``a_j`` (``modal_frequency_factors``).

    A spectral stiffness update (Friswell & Mottershead, *Finite Element Model Updating in
    Structural Dynamics*, 1995, Section 7.2): with the mass-normalised reference modes ``phi_j``
    (rotor on the reference supports, :func:`reference_support_stiffness`) at ``omega_j``,
    ``K' = K + sum_j (a_j^2 - 1) omega_j^2 M phi_j phi_j^T M`` (x and y planes). Every ``phi_j`` stays
    a mode, pair ``j`` moves to ``a_j omega_j`` and the others keep their frequencies (``phi`` are
    M-orthogonal); the mass, the gyroscopic matrix and the mode shapes are unchanged. It stands for
    what the beam model gets wrong about one mode (joints, shrink fits, the FRP's stiffness),
    as the paper tunes its model to the measured frequencies (Section 2.4).
    """
    a = np.asarray(rig.rotor.modal_frequency_factors, float)
    if not len(a) or np.all(a == 1.0):
        return K
    w, px, py = plane_modes(M, K + reference_support_stiffness(rig, M.shape[0]))
    n = min(len(a), len(w))
    gain = (a[:n] ** 2 - 1.0) * w[:n] ** 2
    return K + modal_damping_matrix(M, w[:n], px[:, :n], gain / (2.0 * w[:n])) \
        + modal_damping_matrix(M, w[:n], py[:, :n], gain / (2.0 * w[:n]))


def reference_support_stiffness(rig: RigSpec, n_rotor: int) -> np.ndarray:
    """Support stiffness that defines the reference modes: AMB springs or the rig's supports."""
    if rig.is_full:
        K = np.zeros((n_rotor, n_rotor))
        for loc in ("amb_upper", "amb_lower"):
            sel = node_selector(n_rotor, rig.rotor.locations[loc])
            K += rig.reference_support_stiffness_n_per_m * sel.T @ sel
        return K
    return support_matrices(rig, n_rotor)[0]


def _check_finite(rig: RigSpec, part: str, **mats: np.ndarray) -> None:
    """Refuse matrices that overflowed or lost their scale before any eigen-solve sees them.

    Every entry must be finite and below 1e200 in magnitude (a rotor's largest stiffness
    entry is about 1e12 N/m, its largest mass 1e4 kg); the reader's limits keep single
    values inside, this catches combinations that still overflow.
    """
    for name, a in mats.items():
        if not np.all(np.isfinite(a)) or (a.size and np.max(np.abs(a)) > 1e200):
            raise InputError(rig.source, part, f"the {name} matrix assembled from this table is not finite or "
                                               f"beyond 1e200 (largest |entry| {np.nanmax(np.abs(a)):.3g}); check "
                                               "masses, inertias, moduli and lengths for a unit slip")


def build_structure(rig: RigSpec, *, with_stator: bool = True) -> Structure:
    """Rotor (and stator) full-order matrices, without bearings, AMBs or PMSM."""
    Mr, Kr, Gr = rotor_matrices(rig.rotor)
    _check_finite(rig, "rotor", mass=Mr, stiffness=Kr, gyroscopic=Gr)
    Kr = rotor_stiffness_update(rig, Mr, Kr)
    Dr = rotor_damping(rig, Mr, Kr)
    if not with_stator or rig.stator is None:
        return Structure(Mr, Kr, Dr, Gr, Mr.shape[0], np.asarray(rig.rotor.node_z_m), ())
    Ms, Ks, Ds = stator_matrices(rig.stator)
    _check_finite(rig, "stator", mass=Ms, stiffness=Ks, damping=Ds)
    M = sla.block_diag(Mr, Ms)
    K = sla.block_diag(Kr, Ks)
    D = sla.block_diag(Dr, Ds)
    G = sla.block_diag(Gr, np.zeros_like(Ms))
    return Structure(M, K, D, G, Mr.shape[0], np.asarray(rig.rotor.node_z_m),
                     tuple(b.name for b in rig.stator.bodies))
