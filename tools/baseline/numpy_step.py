"""The NumPy + scipy cKDTree reference step of `sphwarp bench` (sphwarp.experiments.numpy_baseline)
on its own, for tools/peers/run_peers.py:

    python tools/baseline/numpy_step.py [--n 160000] [--steps 3] [--numpy-only]

Prints one JSON line with the time per particle-step and, unless --numpy-only, the same figure for
sphwarp's own step on the CPU.  Without scipy: one line on stderr and exit code 3.
"""

from __future__ import annotations

import argparse
import json
import sys


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=160_000)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--numpy-only", action="store_true", help="time the baseline alone")
    a = ap.parse_args()
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from sphwarp.experiments.bench import bench_size, numpy_baseline

    out = numpy_baseline(a.n, a.steps)
    if "skipped" in out:
        print(out["skipped"], file=sys.stderr)
        sys.exit(3)
    del out["n_requested"]
    if not a.numpy_only:
        ours = bench_size(a.n, "cpu")
        out["sphwarp_ns_per_particle_step"] = ours["ns_per_particle_step"]
        out["ratio"] = out["ns_per_particle_step"] / ours["ns_per_particle_step"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
