"""Where a small scene's GPU step goes: each kernel's device time, per plain step.

    python tools/gpu_step_kernels.py --device cuda:0 [--scenes disk,rings] [--steps 20]

Each scene is stepped plainly (``graphs=False``: every launch from Python, so each is timed on its
own with CUDA events, ``wp.timing_begin``), after a warm-up of two cell-sort periods; prints one
JSON line per scene: per kernel (Warp's activity names) its launches and mean device µs per
step, the memcpys' and memsets' too, and the sum: the device's busy time per step, to set
beside the step's wall time (tools/gpu_blocks.py).  CUDA only (Warp times CPU kernels no such
way).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import warp as wp

from sphwarp import Simulation


def profile(scene: str, device: str, steps: int) -> dict:
    sim = Simulation.from_scene(scene, device=device, graphs=False)
    sim.run(steps=2 * sim.sort_every + 2)
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    sim.run(steps=steps)
    results = wp.timing_end()
    per = defaultdict(lambda: [0, 0.0])
    for r in results:
        name = r.name.split("__locals__")[-1]  # (Warp's closures: the kernel's own name)
        per[name][0] += 1
        per[name][1] += r.elapsed
    rows = sorted(per.items(), key=lambda kv: -kv[1][1])
    return {
        "scene": scene,
        "n": sim.n,
        "steps": steps,
        "device_us_per_step": round(1e3 * sum(v[1] for _, v in rows) / steps, 2),
        "activities_per_step": round(sum(v[0] for _, v in rows) / steps, 2),
        "by_activity": [
            {"name": k, "per_step": round(c / steps, 2), "us_each": round(1e3 * t / c, 2)}
            for k, (c, t) in rows
        ],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--scenes", default="disk,rings,box_tank,rings_pysph,sphere")
    ap.add_argument("--steps", type=int, default=20)
    a = ap.parse_args()
    for scene in a.scenes.split(","):
        print(json.dumps(profile(scene, a.device, a.steps)), flush=True)


if __name__ == "__main__":
    main()
