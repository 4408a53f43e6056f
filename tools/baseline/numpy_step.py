"""A plain NumPy + scipy cKDTree version of the solver's 2D fluid step: the reference the issue's
peer figures quote ("NumPy + cKDTree ~5-6 us per particle-step at 160k"). sphwarp does not use it.

    python tools/baseline/numpy_step.py [--n 160000] [--steps 3]

Same physics as the disk benchmark (`sphwarp bench`): cubic spline h = 1.3 dp, Tait EOS,
continuity, Monaghan viscosity (alpha = 0.01, beta = 0.02), artificial pressure (eps = 0.2,
n = 4), the paper's predictor-corrector with two evaluations per step.  Needs scipy
(`pip install scipy`; not a dependency of sphwarp).  Prints one JSON line with the time per
particle-step and the same figure for sphwarp's own step on the same lattice.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np


def rhs(x, v, rho, m, h, dp, eps=0.2, n=4.0, alpha=0.01, beta=0.02, c0=1.0, rho0=1.0, gamma=7.0):
    from scipy.spatial import cKDTree

    i, j = cKDTree(x).query_pairs(2.0 * h, output_type="ndarray").T
    i, j = np.concatenate([i, j]), np.concatenate([j, i])  # both directions: gather form
    norm = 10.0 / (7.0 * math.pi * h * h)
    p = rho0 * c0**2 / gamma * ((rho / rho0) ** gamma - 1.0)
    cs = c0 * (rho / rho0) ** (0.5 * (gamma - 1.0))
    pr2 = p / rho**2
    rab = x[i] - x[j]
    r = np.linalg.norm(rab, axis=1)
    q = r / h
    w = norm * np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, 0.25 * (2 - q) ** 3)
    dw = norm / h * np.where(q < 1, -3 * q + 2.25 * q**2, -0.75 * (2 - q) ** 2)
    grad = (dw / r)[:, None] * rab
    vab = v[i] - v[j]
    q1 = 1.0 / h
    wdp = norm * (1 - 1.5 * (dp * q1) ** 2 + 0.75 * (dp * q1) ** 3)
    ra = eps * np.maximum(-pr2, 0.0)
    coef = pr2[i] + pr2[j] + (ra[i] + ra[j]) * (w / wdp) ** n
    vr = np.sum(vab * rab, axis=1)
    mu = h * vr / (r * r + 0.01 * h * h)
    pi = (-alpha * 0.5 * (cs[i] + cs[j]) * mu + beta * mu * mu) / (0.5 * (rho[i] + rho[j]))
    coef = coef + np.where(vr < 0, pi, 0.0)
    nn = len(x)
    fij = -(m[j] * coef)[:, None] * grad
    acc = np.stack([np.bincount(i, weights=fij[:, k], minlength=nn) for k in range(x.shape[1])], axis=1)
    drho = np.bincount(i, weights=m[j] * np.sum(vab * grad, axis=1), minlength=nn)
    return acc, drho


def step(x, v, rho, m, h, dp, dt):
    """The paper's predictor-corrector (A4)-(A8), derivatives afresh each step (two evaluations)."""
    f0, d0 = rhs(x, v, rho, m, h, dp)
    xp = x + dt * v + 0.5 * dt * dt * f0
    vp = v + dt * f0
    rp = rho + dt * d0
    f1, d1 = rhs(xp, vp, rp, m, h, dp)
    return xp, vp + 0.5 * dt * (f1 - f0), rp + 0.5 * dt * (d1 - d0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=160_000)
    ap.add_argument("--steps", type=int, default=3)
    a = ap.parse_args()
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from sphwarp import Simulation
    from sphwarp.bench import _timed, lattice_overrides

    sim = Simulation.from_scene("disk", lattice_overrides(a.n), device="cpu")
    x = sim.positions().astype(np.float64)
    v = np.zeros_like(x)
    rho, m = sim.densities().astype(np.float64), sim.masses().astype(np.float64)
    c = sim.config
    h, dt = c.h, c.dt
    x, v, rho = step(x, v, rho, m, h, c.dp, dt)  # warm-up
    t0 = time.perf_counter()
    for _ in range(a.steps):
        x, v, rho = step(x, v, rho, m, h, c.dp, dt)
    base = (time.perf_counter() - t0) / a.steps
    sim.step(3)
    ours = _timed(lambda: sim.step(1), sim.device)
    out = {
        "n": sim.n,
        "numpy_ckdtree_us_per_particle_step": 1e6 * base / sim.n,
        "sphwarp_us_per_particle_step": 1e6 * ours / sim.n,
        "ratio": base / ours,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
