"""Which lattice mode makes the disk clump, and does it grow at the linear rate? (issue 7)

For each (rho_init, eps) the disk (the paper's section 4, Figs 7-8) runs until f05 > 0.05 or
t = 2.08, and every 0.01 time units records, over the interior particles (initial radius < R - 4 h,
away from the free surface), the longitudinal and transverse k = pi axis-mode amplitudes of
:func:`sphwarp.experiments.stress.axis_modes`, the mean interior density and pressure.

The disk does not stay at rho_init: it contracts within a sound-crossing time (R / c0 = 0.1) and
its interior oscillates between tension and compression (period ~0.28).  So the linear growth rate
is taken at the measured interior density at each sample (directional form, h = 1.3 dp, n = 4; the
branch named, 0 where that branch is stable) and integrated over the window where the amplitude of
the dominant component is between A_LO and A_HI dp (the linear regime above the start-up level):
"predicted e-folds" = int sigma_lin(rho_in(t)) dt against "measured e-folds" = ln(A_end / A_start).

    python tools/stress_modes.py [--out out/stress/modes.csv]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

A_LO, A_HI = 3e-3, 5e-2
CASES = ((0.98, 0.0), (0.98, 0.1), (0.98, 0.2), (0.98, 0.4), (0.95, 0.2), (0.95, 0.4))


def branch_rate(rho: float, eps: float, branch: str) -> float:
    """Linear growth rate (1 / time) of one k along x branch at uniform rho (0 where stable)."""
    from sphwarp.analysis.dispersion import Lattice, k_grid, omega2
    from sphwarp.experiments.stress import DISK_DP

    p = Lattice(rho=round(rho, 4), h=1.3, n=4.0, eps=eps, angle=0.0)
    om2 = float(np.min(omega2(p, k_grid(p, "zone", 400), branch)))
    return math.sqrt(-om2) / DISK_DP if om2 < -1e-12 else 0.0


def run_case(rho0: float, eps: float, check_dt: float = 0.01) -> list[dict]:
    from sphwarp import Simulation
    from sphwarp.analysis import metrics
    from sphwarp.experiments.stress import axis_modes

    sim = Simulation.from_scene("disk", {"eps": eps, "rho_init": rho0}, device="cpu")
    c = sim.config
    x0 = sim.initial.x.copy()
    inner = np.linalg.norm(x0, axis=1) < c.radius - 4.0 * c.h_over_dp * c.dp
    rows = []
    while sim.t < 2.08 - 1e-9:
        sim.run(t_end=sim.t + check_dt)
        x = sim.positions()
        m = axis_modes(x[inner], x0[inner], c.dp)
        rho = float(sim.densities()[inner].mean())
        f05 = metrics.clumping(x, c.dp)["f05"]
        rows.append(
            {
                "rho_init": rho0,
                "eps": eps,
                "t": round(sim.t, 4),
                "long": m["long"],
                "trans": m["trans"],
                "rho_in": rho,
                "p_in": (rho**7 - 1.0) / 7.0,
                "f05": f05,
            }
        )
        if f05 > 0.05:
            break
    return rows


def summarise(rows: list[dict]) -> dict:
    onset = next((r["t"] for r in rows if r["f05"] > 0.01), None)
    before = [r for r in rows if onset is None or r["t"] < onset]
    key = max(("long", "trans"), key=lambda k: before[-1][k])  # the dominant one before the onset
    branch = "longitudinal" if key == "long" else "transverse"
    win = [r for r in before if A_LO <= r[key] <= A_HI]
    out = {"rho_init": rows[0]["rho_init"], "eps": rows[0]["eps"], "onset": onset, "dominant": branch}
    out["trans/long before onset"] = before[-1]["trans"] / before[-1]["long"]
    if len(win) >= 2:
        dt = win[1]["t"] - win[0]["t"]
        pred = sum(branch_rate(r["rho_in"], r["eps"], branch) * dt for r in win[1:])
        meas = math.log(win[-1][key] / win[0][key])
        out.update(
            {
                "window": f"{win[0]['t']:.2f}-{win[-1]['t']:.2f}",
                "measured e-folds": meas,
                "predicted e-folds": pred,
                "measured / predicted": meas / pred if pred else math.inf,
            }
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/stress/modes.csv")
    args = ap.parse_args()
    import warp as wp

    wp.config.quiet = True
    from sphwarp.experiments.accuracy import write_csv
    from sphwarp.experiments.stress import markdown_table

    series, summary = [], []
    for rho0, eps in CASES:
        rows = run_case(rho0, eps)
        series += rows
        summary.append(summarise(rows))
        print(summary[-1], flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(series, out)
    print(markdown_table(summary))


if __name__ == "__main__":
    main()
