"""Timoshenko beam elements against closed-form beam theory."""
import numpy as np
import scipy.linalg as sla
from scipy.optimize import brentq

from twin.rotor import fe
from twin.rotor.structure import plane_modes

E, G_SHEAR, RHO = 2.11e11, 8.12e10, 7810.0


def _beam(length, d_out, d_in, nel):
    elems = []
    for i in range(nel):
        m8, k8, g8 = fe.element_matrices(length / nel, E, G_SHEAR, RHO, d_out, d_in)
        elems.append((i, m8, k8, g8))
    return fe.assemble(elems, [], nel + 1)


def _xplane(M, K):
    n = M.shape[0]
    ix = np.sort(np.r_[np.arange(0, n, 4), np.arange(1, n, 4)])
    return M[np.ix_(ix, ix)], K[np.ix_(ix, ix)]


def test_free_free_slender_beam_matches_euler_bernoulli():
    L, d = 1.0, 0.01  # L/d = 100: shear and rotary inertia negligible
    M, K, _ = _beam(L, d, 0.0, 40)
    w2 = sla.eigh(*(_xplane(M, K)[::-1]), eigvals_only=True)
    f = np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi)
    area, inertia = fe.section_properties(d, 0.0)
    c = np.sqrt(E * inertia / (RHO * area * L**4)) / (2 * np.pi)
    beta_l = np.array([4.730040745, 7.853204624, 10.995607838])
    expected = beta_l**2 * c
    assert np.all(f[:2] < 1e-3 * expected[0])          # two rigid-body modes
    np.testing.assert_allclose(f[2:5], expected, rtol=5e-3)


def test_pinned_pinned_slender_beam_matches_euler_bernoulli():
    L, d, nel = 1.0, 0.01, 40
    M, K, _ = _beam(L, d, 0.0, nel)
    Mx, Kx = _xplane(M, K)
    keep = [i for i in range(Mx.shape[0]) if i not in (0, 2 * nel)]  # x = 0 at both ends
    w2 = sla.eigh(Kx[np.ix_(keep, keep)], Mx[np.ix_(keep, keep)], eigvals_only=True)
    f = np.sqrt(w2[:3]) / (2 * np.pi)
    area, inertia = fe.section_properties(d, 0.0)
    expected = (np.arange(1, 4) * np.pi) ** 2 * np.sqrt(E * inertia / (RHO * area * L**4)) / (2 * np.pi)
    np.testing.assert_allclose(f, expected, rtol=5e-3)


def _timoshenko_pinned(n, L, d_out, d_in):
    """Exact pinned-pinned Timoshenko frequency (Hz) of mode n: lower root of the 2x2 determinant.

    With w = W sin(a z), psi = Psi cos(a z), a = n pi / L:
    (kGA a^2 - rho A w^2)(-EI a^2 - kGA + rho I w^2) + (kGA a)^2 = 0.
    """
    area, inertia = fe.section_properties(d_out, d_in)
    kappa = fe.cowper_shear_factor(E / (2 * G_SHEAR) - 1, d_out, d_in)
    kga = kappa * G_SHEAR * area
    a = n * np.pi / L

    def det(w):
        return (kga * a**2 - RHO * area * w**2) * (-E * inertia * a**2 - kga + RHO * inertia * w**2) + (kga * a) ** 2

    w_eb = a**2 * np.sqrt(E * inertia / (RHO * area))
    return brentq(det, 0.3 * w_eb, 1.0 * w_eb) / (2 * np.pi)


def test_thick_hollow_beam_matches_timoshenko_frequency_equation():
    L, do, di, nel = 0.5, 0.12, 0.06, 60  # L/d ~ 4: shear matters (~10 % below Euler-Bernoulli)
    M, K, _ = _beam(L, do, di, nel)
    Mx, Kx = _xplane(M, K)
    keep = [i for i in range(Mx.shape[0]) if i not in (0, 2 * nel)]
    w2 = sla.eigh(Kx[np.ix_(keep, keep)], Mx[np.ix_(keep, keep)], eigvals_only=True)
    f = np.sqrt(w2[:3]) / (2 * np.pi)
    expected = [_timoshenko_pinned(n, L, do, di) for n in (1, 2, 3)]
    area, inertia = fe.section_properties(do, di)
    f_eb = (np.pi / L) ** 2 * np.sqrt(E * inertia / (RHO * area)) / (2 * np.pi)
    assert expected[0] < 0.95 * f_eb        # the case really tests shear deformation
    np.testing.assert_allclose(f, expected, rtol=5e-3)


