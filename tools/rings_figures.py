"""Figures 12-13 of Monaghan (2000) (colliding rubber rings) and their animations, from sphwarp runs.

    python tools/rings_figures.py [--out DIR] [--device cpu|cuda:0] [--reuse]

Runs ``sphwarp.experiments.checks.rings`` for eps = 0 and eps = 0.2 (the scene `rings`, to t = 200), writing
the HDF5 run files ``rings_eps0.h5`` / ``rings_eps0.2.h5`` (a frame per time unit) and the metrics
``rings_eps*.json`` to DIR (default ``out/rings``); ``--reuse`` plots existing run files instead.
Then:

* ``fig12.png``: eps = 0 just after the collision's maximum compression (the fractured rings);
* ``fig13.png``: eps = 0.2, panels a-f: impact, 500 us and 1000 us after impact (the paper's
  13b, 13c), and three later times as the rings bounce apart and oscillate freely;
* ``rings_eps0.gif``, ``rings_eps0.2.gif``: every frame, particles coloured by ring.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from gif_frames import save_gif  # tools/, the script's own folder

from sphwarp.analysis.rings import US_PER_UNIT
from sphwarp.io import read_run

COLOURS = ("tab:blue", "tab:red")


def run(eps: float, out: Path, device: str | None) -> None:
    from sphwarp.experiments import checks

    res = checks.rings({"eps": eps}, device=device, out=str(out / f"rings_eps{eps:g}.h5"))
    (out / f"rings_eps{eps:g}.json").write_text(json.dumps(res))


def contact_and_compression(d: dict) -> tuple[int, int]:
    """Frame of first contact (inter-ring gap < dp) and of maximum compression (min CoM distance)."""
    from sphwarp.analysis.rings import min_gap

    body, m = d["body"], d["m"]
    dp = (
        json.loads(d["attrs"]["config"])["dp"]
        if isinstance(d["attrs"]["config"], str)
        else d["attrs"]["config"]["dp"]
    )
    gaps, comd = [], []
    for x in d["x"]:
        gaps.append(min_gap(x[body == 0], x[body == 1]))
        c = [np.average(x[body == k, 0], weights=m[body == k]) for k in (0, 1)]
        comd.append(c[1] - c[0])
    gaps = np.array(gaps)
    i_c = int(np.nonzero(gaps < dp)[0][0])
    return i_c, int(np.argmin(comd))


def draw(ax, d: dict, k: int, label: str) -> None:
    x, body = d["x"][k], d["body"]
    for b in (0, 1):
        ax.scatter(x[body == b, 0], x[body == b, 1], s=0.6, c=COLOURS[b], linewidths=0)
    ax.set_aspect("equal")
    ax.set_xlim(-12, 12)
    ax.set_ylim(-6.5, 6.5)
    ax.set_title(label, fontsize=9)
    ax.tick_params(labelsize=7)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/rings")
    ap.add_argument("--device", default=None)
    ap.add_argument("--reuse", action="store_true", help="plot existing run files")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for eps in (0.0, 0.2):
        if not (args.reuse and (out / f"rings_eps{eps:g}.h5").exists()):
            run(eps, out, args.device)
    runs = {eps: read_run(out / f"rings_eps{eps:g}.h5") for eps in (0.0, 0.2)}

    # The collision's maximum compression, from the run that bounces: the broken eps = 0 rings
    # keep creeping together, so their own minimum centre distance comes much later.
    t_m = float(runs[0.2]["t"][contact_and_compression(runs[0.2])[1]])
    d = runs[0.0]
    k = int(np.argmin(np.abs(d["t"] - (t_m + 5.0))))  # just after maximum compression
    fig, ax = plt.subplots(figsize=(6, 4))
    draw(
        ax,
        d,
        k,
        f"Fig 12: eps = 0, t = {d['t'][k]:.0f} (maximum compression of the collision at t = {t_m:.0f})",
    )
    fig.tight_layout()
    fig.savefig(out / "fig12.png", dpi=160)
    plt.close(fig)

    d = runs[0.2]
    i_c, i_m = contact_and_compression(d)
    t = d["t"]
    t_c = t[i_c]
    targets = [t_c, t_c + 500 / US_PER_UNIT, t_c + 1000 / US_PER_UNIT]
    late = t[-1] - targets[-1]
    targets += [targets[-1] + late * f for f in (1 / 3, 2 / 3, 1.0)]
    fig, axes = plt.subplots(3, 2, figsize=(8, 8.5))
    for ax, tt, letter in zip(axes.ravel(), targets, "abcdef", strict=True):
        j = int(np.argmin(np.abs(t - tt)))
        draw(
            ax,
            d,
            j,
            f"({letter}) eps = 0.2, t = {t[j]:.0f} ({(t[j] - t_c) * US_PER_UNIT:.0f} us after impact)",
        )
    fig.tight_layout()
    fig.savefig(out / "fig13.png", dpi=160)
    plt.close(fig)

    for eps, d in runs.items():

        def frame(ax, j, eps=eps, d=d):
            draw(ax, d, j, f"eps = {eps:g}, t = {d['t'][j]:.0f}")

        save_gif(plt, out / f"rings_eps{eps:g}.gif", len(d["t"]), frame, (5, 3.4), 0.06)
    print(f"wrote {out}/fig12.png, fig13.png, rings_eps0.gif, rings_eps0.2.gif")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
