"""`sphwarp bench accuracy`: error against wall time for cases with a reference solution.

Cases
-----
- ``expansion``: the 1D expansion (paper section 4) at several dp, each integrator
  and several dt; velocity error over the central 80 % at t = 2.26 and the central particle's
  density error at t = 2.26, against the exact solution (:mod:`sphwarp.analysis.metrics`).
- ``drop``: Monaghan's elliptical drop (J.J. Monaghan, "Simulating free surface flows with SPH",
  J. Comput. Phys. 110, 399-406 (1994), section 4) against the semi-analytic ODE of
  :func:`drop_ode`; error of the semi-axes at t_end.
- ``onset``: the disk (eps = 0) clumping onset time (first t with f05 > 0.01) vs resolution.

Wall times are warm: each integrator's kernels are compiled by a short untimed run first, then
every configuration is timed once from ``Simulation.from_scene`` to the end time (metrics are read
only at the end, so the timing is the solver's).

The elliptical-drop ODE (Monaghan 1994, eqs. for a(t), b(t); derived here)
----------------------------------------------------------------------------
Incompressible, inviscid, free surface, no body force; linear velocity u = -A(t) x, v = A(t) y keeps
an ellipse x^2/a^2 + y^2/b^2 <= 1 an ellipse, with da/dt = -A a, db/dt = A b, so a b = R^2.  The
pressure vanishing on the surface is p = p0(t) (1 - x^2/a^2 - y^2/b^2).  Euler's equation:
Du/Dt = (A^2 - A') x = 2 p0 x / (rho a^2) and Dv/Dt = (A^2 + A') y = 2 p0 y / (rho b^2); eliminating
p0 gives

    dA/dt = A^2 (a^2 - b^2) / (a^2 + b^2).

Invariants: a b = R^2 (volume) and A^2 (a^2 + b^2) = 2 A0^2 R^2 (the kinetic energy
rho pi a b A^2 (a^2 + b^2) / 8, conserved as nothing else stores energy).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from sphwarp.experiments import runner
from sphwarp.experiments.cases import disk_onset, expansion_run
from sphwarp.experiments.output import pyplot, write_csv

INTEGRATORS = ("paper_pc", "midpoint", "leapfrog")
EXPANSION_DP = (0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625)
EXPANSION_DT_OVER_DP = (0.25, 0.1, 0.05)
TARGET_ERR = 0.02
TARGET_S = 1.0


# -- elliptical drop reference -------------------------------------------------------------------
def drop_rhs(y: np.ndarray) -> np.ndarray:
    a, b, A = y
    return np.array([-A * a, A * b, A * A * (a * a - b * b) / (a * a + b * b)])


def drop_ode(t_end: float, radius: float = 1.0, a0: float = 1.0, steps: int = 4000) -> dict:
    """Semi-axes a (along x, shrinking) and b (along y) and strain rate A of the elliptical drop, RK4.

    Returns arrays ``t``, ``a``, ``b``, ``A`` of length steps + 1.
    """
    y = np.array([radius, radius, a0], dtype=float)
    dt = t_end / steps
    out = np.empty((steps + 1, 3))
    out[0] = y
    for i in range(steps):
        k1 = drop_rhs(y)
        k2 = drop_rhs(y + 0.5 * dt * k1)
        k3 = drop_rhs(y + 0.5 * dt * k2)
        k4 = drop_rhs(y + dt * k3)
        y = y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[i + 1] = y
    return {"t": np.linspace(0.0, t_end, steps + 1), "a": out[:, 0], "b": out[:, 1], "A": out[:, 2]}


def drop_time_of_b(b: float, radius: float = 1.0, a0: float = 1.0, num: int = 200001) -> float:
    """Independent check of :func:`drop_ode` by quadrature: with A = A0 R sqrt(2) / sqrt(a^2 + b^2)
    (energy) and a = R^2 / b (volume), db/dt = A b gives t(b) = int_R^b sqrt(s^2 + R^4/s^2) /
    (sqrt(2) A0 R s) ds."""
    s = np.linspace(radius, b, num)
    f = np.sqrt(s * s + radius**4 / (s * s)) / (math.sqrt(2.0) * a0 * radius * s)
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(s)))


def semi_axes(x: np.ndarray, m: np.ndarray) -> tuple[float, float]:
    """Semi-axes of a uniform elliptical particle set from its second moments: <x^2> = a^2 / 4."""
    w = m / m.sum()
    cx, cy = float(w @ x[:, 0]), float(w @ x[:, 1])
    return 2.0 * math.sqrt(float(w @ (x[:, 0] - cx) ** 2)), 2.0 * math.sqrt(float(w @ (x[:, 1] - cy) ** 2))


# -- runs -------------------------------------------------------------------------------------------
def expansion_sweep(
    dps=EXPANSION_DP,
    factors=EXPANSION_DT_OVER_DP,
    integrators=INTEGRATORS,
    device: str | None = None,
    max_seconds: float = 60.0,
    log=print,
) -> list[dict]:
    """The expansion at every (dp, integrator, dt = factor dp); a finer dp only while the previous
    dp's slowest run took less than ``max_seconds``."""
    for integ in integrators:
        runner.warm("expansion_1d", {"integrator": integ}, device)
    rows = []
    for dp in dps:
        slowest = 0.0
        for integ in integrators:
            for f in factors:
                r = expansion_run(dp, f * dp, integ, device)
                rows.append(r)
                slowest = max(slowest, r["seconds"])
                log(_fmt_exp(r))
        if slowest * 4.0 > max_seconds:  # the next dp (2x N, dt / 2) would take about 4x as long
            break
    return rows


