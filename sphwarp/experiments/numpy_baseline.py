"""The reference that `sphwarp bench` compares with: a plain NumPy + scipy cKDTree version of the
solver's 2D fluid step (the issue's peer figures quote "NumPy + cKDTree ~5-6 us per particle-step
at 160k").  The solver does not use it, and sphwarp does not depend on scipy: without it
:func:`run` raises ImportError and the bench reports the baseline as skipped.

Same physics as the disk case of `sphwarp bench speed`: cubic spline h = 1.3 dp, Tait EOS,
continuity (3.2), momentum (2.1) with Monaghan's viscosity (alpha = 0.01, beta = 0.02) and the
artificial pressure (2.4) (eps = 0.2, n = 4), the paper's predictor-corrector (A4)-(A8) with two
evaluations per step, on the same lattice (built by sphwarp's disk builder, no Warp kernel run).
"""

from __future__ import annotations

import math
import time

import numpy as np

SCIPY_MISSING = (
    "the NumPy + cKDTree baseline needs scipy (not a dependency of sphwarp; in the dev extra): "
    "pip install scipy"
)


def kdtree():
    """scipy's cKDTree, imported only here; ImportError with the install hint where scipy is
    missing, and with the import's own error where scipy is there but does not import."""
    try:
        from scipy.spatial import cKDTree
    except ImportError as e:
        import importlib.util

        if importlib.util.find_spec("scipy") is None:
            raise ImportError(SCIPY_MISSING) from None
        raise ImportError(f"scipy is installed but does not import: {e}") from None
    return cKDTree


def rhs(x, v, rho, m, h, dp, eps=0.2, n=4.0, alpha=0.01, beta=0.02, c0=1.0, rho0=1.0, gamma=7.0):
    """(dv/dt, d rho/dt) of the 2D fluid at (x, v, rho)."""
    i, j = kdtree()(x).query_pairs(2.0 * h, output_type="ndarray").T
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


def run(overrides: dict, steps: int = 3) -> dict:
    """Time ``steps`` steps (after one untimed) of the disk scene with ``overrides``: the particle
    count, seconds per step and ns per particle-step.  ImportError without scipy."""
    from sphwarp.config import load_scene
    from sphwarp.scenes import build

    kdtree()  # fail before building the lattice where scipy is missing
    c = load_scene("disk", overrides)
    p = build(c)
    x = p.x.astype(np.float64)
    v = np.zeros_like(x)
    rho, m = p.rho.astype(np.float64), p.m.astype(np.float64)
    x, v, rho = step(x, v, rho, m, c.h, c.dp, c.dt)  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        x, v, rho = step(x, v, rho, m, c.h, c.dp, c.dt)
    base = (time.perf_counter() - t0) / steps
    return {
        "n": len(x),
        "steps": steps,
        "seconds_per_step": base,
        "ns_per_particle_step": 1e9 * base / len(x),
    }
