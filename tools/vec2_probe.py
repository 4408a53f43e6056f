"""Would 2D runs gain from vec2 positions and velocities?  A probe, not the solver.

One gather pass over the same Verlet list (continuity (3.2) and the pressure term of (2.1) with
the cubic spline, the bulk of the fluid pair pass's memory traffic) is timed with the positions
and velocities stored as ``vec3`` (what the solver does in every dimension) and as ``vec2``.

    python tools/vec2_probe.py [--device cuda:0] [--n 160000 4000000] [--repeat 20]

Prints one JSON line per N: ms per pass for each type and their ratio, and the largest
difference of the two results (they must agree to round-off).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import warp as wp

from sphwarp.core.kernels import cubic_dwdr, kernel_norm
from sphwarp.core.neighbors import NeighborList, list_index


def pass_kernel(vec):
    @wp.kernel(module="unique", enable_backward=False)
    def gather(
        counts: wp.array(dtype=int),
        nbrs: wp.array(dtype=int),
        capacity: int,
        col_major: int,
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        aux: wp.array(dtype=wp.vec4),
        h: float,
        norm: float,
        dvdt: wp.array(dtype=vec),
        drhodt: wp.array(dtype=float),
    ):
        a = wp.tid()
        xa = x[a]
        va = v[a]
        pa = aux[a][2]
        acc = vec(0.0)
        drho = float(0.0)
        n = x.shape[0]
        for j in range(counts[a]):
            b = nbrs[list_index(a, j, n, capacity, col_major)]
            r_ab = xa - x[b]
            r2 = wp.dot(r_ab, r_ab)
            if not (r2 < 4.0 * h * h and r2 > 0.0):
                continue
            r = wp.sqrt(r2)
            grad_w = (cubic_dwdr(r, h, norm) / r) * r_ab
            aux_b = aux[b]
            acc = acc - (aux_b[0] * (pa + aux_b[2])) * grad_w
            drho = drho + aux_b[0] * wp.dot(va - v[b], grad_w)
        dvdt[a] = acc
        drhodt[a] = drho

    return gather


def probe(n: int, device: str, repeat: int) -> dict:
    side = int(round(np.sqrt(n)))
    dp = 1.0 / side
    g = (np.arange(side) + 0.5) * dp
    x2 = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    rng = np.random.default_rng(0)
    x2 += rng.uniform(-0.05, 0.05, x2.shape) * dp
    v2 = 0.01 * rng.standard_normal(x2.shape)
    h = 1.3 * dp
    x3 = np.zeros((len(x2), 3), np.float32)
    x3[:, :2] = x2
    v3 = np.zeros_like(x3)
    v3[:, :2] = v2
    xs3 = wp.array(x3, dtype=wp.vec3, device=device)
    nl = NeighborList(2, x2.min(0), x2.max(0), 2.0 * h, len(x2), device)
    nl.rebuild(xs3, 2.0 * h)
    aux = np.zeros((len(x2), 4), np.float32)
    aux[:, 0], aux[:, 1], aux[:, 2] = dp * dp, 1.0, -0.02
    auxw = wp.array(aux, dtype=wp.vec4, device=device)
    norm = kernel_norm(2, h)
    out = {"n": len(x2), "device": str(wp.get_device(device))}
    results = {}
    for name, vec, xs, vs in (
        ("vec3", wp.vec3, x3, v3),
        ("vec2", wp.vec2, x2.astype(np.float32), v2.astype(np.float32)),
    ):
        k = pass_kernel(vec)
        xw, vw = wp.array(xs, dtype=vec, device=device), wp.array(vs, dtype=vec, device=device)
        dv, dr = wp.zeros(len(x2), dtype=vec, device=device), wp.zeros(len(x2), dtype=float, device=device)
        inputs = [nl.counts, nl.nbrs, nl.capacity, nl.col_major, xw, vw, auxw, h, norm, dv, dr]
        wp.launch(k, len(x2), inputs=inputs, device=device)
        wp.synchronize_device(device)
        best = 1e9
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(repeat):
                wp.launch(k, len(x2), inputs=inputs, device=device)
            wp.synchronize_device(device)
            best = min(best, (time.perf_counter() - t0) / repeat)
        out[f"ms_{name}"] = round(1e3 * best, 4)
        results[name] = (dv.numpy()[:, :2], dr.numpy())
    out["vec2_over_vec3"] = round(out["ms_vec2"] / out["ms_vec3"], 3)
    scale = max(np.abs(results["vec3"][0]).max(), 1e-30)
    out["max_rel_diff"] = float(np.abs(results["vec3"][0] - results["vec2"][0]).max() / scale)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n", type=int, nargs="+", default=[160_000])
    ap.add_argument("--repeat", type=int, default=20)
    a = ap.parse_args()
    wp.config.quiet = True
    for n in a.n:
        print(json.dumps(probe(n, a.device, a.repeat)), flush=True)


if __name__ == "__main__":
    main()
