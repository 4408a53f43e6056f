"""What each optional term costs, and proof that unused ones are not compiled (issue: skip what a
scene does not need).

    python tools/feature_cost.py [--n 40000] [--device cpu] [--json] [--repeat 3]

Runs the disk lattice at N particles with the terms switched on one at a time (viscosity,
artificial pressure, the 0.01 rule, XSPH, body force) and all together, the rings (elastic
stress + artificial stress) and the tank of walls without and with the rigid box; prints ms per
step and, for each configuration run in a fresh process, how many Warp modules it loaded (a
scene never loads kernels of terms it does not use).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CONFIGS = {
    "bare (pressure + continuity)": {"alpha": 0.0, "beta": 0.0, "eps": 0.0},
    "+ viscosity": {"alpha": 0.01, "beta": 0.02, "eps": 0.0},
    "+ artificial pressure": {"alpha": 0.0, "beta": 0.0, "eps": 0.2},
    "+ 0.01 rule": {"alpha": 0.0, "beta": 0.0, "eps": 0.0, "pos_rule": True},
    "+ XSPH": {"alpha": 0.0, "beta": 0.0, "eps": 0.0, "xsph": True},
    "+ body force": {"alpha": 0.0, "beta": 0.0, "eps": 0.0, "g": [0.0, -0.1]},
    # the tank scene's fluid terms (alpha 0.1, eps 0.2, g): the tank rows' extra over it = walls, box
    "tank's fluid terms, no walls": {"alpha": 0.1, "beta": 0.0, "eps": 0.2, "g": [0.0, -0.1]},
    "all fluid terms": {
        "alpha": 0.01,
        "beta": 0.02,
        "eps": 0.2,
        "pos_rule": True,
        "xsph": True,
        "g": [0.0, -0.1],
    },
}

_PROBE = """
import json, sys, time
import warp as wp
wp.config.log_level = wp.LOG_WARNING
from sphwarp import Simulation
from sphwarp.experiments.bench import lattice_overrides, loaded_modules
scene, n, ov, device = json.loads(sys.argv[1])
base = lattice_overrides(n) if scene == "disk" else {}
sim = Simulation.from_scene(scene, {**base, **ov}, device=device)
sim.step(3)
def batch(k):  # seconds per step over k steps
    t0 = time.perf_counter()
    sim.step(k)
    wp.synchronize_device(sim.device)
    return (time.perf_counter() - t0) / k
k = max(1, int(0.3 / max(batch(1), 1e-6)))  # batches of ~0.3 s, the best of 3 (the machine is shared)
ms = 1e3 * min(batch(k) for _ in range(3))
names = loaded_modules()
print(json.dumps({"n": sim.n, "ms_per_step": ms, "modules": names}))
"""


def probe(scene: str, n: int, overrides: dict, device: str | None, repeat: int = 1) -> dict:
    """One configuration in ``repeat`` fresh processes; the fastest run (the machine is shared)."""
    arg = json.dumps([scene, n, overrides, device])
    runs = []
    for _ in range(repeat):
        r = subprocess.run([sys.executable, "-c", _PROBE, arg], capture_output=True, text=True, check=False)
        if r.returncode != 0:
            raise RuntimeError(r.stderr.strip().splitlines()[-1])
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    best = min(runs, key=lambda row: row["ms_per_step"])
    best["ms_runs"] = [round(row["ms_per_step"], 3) for row in runs]
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=40_000)
    ap.add_argument("--device", default=None)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--repeat", type=int, default=1, help="fresh processes per configuration; fastest kept")
    a = ap.parse_args()
    rows = []
    for label, ov in CONFIGS.items():
        rows.append({"config": label, "scene": "disk", **probe("disk", a.n, ov, a.device, a.repeat)})
    rows.append(
        {
            "config": "rings: elastic + art. stress",
            "scene": "rings",
            **probe("rings", 0, {}, a.device, a.repeat),
        }
    )
    # walls and a rigid body: the tank without and with the box (the second row's extra is the
    # rigid body alone), at dp = 0.0021: ~37k particles, like the lattice's 40k on both CPU threads
    for label, ov in (("tank: walls, still water", {"box": False}), ("tank: walls + rigid box", {})):
        probed = probe("box_tank", 0, {"dp": 0.0021, **ov}, a.device, a.repeat)
        rows.append({"config": label, "scene": "box_tank", **probed})
    base = rows[0]["ms_per_step"] / rows[0]["n"]
    head = f"{'configuration':34s} {'N':>7s} {'ms/step':>9s} {'x bare':>7s} {'modules':>8s}"
    print(head + "  solid kernels loaded")
    for r in rows:
        solid = any("solid" in m for m in r["modules"])
        rel = r["ms_per_step"] / r["n"] / base
        cols = f"{r['config']:34s} {r['n']:7d} {r['ms_per_step']:9.2f} {rel:7.2f} {len(r['modules']):8d}"
        print(f"{cols}  {solid}")
    if a.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
