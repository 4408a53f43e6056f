"""`sphwarp check`: run a paper test case and measure it against the exact solution / SPEC.

Each check runs the scene for eps = 0 and eps = 0.2 (the paper's pair) unless the caller fixes
eps, and returns one dict of metrics per eps plus the reference value each is compared with.
"""

from __future__ import annotations

from collections.abc import Callable

from .analysis import metrics
from .simulation import Simulation

# (metric, description, reference from SPEC / the paper)
EXPANSION_METRICS = [
    ("verr80", "velocity error, central 80%, t = 2.26", "eps=0.2: within 2% (Fig 9); ref <= 0.1%"),
    ("verr90", "velocity error, central 90%, t = 2.26", "eps=0.2: ref 2-2.6%"),
    ("rho_err_max", "max |central density error|, t <= 5", "eps=0.2: ~2%; eps=0: > 10%"),
    ("t_rho_10pct", "first t with |density error| > 10%", "eps=0: 3.8-4.4 (paper ~4)"),
    ("adj_t4", "spacing metric adj at t = 4", "1 = even spacing"),
    ("adj_t5", "spacing metric adj at t = 5", "near 0 = pairing"),
]
DISK_METRICS = [
    ("f05_t0.26", "f05 at t = 0.26", "eps=0.2: 0"),
    ("f05_t0.52", "f05 at t = 0.52", "eps=0: ~0.17 (NumPy ref)"),
    ("f05_t1.04", "f05 at t = 1.04", "eps=0: ~0.44; eps=0.2: 0"),
    ("f07_t1.04", "f07 at t = 1.04", ""),
    ("dmin_t1.04", "dmin / dp at t = 1.04", "eps=0.2: regular lattice"),
]


def _near(t: float, target: float, dt: float) -> bool:
    return abs(t - target) < 0.5 * dt


def expansion(
    overrides: dict | None = None, device: str | None = None, progress: Callable | None = None
) -> dict:
    """Metrics of the 1D expansion (SPEC section 7) for one configuration."""
    sim = Simulation.from_scene("expansion_1d", overrides, device=device)
    c = sim.config
    x0 = sim.initial.x.ravel().copy()
    ic = metrics.central_index(x0)
    L = c.half_width
    out = {"eps": c.eps, "n": sim.n, "rho_err_max": 0.0, "t_rho_10pct": None}
    dt = sim.stable_dt()

    def record(s: Simulation) -> None:
        e = abs(metrics.expansion_density_error(float(s.densities()[ic]), s.t, c.zeta0, c.rho0))
        out["rho_err_max"] = max(out["rho_err_max"], e)
        if e > 0.1 and out["t_rho_10pct"] is None:
            out["t_rho_10pct"] = round(s.t, 4)
        if _near(s.t, 2.26, dt):
            x, v = s.positions(), s.velocities()
            for frac, key in ((0.8, "verr80"), (0.9, "verr90")):
                out[key] = metrics.expansion_velocity_error(
                    x, v, s.t, metrics.central_mask(x0, L, frac), c.zeta0, L
                )
        for tt, key in ((4.0, "adj_t4"), (5.0, "adj_t5")):
            if _near(s.t, tt, dt):
                out[key] = metrics.spacing_adjacency(s.positions(), x0, L)

    sim.run(t_end=max(c.t_end, 5.0), every=1, callback=record, progress=progress)
    return out


def disk(overrides: dict | None = None, device: str | None = None, progress: Callable | None = None) -> dict:
    """Clumping metrics of the negative-pressure disk (SPEC section 6), 1000 steps."""
    sim = Simulation.from_scene("disk", overrides, device=device)
    c = sim.config
    out = {"eps": c.eps, "n": sim.n}
    dt = sim.stable_dt()

    def record(s: Simulation) -> None:
        for tt in (0.26, 0.52, 1.04):
            if _near(s.t, tt, dt):
                m = metrics.clumping(s.positions(), c.dp)
                for k, val in m.items():
                    out[f"{k}_t{tt}"] = val

    sim.run(steps=1000, every=1, callback=record, progress=progress)
    out["t_end"] = sim.t
    return out


CHECKS = {"expansion_1d": (expansion, EXPANSION_METRICS), "disk": (disk, DISK_METRICS)}


def format_table(results: list[dict], rows_spec: list[tuple]) -> str:
    """A plain-text table: one row per metric, one column per run."""
    head = ["metric"] + [f"eps={r['eps']:g}" for r in results] + ["reference"]
    rows = [head]
    for key, desc, ref in rows_spec:
        vals = []
        for r in results:
            v = r.get(key)
            vals.append("-" if v is None else f"{v:.4g}")
        rows.append([desc, *vals, ref])
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=False)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
