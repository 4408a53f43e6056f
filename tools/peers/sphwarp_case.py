"""sphwarp's own step timed like the peers: the bench lattice (optionally with XSPH) or the
elliptical drop, on a chosen number of CPU threads.

    python tools/peers/sphwarp_case.py lattice [--n 160000] [--xsph] [--threads 2] [--json]
    python tools/peers/sphwarp_case.py drop [--nx 100] [--xsph] [--threads 2] [--json]

``lattice`` is the `sphwarp bench` configuration (`sphwarp.experiments.bench.lattice_overrides`); ``drop`` is
scene `elliptical_drop` with dp = 2R / (2 nx), so nx = 100 gives ~31k particles like PySPH's
`--nx 100`, and dt = 0.2 h / c0 as in the scene file.  Warm, best of 3 batches of ~0.3 s.

Run it with a Python that imports sphwarp (run_peers.py puts this tree on PYTHONPATH).
"""

from __future__ import annotations

import argparse
import json
import time


def step_seconds(sim, batch_s: float = 0.3, repeat: int = 3) -> float:
    """Warm seconds per step: the best of ``repeat`` batches of about ``batch_s`` (the machine is shared)."""
    import warp as wp

    def batch(k: int) -> float:
        t0 = time.perf_counter()
        sim.step(k)
        wp.synchronize_device(sim.device)
        return (time.perf_counter() - t0) / k

    k = max(1, int(batch_s / max(batch(1), 1e-6)))
    return min(batch(k) for _ in range(repeat))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", choices=["lattice", "drop"])
    ap.add_argument("--n", type=int, default=160_000)
    ap.add_argument("--nx", type=int, default=100)
    ap.add_argument("--xsph", action="store_true")
    ap.add_argument(
        "--threads", type=int, default=None, help="CPU threads of the pair loop (default: sphwarp's)"
    )
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    from sphwarp import Simulation
    from sphwarp.experiments.bench import lattice_overrides

    if a.case == "lattice":
        ov = lattice_overrides(a.n)
        ov["xsph"] = a.xsph
        sim = Simulation.from_scene("disk", ov, device="cpu", threads=a.threads)
    else:
        dp = 0.1 / a.nx
        sim = Simulation.from_scene(
            "elliptical_drop",
            {"dp": dp, "dt": 0.2 * 1.3 * dp / 1.4, "xsph": a.xsph},
            device="cpu",
            threads=a.threads,
        )
    sim.step(3)
    t = step_seconds(sim)
    res = {
        "case": a.case,
        "n": sim.n,
        "xsph": bool(sim.config.xsph),
        "threads": sim.threads,
        "ms_per_step": 1e3 * t,
        "us_per_particle_step": 1e6 * t / sim.n,
    }
    if a.json:
        print(json.dumps(res))
    else:
        us, ms = res["us_per_particle_step"], res["ms_per_step"]
        print(f"sphwarp {a.case} N={sim.n} xsph={res['xsph']} threads={sim.threads} {ms:.1f} ms {us:.3f} us")


if __name__ == "__main__":
    main()