def test_gyroscopic_matrix_is_skew_and_mass_stiffness_symmetric():
    M, K, G = _beam(0.6, 0.05, 0.02, 12)
    md, gd = fe.disk_matrices(3.0, 0.02, 0.011)
    M[:4, :4] += md
    G[:4, :4] += gd
    np.testing.assert_allclose(G, -G.T, atol=1e-15)
    np.testing.assert_allclose(M, M.T, atol=1e-15)
    np.testing.assert_allclose(K, K.T, rtol=1e-12, atol=1e-6)
    assert np.abs(G).max() > 0


def test_plane_modes_are_mass_normalised_pairs():
    M, K, _ = _beam(0.6, 0.05, 0.0, 12)
    Ks = K.copy()
    for node in (2, 10):
        for dof in (0, 2):
            Ks[4 * node + dof, 4 * node + dof] += 1e6
    w, px, py = plane_modes(M, Ks)
    np.testing.assert_allclose(px.T @ M @ px, np.eye(len(w)), atol=1e-9)
    np.testing.assert_allclose(py.T @ Ks @ py, np.diag(w**2), rtol=1e-8, atol=1e-3)
    np.testing.assert_allclose(px.T @ M @ py, 0, atol=1e-12)


def test_spinning_disk_splits_forward_up_backward_down():
    """Overhung disk (Ip > Id): forward conical branch rises with speed, backward falls."""
    from twin.analysis.campbell import campbell, state_matrix

    M, K, G = _beam(0.3, 0.03, 0.0, 10)
    md, gd = fe.disk_matrices(5.0, 0.05, 0.03)
    M[-4:, -4:] += md
    G[-4:, -4:] += gd
    n = M.shape[0]
    for node in (0, 4):
        for dof in (0, 2):
            K[4 * node + dof, 4 * node + dof] += 5e6
    cx, cy = np.zeros((11, 2 * n)), np.zeros((11, 2 * n))
    cx[np.arange(11), np.arange(0, n, 4)] = 1.0
    cy[np.arange(11), np.arange(2, n, 4)] = 1.0
    res = campbell(lambda w: state_matrix(M, np.zeros_like(M), K, G, w), [0.0, 500.0, 1000.0], cx, cy,
                   fmax_hz=2000)
    f = res.branches_hz
    wh = res.branch_whirl
    rising = [(b[-1] > b[0] * 1.05) for b in f]
    falling = [(b[-1] < b[0] * 0.95) for b in f]
    assert any(r and w[-1] > 0 for r, w in zip(rising, wh))
    assert any(fl and w[-1] < 0 for fl, w in zip(falling, wh))
    for b, w in zip(f, wh):
        if b[-1] > b[0] * 1.05:
            assert w[-1] > 0, "a rising branch must be forward whirl"


def test_modal_frequency_factors_move_one_mode_pair_and_keep_the_others(tmp_path):
    """rotor.modal_frequency_factors: pair j at a_j times its frequency, every other pair and every shape unchanged.

    Checked against an independent eigen-solve of the updated stiffness on the reference supports
    (scipy's generalised symmetric solver), and the TOML field is range-checked.
    """
    import dataclasses
    from pathlib import Path

    import pytest

    from twin.errors import InputError
    from twin.inputs.rig import load_rig
    from twin.rotor.structure import reference_support_stiffness, rotor_matrices, rotor_stiffness_update

    src = Path(__file__).resolve().parents[1] / "scenarios" / "rigs" / "reference.toml"
    rig = load_rig(src)
    rig = dataclasses.replace(rig, rotor=dataclasses.replace(rig.rotor, modal_frequency_factors=()))
    M, K, _ = rotor_matrices(rig.rotor)
    assert rotor_stiffness_update(rig, M, K) is K          # no factors: the FE model as built
    Kref = reference_support_stiffness(rig, M.shape[0])
    f0, phi0 = sla.eigh(K + Kref, M)
    upd = dataclasses.replace(rig, rotor=dataclasses.replace(rig.rotor, modal_frequency_factors=(1.0, 1.0, 1.1, 1.0, 0.9)))
    K1 = rotor_stiffness_update(upd, M, K)
    np.testing.assert_allclose(K1, K1.T, atol=1e-6 * np.abs(K1).max())
    f1 = sla.eigh(K1 + Kref, M, eigvals_only=True)
    w0, w1 = np.sqrt(np.clip(f0[:14], 0, None)), np.sqrt(np.clip(np.sort(f1)[:14], 0, None))
    # pairs (x and y) in ascending order: pair 3 x1.1, pair 5 x0.9 (900 -> 810 Hz stays between pairs 4 and 6)
    expect = np.repeat([1.0, 1.0, 1.1, 1.0, 0.9, 1.0, 1.0], 2)
    np.testing.assert_allclose(w1, w0 * expect, rtol=1e-9)
    text = src.read_text().replace("modal_frequency_factors = [1.0, 1.0, 1.0, 0.97, 1.1]",
                                   "modal_frequency_factors = [1.0, 3.0]")
    assert text != src.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(InputError, match="modal_frequency_factors"):
        load_rig(bad)
