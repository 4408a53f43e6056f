"""Cubic-spline smoothing kernel (paper section 2; Monaghan & Lattanzio 1985; docs/paper.md).

    W(r, h) = sigma_D / h^D * w(q),  q = r / h, support 2h
    w(q) = 1 - 3/2 q^2 + 3/4 q^3     0 <= q < 1
    w(q) = (2 - q)^3 / 4             1 <= q < 2
    sigma_1 = 2/3, sigma_2 = 10/(7 pi), sigma_3 = 1/pi

The dimension enters only through the normalisation ``norm = sigma_D / h^D``, which the
host computes once per smoothing-length change (:func:`kernel_norm`) and passes to the
device functions, so one source serves 1D, 2D and 3D.  ``cubic_w``/``cubic_dwdr`` are the
device versions used by every SPH term; ``cubic_w_np``/``cubic_dwdr_np`` are NumPy twins
for host-side checks and analysis.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

SIGMA = {1: 2.0 / 3.0, 2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi}


def kernel_norm(dim: int, h: float) -> float:
    """sigma_D / h^D for the cubic spline in ``dim`` dimensions."""
    if dim not in SIGMA:
        raise ValueError(f"dimension must be 1, 2 or 3, got {dim}")
    return SIGMA[dim] / h**dim


@wp.func
def cubic_w(r: float, h: float, norm: float):
    """Kernel value W(r, h); ``norm`` = sigma_D / h^D (paper section 2)."""
    q = r / h
    if q < 1.0:
        return norm * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    if q < 2.0:
        t = 2.0 - q
        return norm * 0.25 * t * t * t
    return 0.0


@wp.func
def cubic_dwdr(r: float, h: float, norm: float):
    """Radial derivative dW/dr; grad_a W_ab = dW/dr * r_ab / r (paper section 2)."""
    q = r / h
    if q < 1.0:
        return norm / h * (-3.0 * q + 2.25 * q * q)
    if q < 2.0:
        t = 2.0 - q
        return -norm / h * 0.75 * t * t
    return 0.0


@wp.func
def cubic_w_dwdr(r: float, h: float, norm: float):
    """W and dW/dr together (one q, one branch) for the loops that need both."""
    q = r / h
    if q < 1.0:
        return norm * (1.0 - 1.5 * q * q + 0.75 * q * q * q), norm / h * (-3.0 * q + 2.25 * q * q)
    if q < 2.0:
        t = 2.0 - q
        return norm * 0.25 * t * t * t, -norm / h * 0.75 * t * t
    return 0.0, 0.0


def cubic_w_np(r, h: float, dim: int):
    """NumPy kernel value, same formula as :func:`cubic_w`."""
    q = np.asarray(r, dtype=np.float64) / h
    w = np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return kernel_norm(dim, h) * w


def cubic_dwdr_np(r, h: float, dim: int):
    """NumPy radial derivative, same formula as :func:`cubic_dwdr`."""
    q = np.asarray(r, dtype=np.float64) / h
    d = np.where(q < 1.0, -3.0 * q + 2.25 * q**2, np.where(q < 2.0, -0.75 * (2.0 - q) ** 2, 0.0))
    return kernel_norm(dim, h) / h * d


def cubic_d2wdr2_np(r, h: float, dim: int):
    """NumPy second radial derivative d^2W/dr^2 of the cubic spline (continuous, kinks at q = 1, 2).

    w''(q) = -3 + 9/2 q on 0 <= q < 1 and 3/2 (2 - q) on 1 <= q < 2; used by the dispersion analysis
    (paper section 3, (3.13)-(3.14)).
    """
    q = np.asarray(r, dtype=np.float64) / h
    d = np.where(q < 1.0, -3.0 + 4.5 * q, np.where(q < 2.0, 1.5 * (2.0 - q), 0.0))
    return kernel_norm(dim, h) / h**2 * d
