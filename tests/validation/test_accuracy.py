"""Accuracy benchmark pieces (issue 7): the elliptical-drop reference, the drop scene against it, and
the expansion's error falling with resolution."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.experiments import accuracy


def test_drop_ode_invariants_and_quadrature():
    r = accuracy.drop_ode(0.0076, radius=1.0, a0=100.0)  # Monaghan (1994): R = 1 m, A0 = 100 /s
    a, b, A = r["a"], r["b"], r["A"]
    np.testing.assert_allclose(a * b, 1.0, rtol=1e-10)  # volume
    np.testing.assert_allclose(A**2 * (a**2 + b**2), 2.0 * 100.0**2, rtol=1e-10)  # kinetic energy
    assert b[-1] > 1.9 and a[-1] < 0.52  # the drop stretches along y
    # independent check: the time to reach b(t_end) by quadrature of db / (A b) with A from the energy
    assert accuracy.drop_time_of_b(b[-1], 1.0, 100.0) == pytest.approx(0.0076, rel=1e-6)
    # an ODE step error would break the match between RK4 resolutions
    coarse = accuracy.drop_ode(0.0076, radius=1.0, a0=100.0, steps=50)
    assert coarse["b"][-1] == pytest.approx(b[-1], rel=1e-6)


def test_drop_scene_follows_ode_early(device, report):
    dp = 0.2 / 25
    sim = Simulation.from_scene("elliptical_drop", {"dp": dp, "dt": 0.2 * 1.3 * dp / 1.4}, device=device)
    a0, b0 = accuracy.semi_axes(sim.initial.x, sim.initial.m)
    sim.run(t_end=0.2)
    a, b = accuracy.semi_axes(sim.positions(), sim.masses())
    ref = accuracy.drop_ode(sim.t, sim.config.radius, sim.config.strain_rate)
    ea = abs(a / a0 - ref["a"][-1] / 0.1) / (ref["a"][-1] / 0.1)
    eb = abs(b / b0 - ref["b"][-1] / 0.1) / (ref["b"][-1] / 0.1)
    report["elliptical drop 2R/25 t=0.2 semi-axis error a"] = ea
    report["elliptical drop 2R/25 t=0.2 semi-axis error b"] = eb
    assert ref["b"][-1] / 0.1 > 1.2  # it has moved well away from the circle
    assert ea < 0.01 and eb < 0.01
    assert ea < 0.006 and eb < 0.005  # bands: measured 0.00245 and 0.00169


def test_expansion_error_falls_with_resolution(device, report):
    errs = []
    for dp in (0.2, 0.1, 0.05):
        r = accuracy.expansion_run(dp, 0.005, "paper_pc", device)
        assert not r["blowup"]
        errs.append(r["verr80"])
        report[f"accuracy expansion dp={dp} dt=0.005 verr80"] = r["verr80"]
    assert errs[0] > errs[1] > errs[2]
    assert math.isfinite(errs[2]) and errs[2] < 0.02
    # bands: measured 0.00219, 0.000586, 7.77e-5 (second order in dp: 3.7x, 7.5x per halving)
    assert errs[0] < 0.005 and errs[1] < 0.0015 and errs[2] < 2e-4


def test_drop_error_and_noise_fall_with_resolution(device, report):
    """The scene's defaults (alpha = 0.1 as PySPH) converge: with alpha = 0.01 the eps = 0.2 term
    roughened the drop more at every refinement (density std 3.0 -> 4.0 -> 8.5 %, error 6.4 -> 3.5
    -> 9.4 % at 2R/25, 50, 100)."""
    rows = {}
    for nc in (25, 50):
        dp = 0.2 / nc
        rows[nc] = r = accuracy.drop_run(dp, 0.2 * 1.3 * dp / 1.4, device)
        report[f"elliptical drop 2R/{nc} t=0.76 semi-axis error"] = r["err"]
        report[f"elliptical drop 2R/{nc} t=0.76 density std"] = r["rho_std"]
    # measured: error 0.0616 -> 0.0307, density std 0.0210 -> 0.0154 (the limits are the bands)
    assert rows[50]["err"] < rows[25]["err"] and rows[50]["err"] < 0.032
    assert rows[50]["rho_std"] < rows[25]["rho_std"] < 0.025


@pytest.mark.parametrize("integrator", ["paper_pc", "leapfrog"])
def test_drift_keeps_positions_to_round_off(integrator, device):
    """Free flight (c0 ~ 0, no viscosity or artificial pressure): x = x0 + v0 t to ~1 ulp after 500
    steps at |x| up to 40.  Plain float32 drifts lost up to 3e-4 (80-180 ulp) here, and that
    round-off paired up the dp = 0.00625 expansion (velocity error 12 % at t = 2.26 with dt = 0.05 dp)."""
    ov = {"c0": 1e-6, "alpha": 0.0, "eps": 0.0, "noise": 0.0, "dt": 6e-3, "integrator": integrator}
    sim = Simulation.from_scene("expansion_1d", ov, device=device)
    sim.run(steps=500)
    x0, v0 = sim.initial.x.ravel(), sim.initial.v.ravel()
    err = np.abs(sim.positions().ravel().astype(np.float64) - (x0 + v0 * sim.t)).max()
    assert err < 2.0 * np.spacing(np.float32(40.0))
