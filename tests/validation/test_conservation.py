"""Conservation laws of the SPH equations and independence of Simulation objects.

The momentum equation (2.1) with (2.4) and Pi_ab is pairwise antisymmetric (symmetric
coefficient times grad_a W_ab = -grad_b W_ba), so sum_a m_a v_a changes only through the body
force; the XSPH correction (4.14) is antisymmetric too, so the centre of mass moves with the total
momentum.  Both hold to float32 round-off, which these tests bound far below any real defect.
"""

from __future__ import annotations

import numpy as np
import pytest

STEPS = 100


def random_blob(make_sim, overrides: dict, seed: int = 5):
    """The disk with 30 % random displacement and a random velocity field (net drift + rotation)."""
    sim = make_sim("disk", {"noise": 0.3, "seed": 3, **overrides})
    rng = np.random.default_rng(seed)
    x = sim.initial.x
    v = np.array([0.05, -0.03]) + 0.05 * rng.standard_normal((sim.n, 2))
    v[:, 0] += -2.0 * x[:, 1]
    v[:, 1] += 2.0 * x[:, 0]
    sim.set_state(v=v)
    return sim


def momentum(sim):
    m = sim.masses().astype(np.float64)
    v = sim.velocities().astype(np.float64)
    return (m[:, None] * v).sum(axis=0), float((m * np.linalg.norm(v, axis=1)).sum())


def centre_of_mass(sim):
    m = sim.masses().astype(np.float64)
    return (m[:, None] * sim.positions().astype(np.float64)).sum(axis=0) / m.sum()


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("plain", {}),
        ("eps0", {"eps": 0.0}),
        ("pos_rule+xsph+g", {"pos_rule": True, "xsph": True, "g": [0.3, -1.0]}),
    ],
)
def test_linear_momentum(make_sim, report, name, overrides):
    sim = random_blob(make_sim, overrides)
    m = sim.masses().astype(np.float64)
    g = np.asarray(sim.config.g, dtype=np.float64)
    p0, s0 = momentum(sim)
    x0 = centre_of_mass(sim)
    v0 = sim.velocities().copy()
    sim.run(steps=STEPS)
    p1, _ = momentum(sim)
    t = sim.t
    # the internal forces really acted: velocities changed by a sizeable fraction
    dv = np.abs(sim.velocities() - v0 - g * t).max()
    assert dv > 0.05 * np.abs(v0).max()
    expected = p0 + m.sum() * g * t
    err = float(np.abs(p1 - expected).max() / s0)
    report[f"momentum rel. error, blob {name}, {STEPS} steps"] = err
    assert err <= 1e-6
    # centre of mass: X(t) = X0 + (P0/M) t + g t^2/2 (exact for pairwise-antisymmetric terms)
    x1 = centre_of_mass(sim)
    disp = p0 / m.sum() * t + 0.5 * g * t**2
    com_err = float(np.abs(x1 - x0 - disp).max() / np.abs(disp).max())
    report[f"centre-of-mass rel. error, blob {name}, {STEPS} steps"] = com_err
    assert com_err <= 1e-4


def test_galilean_invariance(make_sim):
    """A uniform velocity (v_ab = 0 for every pair) leaves d rho/dt = 0 (3.2) and the accelerations
    exactly as at rest (viscosity sees only v_ab)."""
    sim = make_sim("disk", {"noise": 0.3, "seed": 3})
    v = np.zeros((sim.n, 2))
    v[:, 0], v[:, 1] = 0.3, -0.2  # Galilean boost: v_ab = 0 for every pair
    sim.set_state(v=v)
    boosted = sim.derivatives()
    assert np.abs(boosted["drhodt"]).max() == 0.0
    sim.set_state(v=np.zeros((sim.n, 2)))
    at_rest = sim.derivatives()
    np.testing.assert_array_equal(boosted["dvdt"], at_rest["dvdt"])
    assert np.abs(boosted["dvdt"]).max() > 0.0


def _state(sim):
    return sim.positions().copy(), sim.velocities().copy(), sim.densities().copy()


def test_simulations_do_not_interfere(make_sim):
    """Interleaved steps of several Simulation objects in one process: equal configs give identical
    arrays, a different eps gives different ones, and a solo run reproduces the interleaved one."""
    a = make_sim("expansion_1d", {"eps": 0.2})
    b = make_sim("expansion_1d", {"eps": 0.2})
    c = make_sim("expansion_1d", {"eps": 0.0})
    d = make_sim("disk", {"noise": 0.2})  # another dimension, grid and kernel variant in between
    for _ in range(60):
        for s in (a, d, c, b):
            s.step()
    for u, w in zip(_state(a), _state(b), strict=True):
        np.testing.assert_array_equal(u, w)
    assert a.h == b.h and a.t == b.t
    assert any(np.abs(u - w).max() > 0.0 for u, w in zip(_state(a), _state(c), strict=True))
    solo = make_sim("expansion_1d", {"eps": 0.2})
    solo.run(steps=60)
    for u, w in zip(_state(a), _state(solo), strict=True):
        np.testing.assert_array_equal(u, w)
    d_solo = make_sim("disk", {"noise": 0.2})
    d_solo.run(steps=60)
    for u, w in zip(_state(d), _state(d_solo), strict=True):
        np.testing.assert_array_equal(u, w)
    # reset() returns to the initial state exactly
    a.reset()
    np.testing.assert_array_equal(a.positions(), a.initial.x.astype(np.float32))
    assert a.t == 0.0 and a.step_count == 0


