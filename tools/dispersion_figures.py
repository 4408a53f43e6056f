"""Figures 1-6 of the paper's section 3 (omega/c_s against k dp, unstable points on the k axis), each
with the directional (correct) and the laplacian (paper's numbers) forms side by side, plus the
transverse branch, the direct linearisation of the solver against both forms, and the dynamic check.

    python tools/dispersion_figures.py [--out out/dispersion] [--no-solver]

The paper's section 3, (3.12)-(3.15); sphwarp.analysis.dispersion, sphwarp.experiments.linearise.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sphwarp.analysis import dispersion as disp  # noqa: E402

BASE = disp.Lattice(rho=0.95, h=1.3, n=4.0, eps=0.2)
MARKERS = ("o", "s", "^")
K = disp.k_grid(BASE, "pi", 40)

FIGS = {
    "fig1": ("Fig 1: reference, rho = 1.05 rho0, no artificial pressure", [("", dict(rho=1.05, eps=0.0))]),
    "fig2": (
        "Fig 2: n = 2, 4, 6 (rho = 0.95 rho0, eps = 0.2)",
        [(f"n = {n}", dict(n=float(n))) for n in (2, 4, 6)],
    ),
    "fig3": (
        "Fig 3: rho/rho0 = 0.95, 1.0, 1.05 (n = 4, eps = 0.2)",
        [(f"rho = {r:g}", dict(rho=r)) for r in (0.95, 1.0, 1.05)],
    ),
    "fig4": (
        "Fig 4: eps = 0.10, 0.125, 0.15 (h = 1.5 dp, n = 4, rho = 0.95 rho0)",
        [(f"eps = {e:g}", dict(h=1.5, eps=e)) for e in (0.10, 0.125, 0.15)],
    ),
    "fig5": (
        "Fig 5: direction 0, 30, 45 deg (n = 4, eps = 0.2, rho = 0.95 rho0)",
        [(f"{a:g} deg", dict(angle=a)) for a in (0.0, 30.0, 45.0)],
    ),
    "fig6": (
        "Fig 6: h/dp = 1.0, 1.25, 1.5 (n = 4, eps = 0.2, rho = 0.95 rho0)",
        [(f"h = {h:g} dp", dict(h=h)) for h in (1.0, 1.25, 1.5)],
    ),
}


def _save(fig, path: Path) -> Path:
    """Lay out, write at 110 dpi and close a figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _panel(ax, curves, hessian, k=K, exact=False):
    top = 0.0
    for i, (label, kw) in enumerate(curves):
        p = BASE.with_(hessian=hessian, **kw)
        om2 = disp.omega2(p, k)
        r = disp.omega_over_cs(om2, p)
        ok = om2 >= 0
        c = f"C{i}"
        crit = disp.critical_eps(p).eps_crit
        text = f"{label + ': ' if label else ''}eps_crit {crit:.3f}"
        ax.plot(k[ok], r[ok], MARKERS[i], ms=4, color=c, mfc="none" if i == 1 else c, label=text)
        ax.plot(k, np.where(ok, r, np.nan), "-", lw=0.6, color=c)
        if np.any(~ok):
            ax.plot(
                k[~ok], np.zeros(np.sum(~ok)), "x", ms=7, mew=1.5, color=c, clip_on=False, label="unstable"
            )
        top = max(top, np.nanmax(r))
    if exact:
        ax.plot(k, k, ":", color="k", lw=0.8, label="exact: omega = c_s k")
    ax.set_xlim(0, math.pi * 1.02)
    ax.set_ylim(-0.03, 1.3 if exact else top * 1.4)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel("k dp")
    ax.set_ylabel("omega / c_s")
    ax.set_title(f"{hessian} form", fontsize=9)
    ax.legend(fontsize=7, loc="upper right", ncol=2 if len(curves) > 1 else 1)


def paper_figures(out: Path) -> list[Path]:
    paths = []
    for name, (title, curves) in FIGS.items():
        fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.8), sharey=True)
        for ax, hessian in zip(axes, disp.HESSIANS, strict=True):
            _panel(ax, curves, hessian, exact=name == "fig1")
        fig.suptitle(title + "; h = 1.3 dp unless stated", fontsize=10)
        path = _save(fig, out / f"{name}.png")
        paths.append(path)
    return paths


