"""Exact H-infinity norms against closed forms, the LFT of Eq. 10 against python-control, Eq. 19."""
import control
import numpy as np
import pytest
import scipy.linalg as sla

from twin.design.lft import hinf_norm, lft, loop_matrix


@pytest.mark.parametrize("zeta", [0.05, 0.2, 0.5])
def test_second_order_peak_matches_closed_form(zeta):
    # G = wn^2/(s^2 + 2 zeta wn s + wn^2): peak 1/(2 zeta sqrt(1 - zeta^2)) at wn sqrt(1 - 2 zeta^2)
    wn = 2 * np.pi * 100.0
    G = control.ss(control.tf([wn ** 2], [1, 2 * zeta * wn, wn ** 2]))
    g, f = hinf_norm(G)
    assert g == pytest.approx(1 / (2 * zeta * np.sqrt(1 - zeta ** 2)), rel=1e-6)
    assert f == pytest.approx(100.0 * np.sqrt(1 - 2 * zeta ** 2), rel=1e-4)


def test_diagonal_mimo_norm_is_the_largest_channel_and_block_diagonal_identity():
    # ||diag(G1, G2)||_inf = max(||G1||, ||G2||) (paper Eq. 19)
    G1 = control.ss(control.tf([1.0], [1, 0.2, 1]))        # peak 1/(2*0.1*sqrt(1-0.01))
    G2 = control.ss(control.tf([3.0], [1, 1.0]))            # peak 3 at 0
    D = control.append(G1, G2)
    g, _ = hinf_norm(D)
    assert g == pytest.approx(max(1 / (0.2 * np.sqrt(0.99)), 3.0), rel=1e-6)
    assert g == pytest.approx(max(hinf_norm(G1)[0], hinf_norm(G2)[0]), rel=1e-9)


def test_grid_never_exceeds_exact_and_converges():
    G = control.ss(control.tf([1.0, 0.5], [1, 0.02, 4.0]))
    g, f = hinf_norm(G)
    w = 2 * np.pi * np.geomspace(0.01, 10, 2000)
    resp = np.abs(control.frequency_response(G, w).magnitude).ravel()
    assert resp.max() <= g * (1 + 1e-9)
    assert resp.max() > g * 0.95


def test_unstable_closed_loop_is_refused():
    with pytest.raises(ValueError, match="unstable"):
        hinf_norm(control.ss(control.tf([1.0], [1, -1.0])))


def test_lft_matches_python_control_interconnection():
    rng = np.random.default_rng(3)
    n, nw, nu, nz, ny = 6, 3, 2, 4, 2
    A = rng.normal(size=(n, n)) - 4 * np.eye(n)
    B = rng.normal(size=(n, nw + nu))
    C = rng.normal(size=(nz + ny, n))
    D = rng.normal(size=(nz + ny, nw + nu))
    D[nz:, nw:] = 0.0
    P = control.ss(A, B, C, D, inputs=[f"w{i}" for i in range(nw)] + [f"u{i}" for i in range(nu)],
                   outputs=[f"z{i}" for i in range(nz)] + [f"y{i}" for i in range(ny)], name="P")
    Ak = -2 * np.eye(3)
    Bk, Ck, Dk = 0.3 * rng.normal(size=(3, ny)), 0.3 * rng.normal(size=(nu, 3)), 0.1 * rng.normal(size=(nu, ny))
    K = control.ss(Ak, Bk, Ck, Dk, inputs=[f"y{i}" for i in range(ny)], outputs=[f"u{i}" for i in range(nu)],
                   name="K")
    ref = control.interconnect([P, K], inplist=[f"w{i}" for i in range(nw)], outlist=[f"z{i}" for i in range(nz)])
    mine = lft(P, (Ak, Bk, Ck, Dk), nw, nz)
    w = np.array([0.1, 1.0, 7.0, 50.0])
    np.testing.assert_allclose(control.frequency_response(mine, w).frdata, control.frequency_response(ref, w).frdata,
                               rtol=1e-9, atol=1e-12)
    # and Eq. 10 written out at one frequency
    s = 1j * 7.0
    Pj = C @ np.linalg.solve(s * np.eye(n) - A, B) + D
    Kj = Ck @ np.linalg.solve(s * np.eye(3) - Ak, Bk) + Dk
    Pzw, Pzu, Pyw, Pyu = Pj[:nz, :nw], Pj[:nz, nw:], Pj[nz:, :nw], Pj[nz:, nw:]
    G = Pzw + Pzu @ Kj @ np.linalg.solve(np.eye(ny) - Pyu @ Kj, Pyw)
    np.testing.assert_allclose(control.frequency_response(mine, [7.0]).frdata[:, :, 0], G, rtol=1e-9)
    assert np.allclose(np.sort(np.linalg.eigvals(mine.A)),
                       np.sort(np.linalg.eigvals(loop_matrix(A, B[:, nw:], C[nz:], Ak, Bk, Ck, Dk))))
    assert sla.norm(mine.A) > 0


