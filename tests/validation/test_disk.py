"""Negative-pressure disk (paper section 4, Figs 7-8): clumps with eps = 0, not with eps = 0.2.

Scene defaults: 50 x 50 grid cells kept inside R = 0.1 (1976 particles), rho_init = 0.98 rho0,
Tait gamma = 7, h = 1.3 dp, alpha = 0.01, beta = 0.02, n = 4, dt = 0.2 h / c0, 1000 steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphwarp.analysis.metrics import clumping

DP = 0.004
DT = 0.2 * 1.3 * DP  # 0.2 h / c0


def test_builder(make_sim):
    sim = make_sim("disk")
    x = sim.initial.x
    assert sim.n == 1976 and x.shape == (1976, 2)
    # independent count: cell centres (i + 1/2) dp - R of the 50 x 50 grid with r <= R
    i = np.arange(50) - 24.5
    assert int((i[:, None] ** 2 + i[None, :] ** 2 <= 25.0**2).sum()) == 1976
    np.testing.assert_allclose(sim.initial.m, 0.98 * DP**2, rtol=1e-12)
    np.testing.assert_allclose(sim.initial.rho, 0.98, rtol=0)
    np.testing.assert_array_equal(sim.initial.v, 0.0)
    assert np.linalg.norm(x, axis=1).max() <= 0.1
    # lattice positions: every coordinate is a cell centre
    k = (x + 0.1) / DP - 0.5
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert sim.config.dt == pytest.approx(DT, rel=1e-12)
    assert sim.config.h == pytest.approx(1.3 * DP, rel=1e-12)
    np.testing.assert_allclose(sim.positions(), x, atol=1e-8)  # uploaded to the device


def test_clumping_metric():
    """f05, f07, dmin on a lattice, then with particles added on the diagonal 0.4 dp and 0.6 dp from
    two lattice sites (every other distance of the added particles stays above 0.7 dp)."""
    c = (np.arange(20) - 9.5) * DP
    x = np.stack(np.meshgrid(c, c, indexing="ij"), axis=-1).reshape(-1, 2)
    m = clumping(x, DP)
    assert m["f05"] == 0.0 and m["f07"] == 0.0 and m["dmin"] == pytest.approx(1.0, rel=1e-6)
    diag = np.array([1.0, 1.0]) / np.sqrt(2.0) * DP
    x = np.concatenate([x, [x[45] + 0.4 * diag, x[250] + 0.6 * diag]])
    m = clumping(x, DP)
    assert m["dmin"] == pytest.approx(0.4, rel=1e-6)
    assert m["f05"] == pytest.approx(2 / len(x))
    assert m["f07"] == pytest.approx(4 / len(x))


def test_run_time(disk_run):
    r = disk_run(0.2)
    sim = r["sim"]
    assert sim.step_count == 1000
    assert sim.t == pytest.approx(1.04, abs=1e-9)
    for step, rec in r["records"].items():
        assert rec["t"] == pytest.approx(step * DT, abs=1e-9)


# Regression bands beside the paper's (Figs 7-8) qualitative limits, at 2-3 x the values measured on the
# CPU (in the comments): they fix when eps = 0 clumps and how regular eps = 0.2 stays.


def test_eps0_clumps(disk_run):
    recs = disk_run(0.0)["records"]
    rec = recs[1000]
    assert rec["f05"] >= 0.15
    assert rec["dmin"] <= 0.3
    assert rec["f05"] >= 0.2 and rec["dmin"] <= 0.05  # bands: measured f05 0.416, dmin 0.0162
    # onset between t = 0.26 and 0.52 (an independent NumPy code: from t ~ 0.3, f05 ~ 0.17 at 0.52)
    assert recs[250]["f07"] == 0.0 and recs[250]["dmin"] >= 0.8  # measured 0 and 0.917
    assert recs[500]["f05"] >= 0.07 and recs[500]["dmin"] <= 0.15  # measured 0.146 and 0.0557


@pytest.mark.parametrize("step", [250, 500, 1000])
def test_eps02_no_clumping(disk_run, step):
    rec = disk_run(0.2)["records"][step]
    assert math.isclose(rec["t"], {250: 0.26, 500: 0.52, 1000: 1.04}[step], abs_tol=1e-9)
    assert rec["f05"] <= 0.01
    assert rec["f07"] <= 0.05
    assert rec["dmin"] >= 0.4
    # bands: measured f05 = 0 at every step; f07 = 0, 0, 0.0121; 1 - dmin = 0.094, 0.112 (0.448 at
    # step 1000, where dmin >= 0.4 above is the band too)
    assert rec["f05"] == 0.0
    assert rec["f07"] <= {250: 0.0, 500: 0.0, 1000: 0.03}[step]
    assert rec["dmin"] >= {250: 0.75, 500: 0.7, 1000: 0.4}[step]


def test_eps02_stays_a_disk(disk_run):
    """With eps = 0.2 the body stays a coherent disk: finite, no escaping particles, rho near rho0,
    and its momentum (zero initially, no body force) stays zero."""
    sim = disk_run(0.2)["sim"]
    x, v, rho, m = sim.positions(), sim.velocities(), sim.densities(), sim.masses()
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v)) and np.all(np.isfinite(rho))
    assert np.linalg.norm(x, axis=1).max() <= 0.1 + 2.0 * DP
    assert 0.9 <= rho.min() and rho.max() <= 1.1
    p = (m[:, None].astype(np.float64) * v).sum(axis=0)
    assert np.abs(p).max() <= 1e-6 * float((m * np.linalg.norm(v, axis=1)).sum())
