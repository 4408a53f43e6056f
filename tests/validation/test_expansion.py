"""Extreme 1D expansion (paper section 4, Figs 9-11) and the time integrators.

Scene defaults: dp = 0.1, 201 particles on [-10, 10], v = x, linear EOS, alpha = 1 on all pairs,
global h = 1.5 x the current mean spacing, noise 1e-3 dp (seed 1), dt = 0.01, to t = 5.
"""

from __future__ import annotations

import numpy as np
import pytest

from sphwarp.analysis import metrics as met

# ---------------------------------------------------------------------------------------------
# the exact solution and the metric helpers


@pytest.mark.parametrize(("zeta0", "rho0", "c0"), [(1.0, 1.0, 1.0), (0.5, 2.0, 3.0), (-0.3, 1.0, 1.0)])
def test_exact_solution(zeta0, rho0, c0):
    """rho, zeta, P, stretch of expansion_exact satisfy the ODEs of the uniform expansion."""
    d = 1e-5
    for t in (0.0, 0.7, 2.26, 4.0):
        e = met.expansion_exact(t, zeta0, rho0, c0)
        ep, em = met.expansion_exact(t + d, zeta0, rho0, c0), met.expansion_exact(t - d, zeta0, rho0, c0)

        def ddt(key, ep=ep, em=em):
            return (ep[key] - em[key]) / (2.0 * d)

        assert ddt("rho") == pytest.approx(-e["rho"] * e["zeta"], rel=1e-7)  # continuity
        assert ddt("zeta") == pytest.approx(-(e["zeta"] ** 2), rel=1e-7)  # Dv/Dt = 0 with v = zeta x
        assert ddt("stretch") == pytest.approx(e["zeta"] * e["stretch"], rel=1e-7)  # dx/dt = zeta x
        assert e["p"] == pytest.approx(c0**2 * (e["rho"] - rho0), rel=1e-12, abs=1e-15)  # linear EOS
        assert e["rho"] * e["stretch"] == pytest.approx(rho0, rel=1e-14)  # mass conservation
    e0 = met.expansion_exact(0.0, zeta0, rho0, c0)
    assert (e0["zeta"], e0["rho"], e0["p"], e0["stretch"]) == (zeta0, rho0, 0.0, 1.0)


