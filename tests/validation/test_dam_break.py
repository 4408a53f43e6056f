"""The dam break against experiment (scenes/dam_break.toml; docs/dam_break.md), on the CPU.

The coarse case H/dp = 20 (1499 particles) runs to t sqrt(g/H) = 3.2, past the impact on the
far wall: about 15 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.analysis import dam_break as db
from sphwarp.core.particles import FLUID
from sphwarp.experiments.dam_break import dam_break, experiment, reference

COARSE = {"resolution": 20, "t_end": 0.8}  # t sqrt(g/H) = 3.23


@pytest.fixture(scope="module")
def coarse():
    return dam_break(COARSE, device="cpu")


def test_coarse_dam_break_against_experiment(coarse, report):
    """H/dp = 20: no particle leaves the tank, the front never moves back and is within 15 % of
    Martin & Moyce up to the far wall, P1's impact within 0.2 in t sqrt(g/H) of Buchner's."""
    r = coarse
    ref = experiment()
    report["dam_break H/dp=20 front max |Z - Z_MM| / Z_MM"] = r["front_err_max"]
    report["dam_break H/dp=20 P1 arrival - Buchner's (t sqrt(g/H))"] = r["d_arrival"]
    assert r["escaped"] == 0
    assert r["front_monotone"] == 1
    assert r["device"].startswith("cpu") and (r["probe_y"], r["probe_size"]) == (0.2, 0.014)  # recorded
    assert r["front_points"] >= 2  # the reference's points before the wall (T = 0.83, 1.22, 2.0)
    assert r["front_err_max"] < 0.15
    assert abs(r["p1_arrival"] - ref["p1_arrival"]) < 0.2
    assert r["front_t_wall"] is not None and r["front_t_wall"] < r["p1_arrival"] + 0.2


def test_buchner_landmarks():
    """The landmarks of Buchner's own P1 curve (the check's reference column)."""
    m = experiment()
    assert m["p1_arrival"] == pytest.approx(2.478, abs=1e-3)
    assert m["p1_peak1"] == pytest.approx(0.687, abs=1e-3) and m["p1_t_peak1"] == pytest.approx(
        2.774, abs=1e-3
    )
    assert m["p1_plateau"] == pytest.approx(0.542, abs=1e-3)
    assert m["p1_t_peak2"] == pytest.approx(5.833, abs=1e-3)
    mm = reference("martin_moyce_1952")
    assert mm.shape == (15, 2) and np.all(np.diff(mm[:, 0]) > 0) and np.all(np.diff(mm[:, 1]) > 0)


def test_sensor_pressure_is_hydrostatic_at_rest():
    """At t = 0 the column's own left wall sees the hydrostatic pressure rho0 g (H - y) at the
    sensor (Shepard interpolation of the initial Tait state), and the far wall nothing (dry)."""
    sim = Simulation.from_scene("dam_break", {"resolution": 20}, device="cpu")
    c = sim.config
    x, body = sim.positions(), sim.body
    args = (sim.pressures(), sim.densities(), sim.masses(), body)
    y_lo, y_hi = 0.4 * c.height, 0.5 * c.height
    # mirror the column to put its back wall at x = 0 on the far side of the probe (the probe
    # interpolates from x > wall_x - 2h, so probe the column's right face from inside)
    width = c.column_width * c.height
    p = db.sensor_pressure(x, *args, width - 0.5 * c.dp, y_lo, y_hi, sim.h, 5)
    exact = c.rho0 * abs(c.g[1]) * (c.height - 0.45 * c.height)
    assert p == pytest.approx(exact, rel=0.02)
    assert db.sensor_pressure(x, *args, c.tank_length * c.height, y_lo, y_hi, sim.h, 5) == 0.0
    assert np.all(body[: int(np.sum(body == FLUID))] == FLUID)


def test_martin_moyce_column_in_their_scaling():
    """Martin & Moyce's own column (a x 2a, scene martin_moyce): the front is measured in their
    T = t sqrt(2g/a) (twice t sqrt(g/H) for a = H/2) and Z = x / a, starts at Z = 1 (the column's
    face, within dp) and only moves forward; no sensor measures (Buchner's set-up only)."""
    r = dam_break({"resolution": 10, "t_end": 0.2}, device="cpu", scene="martin_moyce")
    s = r["series"]
    assert np.allclose(np.array(s["T_mm"]), 2.0 * np.array(s["tau"]), rtol=1e-12)
    assert abs(s["front_Z"][0] - (1.0 - 0.5 / 5.0)) < 1e-6  # the last fluid column's centre: a - dp/2
    assert r["front_monotone"] == 1 and r["escaped"] == 0
    assert "probe_y" not in r and r["device"].startswith("cpu")  # no sensor in their tank
    assert r["front_points"] == 2  # T reaches 2 x 0.2 sqrt(9.81 / 0.6) = 1.62: their points at 0.83, 1.22
    assert not any(k.startswith(("p1_", "d_")) for k in r)
