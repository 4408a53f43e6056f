"""Measured runs that more than one command makes: the expansion to t = 2.26 (``accuracy``, the
CFL sweep of ``stress``), the disk until clumping (``accuracy`` onset, the ``stress`` maps) and the
rings' collision (``check rings``, the ``stress`` rings sweep).  Each runs one simulation through
:mod:`sphwarp.experiments.runner` and returns one row (a dict).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from sphwarp.analysis import metrics
from sphwarp.experiments import runner
from sphwarp.simulation import Simulation

T_VEL = 2.26  # the expansion's velocity error is measured here (the paper's Fig 9)
T_ONSET = 2.08  # disk runs go on to here (twice the paper's 1000 steps): late (transverse) onsets
F05_ONSET = 0.01  # clumping: more than 1 % of the particles with a neighbour closer than 0.5 dp
MODE_ONSET = 0.05  # lattice disorder: an axis-mode amplitude above 0.05 dp (start-up level ~0.003)
ERROR_WIDTH = 160  # characters of a blow-up's message kept in a row


def expansion_run(
    dp: float,
    dt: float | None,
    integrator: str,
    device: str | None = None,
    eps: float = 0.2,
    overrides: dict | None = None,
) -> dict:
    """One timed expansion run to t = 2.26: wall seconds, velocity error (central 80 %), density error."""
    ov = {"dp": dp, "integrator": integrator, "eps": eps, **({"dt": dt} if dt is not None else {})}
    ov.update(overrides or {})
    t0 = time.perf_counter()
    sim = runner.simulation("expansion_1d", ov, device)
    row = {"case": "expansion", "dp": dp, "dt": dt, "integrator": integrator, "n": sim.n}
    done = runner.run(sim, t_end=T_VEL, catch=True, started=t0)
    if done.blowup:
        nan = math.nan
        return {**row, "seconds": done.wall_s, "steps": sim.step_count, "verr80": nan, "rho_err": nan,
                "blowup": True}  # fmt: skip
    x, v, rho = sim.positions(), sim.velocities(), sim.densities()
    c = sim.config
    x0 = sim.initial.x.ravel()
    ic = metrics.central_index(x0)
    verr = metrics.expansion_velocity_error(
        x, v, sim.t, metrics.central_mask(x0, c.half_width, 0.8), c.zeta0, c.half_width
    )
    rerr = abs(metrics.expansion_density_error(float(rho[ic]), sim.t, c.zeta0, c.rho0))
    return {**row, "seconds": done.wall_s, "steps": sim.step_count, "verr80": verr, "rho_err": rerr,
            "blowup": False}  # fmt: skip


def disk_onset(
    overrides: dict,
    device: str | None = None,
    t_max: float = T_ONSET,
    check_dt: float = 0.01,
    scene: str = "disk",
    threshold: float = F05_ONSET,
    modes: bool = False,
) -> dict:
    """The disk until f05 > ``threshold`` (``onset``, None if not by t_max), checked every
    ``check_dt``; blow-up reported, never raised.

    ``modes``: also the first t at which an axis mode of the interior lattice (:func:`axis_modes`,
    initial radius < R - 4 h) exceeds MODE_ONSET dp (``mode_onset``), which component (``mode``)
    and their ratio ``trans_long`` then.
    """
    t0 = time.perf_counter()
    sim = runner.simulation(scene, overrides, device)
    c = sim.config
    out: dict = {"n": sim.n, "onset": None}
    if modes:
        x0 = sim.initial.x.copy()
        inner = np.linalg.norm(x0, axis=1) < c.radius - 4.0 * c.h_over_dp * c.dp
        out.update(mode_onset=None, mode=None)
    out.update(blowup=False, f05_end=0.0)

    def check(s: Simulation) -> bool:
        x = s.positions()
        if modes and out["mode_onset"] is None:
            m = axis_modes(x[inner], x0[inner], c.dp)
            if max(m.values()) > MODE_ONSET:
                out["mode_onset"] = round(s.t, 4)
                out["mode"] = "longitudinal" if m["long"] >= m["trans"] else "transverse"
                out["trans_long"] = m["trans"] / m["long"]
        out["f05_end"] = metrics.clumping(x, c.dp)["f05"]
        if out["f05_end"] > threshold:
            out["onset"] = round(s.t, 4)
            return True
        return False

    done = runner.run(sim, t_end=t_max, observe=check, interval=check_dt, catch=True, started=t0)
    if done.blowup:
        out.update(blowup=True, blowup_t=done.t_error, error=done.error[:ERROR_WIDTH])
    out["t_reached"] = sim.t
    out["seconds"] = done.wall_s
    return out


def axis_modes(x, x0, dp: float) -> dict:
    """Short-wavelength lattice modes along the axes, from the displacement u = (x - x0) / dp of a
    lattice-initialised 2D set: the second differences u(i+1) - 2 u(i) + u(i-1) along each lattice
    axis, split into the component along that axis ("long", a longitudinal k = pi mode) and across
    it ("trans", transverse), RMS over both axes and the particles with both neighbours, divided
    by 4: a mode of amplitude A (in dp) at k = pi / dp along one axis reads A / sqrt(2), the same
    mode along both axes A; smooth motion (the disk's contraction) contributes O((dp / R)^2)."""
    x, x0 = np.asarray(x, dtype=np.float64), np.asarray(x0, dtype=np.float64)
    ij = np.rint((x0 - x0.min(axis=0)) / dp).astype(np.int64)
    grid = -np.ones(tuple(ij.max(axis=0) + 3), dtype=np.int64)
    grid[ij[:, 0] + 1, ij[:, 1] + 1] = np.arange(len(x))
    u = (x - x0) / dp
    parts: dict[str, list] = {"long": [], "trans": []}
    for axis in (0, 1):
        e = np.eye(2, dtype=np.int64)[axis]
        ip = grid[ij[:, 0] + 1 + e[0], ij[:, 1] + 1 + e[1]]
        im = grid[ij[:, 0] + 1 - e[0], ij[:, 1] + 1 - e[1]]
        ok = (ip >= 0) & (im >= 0)
        d2 = u[ip[ok]] - 2.0 * u[ok] + u[im[ok]]
        parts["long"].append(d2[:, axis])
        parts["trans"].append(d2[:, 1 - axis])
    return {k: float(np.sqrt(np.mean(np.concatenate(v) ** 2)) / 4.0) for k, v in parts.items()}


def rings(
    overrides: dict | None = None,
    device: str | None = None,
    progress: Callable | None = None,
    scene: str = "rings",
    every_t: float = 0.5,
    out: str | None = None,
    frame_every_t: float = 1.0,
    catch: bool = False,
) -> dict:
    """Collision metrics of the rubber rings, recorded every ``every_t`` time units.

    Times and lengths are reported in the paper's units (1 cm, 1 cm / c0) whatever the scene's.

    ``out``: also write an HDF5 run file with a frame every ``frame_every_t`` (for the figures).
    ``catch``: a blow-up returns ``{"blowup": True, "error": its message}`` instead of raising.
    """
    from sphwarp.analysis import rings as rm

    sim = runner.simulation(scene, overrides, device)
    c = sim.config
    body = sim.body
    m = sim.masses()
    dt = sim.stable_dt()
    every = max(1, int(round(every_t * c.r_outer / 4.0 / c.c0 / dt)))
    lu = c.r_outer / 4.0  # the paper's length unit, 1 cm (outer radius 4 cm): 1 in `rings`, 0.01 m in SI
    tu = lu / c.c0  # its time unit, 1 cm / c0
    frames: list[dict] = []
    writer = runner.writer(sim, out)
    frame_every = max(1, int(round(frame_every_t * tu / dt)))

    def record(s: Simulation) -> None:
        if writer is not None and s.step_count % frame_every == 0:
            writer.write(s)
        if s.step_count % every and s.t < c.t_end - 0.5 * dt:
            return
        fm = rm.frame_metrics(s.positions(), s.velocities(), s.densities(), m, s.stresses(), body, c.dp,
                              c.rho0, c.c0, c.mu)  # fmt: skip
        fm["t"] = s.t
        frames.append(fm)

    done = runner.run(sim, observe=record, progress=progress, catch=catch, out=writer)
    if done.blowup:
        return {"blowup": True, "error": done.error}
    wall = done.wall_s
    t = np.array([f["t"] for f in frames]) / tu
    gap = np.array([f["gap"] for f in frames]) / c.dp
    comd = np.array([f["com1"] - f["com0"] for f in frames])
    res: dict = {"eps": c.eps, "n": sim.n, "t_end": float(t[-1]), "wall_s": wall}
    res["ms_per_step"] = 1e3 * wall / max(sim.step_count, 1)
    touching = np.nonzero(gap < 1.0)[0]
    i_c = int(touching[0]) if len(touching) else None
    res["t_contact"] = float(t[i_c]) if i_c is not None else None
    i_m = int(np.argmin(comd))
    res["t_max_compression"] = float(t[i_m])
    # separation: the rings' pieces (not a stray particle) more than the kernel's reach 2h apart
    gap_pieces = np.array([f["gap_pieces"] for f in frames]) / c.dp
    sep = np.nonzero((gap_pieces > 2.0 * c.h_over_dp) & (np.arange(len(t)) > i_m))[0]
    res["t_separation"] = float(t[sep[0]]) if len(sep) else None
    for lk in rm.LINKS:
        key = f"{lk:g}"
        res[f"frag_max_{key}"] = max(max(f["frag0"][key], f["frag1"][key]) for f in frames)
    res["frag_end_1.5"] = max(frames[-1]["frag0"]["1.5"], frames[-1]["frag1"]["1.5"])
    pieces = np.array([max(f["pieces0"], f["pieces1"]) for f in frames])
    res["pieces_max"] = int(pieces.max())
    res["pieces_end"] = int(pieces[-1])
    res["t_first_piece"] = float(t[np.argmax(pieces > 1)]) if pieces.max() > 1 else None
    near = np.abs(t - t[i_m]) <= 10.0
    res["frag_near_max_compression_1.5"] = max(
        max(f["frag0"]["1.5"], f["frag1"]["1.5"]) for f, ok in zip(frames, near, strict=True) if ok
    )
    if i_c is not None:
        for us in (500, 1000):
            target = t[i_c] + us / rm.US_PER_UNIT
            if target <= t[-1] + 1e-9:
                j = int(np.argmin(np.abs(t - target)))
                res[f"dx_{us}us"] = 0.5 * (frames[j]["dx0"] + frames[j]["dx1"]) / lu
                res[f"dy_{us}us"] = 0.5 * (frames[j]["dy0"] + frames[j]["dy1"]) / lu
    vcom = np.array([f["vcom0"] for f in frames]) / c.c0
    res["vcom_min"] = float(vcom.min())
    res["vcom_end"] = float(vcom[-1])
    res["vcom_right_end"] = float(frames[-1]["vcom1"] / c.c0)
    p = np.array([f["momentum"] for f in frames])
    v0 = sim.initial.v
    scale = float(np.sum(sim.initial.m * np.linalg.norm(v0, axis=1)))
    res["momentum_err"] = float(np.abs(p - p[0]).max() / scale)
    e = np.array([sum(f["energy"]) for f in frames])
    res["energy_0"] = float(e[0])
    res["energy_end"] = float(e[-1])
    res["series"] = {
        "t": t.tolist(),
        "gap_dp": gap.tolist(),
        "gap_pieces_dp": gap_pieces.tolist(),
        "frag_1.5": [[f["frag0"]["1.5"], f["frag1"]["1.5"]] for f in frames],
        "pieces": [[f["pieces0"], f["pieces1"]] for f in frames],
        "vcom": [[f["vcom0"], f["vcom1"]] for f in frames],
        "dx": [[f["dx0"], f["dx1"]] for f in frames],
        "dy": [[f["dy0"], f["dy1"]] for f in frames],
        "energy": [f["energy"] for f in frames],
    }
    return res