def test_metric_helpers():
    L, dp = 10.0, 0.1
    x0 = np.linspace(-L, L, 201)
    assert met.central_mask(x0, L, 0.8).sum() == 161
    assert met.central_mask(x0, L, 0.9).sum() == 181
    assert met.central_index(x0) == 100
    t = 2.26
    x = x0 * (1.0 + t)
    v = met.expansion_exact(t)["zeta"] * x
    mask = met.central_mask(x0, L, 0.8)
    assert met.expansion_velocity_error(x, v, t, mask, 1.0, L) == pytest.approx(0.0, abs=1e-14)
    v2 = v.copy()
    v2[120] += 0.05
    v2[200] += 1.0  # outside the central 80 %: ignored
    assert met.expansion_velocity_error(x, v2, t, mask, 1.0, L) == pytest.approx(0.05 / L, rel=1e-9)
    assert met.expansion_density_error(1.1 / (1.0 + t), t) == pytest.approx(0.1, rel=1e-12)
    assert met.spacing_adjacency(x, x0, L) == pytest.approx(1.0, rel=1e-9)
    paired = x0.copy()
    paired[101] -= 0.04 * dp * 10  # one particle moved 0.04 towards its left neighbour
    assert met.spacing_adjacency(paired, x0, L) == pytest.approx(0.06 / 0.14, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# the paper's thresholds (Figs 9-11)


def test_scene_setup(expansion_run):
    sim = expansion_run(0.2)["sim"]
    assert sim.n == 201
    assert sim.config.h_mode == "follow" and sim.config.eos == "linear" and sim.config.visc_all_pairs
    x0 = sim.initial.x.ravel()
    lattice = np.linspace(-10.0, 10.0, 201)
    assert 0.0 < np.abs(x0 - lattice).max() <= 1e-3 * 0.1 * (1 + 1e-9)
    np.testing.assert_allclose(sim.initial.v.ravel(), lattice, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.initial.m, 0.1, rtol=1e-12)
    assert sim.t == pytest.approx(5.0, abs=1e-9)


# Regression bands beside the paper's limits: 2-3 x the values measured on the CPU (in the comments),
# tight enough that a change of the physics shows even where the paper's limit cannot see it.


def test_eps02_velocity_at_t226(expansion_run):
    r = expansion_run(0.2)
    assert r["vel80"] <= 0.01  # Fig 9: within 2 % of exact (0.1 % in the interior)
    assert r["vel90"] <= 0.05
    assert r["vel80"] <= 0.0015  # band: measured 0.000585
    assert r["vel90"] <= 0.045  # band: measured 0.0227


def test_eps02_central_density(expansion_run):
    r = expansion_run(0.2)
    assert r["t"][-1] == pytest.approx(5.0, abs=1e-9)
    assert np.abs(r["rho_err"]).max() <= 0.05  # Fig 11: close to exact to t = 5; a band too (measured 0.0209)


def test_eps02_regular_spacing(expansion_run):
    adj = expansion_run(0.2)["adj"]
    assert adj[4.0] >= 0.9
    assert 1.0 - adj[4.0] <= 0.04 and 1.0 - adj[5.0] <= 0.05  # bands: measured 1 - adj = 0.0148, 0.0208


def test_eps0_density_departs(expansion_run):
    r = expansion_run(0.0)
    t, err = r["t"], np.abs(r["rho_err"])
    assert err[t <= 3.0 + 1e-9].max() <= 0.05  # accurate early ...
    assert err[t < 5.0].max() >= 0.2  # ... then the tensile instability takes over
    # bands: measured 0.0184 to t = 3 (as eps = 0.2: 0.0191) and 0.635 to t = 5
    assert err[t <= 3.0 + 1e-9].max() <= 0.04 and err[t < 5.0].max() >= 0.3


def test_eps0_pairs_up(expansion_run):
    adj = expansion_run(0.0)["adj"]
    assert adj[5.0] <= 0.3
    # bands: measured adj = 0.918 at t = 3 (still regular), 0.0858 at t = 4, 0.00081 at t = 5
    assert adj[3.0] >= 0.75 and adj[4.0] <= 0.25 and adj[5.0] <= 0.0025


def test_h_follows_expansion(expansion_run, report):
    """Global h = 1.5 x the current mean spacing; in 1D the mean gap (x_max - x_min) / (N - 1).

    The last evaluation of a paper_pc step is at the predicted state, whose positions are final
    (r is not corrected), so sim.dp must match the final positions.
    """
    sim = expansion_run(0.2)["sim"]
    x = sim.positions().astype(np.float64).ravel()
    dp = (x.max() - x.min()) / (sim.n - 1)
    report["expansion eps=0.2 mean spacing / initial dp at t=5"] = sim.dp / sim.config.dp
    assert sim.dp == pytest.approx(dp, rel=1e-5)
    assert sim.h == pytest.approx(1.5 * dp, rel=1e-6)
    assert sim.dp > 4.0 * sim.config.dp  # it really followed (about 5x stretch at t = 5)


# ---------------------------------------------------------------------------------------------
# integrators


INTEGRATORS = [("paper_pc", 2), ("paper_pc", 1), ("midpoint", 2), ("leapfrog", 2)]


@pytest.mark.parametrize(("integrator", "pc_evals"), INTEGRATORS)
def test_integrators_expansion(expansion_run, report, integrator, pc_evals):
    r = expansion_run(0.2, integrator, pc_evals)
    rho_err = float(np.abs(r["rho_err"][r["t"] <= 2.26 + 1e-9]).max())
    report[f"expansion eps=0.2 {integrator} evals={pc_evals} max|rho_err| t<=2.26"] = rho_err
    assert r["vel80"] <= 0.01
    assert rho_err <= 0.05
    # bands: measured vel80 0.000583-0.000586 and max|rho_err| to t = 2.26 0.01726-0.01734 for all four
    assert r["vel80"] <= 0.0015 and rho_err <= 0.04


@pytest.mark.parametrize(("integrator", "pc_evals"), INTEGRATORS)
def test_integrator_order(make_sim, report, integrator, pc_evals):
    """Every integrator is second order: halving dt cuts the change of the final state by ~4.

    Measured on the disk with noise and a random velocity field (the expansion interior moves
    force-free, so it cannot tell integrators apart).
    """
    dt0, steps0 = 0.00104, 20
    states = []
    for k in range(3):
        sim = make_sim(
            "disk",
            {"noise": 0.3, "seed": 3, "integrator": integrator, "pc_evals": pc_evals, "dt": dt0 / 2**k},
        )
        rng = np.random.default_rng(5)
        sim.set_state(v=0.05 * rng.standard_normal((sim.n, 2)))
        sim.run(steps=steps0 * 2**k)
        assert sim.t == pytest.approx(dt0 * steps0, rel=1e-12)
        states.append(
            np.concatenate(
                [sim.positions().ravel() / sim.config.dp, sim.velocities().ravel(), sim.densities()]
            ).astype(np.float64)
        )
    d1 = np.sqrt(np.mean((states[0] - states[1]) ** 2))  # rms: steadier than the max norm
    d2 = np.sqrt(np.mean((states[1] - states[2]) ** 2))
    order = float(np.log2(d1 / d2))
    report[f"observed order, disk, {integrator} evals={pc_evals}"] = order
    assert d2 > 0.0
    assert 1.8 <= order <= 2.3  # measured 2.02-2.05 for all four
