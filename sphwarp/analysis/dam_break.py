"""Measures of the dam break (scenes/dam_break.toml; docs/dam_break.md): the surge front, the
pressure at a wall sensor, and the landmarks of a sensor's pressure history.

Times are in t sqrt(g/H), pressures in P / (rho0 g H), the front in Z = x / a (a: the column's
width), Martin & Moyce's and Buchner's scalings (sphwarp/experiments/data/README.md).
"""

from __future__ import annotations

import numpy as np

from sphwarp.core.kernels import cubic_w_np
from sphwarp.core.particles import FLUID


def front(x: np.ndarray, body: np.ndarray) -> float:
    """The surge front: the largest x of a fluid particle (the column's back wall at x = 0)."""
    return float(x[body == FLUID, 0].max())


def sensor_pressure(
    x: np.ndarray,
    p: np.ndarray,
    rho: np.ndarray,
    m: np.ndarray,
    body: np.ndarray,
    wall_x: float,
    y_lo: float,
    y_hi: float,
    h: float,
    points: int,
    clip: bool = False,
) -> float:
    """Mean over ``points`` points spread over [y_lo, y_hi] on the wall face x = ``wall_x`` of the
    fluid pressure there, each a Shepard-normalised SPH interpolation sum_b P_b W_ab m_b / rho_b /
    sum_b W_ab m_b / rho_b (cubic spline, support 2h); 0 at a point no fluid particle reaches (a
    dry wall).  ``clip``: P_b < 0 counts as 0 (TrixiParticles.jl's sensor; with the acoustic
    noise of a weakly compressible fluid it biases a time mean upwards)."""
    fluid = body == FLUID
    near = fluid & (x[:, 0] > wall_x - 2.0 * h) & (x[:, 1] > y_lo - 2.0 * h) & (x[:, 1] < y_hi + 2.0 * h)
    if not np.any(near):
        return 0.0
    xs, vol, ps = x[near].astype(np.float64), (m[near] / rho[near]).astype(np.float64), p[near]
    if clip:
        ps = np.maximum(ps, 0.0)
    ys = y_lo + (np.arange(points) + 0.5) * (y_hi - y_lo) / points
    probe = np.stack([np.full(points, wall_x), ys], axis=1)
    r = np.linalg.norm(probe[:, None, :] - xs[None, :, :], axis=2)
    w = cubic_w_np(r, h, 2) * vol[None, :]
    total = w.sum(axis=1)
    safe = np.where(total > 0.0, total, 1.0)
    return float(np.mean(np.where(total > 0.0, (w @ ps) / safe, 0.0)))


def running_mean(p: np.ndarray, k: int) -> np.ndarray:
    """Running mean over ``k`` samples (k odd), shorter at the ends."""
    if k <= 1 or len(p) < k:
        return p
    c = np.convolve(np.ones(len(p)), np.ones(k), "same")
    return np.convolve(p, np.ones(k), "same") / c


def pressure_landmarks(
    tau: np.ndarray,
    p: np.ndarray,
    arrival_level: float = 0.1,
    first_window: float = 1.0,
    plateau: tuple[float, float] = (3.5, 5.0),
    second: tuple[float, float] = (5.0, 6.5),
    smooth: float = 0.0,
) -> dict:
    """Arrival (first tau with p >= ``arrival_level``, linearly interpolated), first peak (max
    within ``first_window`` after arrival: value and time), plateau (mean over ``plateau``) and
    second peak (max over ``second``: value and time) of a sensor history; ``smooth``: a running
    mean over that span of tau first (the peaks of a noisy series)."""
    tau, p = np.asarray(tau, dtype=np.float64), np.asarray(p, dtype=np.float64)
    if smooth > 0.0 and len(tau) > 2:
        k = max(1, int(round(smooth / np.median(np.diff(tau))))) | 1
        p = running_mean(p, k)
    out: dict = {
        "arrival": None,
        "peak1": None,
        "t_peak1": None,
        "plateau": None,
        "peak2": None,
        "t_peak2": None,
    }
    above = np.nonzero(p >= arrival_level)[0]
    if len(above) == 0:
        return out
    i = above[0]
    if i > 0:
        f = (arrival_level - p[i - 1]) / (p[i] - p[i - 1])
        out["arrival"] = float(tau[i - 1] + f * (tau[i] - tau[i - 1]))
    else:
        out["arrival"] = float(tau[i])
    for key, (lo, hi) in (("1", (out["arrival"], out["arrival"] + first_window)), ("2", second)):
        sel = np.nonzero((tau >= lo) & (tau <= hi))[0]
        if len(sel):
            k = sel[np.argmax(p[sel])]
            out["peak" + key], out["t_peak" + key] = float(p[k]), float(tau[k])
    sel = (tau >= plateau[0]) & (tau <= plateau[1])
    if np.any(sel):
        out["plateau"] = float(p[sel].mean())
    return out


def front_error(T: np.ndarray, Z: np.ndarray, T_ref: np.ndarray, Z_ref: np.ndarray, Z_max: float) -> dict:
    """The front against a reference at the reference's times up to where it reaches ``Z_max``
    (the far wall) and within the simulated span: max and mean |Z - Z_ref| / Z_ref, the signed
    (Z - Z_ref) / Z_ref at each point compared, their number, and the time the simulated front
    reaches Z_max (None: it did not)."""
    T, Z = np.asarray(T, dtype=np.float64), np.asarray(Z, dtype=np.float64)
    sel = (T_ref <= T[-1]) & (T_ref >= T[0]) & (Z_ref < Z_max)
    signed = (np.interp(T_ref[sel], T, Z) - Z_ref[sel]) / Z_ref[sel]
    rel = np.abs(signed)
    hit = np.nonzero(Z >= Z_max)[0]
    return {
        "max": float(rel.max()) if len(rel) else None,
        "mean": float(rel.mean()) if len(rel) else None,
        "signed": signed,
        "points": int(sel.sum()),
        "t_wall": float(T[hit[0]]) if len(hit) else None,
    }