def _initial_rhs(make_sim, overrides):
    return make_sim("disk", {"noise": 0.3, "seed": 3, **overrides}).derivatives()["dvdt"]


def test_tensile_exponent_variants(make_sim):
    """Whole n compiles f^n as products, other n use pow: both give the same forces, and kernels
    for different n coexist in one process (each n gets its own product count)."""
    forces = {n: _initial_rhs(make_sim, {"n": n}) for n in (2.0, 4.0, 6.0)}
    scale = np.abs(forces[4.0]).max()
    for n, f_int in forces.items():
        f_pow = _initial_rhs(make_sim, {"n": n * (1.0 + 1e-7)})  # not whole: the pow path
        np.testing.assert_allclose(f_int, f_pow, rtol=0, atol=1e-5 * scale, err_msg=f"n = {n}")
    # n matters at this state (P < 0 everywhere: the artificial pressure is on), so a mix-up shows
    assert np.abs(forces[2.0] - forces[4.0]).max() > 1e-2 * scale
    assert np.abs(forces[6.0] - forces[4.0]).max() > 1e-2 * scale


@pytest.mark.parametrize(("integrator", "pc_evals"), [("paper_pc", 2), ("paper_pc", 1), ("leapfrog", 2)])
def test_cell_sort_is_transparent(make_sim, integrator, pc_evals):
    """Sorting the device arrays by grid cell (every step here) changes only the summation order:
    the host arrays come back in the original particle order and match an unsorted run."""
    runs = []
    rng = np.random.default_rng(8)
    masses = None
    for sort_every in (0, 1):
        sim = make_sim("disk", {"noise": 0.3, "seed": 3, "integrator": integrator, "pc_evals": pc_evals})
        sim.sort_every = sort_every
        if masses is None:
            masses = (sim.initial.m * rng.uniform(0.9, 1.1, sim.n)).astype(np.float32)
            v = 0.05 * rng.standard_normal((sim.n, 2))
        sim.set_state(v=v, m=masses)  # distinct masses reveal any permutation mix-up
        sim.run(steps=30)
        runs.append(sim)
    unsorted, s = runs
    assert not np.array_equal(s.state.perm.numpy(), np.arange(s.n))  # it really reordered
    np.testing.assert_array_equal(s.masses(), masses)
    dp = s.config.dp
    np.testing.assert_allclose(s.positions(), unsorted.positions(), rtol=0, atol=2e-5 * dp)
    np.testing.assert_allclose(s.velocities(), unsorted.velocities(), rtol=0, atol=2e-6)
    np.testing.assert_allclose(s.densities(), unsorted.densities(), rtol=2e-6)
    np.testing.assert_allclose(s.pressures(), unsorted.pressures(), rtol=0, atol=2e-6)


def test_set_state_after_sorting_round_trips(make_sim):
    """set_state takes and positions() returns the original particle order, also after sorting."""
    sim = make_sim("disk", {"noise": 0.3, "seed": 3})
    sim.sort_every = 1
    sim.run(steps=3)
    assert not np.array_equal(sim.state.perm.numpy(), np.arange(sim.n))
    rng = np.random.default_rng(2)
    v = rng.standard_normal((sim.n, 2))
    rho = 0.98 + 0.01 * rng.random(sim.n)
    sim.set_state(v=v, rho=rho)
    np.testing.assert_array_equal(sim.velocities(), v.astype(np.float32))
    np.testing.assert_array_equal(sim.densities(), rho.astype(np.float32))
    with pytest.raises(ValueError):
        sim.set_state(v=np.zeros((sim.n, 3)))


