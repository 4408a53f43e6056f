"""The elastic solid's terms (paper section 4; docs/paper.md): the Jaumann rate (4.8)-(4.10), the
artificial stress (4.12)-(4.13) in 2D and 3D, and the momentum equation (4.11).

The device functions are called through tiny kernels; the solver's two passes (velocity gradient ->
dS/dt, then momentum) on three particles are checked against values computed here in float64 NumPy
from the formulas, with float32 inputs, so only float32 round-off separates them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from sphwarp import Simulation
from sphwarp.core.equations import artificial_stress_2d, artificial_stress_3d, jaumann_stress_rate

EPS = 0.2
SIGMA2 = 10.0 / (7.0 * math.pi)


@wp.kernel
def _art_stress(sig: wp.array(dtype=wp.mat33), rho: float, eps: float, r2: wp.array(dtype=wp.mat33),
                r3: wp.array(dtype=wp.mat33)):  # fmt: skip
    i = wp.tid()
    r2[i] = artificial_stress_2d(sig[i], rho, eps)
    r3[i] = artificial_stress_3d(sig[i], rho, eps)


@wp.kernel
def _jaumann(
    s: wp.array(dtype=wp.mat33), g: wp.array(dtype=wp.mat33), mu: float, out: wp.array(dtype=wp.mat33)
):
    i = wp.tid()
    out[i] = jaumann_stress_rate(s[i], g[i], mu)


def _m33(a: np.ndarray) -> np.ndarray:
    """(N, D, D) -> (N, 3, 3) float32, zero-padded."""
    out = np.zeros((len(a), 3, 3), dtype=np.float32)
    d = a.shape[1]
    out[:, :d, :d] = a
    return out


def art_stress_both(sig: np.ndarray, rho: float = 1.3, eps: float = EPS) -> tuple[np.ndarray, np.ndarray]:
    """artificial_stress_2d and artificial_stress_3d of (N, D, D) stresses, as (N, 3, 3)."""
    s = wp.array(_m33(sig), dtype=wp.mat33, device="cpu")
    r2 = wp.zeros(len(sig), dtype=wp.mat33, device="cpu")
    r3 = wp.zeros(len(sig), dtype=wp.mat33, device="cpu")
    wp.launch(_art_stress, len(sig), inputs=[s, rho, eps, r2, r3], device="cpu")
    return r2.numpy(), r3.numpy()


def art_stress(sig2: np.ndarray, rho: float = 1.3, eps: float = EPS):
    r2, r3 = art_stress_both(sig2, rho, eps)
    return r2[:, :2, :2], r3[:, :2, :2]


def art_stress_reference(sig: np.ndarray, rho: float, eps: float) -> np.ndarray:
    """(4.12), (4.13): in sigma's principal frame R'^ii = -eps sigma'^ii / rho^2 where sigma'^ii > 0,
    else 0; rotated back (NumPy eigh, float64)."""
    lam, q = np.linalg.eigh(sig.astype(np.float64))
    return q @ np.diag(np.where(lam > 0.0, -eps * lam / rho**2, 0.0)) @ q.T


def rot(th: float) -> np.ndarray:
    return np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def test_artificial_stress_tension_aligned_with_x():
    rho = 1.3
    sig = np.array([[[0.03, 0.0], [0.0, 0.01]], [[0.01, 0.0], [0.0, 0.05]]])
    for r in art_stress(sig, rho):
        np.testing.assert_allclose(r, -EPS * sig / rho**2, rtol=1e-5, atol=1e-9)


def test_artificial_stress_compression_gives_zero_and_mixed_keeps_tension():
    sig = np.array([[[-0.03, 0.0], [0.0, -0.01]], [[0.02, 0.0], [0.0, -0.04]]])
    for r in art_stress(sig, 1.0):
        np.testing.assert_allclose(r[0], 0.0, atol=1e-9)
        np.testing.assert_allclose(r[1], [[-EPS * 0.02, 0.0], [0.0, 0.0]], rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("th", [0.3, 1.1, -0.7, np.pi / 4, np.pi / 2])
def test_artificial_stress_rotates_with_the_stress(th):
    """R(Q sigma Q^T) = Q R(sigma) Q^T for tension/tension, tension/compression, compression."""
    base = np.array([[[0.03, 0.0], [0.0, 0.01]], [[0.02, 0.0], [0.0, -0.04]], [[-0.02, 0.0], [0.0, -0.01]]])
    q = rot(th)
    rotated = np.einsum("ij,njk,lk->nil", q, base, q)
    r_base = art_stress(base)[0]
    for r in art_stress(rotated):
        np.testing.assert_allclose(r, np.einsum("ij,njk,lk->nil", q, r_base, q), atol=2e-7)


def test_artificial_stress_3d_out_of_plane_tension():
    """3D: principal stresses (0.03, -0.02, 0.05) in a frame tilted out of the x-y plane, so the
    z axis carries tension: R = Q diag(-eps 0.03, 0, -eps 0.05)/rho^2 Q^T, all nine components."""
    rng = np.random.default_rng(11)
    rho = 1.1
    cases = []
    for principal in ([0.03, -0.02, 0.05], [-0.01, -0.03, 0.04], [0.02, 0.01, 0.03], [-0.02, -0.01, -0.03]):
        q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        cases.append(q @ np.diag(principal) @ q.T)
    cases.append(np.diag([0.0, 0.0, 0.04]))  # pure out-of-plane tension, no in-plane stress
    sig = np.array(cases)
    _, r3 = art_stress_both(sig, rho)
    for k, s in enumerate(sig):
        expected = art_stress_reference(np.asarray(s, dtype=np.float32), rho, EPS)
        # eig3 in float32: eigenvectors to ~1e-6, so 2e-5 of the largest R (eps 0.05 / rho^2)
        np.testing.assert_allclose(r3[k], expected, rtol=0, atol=2e-5 * EPS * 0.05 / rho**2)
    assert r3[-1, 2, 2] == pytest.approx(-EPS * 0.04 / rho**2, rel=1e-6)
    assert np.abs(r3[-1, :2, :2]).max() < 1e-9


def jaumann(s: np.ndarray, g: np.ndarray, mu: float) -> np.ndarray:
    sa = wp.array(_m33(s), dtype=wp.mat33, device="cpu")
    ga = wp.array(_m33(g), dtype=wp.mat33, device="cpu")
    out = wp.zeros(len(s), dtype=wp.mat33, device="cpu")
    wp.launch(_jaumann, len(s), inputs=[sa, ga, mu, out], device="cpu")
    return out.numpy()


def jaumann_reference(s: np.ndarray, g: np.ndarray, mu: float) -> np.ndarray:
    """(4.8)-(4.10) with 3x3 tensors: 2 mu (eps_dot - delta tr(eps_dot)/3) + S Omega^T + Omega S."""
    e = 0.5 * (g + g.T)
    om = 0.5 * (g - g.T)
    return 2.0 * mu * (e - np.trace(e) / 3.0 * np.eye(3)) + s @ om.T + om @ s


def test_jaumann_rate_dilatation_and_rotation():
    """A velocity gradient with trace (dilatation), shear and spin on a stressed element: every
    component of (4.8), including dS^zz = -2 mu tr/3 of the plane-strain trace."""
    g = np.array([[[0.03, 0.012, 0.0], [-0.02, 0.05, 0.0], [0.0, 0.0, 0.0]]])
    s = np.array([[[0.02, 0.013, 0.0], [0.013, -0.01, 0.0], [0.0, 0.0, -0.01]]])
    out = jaumann(s, g, 0.22)
    expected = jaumann_reference(s[0].astype(np.float32), g[0].astype(np.float32), 0.22)
    np.testing.assert_allclose(out[0], expected, rtol=0, atol=2e-6 * np.abs(expected).max())
    assert expected[2, 2] == pytest.approx(-2 * 0.22 * 0.08 / 3 + 0.0)  # S^zz has no spin share


def test_jaumann_rigid_rotation_keeps_norm_and_rotates_stress():
    """dS/dt for v = omega x r: |S| stays constant and S(t) = Q(t) S0 Q(t)^T (RK4 on (4.8))."""
    w = 0.7
    g = np.array([[[0.0, -w], [w, 0.0]]])  # dv^i/dx^j of v = (-w y, w x)
    s0 = np.array([[[0.02, 0.013], [0.013, -0.02]]])
    s = s0.copy()
    dt, steps = 0.01, 200
    for _ in range(steps):
        k1 = jaumann(s, g, 0.22)[:, :2, :2]
        k2 = jaumann(s + 0.5 * dt * k1, g, 0.22)[:, :2, :2]
        k3 = jaumann(s + 0.5 * dt * k2, g, 0.22)[:, :2, :2]
        k4 = jaumann(s + dt * k3, g, 0.22)[:, :2, :2]
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    q = rot(w * dt * steps)
    np.testing.assert_allclose(np.linalg.norm(s), np.linalg.norm(s0), rtol=1e-5)
    np.testing.assert_allclose(s[0], q @ s0[0] @ q.T, atol=1e-6)
    assert np.abs(s[0] - s0[0]).max() > 0.01  # it did rotate (by 1.4 rad)


# -- the SPH velocity gradient of linear fields on a 21 x 21 lattice (the interior) ---------------


def _lattice(mu=0.22):
    over = {"solid": True, "eos": "linear", "mu": mu, "rho_init": 1.0, "alpha": 0.0, "beta": 0.0,
            "eps": 0.0, "nx": 21, "ny": 21, "h_over_dp": 1.5}  # fmt: skip
    return Simulation.from_scene("lattice", over, device="cpu")


def _rates(sim, v, S=None):
    sim.set_state(v=v, S=S)
    ds = sim.derivatives()["dSdt"]
    inner = np.all(np.abs(sim.positions()) < 6.0, axis=1)  # > 2h from the free edges
    return ds[inner], inner


def test_pure_shear_stress_rate_is_two_mu_strain_rate():
    sim = _lattice()
    x = sim.positions()
    gam = 0.01
    ds, _ = _rates(sim, np.stack([gam * x[:, 0], -gam * x[:, 1]], axis=1))
    # The SPH gradient of a linear field on this lattice is exact to 0.67 % (sum_b V_b x_ba (x) grad W
    # = 1.0067 I for the cubic spline at h = 1.5 dp): tolerance 1 %.
    expected = 2 * 0.22 * np.diag([gam, -gam])
    np.testing.assert_allclose(ds, np.broadcast_to(expected, ds.shape), atol=1e-2 * 2 * 0.22 * gam)
    # simple shear v = (gam y, 0): strain rate gam/2 off-diagonal, trace 0
    ds, _ = _rates(sim, np.stack([gam * x[:, 1], 0 * x[:, 1]], axis=1))
    np.testing.assert_allclose(ds[:, 0, 1], 0.22 * gam, rtol=1e-2)
    np.testing.assert_allclose(ds[:, 0, 0], 0.0, atol=1e-2 * 0.22 * gam)


def test_dilatation_stress_rate_is_deviatoric():
    """Uniform expansion v = gam x: eps_dot = gam I (2D), tr = 2 gam, so dS/dt = 2 mu gam (1 - 2/3) I
    in plane (and -4 mu gam / 3 out of plane): the 1/3 of (4.8), not 1/2 (which would give 0)."""
    sim = _lattice()
    gam = 0.01
    ds, _ = _rates(sim, gam * sim.positions())
    expected = 2 * 0.22 * gam / 3.0 * np.eye(2)
    np.testing.assert_allclose(ds, np.broadcast_to(expected, ds.shape), atol=1e-2 * 2 * 0.22 * gam)


def test_rigid_rotation_stress_rate_is_the_jaumann_rotation():
    sim = _lattice()
    x = sim.positions()
    w = 0.05
    s0 = np.array([[0.02, 0.013], [0.013, -0.02]])
    ds, _ = _rates(sim, np.stack([-w * x[:, 1], w * x[:, 0]], axis=1), np.broadcast_to(s0, (sim.n, 2, 2)))
    om = np.array([[0.0, -w], [w, 0.0]])
    expected = om @ s0 - s0 @ om  # S Omega^T + Omega S; no strain rate
    np.testing.assert_allclose(
        ds[:, :2, :2], np.broadcast_to(expected, (len(ds), 2, 2)), atol=1e-2 * 0.05 * 0.04
    )
    np.testing.assert_allclose(np.einsum("nij,ij->n", ds[:, :2, :2], s0), 0.0, atol=1e-7)  # d|S|^2/dt = 0


# -- the solver's passes on three particles -----------------------------------------------------
X3 = np.array([[0.0, 0.0], [0.9, 0.35], [-0.3, 1.05]], dtype=np.float32)
M3 = np.array([0.9, 1.2, 1.05], dtype=np.float32)
RHO3 = np.array([1.02, 0.97, 1.01], dtype=np.float32)
A_GRAD = np.array([[0.03, 0.012], [-0.02, 0.05]])  # dv^i/dx^j: trace 0.08, shear and spin
S3 = np.array(
    [[[0.02, 0.013], [0.013, -0.01]], [[-0.015, 0.004], [0.004, 0.03]], [[0.01, -0.02], [-0.02, 0.005]]],
    dtype=np.float32,
)


def three_solid(eps: float = 0.0, mu: float = 0.22, alpha: float = 0.0, half: bool = True):
    """Three particles of unequal mass and density; ``half``: each pair once (b's shares by
    symmetry, the CPU's default), else every pair from both sides (as on a GPU)."""
    over = {"solid": True, "eos": "linear", "mu": mu, "alpha": alpha, "beta": 0.0, "eps": eps,
            "nx": 3, "ny": 1, "h_over_dp": 1.3}  # fmt: skip
    sim = Simulation.from_scene("lattice", over, device="cpu", half_lists=half)
    assert sim.rhs.features.half == half
    # a linear field plus a kick towards particle 0 for particle 1: pairs approach and recede
    kick = np.array([[0.0, 0.0], [-0.04, -0.01], [0.0, 0.0]])
    v = (X3.astype(np.float64) @ A_GRAD.T + np.array([0.01, -0.02]) + kick).astype(np.float32)
    sim.set_state(x=X3, v=v, rho=RHO3, m=M3, S=S3)
    return sim, v.astype(np.float64)


def _kernel_grads(h: float = 1.3):
    """grad_a W_ab (2D cubic spline) and W_ab for every pair of X3, float64."""
    x = X3.astype(np.float64)
    grad = np.zeros((3, 3, 2))
    wab = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            if a == b:
                continue
            r_ab = x[a] - x[b]
            r = np.linalg.norm(r_ab)
            q = r / h
            assert q < 2.0
            d = -3.0 * q + 2.25 * q**2 if q < 1.0 else -0.75 * (2.0 - q) ** 2
            f = 1.0 - 1.5 * q**2 + 0.75 * q**3 if q < 1.0 else 0.25 * (2.0 - q) ** 3
            grad[a, b] = SIGMA2 / h**3 * d * r_ab / r
            wab[a, b] = SIGMA2 / h**2 * f
    return grad, wab


@pytest.mark.parametrize("half", [True, False])
def test_solver_stress_rate_on_three_particles(half):
    """dS/dt = 2 mu (eps_dot - delta tr/3) + S Omega^T + Omega S (4.8)-(4.10) with the SPH gradient
    (dv^i/dx^j)_a = sum_b m_b/rho_b (v_b - v_a)^i dW_ab/dx_a^j of a field with nonzero trace.
    Half lists: b's term comes from the pair (a, b) as -(m_a/rho_a) v_ab (x) grad_a W_ab."""
    sim, v = three_solid(half=half)
    ds = sim.derivatives()["dSdt"]
    grad, _ = _kernel_grads()
    m, rho = M3.astype(np.float64), RHO3.astype(np.float64)
    for a in range(3):
        g = np.zeros((3, 3))
        for b in range(3):
            if b != a:
                g[:2, :2] += m[b] / rho[b] * np.outer(v[b] - v[a], grad[a, b])
        s = np.zeros((3, 3))
        s[:2, :2] = S3[a]
        expected = jaumann_reference(s, g, 0.22)[:2, :2]
        atol = 2e-6 * np.abs(expected).max()
        np.testing.assert_allclose(ds[a], expected, rtol=0, atol=atol)
        # the volumetric part matters: tr/2 in place of tr/3 would be 100 tolerances off
        assert 2 * 0.22 * abs(np.trace(g)) * (1 / 2 - 1 / 3) > 100 * atol


@pytest.mark.parametrize("half", [True, False])
@pytest.mark.parametrize("eps", [0.0, 0.2])
def test_solver_solid_momentum_on_three_particles(eps, half):
    """(4.11): dv_a/dt = sum_b m_b (sigma_a/rho_a^2 + sigma_b/rho_b^2 - Pi_ab I
    + f^n (R_a + R_b)) grad_a W_ab with sigma = -P I + S (4.6), P = c0^2 (rho - rho0) (4.7), R the
    artificial stress (4.12) (2D), f = W(r)/W(dp), n = 4; Pi_ab on approaching pairs.  Half lists:
    b's share is -(m_a/m_b) times a's (the pair term is antisymmetric)."""
    alpha, h = 1.0, 1.3
    sim, v = three_solid(eps=eps, alpha=alpha, half=half)
    dvdt = sim.derivatives()["dvdt"]
    grad, wab = _kernel_grads()
    x, m, rho = X3.astype(np.float64), M3.astype(np.float64), RHO3.astype(np.float64)
    p = rho - 1.0
    sig = [S3[a].astype(np.float64) - p[a] * np.eye(2) for a in range(3)]
    R = [art_stress_reference(sig[a], rho[a], eps) for a in range(3)]
    q = 1.0 / h  # W(dp) at dp = 1: q < 1, the spline's inner branch
    w_dp = SIGMA2 / h**2 * (1.0 - 1.5 * q**2 + 0.75 * q**3)
    expected = np.zeros((3, 2))
    n_visc = 0
    for a in range(3):
        for b in range(3):
            if b == a:
                continue
            t = sig[a] / rho[a] ** 2 + sig[b] / rho[b] ** 2 + (wab[a, b] / w_dp) ** 4 * (R[a] + R[b])
            r_ab, v_ab = x[a] - x[b], v[a] - v[b]
            if v_ab @ r_ab < 0.0:
                n_visc += 1
                mu = h * (v_ab @ r_ab) / (r_ab @ r_ab + 0.01 * h * h)
                t -= (-alpha * 1.0 * mu) / (0.5 * (rho[a] + rho[b])) * np.eye(2)
            expected[a] += m[b] * t @ grad[a, b]
    assert 0 < n_visc < 6  # some pairs approach, some recede
    if eps > 0.0:
        assert max(np.abs(r).max() for r in R) > 0.0  # some principal stress is tensile
    np.testing.assert_allclose(dvdt, expected, rtol=0, atol=2e-6 * np.abs(expected).max())
