"""Compare one scene's state after N steps on two devices (GPU correctness).

The GPU machine has no CPU compiler for Warp, so the two runs happen on different machines:

    python tools/device_parity.py run --scene disk --steps 200 --device cuda:0 --save gpu.npz
    python tools/device_parity.py run --scene disk --steps 200 --device cpu --save cpu.npz
    python tools/device_parity.py compare cpu.npz gpu.npz

``compare`` prints one JSON object: max |x_a - x_b| / dp, max relative density difference and
the clumping metrics of both.  On a machine where Warp is staged by hand rather than installed,
run it through ``tools/with_warp.sh`` (SPHWARP_WARP_DIR names the staged warp's folder), as
``tools/device_run.sh`` does.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import warp as wp

from sphwarp import Simulation
from sphwarp.analysis.metrics import clumping
from sphwarp.config import parse_override


def run(a) -> None:
    wp.config.log_level = wp.LOG_WARNING
    sim = Simulation.from_scene(a.scene, dict(parse_override(s) for s in a.set), device=a.device)
    sim.run(steps=a.steps)
    np.savez(
        a.save,
        x=sim.positions(),
        rho=sim.densities(),
        t=sim.t,
        dp=sim.config.dp,
        scene=a.scene,
        device=str(sim.device),
        steps=a.steps,
    )


def compare(a) -> None:
    wp.config.log_level = wp.LOG_WARNING
    p, q = np.load(a.a), np.load(a.b)
    dp = float(p["dp"])
    out = {
        "scene": str(p["scene"]),
        "steps": int(p["steps"]),
        "devices": [str(p["device"]), str(q["device"])],
        "n": int(p["x"].shape[0]),
        "t": float(p["t"]),
        "max_dx_over_dp": float(np.abs(p["x"] - q["x"]).max() / dp),
        "max_rel_drho": float(np.abs(p["rho"] / q["rho"] - 1).max()),
    }
    if p["x"].shape[1] > 1:
        out["clumping"] = [clumping(p["x"], dp), clumping(q["x"], dp)]
    print(json.dumps(out))


def main() -> None:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--scene", default="disk")
    r.add_argument("--steps", type=int, default=200)
    r.add_argument("--device", default=None)
    r.add_argument("--set", action="append", default=[])
    r.add_argument("--save", required=True)
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    a = ap.parse_args()
    run(a) if a.cmd == "run" else compare(a)


if __name__ == "__main__":
    main()
