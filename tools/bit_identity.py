"""Bit-identity of the physics: fixed runs of four scenes, their final arrays hashed.

    python tools/bit_identity.py --record tests/data/bit_identity.json   # before a change
    python tools/bit_identity.py --check tests/data/bit_identity.json    # after it: exit 1 on a difference
    python tools/bit_identity.py --check REF.json --npz DIR              # also write the arrays (to diff)

Each case runs a built-in scene at its defaults on the CPU from t = 0, on one thread (so that
the result does not depend on the machine's core count), and hashes (SHA-256) the bytes of the
final x, v, rho (and S for solids, the rigid bodies' q, u); the float64 sum of each array is
kept beside its hash so that a mismatch says by how much.
``tests/validation/test_bit_identity.py`` runs the same cases.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

# (scene, steps or None, t_end or None): the fixed runs
CASES: dict[str, tuple[str, int | None, float | None]] = {
    "disk": ("disk", 1000, None),
    "rings": ("rings", 500, None),
    "box_tank": ("box_tank", 200, None),
    "expansion_1d": ("expansion_1d", None, 2.26),
}


def final_arrays(case: str) -> dict[str, np.ndarray]:
    """Run one case on the CPU and return its final state arrays (original particle order)."""
    from sphwarp import Simulation

    scene, steps, t_end = CASES[case]
    sim = Simulation.from_scene(
        scene, device="cpu", threads=1
    )  # the record must not depend on the core count
    if steps is not None:
        sim.run(steps=steps)
    else:
        sim.run(t_end=t_end)
    out = {"x": sim.positions(), "v": sim.velocities(), "rho": sim.densities()}
    if sim.config.solid:
        out["S"] = sim.stresses()
    if sim.rigid is not None:
        state = sim.rigid.state()
        out["rigid_q"], out["rigid_u"] = state["q"], state["u"]
    out["t"] = np.array([sim.t], dtype=np.float64)
    out["step"] = np.array([sim.step_count], dtype=np.int64)
    return out


def digest(arrays: dict[str, np.ndarray]) -> dict[str, dict]:
    """SHA-256 of each array's bytes (C order), with its dtype, shape and float64 sum."""
    rows = {}
    for k, a in arrays.items():
        a = np.ascontiguousarray(a)
        rows[k] = {
            "sha256": hashlib.sha256(a.tobytes()).hexdigest(),
            "dtype": str(a.dtype),
            "shape": list(a.shape),
            "sum": float(np.sum(a, dtype=np.float64)),
        }
    return rows


def compare(ref: dict[str, dict], got: dict[str, dict]) -> list[str]:
    """One line per array that is not bit-identical to the reference (empty list: identical)."""
    bad = []
    for k in sorted(set(ref) | set(got)):
        r, g = ref.get(k), got.get(k)
        if r is None or g is None:
            bad.append(f"{k}: {'missing now' if g is None else 'not in the reference'}")
        elif r != g:
            bad.append(
                f"{k}: sha256 differs (sum {r['sum']!r} -> {g['sum']!r}, shape {r['shape']} -> {g['shape']})"
            )
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--record", type=Path, metavar="FILE.json", help="write the hashes")
    mode.add_argument("--check", type=Path, metavar="FILE.json", help="compare with recorded hashes")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated subset of " + ", ".join(CASES))
    ap.add_argument("--npz", type=Path, metavar="DIR", help="also save each case's arrays as DIR/CASE.npz")
    args = ap.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        ap.error(f"unknown case {unknown[0]!r} (cases: {', '.join(CASES)})")
    ref = {}
    if args.check:
        try:
            ref = json.loads(args.check.read_text())["cases"]
        except (OSError, ValueError, KeyError) as e:
            ap.error(f"cannot read {args.check}: {e}")
    results, failures = {}, 0
    for case in cases:
        arrays = final_arrays(case)
        if args.npz:
            args.npz.mkdir(parents=True, exist_ok=True)
            np.savez(args.npz / f"{case}.npz", **arrays)
        results[case] = digest(arrays)
        if args.check:
            bad = compare(ref.get(case, {}), results[case])
            failures += bool(bad)
            print(f"{case}: {'bit-identical' if not bad else 'DIFFERS'}")
            for line in bad:
                print("   ", line)
        else:
            print(f"{case}: recorded {len(results[case])} arrays")
    if args.record:
        import warp as wp

        meta = {"warp": wp.config.version, "numpy": np.__version__, "device": "cpu", "runs": CASES}
        args.record.parent.mkdir(parents=True, exist_ok=True)
        args.record.write_text(json.dumps({"meta": meta, "cases": results}, indent=1) + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
