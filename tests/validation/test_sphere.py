"""The 3D ball (the disk's 3D counterpart; exercises the 3D kernel normalisation and hash grid).

Defaults: cubic lattice of 20 cells across R = 0.1 (dp = 0.01), rho_init = 0.98, Tait, eps = 0.2,
h = 1.3 dp, dt = 0.2 h / c0.
"""

from __future__ import annotations

import numpy as np
import pytest

STEPS = 50


@pytest.fixture(scope="module")
def sphere(make_sim, report):
    """The ball after 50 steps, with a mirror/rotation permutation table of its lattice."""
    sim = make_sim("sphere")
    x0 = sim.initial.x.copy()
    dp = sim.config.dp
    key = {tuple(np.round(2.0 * p / dp).astype(int)): i for i, p in enumerate(x0)}
    transforms = {
        "mirror x": np.diag([-1.0, 1.0, 1.0]),
        "swap x,y": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
        "rotate z 90": np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
    }
    perms = {
        k: np.array([key[tuple(np.round(2.0 * (T @ p) / dp).astype(int))] for p in x0])
        for k, T in transforms.items()
    }
    sim.run(steps=STEPS)
    rho = sim.densities()
    report[f"sphere {STEPS} steps rho min / rho_init"] = float(rho.min() / 0.98)
    report[f"sphere {STEPS} steps rho max / rho_init"] = float(rho.max() / 0.98)
    return {"sim": sim, "x0": x0, "transforms": transforms, "perms": perms}


def test_builder(make_sim):
    sim = make_sim("sphere")
    i = np.arange(20) - 9.5  # cell centres in units of dp
    expected = int((i[:, None, None] ** 2 + i[None, :, None] ** 2 + i[None, None, :] ** 2 <= 100.0).sum())
    assert sim.n == expected == 4224
    assert sim.dim == 3 and sim.positions().shape == (expected, 3)
    np.testing.assert_allclose(sim.initial.m, 0.98 * 0.01**3, rtol=1e-12)
    assert sim.config.dt == pytest.approx(0.2 * 1.3 * 0.01, rel=1e-12)


def test_runs_stably(sphere, report):
    sim = sphere["sim"]
    assert sim.step_count == STEPS and sim.t == pytest.approx(STEPS * 0.0026, abs=1e-12)
    x, v, rho = sim.positions(), sim.velocities(), sim.densities()
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v)) and np.all(np.isfinite(rho))
    # in tension at 0.98 rho0 the ball contracts slightly towards rho0 and oscillates
    assert np.all(np.abs(rho / 0.98 - 1.0) <= 0.1)
    assert abs(np.median(rho) / 0.98 - 1.0) <= 0.05
    assert np.abs(x - sphere["x0"]).max() <= 0.5 * sim.config.dp
    assert np.abs(x - sphere["x0"]).max() > 0.0
    med = float(np.median(rho) / 0.98 - 1.0)
    disp = float(np.abs(x - sphere["x0"]).max() / sim.config.dp)
    report["sphere 50 steps median rho / rho_init - 1"] = med
    report["sphere 50 steps max displacement / dp"] = disp
    # band: measured 0.107 (the density's median, 0.0277, and extremes sit near their limits already)
    assert disp <= 0.3
    assert np.linalg.norm(x, axis=1).max() <= 0.1


def test_momentum(sphere, report):
    sim = sphere["sim"]
    m = sim.masses().astype(np.float64)
    v = sim.velocities().astype(np.float64)
    scale = float((m * np.linalg.norm(v, axis=1)).sum())
    assert scale > 0.0
    err = float(np.abs((m[:, None] * v).sum(axis=0)).max() / scale)
    report["sphere 50 steps momentum rel. error"] = err
    assert err <= 1e-6
    assert err <= 2e-8  # band: measured 6.8e-9


def test_lattice_symmetry(sphere, report):
    """The ball and its lattice are symmetric under x -> -x, x <-> y and a 90 degree rotation about z;
    the solution must keep that symmetry (to float32 round-off)."""
    sim = sphere["sim"]
    x = sim.positions().astype(np.float64)
    v = sim.velocities().astype(np.float64)
    rho = sim.densities().astype(np.float64)
    moved = np.abs(x - sphere["x0"]).max()
    vmax = np.abs(v).max()
    for name, T in sphere["transforms"].items():
        j = sphere["perms"][name]
        ex = float(np.abs(x[j] - x @ T.T).max() / moved)
        ev = float(np.abs(v[j] - v @ T.T).max() / vmax)
        er = float(np.abs(rho[j] - rho).max())
        report[f"sphere symmetry {name}: x error / max displacement"] = ex
        report[f"sphere symmetry {name}: v error / max |v|"] = ev
        report[f"sphere symmetry {name}: rho error"] = er
        assert ex <= 1e-3, name
        assert ev <= 1e-3, name
        assert er <= 1e-5, name
        # bands: measured 1.4e-5 (x), 1.5e-5-1.9e-5 (v), 6.0e-7-7.2e-7 (rho) for the three maps
        assert ex <= 4e-5 and ev <= 5e-5 and er <= 2e-6, name