def transverse_figure(out: Path) -> Path:
    """Both eigen-branches of the 2x2 Bloch matrix (signed: below 0 is the growth rate / c_s)."""
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.8), sharey=True)
    for ax, rho in zip(axes, (0.95, 1.05), strict=True):
        for i, angle in enumerate((0.0, 30.0, 45.0)):
            p = BASE.with_(rho=rho, angle=angle)
            k = disp.k_grid(p, "zone", 60)
            lon = disp.omega_over_cs(disp.omega2(p, k), p)
            tr = disp.omega_over_cs(disp.omega2(p, k, "transverse"), p)
            c = f"C{i}"
            ax.plot(k, lon, "-", color=c, lw=1.0, label=f"{angle:g} deg longitudinal")
            ax.plot(k, tr, "--", color=c, lw=1.2, label=f"{angle:g} deg transverse")
            if angle not in (0.0, 45.0):
                ev = disp.omega_over_cs(disp.bloch_branches(p, k), p)
                ax.plot(k, ev[:, 0], ".", color=c, ms=2)
                ax.plot(k, ev[:, 1], ".", color=c, ms=2, label=f"{angle:g} deg eigenvalues")
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_xlabel("k dp (to the Brillouin-zone edge of the ray)")
        ax.set_ylabel("signed omega / c_s  (< 0: growth rate / c_s)")
        ax.set_title(
            f"rho = {rho:g} rho0 (P {'<' if rho < 1 else '>'} 0), eps = 0.2, n = 4, h = 1.3 dp", fontsize=9
        )
        ax.set_ylim(-0.25, 1.1)
        ax.legend(fontsize=6.5, loc="upper right", ncol=2)
    fig.suptitle("Transverse branch (displacement normal to k): unstable at short wavelength", fontsize=10)
    return _save(fig, out / "transverse.png")


def solver_figure(out: Path) -> Path:
    """The solver's own linearisation (Warp kernels) against both analytic forms."""
    from sphwarp.experiments import linearise as lin

    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.8))
    for ax, kw in zip(axes, (dict(h=1.3), dict(h=1.0)), strict=True):
        p = BASE.with_(r_model="perturbed", **kw)
        sim = lin.lattice_simulation(p, device="cpu")
        kf = disp.k_grid(p, "pi", 200)
        for j, hessian in enumerate(disp.HESSIANS):
            q = p.with_(hessian=hessian)
            ax.plot(kf, disp.omega2(q, kf), "-" if j == 0 else "--", color=f"C{j}", label=f"{hessian} form")
        ks = disp.k_grid(p, "pi", 12)
        meas = [lin.solver_omega2(p, k, sim=sim) for k in ks]
        ax.plot(ks, meas, "ko", mfc="none", ms=6, label="solver (Warp kernels, finite differences)")
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_xlabel("k dp")
        ax.set_ylabel("omega^2 dp^2 / c0^2")
        ax.set_title(f"rho = 0.95 rho0, n = 4, eps = 0.2, h = {p.h:g} dp, along x", fontsize=9)
        ax.legend(fontsize=7)
        inset = ax.inset_axes([0.1, 0.62, 0.3, 0.25])
        inset.plot(ks, np.array(meas) - disp.omega2(p, ks), "k.")
        inset.set_xlabel("solver - directional", fontsize=6, labelpad=1)
        inset.tick_params(labelsize=5)
        inset.yaxis.get_offset_text().set_fontsize(5)
    fig.suptitle("Direct linearisation of the real solver decides: the directional form", fontsize=10)
    return _save(fig, out / "solver_vs_forms.png")


def dynamic_figure(out: Path) -> Path:
    from sphwarp.experiments import linearise as lin

    fig, ax = plt.subplots(figsize=(6.5, 4))
    p = BASE
    sim = lin.lattice_simulation(p, cells=101, device="cpu", dt=0.1)
    for i, eps in enumerate((0.10, 0.14, 0.16, 0.20)):
        sim.set_eps(eps)
        r = lin.dynamic_check(p.with_(eps=eps), sim=sim, t_end=40.0, dt=0.1)
        w2 = r.omega2_predicted
        pred = np.cos(math.sqrt(w2) * r.t) if w2 > 0 else np.cosh(math.sqrt(-w2) * r.t)
        lap = disp.omega2(p.with_(eps=eps, hessian="laplacian"), [math.pi])[0]
        c = f"C{i}"
        ax.plot(r.t, r.amplitude, "-", color=c, lw=2, alpha=0.6, label=f"eps = {eps:g}: stepper")
        ax.plot(
            r.t,
            pred,
            ":",
            color="k",
            lw=1,
            label="directional prediction" if i == 0 else None,
        )
        ax.text(
            r.t[-1] * 0.62,
            -4.2 + 1.0 * i,
            f"eps {eps:g}: w2 fit {r.omega2_measured:+.5f}, dir {w2:+.5f}, lap {lap:+.5f}",
            fontsize=6.5,
            color=c,
        )
    ax.set_ylim(-5, 12)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel("t c0 / dp")
    ax.set_ylabel("mode amplitude / initial")
    ax.set_title(
        "Stepper on a 101x101 lattice, k = pi/dp along x, rho 0.95, h 1.3 dp, n 4 (eps_crit 0.150)",
        fontsize=8,
    )
    ax.legend(fontsize=7, loc="upper left")
    return _save(fig, out / "dynamic_check.png")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/dispersion")
    ap.add_argument("--no-solver", action="store_true", help="skip the figures that run the solver")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = paper_figures(out) + [transverse_figure(out)]
    if not args.no_solver:
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING
        paths += [solver_figure(out), dynamic_figure(out)]
    for p in paths:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
