"""Extreme 1D expansion (paper section 4, Figs 9-11; SPEC section 7).

Particles uniform on [-L, L] at spacing dp (201 for L = 10, dp = 0.1), rho = rho0, v = zeta0 x.
"""

from __future__ import annotations

import numpy as np

from sphwarp.config import Config
from sphwarp.particles import Particles, jitter


def build(c: Config) -> Particles:
    cells = int(round(2.0 * c.half_width / c.dp))
    x = np.linspace(-c.half_width, c.half_width, cells + 1)[:, None]
    v = c.zeta0 * x  # the exact initial velocity, before the noise
    x = jitter(x, c.noise, c.dp, c.seed)
    n = len(x)
    return Particles(x=x, v=v, rho=np.full(n, c.rho0), m=np.full(n, c.rho0 * c.dp))
