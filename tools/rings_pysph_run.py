"""Run the `rings_pysph` scene (PySPH's rings example parameters) to t = 2e-4 s and time it.

    python tools/rings_pysph_run.py [--device cuda:0] [--t-end 2e-4] [--json OUT]

Prints the particle count, wall time, time per particle-step, and per ring at the end the number
of pieces (fragments of >= 10 particles, link 1.5 dx) and the largest nearest-neighbour distance
in units of dx (PySPH 1.0b2: 1.21 dx, rebounding intact).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sphwarp import Simulation
from sphwarp.analysis import rings as rm
from sphwarp.core.neighbors import nearest_distances


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--t-end", type=float, default=2e-4)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    sim = Simulation.from_scene("rings_pysph", {"t_end": args.t_end}, device=args.device)
    sim.step(2)  # compile
    t0 = time.perf_counter()
    sim.run()
    wall = time.perf_counter() - t0
    x, v, body, dx = sim.positions(), sim.velocities(), sim.body, sim.config.dp
    out = {"device": str(sim.device), "n": sim.n, "steps": sim.step_count, "t": sim.t, "wall_s": wall}
    out["us_per_particle_step"] = 1e6 * wall / ((sim.step_count - 2) * sim.n)
    for k in (0, 1):
        xk = x[body == k]
        sizes = rm.fragments(xk, 1.5 * dx)
        out[f"pieces{k}"] = int(np.sum(sizes >= rm.MIN_PIECE))
        out[f"fragments{k}"] = int(len(sizes))
        out[f"max_nn_gap{k}_dx"] = float(nearest_distances(xk, 4.0 * dx).max() / dx)
        out[f"vcom{k}"] = float(v[body == k, 0].mean())
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
