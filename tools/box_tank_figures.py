"""Fig 14 of Monaghan (2000) (a weighted box falling into a water tank) and animations, from sphwarp runs.

    python tools/box_tank_figures.py [--out DIR] [--device cpu|cuda:0] [--reuse] [--set KEY=VALUE ...]

Runs ``sphwarp.experiments.checks.box_tank`` for eps = 0 and eps = 0.2 (scene `box_tank`, to its t_end),
writing ``box_eps0.h5`` / ``box_eps0.2.h5`` (a frame every 0.01 s) and the metrics
``box_tank.json`` to DIR (default ``out/box_tank``); ``--reuse`` plots existing run files. Then:

* ``fig14.png``: (a) eps = 0 and (b) eps = 0.2 at t = 0.28 s, velocity vectors on the fluid
  coloured by speed, walls grey, the box black (the paper shows the velocity field);
* ``box_trajectory.png``: box bottom height and the wave crest against t for both runs;
* ``box_eps0.gif``, ``box_eps0.2.gif``: every frame, coloured by speed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from gif_frames import save_gif  # tools/, the script's own folder

from sphwarp.core.particles import FLUID, WALL
from sphwarp.core.rigid import box_bottom
from sphwarp.io import read_run


def bottoms(d: dict) -> np.ndarray:
    """The box's bottom height in every frame of a run file (its first rigid body)."""
    cfg = d["attrs"]["config"]
    half = 0.5 * np.array([cfg["box_width"], cfg["box_height"]])
    return box_bottom(d["rigid_x"][:, 0, 1], d["rigid_angle"][:, 0], half)


def draw(ax, d: dict, k: int, label: str, vmax: float, arrows: bool = True) -> None:
    x, v, body = d["x"][k], d["v"][k], d["body"]
    fl = body == FLUID
    speed = np.linalg.norm(v[fl], axis=1)
    ax.scatter(x[body == WALL, 0], x[body == WALL, 1], s=0.4, c="0.55", linewidths=0)
    ax.scatter(x[body > WALL, 0], x[body > WALL, 1], s=0.6, c="k", linewidths=0)
    sc = ax.scatter(x[fl, 0], x[fl, 1], s=1.6, c=speed, cmap="viridis", vmin=0, vmax=vmax, linewidths=0)
    bottom = bottoms(d)[k]
    ax.text(
        0.99, 0.95, f"box bottom {bottom:.3f} m", transform=ax.transAxes, ha="right", va="top", fontsize=8
    )
    if arrows:  # the paper's Fig 14 shows velocity vectors: one in ~10 particles
        pick = np.nonzero(fl)[0][:: max(1, int(fl.sum() // 700))]
        ax.quiver(x[pick, 0], x[pick, 1], v[pick, 0], v[pick, 1], color="0.1", scale=30, width=0.0016,
                  headwidth=3)  # fmt: skip
    ax.set_aspect("equal")
    ax.set_xlim(-0.03, 0.75)
    ax.set_ylim(-0.03, 0.32)
    ax.set_title(label, fontsize=9)
    ax.tick_params(labelsize=7)
    return sc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/box_tank")
    ap.add_argument("--device", default=None)
    ap.add_argument("--reuse", action="store_true", help="plot existing run files")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene overrides")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sphwarp.config import parse_override
    from sphwarp.experiments import checks

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = dict(parse_override(s) for s in args.set)
    results = []
    for eps in (0.0, 0.2):
        path = out / f"box_eps{eps:g}.h5"
        if not (args.reuse and path.exists()):
            results.append(checks.box_tank({**overrides, "eps": eps}, device=args.device, out=str(path)))
    if results:
        checks.box_tank_compare(results)
        (out / "box_tank.json").write_text(json.dumps(results))
    runs = {eps: read_run(out / f"box_eps{eps:g}.h5") for eps in (0.0, 0.2)}
    # colour range: the 99.5th percentile of the fluid's speed (a few jet tips go faster)
    vmax = max(
        float(np.percentile(np.linalg.norm(d["v"][:, d["body"] == FLUID], axis=2), 99.5))
        for d in runs.values()
    )

    fig, axes = plt.subplots(2, 1, figsize=(7.5, 7))
    for ax, (eps, d), letter in zip(axes, runs.items(), "ab", strict=True):
        k = int(np.argmin(np.abs(d["t"] - 0.28)))
        what = "without" if eps == 0 else "with"
        sc = draw(
            ax, d, k, f"({letter}) {what} artificial pressure (eps = {eps:g}), t = {d['t'][k]:.2f} s", vmax
        )
    fig.colorbar(sc, ax=axes, label="speed (m/s)", shrink=0.8)
    fig.savefig(out / "fig14.png", dpi=170)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    from sphwarp.analysis.box_tank import crest

    for (eps, d), colour in zip(runs.items(), ("tab:blue", "tab:orange"), strict=True):
        cfg = d["attrs"]["config"]
        right = d["rigid_x"][:, 0, 0] + 0.5 * cfg["box_width"] + cfg["dp"]  # the box's right face
        crests = [crest(x, d["body"], r)[1] for x, r in zip(d["x"], right, strict=True)]
        ax.plot(d["t"], bottoms(d), color=colour, label=f"box bottom, eps = {eps:g}")
        ax.plot(d["t"], crests, color=colour, ls="--", label=f"wave crest ahead of the box, eps = {eps:g}")
    ax.axhline(0.1, color="0.5", ls=":", lw=0.8)
    ax.plot([0.28], [0.1], "k+", label="paper: 0.1 m at 0.28 s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("height (m)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "box_trajectory.png", dpi=150)
    plt.close(fig)

    for eps, d in runs.items():

        def frame(ax, j, eps=eps, d=d):
            draw(ax, d, j, f"eps = {eps:g}, t = {d['t'][j]:.2f} s", vmax, arrows=False)

        save_gif(plt, out / f"box_eps{eps:g}.gif", len(d["t"]), frame, (6, 3.2), 0.08)
    print(f"wrote {out}/fig14.png, box_trajectory.png, box_eps0.gif, box_eps0.2.gif")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
