"""Figures 7-11 of Monaghan (2000), "SPH without a tensile instability", from sphwarp runs.

    python tools/figures.py [--out DIR] [--device cpu|cuda:0] [--only fig7_8,fig9,fig10,fig11,sphere]

Each simulation runs once and feeds every figure that needs it:

* disk (the paper's section 4, "Dynamics of a Disk"), eps = 0 and 0.2, 1000 steps (t = 1.04):
  Figs 7-8;
* expansion_1d (section 4, the 1D expansion with its exact solution), eps = 0 and 0.2, to t = 5
  with a callback every step: Figs 9-11;
* sphere (the disk's 3D counterpart), eps = 0 and 0.2, 400 steps (t = 1.04): a central slab.

Writes PNGs and ``summary.json`` (the key numbers) to DIR, default ``out/figures``; with ``--only``
the sections of an existing ``summary.json`` that were not recomputed are kept.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

from sphwarp import Simulation, __version__
from sphwarp.analysis import metrics
from sphwarp.core.neighbors import nearest_distances

wp.config.log_level = wp.LOG_WARNING

EPSILONS = (0.0, 0.2)
DISK_STEPS = 1000  # the paper's Figs 7-8: "after 1000 steps" (t = 1.04 at dt = 0.2 h / c0)
SPHERE_STEPS = 400  # t = 1.04 at the sphere scene's dt
CLUMP_TIMES = (0.26, 0.52, 1.04)
EXP_T_END = 5.0
T_FIG9, T_FIG10 = 2.26, 2.94
EXP_TIMES = (T_FIG9, T_FIG10, 3.0, 4.0, 5.0)
FIGURES = ("fig7_8", "fig9", "fig10", "fig11", "sphere")
COLORS = {0.0: "tab:red", 0.2: "tab:blue"}


def _pyplot():
    """matplotlib.pyplot on the Agg backend, or exit with a one-line hint."""
    try:
        import matplotlib
    except ImportError:
        sys.exit("tools/figures.py needs matplotlib: pip install sphwarp[figures]")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class Snapshots:
    """Callback keeping, for each target time, the state of the callback nearest to it."""

    def __init__(self, times, velocities: bool = False):
        self.times = tuple(times)
        self.velocities = velocities
        self.best = {t: (math.inf, None) for t in self.times}

    def __call__(self, sim: Simulation) -> None:
        better = [t for t in self.times if abs(sim.t - t) < self.best[t][0]]
        if not better:
            return
        state = {"t": float(sim.t), "step": int(sim.step_count), "x": sim.positions().copy()}
        if self.velocities:
            state["v"] = sim.velocities().copy()
        for t in better:
            self.best[t] = (abs(sim.t - t), state)

    def __getitem__(self, t: float) -> dict:
        return self.best[t][1]


def _eps_label(eps: float) -> str:
    return f"ε = {eps:g}"


def _finite(v):
    """JSON-safe numbers: inf / nan become None."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


# -- simulations ------------------------------------------------------------------------------------
def run_clumping_scene(scene: str, steps: int, device: str | None) -> dict:
    """A disk / sphere run per eps: snapshots at CLUMP_TIMES and the clumping metrics there."""
    out = {}
    for eps in EPSILONS:
        sim = Simulation.from_scene(scene, {"eps": eps}, device=device)
        snaps = Snapshots(CLUMP_TIMES + (0.0,))
        t0 = time.perf_counter()
        sim.run(steps=steps, every=1, callback=snaps)
        wall = time.perf_counter() - t0
        dp = float(sim.config.dp)
        clump = {}
        for t in CLUMP_TIMES:
            s = snaps[t]
            clump[f"{t:g}"] = {"t": round(s["t"], 6), "step": s["step"], **metrics.clumping(s["x"], dp)}
        out[eps] = {
            "sim": sim,
            "snaps": snaps,
            "metrics": clump,
            "n": sim.n,
            "dp": dp,
            "wall_s": wall,
            "final": {"t": float(sim.t), "step": sim.step_count, "x": sim.positions().copy()},
        }
        print(f"  {scene} eps={eps:g}: N={sim.n}, {sim.step_count} steps to t={sim.t:.4f} in {wall:.1f} s")
    return out