@pytest.fixture(scope="module")
def design_loop():
    """``G_zw`` of the shipped 4.3 A set at 0 rpm on the reference rig (a badly scaled loop of the kind
    AB13DD can fail on) and its peak by a dense scan near it."""
    from pathlib import Path
    from firmware_model.params import load_params
    from twin.design import structure as S
    from twin.design.plant import N_W, N_Z, PlantModel, weighted_plant
    from twin.inputs.rig import load_rig
    root = Path(__file__).resolve().parents[2]
    ps = load_params(root / "firmware_model" / "params" / "opt_ib_4p3.toml")
    theta, st = S.from_params(ps)
    pm = PlantModel(load_rig(root / "scenarios" / "rigs" / "reference.toml"), ps.bias_current_a)
    return lft(weighted_plant(pm, 0.0), S.controller_ss(theta, st), N_W, N_Z)


def _scan_peak(G, f_hz):
    A, (sc, _) = sla.matrix_balance(G.A, permute=False, separate=True)
    B, C = G.B / sc[:, None], G.C * sc[None, :]
    return max(np.linalg.svd(C @ np.linalg.solve(2j * np.pi * f * np.eye(len(A)) - A, B) + G.D,
                             compute_uv=False)[0] for f in f_hz)


def test_a_realisation_ab13dd_fails_on_is_replaced_by_the_next(design_loop, monkeypatch):
    """AB13DD not converging (measured on a 232-state loop with one BLAS thread, the realisation as given
    and the balanced one): the balanced real Schur form answers, with the same peak."""
    import twin.design.lft as L
    g0, f0 = hinf_norm(design_loop)
    real = control.linfnorm
    calls = []

    def failing(sys, tol):
        calls.append(sys.A.shape)
        if len(calls) <= 2:
            raise ArithmeticError("The (periodic) QR (or QZ) algorithm did not converge")
        return real(sys, tol)
    monkeypatch.setattr(L.control, "linfnorm", failing)
    g, f = hinf_norm(design_loop)
    assert len(calls) == 3
    assert g == pytest.approx(g0, rel=1e-6) and f == pytest.approx(f0, rel=1e-3)
    assert _scan_peak(design_loop, f * (1 + np.linspace(-0.01, 0.01, 41))) == pytest.approx(g, rel=1e-5)


def test_a_peak_that_the_loop_does_not_have_is_not_taken(design_loop, monkeypatch):
    """A realisation that lost the transfer function (the unbalanced matrix in Schur form reported 1.167
    and 6.24 where the loop has 0.899) is caught: sigma_max at the returned frequency must be the peak."""
    import twin.design.lft as L
    g0, f0 = hinf_norm(design_loop)
    real = control.linfnorm
    calls = []

    def wrong_first(sys, tol):
        calls.append(1)
        g, w = real(sys, tol)
        return (5.0 * g, w) if len(calls) == 1 else (g, w)
    monkeypatch.setattr(L.control, "linfnorm", wrong_first)
    assert hinf_norm(design_loop)[0] == pytest.approx(g0, rel=1e-6) and len(calls) == 2

    monkeypatch.setattr(L.control, "linfnorm", lambda sys, tol: (5.0 * g0, 2 * np.pi * f0))
    with pytest.raises(ArithmeticError, match="not confirmed"):
        hinf_norm(design_loop)
