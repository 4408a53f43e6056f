"""Bytes per particle of fluid scenes and the largest N that fits a memory budget.

    python tools/memory_report.py [--budget-gb 8] [--device cpu]

Counts every device array of a Simulation (state, predictor copies, derivatives, EOS pass,
neighbour list at its grown capacity, the hash grid's cells and per-point arrays), after a
few steps so the neighbour list has its working size.
"""

from __future__ import annotations

import argparse
import json

import warp as wp

from sphwarp import Simulation


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget-gb", type=float, default=8.0)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    for scene in ("disk", "sphere", "expansion_1d"):
        sim = Simulation.from_scene(scene, {}, device=a.device)
        sim.step(5)
        m = sim.memory_bytes()
        m.update(scene=scene, dim=sim.dim, n=sim.n, largest_n=int(a.budget_gb * 1e9 / m["per_particle"]))
        print(json.dumps(m))


if __name__ == "__main__":
    main()
