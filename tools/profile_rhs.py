"""Break one right-hand-side evaluation into its parts.

Parts: neighbour-list build (hash grid + list, done every few steps), the per-evaluation list
check, the EOS pass and the pair loop; then a whole evaluation and a whole step.

    python tools/profile_rhs.py [--device cuda:0] [--n 1000000 4000000] [--block-dims 128 512]

Prints one JSON line per (N, sorted or not) with milliseconds per part.
"""

from __future__ import annotations

import argparse
import json

import warp as wp

from sphwarp import Simulation
from sphwarp.experiments.bench import _timed, lattice_overrides


def profile(n: int, device: str, sort_every: int, block_dim: int = 256) -> dict:
    sim = Simulation.from_scene(
        "disk", lattice_overrides(n), device=device, sort_every=sort_every, block_dim=block_dim
    )
    sim.step(2)
    b = sim.state

    def build():
        sim.nlist.build(b.x, 2.0 * sim.h * (1.0 + sim.nlist.skin))

    def check():
        sim.nlist.ensure(b.x, 2.0 * sim.h)

    def eos():
        sim.rhs.eos(b.rho, b.x)

    def interact():
        sim.rhs.pair_passes(b.x, b.v, b.F, b.D, b.W)

    def rhs():
        sim.rhs.evaluate(b.x, b.v, b.rho, b.F, b.D, b.W)

    def step():
        sim.step(1)

    out = {"n": sim.n, "device": str(sim.device), "sort_every": sort_every, "block_dim": block_dim}
    sim.step(20)
    out["list_builds_per_step"] = sim.nlist.builds / sim.step_count
    out["list_capacity"] = sim.nlist.capacity
    parts = (("list_build", build), ("list_check", check), ("eos", eos), ("interact", interact))
    for name, fn in (*parts, ("rhs", rhs), ("step", step)):
        out[f"ms_{name}"] = round(1e3 * _timed(fn, sim.device), 4)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default=None)
    ap.add_argument("--n", type=int, nargs="+", default=[160_000])
    ap.add_argument("--block-dims", type=int, nargs="*", default=[])
    a = ap.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    for n in a.n:
        for sort_every in (0, 25):
            print(json.dumps(profile(n, a.device, sort_every)), flush=True)
        if a.block_dims:
            for bd in a.block_dims:
                print(json.dumps(profile(n, a.device, 25, bd)), flush=True)


if __name__ == "__main__":
    main()