def _fmt_exp(r: dict) -> str:
    return (
        f"expansion dp={r['dp']:<8g} dt={r['dt']:<9.4g} {r['integrator']:9s} N={r['n']:<5d} "
        f"{r['seconds']:7.3f} s  verr80={100 * r['verr80']:.4f} %  rho_err={100 * r['rho_err']:.4f} %"
    )


def drop_run(
    dp: float,
    dt: float,
    device: str | None = None,
    integrator: str = "paper_pc",
    overrides: dict | None = None,
) -> dict:
    """One timed elliptical-drop run to the scene's t_end; semi-axis error against :func:`drop_ode`."""
    ov = {"dp": dp, "dt": dt, "integrator": integrator, **(overrides or {})}
    t0 = time.perf_counter()
    sim = runner.simulation("elliptical_drop", ov, device)
    a_init, b_init = semi_axes(sim.initial.x, sim.initial.m)
    wall = runner.run(sim, started=t0).wall_s
    x = sim.positions()
    c = sim.config
    ref = drop_ode(sim.t, c.radius, c.strain_rate)
    a_ex, b_ex = ref["a"][-1] / c.radius, ref["b"][-1] / c.radius
    a_s, b_s = semi_axes(x, sim.masses())
    a_s, b_s = a_s / a_init, b_s / b_init  # the lattice disk's moment radius is R to O(dp^2)
    rho = sim.densities()
    return {
        "case": "drop",
        "dp": dp,
        "dt": dt,
        "integrator": integrator,
        "n": sim.n,
        "seconds": wall,
        "steps": sim.step_count,
        "t": sim.t,
        "a_sph": a_s,
        "b_sph": b_s,
        "a_ode": a_ex,
        "b_ode": b_ex,
        "err_a": abs(a_s - a_ex) / a_ex,
        "err_b": abs(b_s - b_ex) / b_ex,
        "err": max(abs(a_s - a_ex) / a_ex, abs(b_s - b_ex) / b_ex),
        # particle noise: the exact density is uniform (weakly compressible: ~ Mach^2 / 2 = 0.26 %)
        "rho_std": float(np.std(rho) / c.rho0),
    }


def drop_sweep(cells=(25, 50, 100), dt_factors=(0.2, 0.1), device=None, log=print) -> list[dict]:
    runner.warm("elliptical_drop", {"dp": 0.02}, device)
    rows = []
    for nc in cells:
        dp = 0.2 / nc
        for f in dt_factors:
            r = drop_run(dp, f * 1.3 * dp / 1.4, device)
            rows.append(r)
            log(
                f"drop 2R/{nc:<4d} N={r['n']:<6d} dt={r['dt']:.3g} {r['seconds']:7.2f} s  "
                f"a/R={r['a_sph']:.4f} "
                f"(ODE {r['a_ode']:.4f})  b/R={r['b_sph']:.4f} (ODE {r['b_ode']:.4f})  "
                f"err={100 * r['err']:.3f} %  rho std={100 * r['rho_std']:.2f} %"
            )
    return rows


def onset_sweep(cells=(25, 50, 100), device=None, log=print) -> list[dict]:
    rows = []
    for nc in cells:
        dp = 0.2 / nc
        r = disk_onset({"eps": 0.0, "dp": dp, "dt": 0.2 * 1.3 * dp}, device)
        rows.append({"case": "onset", "dp": dp, "cells": nc, **r})
        log(f"disk eps=0 2R/{nc:<4d} N={r['n']:<6d} onset t = {r['onset']}  ({r['seconds']:.1f} s)")
    return rows


