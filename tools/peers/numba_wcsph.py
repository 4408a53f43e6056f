"""A Numba cell-list peer of sphwarp's benchmark step (issue 7's "Numba cell-list kernel").

    python tools/peers/numba_wcsph.py [--n 160000] [--threads 1 2] [--xsph] [--check] [--json]

Needs numba (a tool, not a dependency of sphwarp: `pip install numba` into a separate venv; see
README.md, section Peers); ``--check`` also imports sphwarp (run_peers.py puts this tree on
PYTHONPATH; by hand: ``PYTHONPATH=. /tmp/peervenv/bin/python tools/peers/numba_wcsph.py --check``).
The same physics and integrator as `sphwarp bench` (the disk lattice of
`sphwarp.experiments.bench.lattice_overrides`): 2D cubic spline, h = 1.3 dp, Tait EOS (gamma = 7,
c0 = rho0 = 1), continuity density (3.2), Monaghan viscosity on approaching pairs (alpha = 0.01, beta = 0.02),
artificial pressure (eps = 0.2, n = 4, W(dp) at the lattice spacing), optionally XSPH (4.14,
xsph_eps = 0.5; off in `sphwarp bench`), and the paper's predictor-corrector (A4)-(A8) with two
evaluations per step.

Implementation: float64 throughout.  Each evaluation bins the particles into square cells of
side h (serial counting sort; ``--reach 1`` for the classic 2h cells and 3 x 3 search, ~13 %
slower here), gathers x, v and the per-particle (m, rho, P/rho^2, c_s) into cell order, and runs
ONE fused gather loop (momentum + continuity + XSPH) over the 5 x 5 neighbouring cells of each
particle (each row of cells one contiguous range of the sorted arrays), `prange` over the sorted
particles (no atomics: each particle sums its own neighbours; every pair is evaluated from both
sides).
The state itself is re-sorted by cell every 25 steps (as sphwarp does) so the gathers stay local.
Threads: `numba.set_num_threads(k)` on the same parallel=True code.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numba
import numpy as np
from numba import njit, prange

SIGMA2 = 10.0 / (7.0 * math.pi)
REACH = 2  # cells of side h, 5 x 5 searched: ~42 candidates per particle instead of ~61 with 2h cells


@njit(cache=True)
def _cell_sort(x, lo0, lo1, inv_cell, nx, ny):
    """Counting sort of the particles by cell (row-major, side = 1 / inv_cell).

    Returns (order, start) with the particles of cell c at order[start[c]:start[c + 1]].
    """
    n = x.shape[0]
    ncell = nx * ny
    key = np.empty(n, np.int64)
    count = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        cx = min(max(int((x[i, 0] - lo0) * inv_cell), 0), nx - 1)
        cy = min(max(int((x[i, 1] - lo1) * inv_cell), 0), ny - 1)
        k = cy * nx + cx
        key[i] = k
        count[k + 1] += 1
    for c in range(ncell):
        count[c + 1] += count[c]
    start = count.copy()
    fill = count[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        k = key[i]
        order[fill[k]] = i
        fill[k] += 1
    return order, start


@njit(parallel=True, error_model="numpy", cache=True)
def _rhs_sorted(order, start, nx, ny, lo0, lo1, inv_cell, reach, x, v, rho, m, p, h, inv_wdp, eps, alpha,
                beta, xsph_eps, rho0, c0, gamma, do_xsph, acc, drho, dxs):  # fmt: skip
    """Fused pair loop over cell-sorted copies; results scattered back to the caller's order."""
    n = x.shape[0]
    xs = np.empty((n, 2))
    vs = np.empty((n, 2))
    aux = np.empty((n, 4))  # m, rho, P/rho^2, c_s in cell order
    for k in prange(n):
        i = order[k]
        xs[k, 0] = x[i, 0]
        xs[k, 1] = x[i, 1]
        vs[k, 0] = v[i, 0]
        vs[k, 1] = v[i, 1]
        r = rho[i]
        s = r / rho0
        pk = rho0 * c0 * c0 / gamma * (s**gamma - 1.0)
        p[i] = pk
        aux[k, 0] = m[i]
        aux[k, 1] = r
        aux[k, 2] = pk / (r * r)
        aux[k, 3] = c0 * s ** (0.5 * (gamma - 1.0))
    norm = SIGMA2 / (h * h)
    inv_h = 1.0 / h
    support2 = 4.0 * h * h
    eta2 = 0.01 * h * h
    for k in prange(n):
        xa0 = xs[k, 0]
        xa1 = xs[k, 1]
        va0 = vs[k, 0]
        va1 = vs[k, 1]
        rho_a = aux[k, 1]
        pr2_a = aux[k, 2]
        c_a = aux[k, 3]
        ra = eps * max(-pr2_a, 0.0)
        cx = min(max(int((xa0 - lo0) * inv_cell), 0), nx - 1)
        cy = min(max(int((xa1 - lo1) * inv_cell), 0), ny - 1)
        a0 = 0.0
        a1 = 0.0
        dr = 0.0
        w0 = 0.0
        w1 = 0.0
        for jy in range(max(cy - reach, 0), min(cy + reach + 1, ny)):
            row = jy * nx
            # the cells cx - reach .. cx + reach of a row are contiguous in the sorted order: one range
            b_lo = start[row + max(cx - reach, 0)]
            b_hi = start[row + min(cx + reach, nx - 1) + 1]
            for b in range(b_lo, b_hi):
                rx = xa0 - xs[b, 0]
                ry = xa1 - xs[b, 1]
                r2 = rx * rx + ry * ry
                if r2 >= support2 or r2 == 0.0:
                    continue
                r = math.sqrt(r2)
                q = r * inv_h
                if q < 1.0:
                    w = norm * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
                    dwdr = norm * inv_h * (-3.0 * q + 2.25 * q * q)
                else:
                    t = 2.0 - q
                    w = norm * 0.25 * t * t * t
                    dwdr = -norm * inv_h * 0.75 * t * t
                g = dwdr / r
                gx = g * rx
                gy = g * ry
                m_b = aux[b, 0]
                rho_b = aux[b, 1]
                pr2_b = aux[b, 2]
                vx = va0 - vs[b, 0]
                vy = va1 - vs[b, 1]
                f = w * inv_wdp
                f2 = f * f
                coef = pr2_a + pr2_b + (ra + eps * max(-pr2_b, 0.0)) * (f2 * f2)  # (2.1) + (2.7), n = 4
                vr = vx * rx + vy * ry
                if vr < 0.0:
                    mu = h * vr / (r2 + eta2)
                    coef += (-alpha * 0.5 * (c_a + aux[b, 3]) * mu + beta * mu * mu) / (0.5 * (rho_a + rho_b))
                mc = m_b * coef
                a0 -= mc * gx
                a1 -= mc * gy
                dr += m_b * (vx * gx + vy * gy)
                if do_xsph:
                    cw = m_b / (0.5 * (rho_a + rho_b)) * w
                    w0 -= cw * vx
                    w1 -= cw * vy
        i = order[k]
        acc[i, 0] = a0
        acc[i, 1] = a1
        drho[i] = dr
        dxs[i, 0] = xsph_eps * w0
        dxs[i, 1] = xsph_eps * w1