@pytest.mark.parametrize("scene, overrides", [("disk", {"noise": 0.3}), ("rings", {"dp": 0.2})])
def test_threaded_pair_loop_is_identical(device, scene, overrides):
    """Splitting the CPU pair loops over threads changes nothing, bit for bit, with full lists (each
    particle's sum in one thread); with half lists (each thread's shares in its own row) only at
    round-off level.  For the elastic rings both the stress pass and the momentum pass split."""
    from sphwarp import Simulation

    for half in (False, True):
        runs = [
            Simulation.from_scene(scene, overrides, device=device, threads=t, half_lists=half)
            for t in (1, 2, 3)
        ]
        for sim in runs:
            sim.run(steps=20)
        solid = runs[0].config.solid
        for sim in runs[1:]:
            if half:
                np.testing.assert_allclose(sim.positions(), runs[0].positions(), rtol=0, atol=1e-5 * sim.dp)
                np.testing.assert_allclose(sim.densities(), runs[0].densities(), rtol=1e-5)
                if solid:
                    s0 = runs[0].stresses()
                    np.testing.assert_allclose(sim.stresses(), s0, rtol=0, atol=1e-5 * np.abs(s0).max())
            else:
                np.testing.assert_array_equal(sim.positions(), runs[0].positions())
                np.testing.assert_array_equal(sim.densities(), runs[0].densities())
                if solid:
                    np.testing.assert_array_equal(sim.stresses(), runs[0].stresses())


@pytest.mark.parametrize("scene", ["disk", "rings"])
def test_speculative_pair_passes_change_nothing(device, scene):
    """The GPU's order (pair passes queued before the list check's answer, run again after a
    rebuild) gives the same run, bit for bit, as checking first; forced here on the CPU."""
    from sphwarp import Simulation

    overrides = {"noise": 0.3} if scene == "disk" else {"dp": 0.2}
    # no cell sort: every rebuild after the first is one the displacement check asked for
    runs = [Simulation.from_scene(scene, overrides, device=device, sort_every=0) for _ in range(2)]
    runs[1].speculate = True
    for sim in runs:
        sim.run(steps=60)
    assert runs[1].nlist.builds == runs[0].nlist.builds >= 2
    np.testing.assert_array_equal(runs[1].positions(), runs[0].positions())
    np.testing.assert_array_equal(runs[1].densities(), runs[0].densities())


@pytest.mark.parametrize(
    "scene, overrides, threads",
    [
        ("disk", {"noise": 0.3, "xsph": True}, 2),
        ("box_tank", {"dp": 0.02, "box_bottom": 0.16}, 2),
        ("rings", {}, 1),
        ("rings", {}, 2),
    ],
)
def test_half_lists_match_full_lists(device, scene, overrides, threads):
    """Each pair once (half list, b's share from a's by symmetry) = every pair from both sides:
    dv/dt, d rho/dt, XSPH (and for the elastic rings dS/dt, whose velocity gradient the stress pass
    also sums each pair once) agree to float32 round-off on a disordered state, with walls and a box."""
    from sphwarp import Simulation

    sims = [
        Simulation.from_scene(scene, overrides, device=device, half_lists=h, threads=threads) for h in (0, 1)
    ]
    rng = np.random.default_rng(5)
    n, dim = sims[0].n, sims[0].dim
    state = {
        "v": sims[0].velocities() + 0.05 * sims[0].config.c0 * rng.standard_normal((n, dim)),
        "rho": sims[0].config.rho0 * (1.0 + 0.01 * rng.standard_normal(n)),
    }
    if sims[0].config.solid:  # a symmetric deviatoric stress of the size a collision builds
        s = 0.02 * rng.standard_normal((n, dim, dim))
        state["S"] = 0.5 * (s + s.transpose(0, 2, 1))
    out = []
    for sim in sims:
        sim.set_state(**state)
        d = sim.derivatives()
        out.append([d["dvdt"], d["drhodt"]] + [d[k] for k in ("xsph", "dSdt") if k in d])
    assert sims[1].rhs.features.half and not sims[0].rhs.features.half
    assert sims[1].threads == threads
    pairs = [int(sim.nlist.counts.numpy().sum()) for sim in sims]
    assert 2 * pairs[1] == pairs[0]  # each pair once
    assert len(out[0]) == (4 if sims[0].config.solid else 3 if sims[0].config.xsph else 2)
    for full, half in zip(*out, strict=True):
        scale = np.max(np.abs(full))
        assert scale > 0
        np.testing.assert_allclose(half, full, rtol=0, atol=1e-5 * scale)


def test_grid_and_verlet_neighbour_search_agree(device):
    """The memory-lean hash-grid path and the Verlet-list path compute the same physics."""
    from sphwarp import Simulation

    sims = {
        mode: Simulation.from_scene(
            "disk", {"noise": 0.3, "neighbour_search": mode, "xsph": True}, device=device
        )
        for mode in ("verlet", "grid")
    }
    for sim in sims.values():
        sim.run(steps=30)
    a, b = sims["verlet"], sims["grid"]
    # same pairs, possibly summed in another order: float32 round-off only
    tol = 1e-5 * a.config.dp  # a few float32 ulps
    np.testing.assert_allclose(a.positions(), b.positions(), rtol=0, atol=tol)
    np.testing.assert_allclose(a.densities(), b.densities(), rtol=1e-5)
    assert a.memory_bytes()["per_particle"] > b.memory_bytes()["per_particle"] + 80
