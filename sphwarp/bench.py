"""`sphwarp bench`: time one right-hand side and one full step on a 2D lattice like the disk.

The lattice is the disk builder at h = 1.3 dp, eps = 0.2, alpha = 0.01 with dp chosen so the
particle count is close to the requested N.  Times are warm (kernels compiled, a few steps run
first), synchronised, and the best of ``repeat`` timed batches.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time

import warp as wp

from .simulation import Simulation

DEFAULT_CPU_SIZES = (2_500, 10_000, 40_000, 160_000, 640_000)
DEFAULT_GPU_SIZES = (2_500, 40_000, 160_000, 640_000, 1_000_000, 4_000_000)


def lattice_overrides(n: int) -> dict:
    radius = 0.1
    dp = radius * math.sqrt(math.pi / n)
    return {"dp": dp, "radius": radius, "eps": 0.2, "alpha": 0.01, "h_over_dp": 1.3, "dt": 0.2 * 1.3 * dp}


def _timed(fn, device, min_time: float = 0.3, repeat: int = 3) -> float:
    """Best mean seconds per call over ``repeat`` batches of about ``min_time`` each."""
    fn()
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    fn()
    wp.synchronize_device(device)
    once = max(time.perf_counter() - t0, 1e-6)
    calls = max(1, int(min_time / once))
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        wp.synchronize_device(device)
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def bench_size(n: int, device: str | None = None, repeat: int = 3) -> dict:
    sim = Simulation.from_scene("disk", lattice_overrides(n), device=device)
    b = sim.buf
    sim.step(3)

    def rhs():
        sim.evaluate(b.x, b.v, b.rho, b.F, b.D, b.W)

    def step():
        sim.step(1)

    t_rhs = _timed(rhs, sim.device, repeat=repeat)
    t_step = _timed(step, sim.device, repeat=repeat)
    return {
        "n": sim.n,
        "device": str(sim.device),
        "integrator": f"{sim.config.integrator} ({sim.integrator.evals} evaluations/step)",
        "ms_per_rhs": 1e3 * t_rhs,
        "ms_per_step": 1e3 * t_step,
        "ns_per_particle_step": 1e9 * t_step / sim.n,
    }


_STARTUP = (
    "import time; t0 = time.perf_counter()\n"
    "import warp as wp; wp.config.log_level = wp.LOG_WARNING\n"
    "from sphwarp import Simulation\n"
    "s = Simulation.from_scene('disk', {{'eps': 0.2}}, device={device!r}); s.step(1); wp.synchronize()\n"
    "print(time.perf_counter() - t0)\n"
)


def startup_times(device: str | None = None) -> dict:
    """Seconds from interpreter start to the first step done: cold kernel cache and warm cache."""
    code = _STARTUP.format(device=device)
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        for label in ("cold_start_s", "warm_start_s"):
            env = dict(os.environ, WARP_CACHE_PATH=cache)
            r = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False
            )
            lines = r.stdout.strip().splitlines()
            if r.returncode != 0 or not lines:
                raise RuntimeError(f"start-up probe failed: {r.stderr.strip().splitlines()[-1:]}")
            out[label] = float(lines[-1])
    return out