@njit(parallel=True, cache=True)
def _axpy3(out, a, b, cb, c, cc):
    """out = a + cb b + cc c, elementwise over the first axis (2D arrays)."""
    for i in prange(out.shape[0]):
        for k in range(out.shape[1]):
            out[i, k] = a[i, k] + cb * b[i, k] + cc * c[i, k]


@njit(parallel=True, cache=True)
def _axpy1(out, a, b, cb, c, cc):
    for i in prange(out.shape[0]):
        out[i] = a[i] + cb * b[i] + cc * c[i]


class NumbaWCSPH:
    """State and parameters of one run (float64 arrays, particles in the solver's own order)."""

    def __init__(self, x, v, rho, m, h, dp, dt, eps=0.2, alpha=0.01, beta=0.02, xsph=False, xsph_eps=0.5,
                 rho0=1.0, c0=1.0, gamma=7.0, sort_every=25, reach=REACH):  # fmt: skip
        self.x = np.ascontiguousarray(x, dtype=np.float64)
        self.v = np.ascontiguousarray(v, dtype=np.float64)
        self.rho = np.ascontiguousarray(rho, dtype=np.float64)
        self.m = np.ascontiguousarray(m, dtype=np.float64)
        self.perm = np.arange(len(self.m))  # slot k holds original particle perm[k]
        self.h, self.dt = float(h), float(dt)
        q = dp / h
        self.inv_wdp = 1.0 / (SIGMA2 / (h * h) * (1.0 - 1.5 * q * q + 0.75 * q**3))
        self.eps, self.alpha, self.beta = float(eps), float(alpha), float(beta)
        self.xsph, self.xsph_eps = bool(xsph), float(xsph_eps)
        self.rho0, self.c0, self.gamma = float(rho0), float(c0), float(gamma)
        self.sort_every = sort_every
        self.reach = int(reach)  # cells of side 2h / reach, searched reach cells either side
        self.steps = 0
        n = len(self.m)
        self.F0, self.F = np.zeros((n, 2)), np.zeros((n, 2))
        self.D0, self.D = np.zeros(n), np.zeros(n)
        self.W0, self.W = np.zeros((n, 2)), np.zeros((n, 2))
        self.p = np.zeros(n)
        self.x0, self.v0, self.rho0_arr = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n)

    def _grid(self, x):
        cell = 2.0 * self.h / self.reach
        lo = x.min(axis=0) - 1e-9
        nx = int((x[:, 0].max() - lo[0]) / cell) + 1
        ny = int((x[:, 1].max() - lo[1]) / cell) + 1
        return float(lo[0]), float(lo[1]), 1.0 / cell, nx, ny

    def rhs(self, x, v, rho, F, D, W):
        lo0, lo1, inv_cell, nx, ny = self._grid(x)
        order, start = _cell_sort(x, lo0, lo1, inv_cell, nx, ny)
        _rhs_sorted(order, start, nx, ny, lo0, lo1, inv_cell, self.reach, x, v, rho, self.m, self.p, self.h,
                    self.inv_wdp, self.eps, self.alpha, self.beta, self.xsph_eps, self.rho0, self.c0,
                    self.gamma, self.xsph, F, D, W)  # fmt: skip
        return order

    def sort_by_cell(self):
        order = _cell_sort(self.x, *self._grid(self.x))[0]
        self.x, self.v, self.rho, self.m = self.x[order], self.v[order], self.rho[order], self.m[order]
        self.perm = self.perm[order]

    def step(self):
        """The paper's predictor-corrector (A4)-(A8), derivatives afresh at the step's start."""
        if self.sort_every and self.steps % self.sort_every == 0:
            self.sort_by_cell()
        dt = self.dt
        self.rhs(self.x, self.v, self.rho, self.F0, self.D0, self.W0)
        self.x0[:], self.v0[:], self.rho0_arr[:] = self.x, self.v, self.rho
        if self.xsph:  # (A5) with the XSPH drift velocity v0 + W0
            _axpy3(self.x, self.x0, self.v0, dt, self.W0, dt)
            _axpy3(self.x, self.x, self.F0, 0.5 * dt * dt, self.F0, 0.0)
        else:
            _axpy3(self.x, self.x0, self.v0, dt, self.F0, 0.5 * dt * dt)
        _axpy3(self.v, self.v0, self.F0, dt, self.F0, 0.0)  # (A4)
        _axpy1(self.rho, self.rho0_arr, self.D0, dt, self.D0, 0.0)  # (A6)
        self.rhs(self.x, self.v, self.rho, self.F, self.D, self.W)
        _axpy3(self.v, self.v, self.F, 0.5 * dt, self.F0, -0.5 * dt)  # (A7)
        _axpy1(self.rho, self.rho, self.D, 0.5 * dt, self.D0, -0.5 * dt)  # (A8)
        self.steps += 1

    def original(self, a):
        """An array in the particles' original order."""
        out = np.empty_like(a)
        out[self.perm] = a
        return out