def run_expansion(device: str | None) -> dict:
    """The 1D expansion per eps to t = 5: central density every step and snapshots for Figs 9-10."""
    out = {}
    for eps in EPSILONS:
        sim = Simulation.from_scene("expansion_1d", {"eps": eps}, device=device)
        x0 = sim.initial.x.ravel().copy()
        ic = metrics.central_index(x0)
        snaps = Snapshots(EXP_TIMES, velocities=True)
        trace_t, trace_rho = [], []

        def record(s, snaps=snaps, trace_t=trace_t, trace_rho=trace_rho, ic=ic):
            trace_t.append(float(s.t))
            trace_rho.append(float(s.densities()[ic]))
            snaps(s)

        t0 = time.perf_counter()
        sim.run(t_end=EXP_T_END, every=1, callback=record)
        wall = time.perf_counter() - t0
        c = sim.config
        L, zeta0, rho0 = float(c.half_width), float(c.zeta0), float(c.rho0)
        t = np.array(trace_t)
        rho = np.array(trace_rho)
        err = (rho - rho0 / (1.0 + zeta0 * t)) * (1.0 + zeta0 * t) / rho0
        big = np.nonzero(np.abs(err) > 0.1)[0]
        s9 = snaps[T_FIG9]
        vel = {}
        for frac in (0.8, 0.9):
            mask = metrics.central_mask(x0, L, frac)
            vel[f"central_{int(frac * 100)}"] = metrics.expansion_velocity_error(
                s9["x"], s9["v"], s9["t"], mask, zeta0, L
            )
        adj = {f"{tt:g}": metrics.spacing_adjacency(snaps[tt]["x"], x0, L) for tt in (T_FIG10, 3.0, 4.0, 5.0)}
        out[eps] = {
            "sim": sim,
            "x0": x0,
            "ic": ic,
            "snaps": snaps,
            "t": t,
            "rho": rho,
            "err": err,
            "wall_s": wall,
            "summary": {
                "n": sim.n,
                "central_particle": {"index": ic, "x0": float(x0[ic])},
                "velocity_error_t2.26": {"t": round(s9["t"], 6), **vel},
                "max_central_density_error": float(np.max(np.abs(err))),
                "t_density_error_exceeds_10pct": float(t[big[0]]) if len(big) else None,
                "central_density_error_at": {
                    f"{tt:g}": float(err[np.argmin(np.abs(t - tt))]) for tt in (2.26, 3.0, 4.0, 5.0)
                },
                "adj": adj,
                "h_final": float(sim.h),
                "wall_s": round(wall, 2),
            },
        }
        print(
            f"  expansion_1d eps={eps:g}: N={sim.n}, {sim.step_count} steps to t={sim.t:.4f} in {wall:.1f} s"
        )
    return out


# -- figures ---------------------------------------------------------------------------------------------
def _square_xy(ax, lim: float) -> None:
    """Equal-aspect x-y axes over [-lim, lim]^2 (the disk and the sphere slab)."""
    ax.set_aspect("equal")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=150)
    print(path)


def fig7_8(plt, disk: dict, out: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.8), constrained_layout=True)
    lim = 1.08 * max(float(np.max(np.abs(disk[eps]["final"]["x"]))) for eps in EPSILONS)
    for ax, eps in zip(axes, EPSILONS, strict=True):
        r = disk[eps]
        f = r["final"]
        m = metrics.clumping(f["x"], r["dp"])
        x = f["x"]
        ax.scatter(x[:, 0], x[:, 1], s=3.0, c="k", linewidths=0)
        _square_xy(ax, lim)
        ax.set_title(
            f"{'Fig 7' if eps == 0 else 'Fig 8'}: {_eps_label(eps)}, t = {f['t']:.2f} (step {f['step']}), "
            f"N = {r['n']}\nf05 = {m['f05']:.3f}, f07 = {m['f07']:.3f}, dmin = {m['dmin']:.3g} Δp",
            fontsize=10,
        )
    fig.suptitle("Disk in tension (ρ = 0.98 ρ0, h = 1.3 Δp, n = 4): particle positions", fontsize=11)
    _save(fig, out / "fig7_8_disk.png")
    plt.close(fig)


