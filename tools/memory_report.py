"""Bytes per particle of fluid and solid scenes and the largest N that fits a memory budget.

    python tools/memory_report.py [--budget-gb 8] [--device cpu]

Counts every device array of a Simulation (state, predictor copies, derivatives, EOS pass,
neighbour list at its grown capacity, the hash grid's cells and per-point arrays), after a
few steps so the neighbour list has its working size, for both neighbour searches, at sizes
(126k disk, 65k sphere) where the per-particle cost has settled.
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
    cases = [("disk", {"dp": 0.0005}), ("sphere", {"dp": 0.004}), ("expansion_1d", {}), ("rings", {})]
    for scene, overrides in cases:
        for mode in ("verlet", "grid"):
            sim = Simulation.from_scene(scene, {**overrides, "neighbour_search": mode}, device=a.device)
            sim.step(2)
            m = sim.memory_bytes()
            m.update(scene=scene, neighbour_search=mode, dim=sim.dim, n=sim.n)
            m["largest_n"] = int(a.budget_gb * 1e9 / m["per_particle"])
            print(json.dumps(m), flush=True)


if __name__ == "__main__":
    main()