# -- output -----------------------------------------------------------------------------------------
def pareto(rows: list[dict], err_key: str) -> list[dict]:
    """Rows not beaten by another in both seconds and error, fastest first."""
    ok = sorted((r for r in rows if math.isfinite(r.get(err_key, math.nan))), key=lambda r: r["seconds"])
    front, best = [], math.inf
    for r in ok:
        if r[err_key] < best:
            front.append(r)
            best = r[err_key]
    return front


def fastest_within(rows: list[dict], err_key: str = "verr80", target: float = TARGET_ERR) -> dict | None:
    ok = [r for r in rows if math.isfinite(r.get(err_key, math.nan)) and r[err_key] <= target]
    return min(ok, key=lambda r: r["seconds"]) if ok else None


def plot_pareto(rows: list[dict], path: Path, err_keys, title: str, group=("integrator",)) -> bool:
    plt = pyplot(optional=True)
    if plt is None:
        return False
    fig, axes = plt.subplots(1, len(err_keys), figsize=(6 * len(err_keys), 4.5), squeeze=False)
    for ax, (key, label) in zip(axes[0], err_keys, strict=False):
        groups = sorted({tuple(r[g] for g in group) for r in rows})
        for gk in groups:
            sel = [r for r in rows if tuple(r[g] for g in group) == gk and math.isfinite(r[key])]
            ax.scatter([r["seconds"] for r in sel], [r[key] for r in sel], label=" ".join(map(str, gk)), s=18)
        front = pareto(rows, key)
        ax.plot([r["seconds"] for r in front], [r[key] for r in front], "k--", lw=1, label="Pareto front")
        if key == "verr80":
            ax.axhline(TARGET_ERR, color="r", lw=0.8)
            ax.axvline(TARGET_S, color="r", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall seconds (warm, CPU)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def expansion_table(rows: list[dict]) -> str:
    lines = [
        f"{'dp':>8} {'N':>5} {'integrator':>9} {'dt':>9} {'steps':>6} {'seconds':>8} {'verr80 %':>9} "
        f"{'rho_err %':>9}"
    ]
    for r in rows:
        lines.append(
            f"{r['dp']:>8g} {r['n']:>5d} {r['integrator']:>9} {r['dt']:>9.4g} {r['steps']:>6d} "
            f"{r['seconds']:>8.3f} {100 * r['verr80']:>9.4f} {100 * r['rho_err']:>9.4f}"
        )
    return "\n".join(lines)


def run_all(
    out_dir: str | Path = "out/accuracy",
    cases=("expansion", "drop", "onset"),
    device=None,
    quick: bool = False,
    log=print,
) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res: dict = {}
    if "expansion" in cases:
        dps = EXPANSION_DP[:3] if quick else EXPANSION_DP
        rows = expansion_sweep(dps=dps, device=device, log=log)
        write_csv(rows, out / "expansion.csv")
        plot_pareto(
            rows,
            out / "expansion_pareto.png",
            [
                ("verr80", "velocity error, central 80 %, t = 2.26"),
                ("rho_err", "|central density error|, t = 2.26"),
            ],
            "1D expansion: error against wall time",
        )
        log("\n" + expansion_table(rows))
        best = fastest_within(rows)
        res["expansion"] = {"rows": rows, "fastest_within_2pct": best}
        if best:
            log(
                f"\ntarget (verr80 <= 2 % in <= 1 s): fastest {best['integrator']} dp={best['dp']:g} "
                f"dt={best['dt']:g}: {best['seconds']:.3f} s, verr80 = {100 * best['verr80']:.3f} % -> "
                f"{'MET' if best['seconds'] <= TARGET_S else 'NOT met'}"
            )
    if "drop" in cases:
        rows = drop_sweep(cells=(25, 50) if quick else (25, 50, 100), device=device, log=log)
        write_csv(rows, out / "drop.csv")
        plot_pareto(
            rows,
            out / "drop_pareto.png",
            [("err", "max semi-axis error at t = 0.76")],
            "elliptical drop: semi-axis error against wall time",
            group=("dp",),
        )
        res["drop"] = rows
    if "onset" in cases:
        rows = onset_sweep(cells=(25, 50) if quick else (25, 50, 100), device=device, log=log)
        write_csv(rows, out / "onset.csv")
        res["onset"] = rows
    log(f"written to {out}/")
    return res