def _expansion_state(r: dict, t: float):
    """Snapshot nearest t, sorted by position: (t, x, v, x0 of the same particles, zeta(t))."""
    s = r["snaps"][t]
    x, v = s["x"].ravel(), s["v"].ravel()
    order = np.argsort(x)
    zeta = metrics.expansion_exact(s["t"], float(r["sim"].config.zeta0))["zeta"]
    return s["t"], x[order], v[order], r["x0"][order], zeta


def fig9(
    plt, exp: dict, out: Path, t: float = T_FIG9, name: str = "fig9_velocity.png", tag: str = "Fig 9"
) -> None:
    """v against x over the whole material, and the deviation v - zeta x on an interior scale."""
    fig, axes = plt.subplots(
        2, 2, figsize=(11, 7.5), sharex="col", height_ratios=(2, 1.3), constrained_layout=True
    )
    L = float(exp[EPSILONS[0]]["sim"].config.half_width)
    # deviation scale: what the central 80% reaches (the boundary zones run off it), same for both eps
    dev = max(
        float(np.max(np.abs((v - z * x)[metrics.central_mask(x0, L, 0.8)])))
        for _, x, v, x0, z in (_expansion_state(exp[eps], t) for eps in EPSILONS)
    )
    for col, eps in enumerate(EPSILONS):
        r = exp[eps]
        ts, x, v, x0, zeta = _expansion_state(r, t)
        xs = np.array([x.min(), x.max()])
        ax = axes[0, col]
        ax.plot(xs, zeta * xs, "-", color="0.6", lw=1.0, label="exact v = ζ(t) x")
        ax.plot(x, v, ".", ms=3, color=COLORS[eps], label="SPH")
        ax.set_ylabel("v / c0")
        e80 = metrics.expansion_velocity_error(x, v, ts, metrics.central_mask(x0, L, 0.8), 1.0, L)
        e90 = metrics.expansion_velocity_error(x, v, ts, metrics.central_mask(x0, L, 0.9), 1.0, L)
        ax.set_title(
            f"{tag}{'ab'[col]}: {_eps_label(eps)}, t = {ts:.2f}, N = {r['sim'].n}\n"
            f"max |v − ζx| / (ζ0 L): central 80% {e80:.2%}, central 90% {e90:.2%}",
            fontsize=10,
        )
        ax.legend(loc="upper left", fontsize=8)
        ax = axes[1, col]
        ax.plot(x, v - zeta * x, ".-", ms=3, lw=0.5, color=COLORS[eps])
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_ylim(-1.4 * dev, 1.4 * dev)
        ax.set_xlabel("x")
        ax.set_ylabel("v − ζ(t) x")
        ax.set_title("deviation from exact, interior scale (boundary zones off scale)", fontsize=9)
    fig.suptitle("Extreme 1D expansion: velocity against position", fontsize=11)
    _save(fig, out / name)
    plt.close(fig)