def _sphwarp_sim(n, xsph, extra=None):
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    from sphwarp import Simulation
    from sphwarp.experiments.bench import lattice_overrides

    ov = lattice_overrides(n)
    ov["xsph"] = xsph
    ov.update(extra or {})
    return Simulation.from_scene("disk", ov, device="cpu")


def _peer_from(sim, xsph):
    c = sim.config
    return NumbaWCSPH(sim.positions(), sim.velocities(), sim.densities(), sim.masses(), c.h, c.dp, c.dt,
                      eps=c.eps, alpha=c.alpha, beta=c.beta, xsph=xsph, xsph_eps=c.xsph_eps, rho0=c.rho0,
                      c0=c.c0, gamma=c.gamma)  # fmt: skip


def check(n=3000, seed=1, steps=20) -> dict:
    """One RHS and ``steps`` full steps against sphwarp (float32) from the same perturbed state."""
    out = {"n": None}
    for xsph in (False, True):
        sim = _sphwarp_sim(n, xsph, {"noise": 0.1, "seed": seed})
        rng = np.random.default_rng(seed)
        c = sim.config
        v = 0.05 * c.c0 * rng.standard_normal((sim.n, 2))
        rho = c.rho_init * (1.0 + 0.01 * rng.standard_normal(sim.n))
        sim.set_state(v=v, rho=rho)
        d = sim.derivatives()
        F, D = d["dvdt"], d["drhodt"]
        peer = _peer_from(sim, xsph)
        F64, D64, W64 = np.zeros((sim.n, 2)), np.zeros(sim.n), np.zeros((sim.n, 2))
        peer.rhs(peer.x, peer.v, peer.rho, F64, D64, W64)

        def rel(a, b_):
            return float(np.max(np.abs(a - b_)) / np.max(np.abs(b_)))

        res = {"acc_rel": rel(F, F64), "drho_rel": rel(D, D64)}
        if xsph:
            res["xsph_rel"] = rel(d["xsph"], W64)
        sim.step(steps)
        for _ in range(steps):
            peer.step()
        res["x_after_steps_over_dp"] = float(np.max(np.abs(sim.positions() - peer.original(peer.x))) / c.dp)
        res["rho_after_steps_rel"] = float(np.max(np.abs(sim.densities() - peer.original(peer.rho))) / c.rho0)
        out["n"] = sim.n
        out["steps"] = steps
        out["xsph" if xsph else "no_xsph"] = res
    return out


