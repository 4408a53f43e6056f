"""The time step: the CFL rule of Simulation.stable_dt and the stability estimate dt_limit, against
the formulas evaluated here in float64 at a state with varied densities and velocities.

    stable_dt = cfl h / (c_max + v_max + 1.2 (alpha c_max + 2 beta v_max))
    dt_limit  = 0.4 h / (c_max (1 + 1.2 alpha) + 2.4 beta v_max)

with c_max the largest Tait sound speed c0 (rho/rho0)^((gamma-1)/2) (2.2) and v_max the largest |v|.
"""

from __future__ import annotations

import numpy as np
import pytest

from sphwarp import Simulation

CFL, ALPHA, BETA = 0.25, 0.5, 0.7


def cfl_sim(device) -> tuple[Simulation, float, float]:
    over = {"nx": 5, "ny": 4, "cfl": CFL, "alpha": ALPHA, "beta": BETA}
    sim = Simulation.from_scene("lattice", over, device=device)
    assert sim.config.dt is None and sim.config.cfl == CFL  # cfl replaced the scene's dt
    rng = np.random.default_rng(3)
    v = rng.standard_normal((sim.n, 2)).astype(np.float32)  # |v| up to ~3 c0: the v terms matter
    rho = rng.uniform(0.97, 1.04, sim.n).astype(np.float32)
    sim.set_state(v=v, rho=rho)
    c_max = float((rho.astype(np.float64) / 1.0).max() ** 3)  # gamma = 7: (gamma - 1) / 2 = 3
    v_max = float(np.linalg.norm(v.astype(np.float64), axis=1).max())
    return sim, c_max, v_max


def test_stable_dt_is_the_cfl_rule(device):
    sim, c_max, v_max = cfl_sim(device)
    h = sim.h
    expected = CFL * h / (c_max + v_max + 1.2 * (ALPHA * c_max + 2.0 * BETA * v_max))
    assert sim.stable_dt() == pytest.approx(expected, rel=2e-6)
    # the viscous part is a large share of the rule here, so dropping it could not pass
    assert CFL * h / (c_max + v_max) > 1.5 * expected
    sim.step()
    assert sim.t == pytest.approx(expected, rel=2e-6)  # the step used it


def test_dt_limit(device):
    sim, c_max, v_max = cfl_sim(device)
    expected = 0.4 * sim.h / (c_max * (1.0 + 1.2 * ALPHA) + 2.4 * BETA * v_max)
    assert sim.dt_limit() == pytest.approx(expected, rel=2e-6)


def test_fixed_dt(device):
    sim = Simulation.from_scene("lattice", {"nx": 3, "ny": 3, "dt": 0.013}, device=device)
    assert sim.stable_dt() == 0.013