def fig10(
    plt,
    exp: dict,
    out: Path,
    t: float = T_FIG10,
    name: str = "fig10_centre.png",
    tag: str = "Fig 10",
    window: float = 5.0,
) -> None:
    """v against x near the centre (markers at the particles) and the consecutive spacings."""
    fig, axes = plt.subplots(
        2, 2, figsize=(11, 7), sharex=True, height_ratios=(2, 1), constrained_layout=True
    )
    L = float(exp[EPSILONS[0]]["sim"].config.half_width)
    dp0 = float(exp[EPSILONS[0]]["sim"].config.dp)
    spread = []
    for col, eps in enumerate(EPSILONS):
        r = exp[eps]
        ts, x, v, _, zeta = _expansion_state(r, t)
        keep = np.abs(x) <= window
        xk, vk = x[keep], v[keep]
        xs = np.array([-window, window])
        ax = axes[0, col]
        ax.plot(xs, zeta * xs, "-", color="0.6", lw=1.0, label="exact v = ζ(t) x")
        ax.plot(xk, vk, "o", ms=5, mfc="none", color=COLORS[eps], label="SPH particles")
        lo, hi = min(float(vk.min()), -zeta * window), max(float(vk.max()), zeta * window)
        rug = lo - 0.1 * (hi - lo)  # the particle positions as ticks below the data
        ax.plot(xk, np.full_like(xk, rug), "|", ms=14, color=COLORS[eps], label="positions")
        ax.set_xlim(-window, window)
        ax.set_ylabel("v / c0")
        adj = metrics.spacing_adjacency(r["snaps"][t]["x"], r["x0"], L)
        ax.set_title(f"{tag}{'ab'[col]}: {_eps_label(eps)}, t = {ts:.2f}, adj = {adj:.2f}", fontsize=10)
        ax.legend(loc="upper left", fontsize=8)
        ax = axes[1, col]
        exact = dp0 * (1.0 + float(r["sim"].config.zeta0) * ts)
        gaps = np.diff(x) / exact
        mids = 0.5 * (x[1:] + x[:-1])
        g = np.abs(mids) <= window
        ax.plot(mids[g], gaps[g], "o-", ms=4, lw=0.8, color=COLORS[eps])
        ax.axhline(1.0, color="0.6", lw=0.8)
        spread.append(float(np.max(np.abs(gaps[g] - 1.0))))
        ax.set_xlabel("x")
        ax.set_ylabel("spacing / Δp(1 + ζ0 t)")
    half = max(0.03, 1.25 * max(spread))  # the same zoomed scale for both eps
    for ax in axes[1]:
        ax.set_ylim(max(0.0, 1.0 - half), 1.0 + half)
    fig.suptitle(
        f"Extreme 1D expansion near the centre (|x| ≤ {window:g}): pairing shows as alternating spacings",
        fontsize=11,
    )
    _save(fig, out / name)
    plt.close(fig)


def fig11(plt, exp: dict, out: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    c = exp[EPSILONS[0]]["sim"].config
    ts = np.linspace(0.0, EXP_T_END, 400)
    axes[0].plot(
        ts, float(c.rho0) / (1.0 + float(c.zeta0) * ts), "-", color="k", lw=1.2, label="exact ρ0 / (1 + ζ0 t)"
    )
    for eps in EPSILONS:
        r = exp[eps]
        tt = r["summary"]["t_density_error_exceeds_10pct"]
        note = f", |err| > 10% from t = {tt:.2f}" if tt is not None else ", |err| ≤ 10% throughout"
        axes[0].plot(r["t"], r["rho"], "--", color=COLORS[eps], lw=1.4, label=_eps_label(eps) + note)
        axes[1].plot(r["t"], 100.0 * r["err"], "-", color=COLORS[eps], lw=1.2, label=_eps_label(eps))
    axes[0].set_xlabel("t")
    axes[0].set_ylabel("ρ of the central particle / ρ0")
    axes[0].set_title("Fig 11: density of the central particle", fontsize=10)
    axes[0].legend(fontsize=8)
    axes[1].set_yscale("symlog", linthresh=1.0)
    axes[1].axhline(0.0, color="k", lw=0.8)
    for y in (-10.0, 10.0):
        axes[1].axhline(y, color="0.6", lw=0.6, ls=":")
    axes[1].set_xlabel("t")
    axes[1].set_ylabel("(ρ − ρ_exact) / ρ_exact  [%]  (symlog)")
    axes[1].set_title("relative error of the central density (dotted: ±10%)", fontsize=10)
    axes[1].legend(fontsize=8, loc="upper left")
    fig.suptitle("Extreme 1D expansion: central density against time", fontsize=11)
    _save(fig, out / "fig11_density.png")
    plt.close(fig)


def fig_sphere(plt, sphere: dict, out: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 5.6), constrained_layout=True)
    lim = 1.08 * max(float(np.max(np.abs(sphere[eps]["final"]["x"][:, :2]))) for eps in EPSILONS)
    for ax, eps in zip(axes, EPSILONS, strict=True):
        r = sphere[eps]
        f = r["final"]
        m = r["metrics"][f"{CLUMP_TIMES[-1]:g}"]
        x = f["x"]
        dnn = nearest_distances(x, 2.0 * r["dp"]) / r["dp"]  # over the whole ball, in dp
        slab = np.abs(x[:, 2]) < r["dp"]
        sc = ax.scatter(
            x[slab, 0],
            x[slab, 1],
            s=9.0,
            c=np.minimum(dnn[slab], 2.0),
            cmap="viridis",
            vmin=0.0,
            vmax=1.2,
            linewidths=0,
        )
        _square_xy(ax, lim)
        ax.set_title(
            f"{_eps_label(eps)}, t = {f['t']:.2f} (step {f['step']}), N = {r['n']}"
            f", slab {int(slab.sum())}\n"
            f"whole ball: f05 = {m['f05']:.3f}, f07 = {m['f07']:.3f}, dmin = {m['dmin']:.3g} Δp",
            fontsize=10,
        )
    fig.colorbar(sc, ax=axes, shrink=0.8, label="nearest-neighbour distance (3D) / Δp")
    fig.suptitle("3D ball in tension (ρ = 0.98 ρ0): particles with |z| < Δp, projected on z = 0", fontsize=11)
    _save(fig, out / "sphere_slab.png")
    plt.close(fig)


