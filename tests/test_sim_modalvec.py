"""The modal state's vector products give the bits of their plain loops (twin.sim.modalvec)."""
import numpy as np
import pytest
from numba import njit

from twin.sim.modalvec import advance, advance_loop, project, project_loop


@njit(cache=False)
def _project_18(czr, czi, zr, zi, y):
    project(czr, czi, zr, zi, y, 18)


@njit(cache=False)
def _project_7(czr, czi, zr, zi, y):
    project(czr, czi, zr, zi, y, 7)


@njit(cache=False)
def _advance_6(lr, li, bzr, bzi, zr, zi, u):
    advance(lr, li, bzr, bzi, zr, zi, (0, 1, 2, 3, 10, 11), (u[0], u[1], u[2], u[3], u[4], u[5]))


@pytest.mark.parametrize("n", [28, 7, 1])
def test_project_same_bits_as_the_loop(n):
    rng = np.random.default_rng(n)
    czr, czi = rng.normal(size=(2, n, 24)) * 10.0 ** rng.integers(-6, 6, size=(2, n, 24))
    zr, zi = rng.normal(size=(2, n))
    for fn, nrows in ((_project_18, 18), (_project_7, 7)):
        y_vec = np.full(24, 7.0)
        y_ref = np.full(24, 7.0)
        fn(czr, czi, zr, zi, y_vec)
        project_loop(czr, czi, zr, zi, y_ref, nrows)
        assert np.array_equal(y_vec, y_ref)
        assert np.all(y_vec[nrows:] == 7.0)      # the rows past nrows are left as they were
        # and it is the projection: against numpy's complex product
        expect = ((czr + 1j * czi).T @ (zr + 1j * zi)).real[:nrows]
        assert np.allclose(y_vec[:nrows], expect, rtol=1e-12, atol=1e-9 * np.abs(czr).max())


@pytest.mark.parametrize("n", [28, 30, 3])
def test_advance_same_bits_as_the_loop(n):
    rng = np.random.default_rng(100 + n)
    lam = np.exp((-50.0 + 1j * rng.uniform(-3e3, 3e3, n)) * 25e-6)
    lr, li = np.ascontiguousarray(lam.real), np.ascontiguousarray(lam.imag)
    bzr, bzi = rng.normal(size=(2, 14, n))
    u = rng.normal(size=6) * 100.0
    z_vec = [rng.normal(size=n), rng.normal(size=n)]
    z_ref = [z_vec[0].copy(), z_vec[1].copy()]
    expect = lam * (z_ref[0] + 1j * z_ref[1]) + (bzr + 1j * bzi)[[0, 1, 2, 3, 10, 11]].T @ u
    for _ in range(50):
        _advance_6(lr, li, bzr, bzi, z_vec[0], z_vec[1], u)
        advance_loop(lr, li, bzr, bzi, z_ref[0], z_ref[1], np.array([0, 1, 2, 3, 10, 11]), u)
        if _ == 0:
            assert np.allclose(z_vec[0] + 1j * z_vec[1], expect, rtol=1e-12, atol=1e-12)
    assert np.array_equal(z_vec[0], z_ref[0]) and np.array_equal(z_vec[1], z_ref[1])


def test_strided_arrays_are_refused():
    """The vector loads read consecutive doubles: a strided view must not compile."""
    lam = np.exp(1j * np.arange(8.0))
    z = [np.zeros(8), np.zeros(8)]
    with pytest.raises(Exception, match="advance"):
        _advance_6(lam.real, lam.imag, np.zeros((14, 8)), np.zeros((14, 8)), z[0], z[1], np.zeros(6))
