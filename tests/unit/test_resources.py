"""The memory a scene needs is estimated from its config and checked before anything is built
(issue "Nothing lost, nothing let in"): the closed-form N of each builder, the estimate against
what a simulation really holds, and refusals in a child under a 3 GB RLIMIT_AS (so a check that
fails cannot take the machine down)."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sphwarp.scenes import build

from sphwarp import Simulation, load_scene
from sphwarp.resources import MemoryLimitError, available_memory, check_memory, estimate, particle_count

ROOT = Path(__file__).resolve().parents[2]
LIMIT_AS = 3 << 30
SCENES = ["disk", "sphere", "elliptical_drop", "rings", "lattice", "lattice_1d", "expansion_1d", "box_tank"]


def limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_AS, LIMIT_AS))


@pytest.mark.parametrize("scene", SCENES)
def test_particle_count_matches_the_builder(scene):
    c = load_scene(scene)
    n, points = particle_count(c)
    real = build(c).n
    assert abs(n - real) <= 0.1 * real + 2 and points >= 0.9 * real


@pytest.mark.parametrize("scene,overrides", [("disk", {"dp": 0.001}), ("sphere", {}), ("rings", {})])
def test_estimate_bounds_the_device_arrays(scene, overrides):
    """The device estimate is at least what the simulation holds after a few steps (the list at its
    working capacity) and not far above it."""
    sim = Simulation.from_scene(scene, overrides, device="cpu")
    sim.step(2)
    real = sim.memory_bytes()["total"]
    est = estimate(sim.config)["device"]
    assert real <= est <= 1.5 * real, (real, est)


def test_check_is_fast_and_names_n_and_memory():
    c = load_scene("disk", {"dp": 1e-5})
    t = time.perf_counter()
    with pytest.raises(MemoryLimitError) as e:
        check_memory(c, "cpu")
    assert time.perf_counter() - t < 0.05
    msg = str(e.value)
    assert "\n" not in msg and "N = 3.14e+08" in msg and "GB" in msg
    assert check_memory(load_scene("disk"), "cpu")["n"] > 1900


def test_available_memory_sees_rlimit_as():
    code = "from sphwarp.resources import available_memory; b, what = available_memory(); print(b, what)"
    r = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=limit_memory,
    )
    free, what = r.stdout.split(maxsplit=1)
    assert 0 < int(free) < LIMIT_AS and "RLIMIT_AS" in what
    assert available_memory()[0] > 0


@pytest.mark.parametrize(
    "args",
    [
        ["disk", "--set", "dp=1e-5"],
        ["sphere", "--set", "dp=1e-4"],
        ["box_tank", "--set", "dp=1e-5"],
        ["lattice", "--set", "nx=100000", "--set", "ny=100000"],
        ["rings", "--set", "dp=1e-5"],
        ["expansion_1d", "--set", "dp=1e-8"],
    ],
    ids=lambda a: a[0],
)
def test_huge_scene_is_refused_before_building(tmp_path, args):
    t = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "sphwarp", "run", *args, "--steps", "1", "--out", "o.h5"],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=limit_memory,
    )
    wall = time.perf_counter() - t
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert (
        lines[-1].startswith("sphwarp: error: scene")
        and "particles" in lines[-1]
        and "RLIMIT_AS" in lines[-1]
    )
    assert sum(ln.startswith("sphwarp: error:") for ln in lines) == 1
    assert os.listdir(tmp_path) == []
    assert wall < 10  # the process start (Python, NumPy, h5py) dominates: about 0.6 s here