# -- driver ----------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/figures", help="output folder (default out/figures)")
    ap.add_argument("--device", default=None, help="warp device, e.g. cpu or cuda:0 (default: GPU if any)")
    ap.add_argument("--only", default=",".join(FIGURES), help="comma list of " + ",".join(FIGURES))
    a = ap.parse_args(argv)
    only = [s.strip() for s in a.only.split(",") if s.strip()]
    bad = [s for s in only if s not in FIGURES]
    if bad:
        ap.error(f"unknown figure(s) {bad}; choose from {','.join(FIGURES)}")
    plt = _pyplot()
    wp.init()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "summary.json"
    summary = {}
    if path.is_file():
        try:
            summary = json.loads(path.read_text())
        except ValueError:
            summary = {}
    t_start = time.perf_counter()
    device = str(wp.get_device(a.device)) if a.device else None

    if "fig7_8" in only:
        disk = run_clumping_scene("disk", DISK_STEPS, device)
        summary["disk"] = {
            f"eps={eps:g}": {
                "n": disk[eps]["n"],
                "wall_s": round(disk[eps]["wall_s"], 2),
                **disk[eps]["metrics"],
            }
            for eps in EPSILONS
        }
        fig7_8(plt, disk, out)
    if any(f in only for f in ("fig9", "fig10", "fig11")):
        exp = run_expansion(device)
        summary["expansion_1d"] = {f"eps={eps:g}": exp[eps]["summary"] for eps in EPSILONS}
        if "fig9" in only:
            fig9(plt, exp, out)
        if "fig10" in only:
            fig10(plt, exp, out)
        if "fig9" in only or "fig10" in only:  # supplement: the same at t = 4, where eps = 0 has broken up
            fig9(plt, exp, out, 4.0, "fig9_velocity_t4.png", "Suppl. t = 4, Fig 9")
            fig10(plt, exp, out, 4.0, "fig10_centre_t4.png", "Suppl. t = 4, Fig 10")
        if "fig11" in only:
            fig11(plt, exp, out)
    if "sphere" in only:
        sphere = run_clumping_scene("sphere", SPHERE_STEPS, device)
        summary["sphere"] = {
            f"eps={eps:g}": {
                "n": sphere[eps]["n"],
                "dp": sphere[eps]["dp"],
                "wall_s": round(sphere[eps]["wall_s"], 2),
                **sphere[eps]["metrics"],
            }
            for eps in EPSILONS
        }
        fig_sphere(plt, sphere, out)

    summary["meta"] = {
        "sphwarp": __version__,
        "warp": wp.__version__,
        "device": str(wp.get_device(device)),
        "sections_this_run": only,
        "wall_s_this_run": round(time.perf_counter() - t_start, 2),
        "clumping": "f05/f07: fraction of particles whose nearest neighbour is closer than 0.5/0.7 dp; "
        "dmin: smallest nearest-neighbour distance in dp",
        "velocity_error": "max |v - zeta(t) x| / (zeta0 L) over particles starting in the central fraction",
        "adj": "min ratio of consecutive spacings of the central 80% (1 uniform, ~0 paired)",
    }
    path.write_text(json.dumps(_finite(summary), indent=2) + "\n")
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
