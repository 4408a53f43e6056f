"""Elastic solid (paper section 4; SPEC sections 3 and 8): Jaumann rate, artificial stress, rings.

Unit tests call the device functions of :mod:`sphwarp.core.equations` through small kernels, and the
solver's first pass (SPH velocity gradient -> dS/dt) on a lattice in a prescribed velocity field.
The ring collisions run at dp = 0.2 (half the paper's resolution, 1096 particles) to keep CI short;
the full-resolution numbers are in the README.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from sphwarp import Simulation
from sphwarp.analysis import rings as rm
from sphwarp.core.equations import artificial_stress_2d, artificial_stress_3d, jaumann_stress_rate

EPS = 0.2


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


def _m33(a2: np.ndarray) -> np.ndarray:
    out = np.zeros((len(a2), 3, 3), dtype=np.float32)
    out[:, :2, :2] = a2
    return out


def art_stress(sig2: np.ndarray, rho: float = 1.3, eps: float = EPS):
    sig = wp.array(_m33(sig2), dtype=wp.mat33, device="cpu")
    r2 = wp.zeros(len(sig2), dtype=wp.mat33, device="cpu")
    r3 = wp.zeros(len(sig2), dtype=wp.mat33, device="cpu")
    wp.launch(_art_stress, len(sig2), inputs=[sig, rho, eps, r2, r3], device="cpu")
    return r2.numpy()[:, :2, :2], r3.numpy()[:, :2, :2]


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


def jaumann(s2: np.ndarray, g2: np.ndarray, mu: float) -> np.ndarray:
    s = wp.array(_m33(s2), dtype=wp.mat33, device="cpu")
    g = wp.array(_m33(g2), dtype=wp.mat33, device="cpu")
    out = wp.zeros(len(s2), dtype=wp.mat33, device="cpu")
    wp.launch(_jaumann, len(s2), inputs=[s, g, mu, out], device="cpu")
    return out.numpy()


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


def _lattice(mu=0.22):
    over = {"solid": True, "eos": "linear", "mu": mu, "rho_init": 1.0, "alpha": 0.0, "beta": 0.0,
            "eps": 0.0, "nx": 21, "ny": 21, "h_over_dp": 1.5}  # fmt: skip
    return Simulation.from_scene("lattice", over, device="cpu")


def _rates(sim, v, S=None):
    sim.set_state(v=v, S=S)
    b = sim.state
    sim.evaluate(b.x, b.v, b.rho, b.F0, b.D0, b.W0, b.S, b.dS0)
    ds = sim._host(b.dS0)
    inner = np.all(np.abs(sim.positions()) < 6.0, axis=1)  # > 2h from the free edges
    return ds[inner], inner


def test_pure_shear_stress_rate_is_two_mu_strain_rate():
    sim = _lattice()
    x = sim.positions()
    gam = 0.01
    ds, _ = _rates(sim, np.stack([gam * x[:, 0], -gam * x[:, 1]], axis=1))
    # The SPH gradient of a linear field on this lattice is exact to 0.67 % (sum_b V_b x_ba (x) grad W
    # = 1.0067 I for the cubic spline at h = 1.5 dp): tolerance 1 %.
    expected = 2 * 0.22 * np.diag([gam, -gam, 0.0])
    np.testing.assert_allclose(ds, np.broadcast_to(expected, ds.shape), atol=1e-2 * 2 * 0.22 * gam)
    # simple shear v = (gam y, 0): strain rate gam/2 off-diagonal, trace 0
    ds, _ = _rates(sim, np.stack([gam * x[:, 1], 0 * x[:, 1]], axis=1))
    np.testing.assert_allclose(ds[:, 0, 1], 0.22 * gam, rtol=1e-2)
    np.testing.assert_allclose(ds[:, 0, 0], 0.0, atol=1e-2 * 0.22 * gam)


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


# -- colliding rings (SPEC section 8) at the paper's resolution, to just past maximum compression --
# Fracture needs the paper's dp = 0.1: at dp = 0.125-0.2 the eps = 0 rings only shed single
# particles by t = 90.  At dp = 0.1 the eps = 0 rings break into pieces at t ~ 69 (maximum
# compression of the bouncing eps = 0.2 case: t = 69.5), so the runs stop at T_RINGS.
T_RINGS = 76.0
_RINGS: dict = {}


def rings_run(eps: float) -> dict:
    """Rings scene for ``eps`` to T_RINGS: pieces per ring and CoM x-velocities every time unit."""
    if eps in _RINGS:
        return _RINGS[eps]
    sim = Simulation.from_scene("rings", {"eps": eps, "t_end": T_RINGS}, device="cpu", threads=2)
    body, m = sim.body, sim.masses()
    rec: dict = {"t": [], "pieces": [], "vcom": []}

    def record(s):
        x, v = s.positions(), s.velocities()
        rec["t"].append(s.t)
        sizes = [rm.fragments(x[body == k], 1.5 * s.config.dp) for k in (0, 1)]
        rec["pieces"].append([int(np.sum(z >= rm.MIN_PIECE)) for z in sizes])
        rec["vcom"].append([float(np.average(v[body == k, 0], weights=m[body == k])) for k in (0, 1)])

    sim.run(every=50, callback=record)
    out = {k: np.array(val) for k, val in rec.items()}
    out["finite"] = bool(np.all(np.isfinite(sim.velocities())) and np.all(np.isfinite(sim.stresses())))
    _RINGS[eps] = out
    return out


def test_rings_eps0_fracture_near_maximum_compression(report):
    r = rings_run(0.0)
    broken = r["pieces"].max(axis=1) > 1
    assert broken.any(), "eps = 0: no ring broke into more than one piece"
    t_break = r["t"][np.argmax(broken)]
    report["rings eps=0 first fracture t (dp=0.1)"] = t_break
    assert 55.0 <= t_break <= T_RINGS  # near maximum compression (t ~ 70), not at first contact


def test_rings_eps02_bounce_in_one_piece(report):
    r = rings_run(0.2)
    assert r["finite"]
    assert np.all(r["pieces"] == 1), "eps = 0.2: a ring broke"
    v0, v1 = r["vcom"][:, 0], r["vcom"][:, 1]
    assert v0[0] > 0.05 and v1[0] < -0.05
    report["rings eps=0.2 CoM velocity at t=76"] = v0[-1]
    assert v0[-1] < 0.0 and v1[-1] > 0.0, "eps = 0.2: the centre-of-mass velocities did not reverse"


def test_fragment_and_gap_metrics_on_known_sets():
    """Components of a chain, a separate cluster and a lone particle; the exact gap of two sets."""
    from sphwarp.analysis import rings as rm

    chain = np.stack([np.arange(30) * 0.1, np.zeros(30)], axis=1)  # links of 0.1: one component
    cluster = np.array([[5.0, 5.0], [5.05, 5.0], [5.0, 5.05]])
    lone = np.array([[-3.0, 2.0]])
    x = np.concatenate([chain, cluster, lone])
    sizes = rm.fragment_sizes(x, [0.099, 0.15])
    assert sizes[0.15].tolist() == [30, 3, 1]
    assert sizes[0.099].tolist()[:2] == [3, 1] and len(sizes[0.099]) == 32  # chain links break
    # only the 30-particle chain is a piece (>= MIN_PIECE): the cluster and the lone one are strays
    pieces = rm.in_pieces(rm.fragment_labels(x, [0.15])[0.15])
    assert pieces.tolist() == [True] * 30 + [False] * 4
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([[4.0, 3.0], [1.5, 2.0], [9.0, 0.0]])
    assert rm.min_gap(a, b) == pytest.approx(np.hypot(0.5, 2.0))
    # touching float32 sets whose defining pair sits exactly on the strip bounds
    a32 = np.array([[-0.05619969, 0.0], [-1.0, 0.0]], dtype=np.float32)
    b32 = np.array([[0.056199685, 0.0], [1.0, 0.0]], dtype=np.float32)
    assert rm.min_gap(a32, b32) == pytest.approx(0.05619969 + 0.056199685, rel=1e-6)
    # the cell search is exact: against all pairs, for apart, touching and interleaved sets
    rng = np.random.default_rng(4)
    for shift in ([3.0, 0.0], [1.02, 0.3], [0.0, 0.0], [-2.0, 1.5]):
        a = rng.random((300, 2)) * [1.0, 2.0]
        b = rng.random((200, 2)) * [1.5, 0.5] + shift
        brute = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min()
        assert rm.min_gap(a, b) == pytest.approx(brute, rel=1e-12)
