"""Run one scene on the CPU and on a CUDA device and compare the states (GPU correctness).

    python tools/device_parity.py [--scene disk] [--steps 200] [--set KEY=VALUE ...]

Prints one JSON object: max |x_cpu - x_gpu| / dp, max relative density difference, and the
clumping metrics on both devices.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import warp as wp

from sphwarp import Simulation
from sphwarp.analysis.metrics import clumping
from sphwarp.config import parse_override


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="disk")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    ov = dict(parse_override(s) for s in a.set)
    sims = {d: Simulation.from_scene(a.scene, ov, device=d) for d in ("cpu", a.device)}
    for s in sims.values():
        s.run(steps=a.steps)
    c, g = sims["cpu"], sims[a.device]
    dp = c.config.dp
    out = {
        "scene": a.scene,
        "steps": a.steps,
        "n": c.n,
        "t": c.t,
        "max_dx_over_dp": float(np.abs(c.positions() - g.positions()).max() / dp),
        "max_rel_drho": float(np.abs(c.densities() / g.densities() - 1).max()),
    }
    if c.dim > 1:
        out["clumping_cpu"] = clumping(c.positions(), dp)
        out["clumping_gpu"] = clumping(g.positions(), dp)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