def bench(n, threads, xsph=False, steps=None, repeat=3, reach=REACH) -> dict:
    """Warm us per particle-step (JIT excluded), best of ``repeat`` batches, per thread count."""
    sim = _sphwarp_sim(n, xsph)
    nreal = sim.n
    peer = _peer_from(sim, xsph)
    peer.reach = reach
    del sim
    results = []
    for t in threads:
        numba.set_num_threads(t)
        peer.step()  # JIT (or cache load) and warm-up at this thread count
        peer.step()
        once = time.perf_counter()
        peer.step()
        once = time.perf_counter() - once
        k = steps or max(2, int(1.0 / once))
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            for _ in range(k):
                peer.step()
            best = min(best, (time.perf_counter() - t0) / k)
        results.append(
            {"threads": t, "n": nreal, "ms_per_step": 1e3 * best, "us_per_particle_step": 1e6 * best / nreal}
        )
    if not np.all(np.isfinite(peer.x)):
        raise RuntimeError("numba peer: non-finite state")
    layer = numba.threading_layer()
    return {"xsph": xsph, "threading_layer": layer, "dtype": "float64", "reach": reach, "runs": results}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=160_000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--xsph", action="store_true", help="XSPH on (sphwarp bench has it off)")
    ap.add_argument("--reach", type=int, default=REACH, help="cells of side 2h/reach, reach either side")
    ap.add_argument("--steps", type=int, default=None, help="steps per timed batch (default: ~1 s)")
    ap.add_argument("--check", action="store_true", help="compare with sphwarp on a small lattice and exit")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.check:
        print(json.dumps(check()))
        return
    out = bench(a.n, a.threads, a.xsph, a.steps, reach=a.reach)
    if a.json:
        print(json.dumps(out))
        return
    for r in out["runs"]:
        us, ms = r["us_per_particle_step"], r["ms_per_step"]
        xs = " +xsph" if a.xsph else ""
        print(f"numba{xs}  N={r['n']}  threads={r['threads']}  {ms:.1f} ms/step  {us:.3f} us/particle-step")


if __name__ == "__main__":
    main()
