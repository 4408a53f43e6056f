"""`sphwarp stress`: stability sweeps of the disk and the expansion, in parallel local processes.

Each run records blow-up (a :class:`SimulationError`: NaN, runaway speed or density, escape) and
the clumping onset time, the first t with f05 > 0.01 (disk, checked every 0.01 time units).
Sweeps (default, a few minutes on 2 cores):

- ``map``: disk onset over (eps, rho_init / rho0), with the linear critical eps of
  :func:`sphwarp.analysis.dispersion.critical_eps` (directional Hessian, h = 1.3 dp, n = 4) drawn
  on top for the longitudinal branch at 0 and 45 degrees and the transverse branch at 45 degrees;
- ``cfl``: disk (eps = 0.2) and expansion over the CFL number (blow-up, onset, error);
- ``h``: disk onset over h/dp for eps = 0 and 0.2.
"""

from __future__ import annotations

import math
import multiprocessing as mp
from pathlib import Path

from .accuracy import clumping_onset, expansion_run, write_csv

EPS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3)
RHOS = (0.95, 0.97, 0.98, 0.99)
CFLS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.4)
H_OVER_DP = (1.0, 1.15, 1.3, 1.5, 2.0)


def _job(job: dict) -> dict:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    kind, ov = job["kind"], job["overrides"]
    if kind == "disk":
        r = clumping_onset(ov, device="cpu", t_max=job.get("t_max", 1.04))
    else:
        try:
            e = expansion_run(ov["dp"], None, "paper_pc", "cpu", overrides={"cfl": ov["cfl"]})
            r = {
                "blowup": e["blowup"],
                "verr80": e["verr80"],
                "rho_err": e["rho_err"],
                "seconds": e["seconds"],
            }
        except Exception as exc:  # noqa: BLE001 - a stress run reports, never stops the sweep
            r = {"blowup": True, "error": str(exc)[:120]}
    return {"sweep": job["sweep"], "kind": kind, **ov, **r}


def jobs(sweeps=("map", "cfl", "h"), quick: bool = False) -> list[dict]:
    out = []
    eps = EPS[::2] if quick else EPS
    rhos = RHOS[::2] if quick else RHOS
    if "map" in sweeps:
        for r in rhos:
            for e in eps:
                out.append({"sweep": "map", "kind": "disk", "overrides": {"eps": e, "rho_init": r}})
    if "cfl" in sweeps:
        for c in CFLS:
            out.append({"sweep": "cfl", "kind": "disk", "overrides": {"eps": 0.2, "cfl": c}})
            out.append({"sweep": "cfl", "kind": "expansion", "overrides": {"dp": 0.1, "cfl": c}})
    if "h" in sweeps:
        for hd in H_OVER_DP:
            for e in (0.0, 0.2):
                out.append(
                    {
                        "sweep": "h",
                        "kind": "disk",
                        "overrides": {"eps": e, "h_over_dp": hd, "dt": 0.2 * hd * 0.004},
                    }
                )
    return out


def critical_curves(rhos) -> dict:
    from .analysis.dispersion import Lattice, critical_eps

    curves = {}
    for label, branch, angle in (
        ("longitudinal 0 deg", "longitudinal", 0.0),
        ("longitudinal 45 deg", "longitudinal", 45.0),
        ("transverse 45 deg", "transverse", 45.0),
    ):
        curves[label] = [
            critical_eps(Lattice(rho=r, h=1.3, n=4.0, eps=0.0, angle=angle), branch).eps_crit for r in rhos
        ]
    return curves


def plot_map(rows: list[dict], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    sel = [r for r in rows if r["sweep"] == "map"]
    rhos = sorted({r["rho_init"] for r in sel})
    eps = sorted({r["eps"] for r in sel})
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for r in sel:
        t = r.get("onset")
        colour = "k" if r.get("blowup") else ("tab:green" if t is None else plt.cm.autumn(min(t / 1.04, 1.0)))
        ax.scatter(r["rho_init"], r["eps"], s=160, color=colour, marker="s")
        ax.annotate(
            "-" if t is None else f"{t:.2f}", (r["rho_init"], r["eps"]), fontsize=7, ha="center", va="center"
        )
    fine = [rhos[0] + i * (rhos[-1] - rhos[0]) / 40 for i in range(41)]
    for label, vals in critical_curves(fine).items():
        ax.plot(fine, [v if math.isfinite(v) else float("nan") for v in vals], label=f"eps_crit {label}")
    ax.set_xlabel("rho_init / rho0")
    ax.set_ylabel("eps")
    ax.set_ylim(-0.02, max(eps) + 0.05)
    ax.set_title("disk: clumping onset t (f05 > 0.01, t <= 1.04; '-' none)\nlines: linear critical eps")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def run(
    out_dir="out/stress", sweeps=("map", "cfl", "h"), processes: int | None = None, quick=False, log=print
) -> list[dict]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = jobs(sweeps, quick)
    procs = processes or min(mp.cpu_count(), 8)
    rows = []
    with mp.get_context("spawn").Pool(procs) as pool:
        for r in pool.imap_unordered(_job, todo):
            rows.append(r)
            keys = {k: r[k] for k in ("eps", "rho_init", "cfl", "h_over_dp", "dp") if k in r}
            log(
                f"[{len(rows)}/{len(todo)}] {r['sweep']:4s} {r['kind']:9s} {keys} blowup={r.get('blowup')} "
                f"onset={r.get('onset')} verr80={r.get('verr80', '')}"
            )
    rows.sort(key=lambda r: (r["sweep"], r["kind"], str(sorted(r.items()))))
    write_csv(rows, out / "stress.csv")
    plot_map(rows, out / "disk_onset_map.png")
    log(f"written to {out}/")
    return rows
