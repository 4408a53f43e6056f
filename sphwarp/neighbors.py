"""Neighbour search on ``wp.HashGrid`` (cell width 2h, the kernel support).

Warp's hash grid maps a cell coordinate to a bucket modulo the grid dimensions, so points
outside the sized domain (or at negative coordinates) alias into buckets shared with distant
points; every query therefore filters candidates by distance (the SPH loops do ``r2 < 4 h^2``),
which makes the search exact anywhere in space.  The dimensions are sized from the domain and
2h, capped so the bucket arrays stay small; unused axes get one cell.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})


# Most cells per axis by dimension: bounds bucket memory (2 int32 per cell) at about 8 MB.
_MAX_CELLS_PER_AXIS = {1: 1 << 20, 2: 1024, 3: 128}


def grid_dims(dim: int, lo, hi, cell_width: float) -> tuple[int, int, int]:
    """Hash-grid dimensions covering the box [lo, hi] with cells of ``cell_width``."""
    dims = [1, 1, 1]
    cap = _MAX_CELLS_PER_AXIS[dim]
    for k in range(dim):
        extent = float(hi[k]) - float(lo[k])
        dims[k] = int(min(cap, max(1, math.ceil(extent / cell_width) + 1)))
    return dims[0], dims[1], dims[2]


class NeighborGrid:
    """A hash grid for one particle set; rebuild it whenever positions change."""

    def __init__(self, dim: int, lo, hi, cell_width: float, device=None):
        self.dim = dim
        self.dims = grid_dims(dim, lo, hi, cell_width)
        self.grid = wp.HashGrid(*self.dims, device=device)
        self.cell_width = float(cell_width)

    @property
    def id(self) -> wp.uint64:
        return self.grid.id

    def build(self, x: wp.array, cell_width: float | None = None) -> None:
        """Bucket the points ``x`` (vec3) with cells of ``cell_width`` (default: the last one)."""
        if cell_width is not None:
            self.cell_width = float(cell_width)
        self.grid.build(x, self.cell_width)


@wp.kernel
def _count_neighbors(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    radius: float,
    counts: wp.array(dtype=int),
):
    a = wp.tid()
    xa = x[a]
    n = int(0)
    for b in wp.hash_grid_query(grid, xa, radius):
        d = xa - x[b]
        if b != a and wp.dot(d, d) < radius * radius:
            n += 1
    counts[a] = n


@wp.kernel
def _list_neighbors(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    radius: float,
    offsets: wp.array(dtype=int),
    out: wp.array(dtype=int),
):
    a = wp.tid()
    xa = x[a]
    k = offsets[a]
    for b in wp.hash_grid_query(grid, xa, radius):
        d = xa - x[b]
        if b != a and wp.dot(d, d) < radius * radius:
            out[k] = b
            k += 1


@wp.kernel
def _nearest_distance(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    radius: float,
    out: wp.array(dtype=float),
):
    a = wp.tid()
    xa = x[a]
    best = float(1.0e30)
    for b in wp.hash_grid_query(grid, xa, radius):
        d = xa - x[b]
        r2 = wp.dot(d, d)
        if b != a and r2 < best:
            best = r2
    out[a] = wp.sqrt(best)


def _as_vec3(points: np.ndarray, device) -> wp.array:
    p = np.zeros((len(points), 3), dtype=np.float32)
    p[:, : points.shape[1]] = points
    return wp.array(p, dtype=wp.vec3, device=device)


def neighbor_lists(points: np.ndarray, radius: float, device=None) -> list[np.ndarray]:
    """Sorted neighbour indices within ``radius`` (excluding self) of each point, via the hash grid.

    ``points`` is (N, D) with D in 1..3.  Used by tests and analysis; the solver loops fuse the
    query into the physics kernels instead.
    """
    points = np.asarray(points, dtype=np.float64)
    dim = points.shape[1]
    x = _as_vec3(points, device)
    ng = NeighborGrid(dim, points.min(axis=0), points.max(axis=0), radius, device=device)
    ng.build(x)
    counts = wp.zeros(len(points), dtype=int, device=device)
    wp.launch(_count_neighbors, dim=len(points), inputs=[ng.id, x, radius, counts], device=device)
    c = counts.numpy()
    offsets = np.concatenate([[0], np.cumsum(c)[:-1]]).astype(np.int32)
    out = wp.zeros(max(int(c.sum()), 1), dtype=int, device=device)
    wp.launch(
        _list_neighbors,
        dim=len(points),
        inputs=[ng.id, x, radius, wp.array(offsets, dtype=int, device=device), out],
        device=device,
    )
    flat = out.numpy()
    return [np.sort(flat[o : o + k]) for o, k in zip(offsets, c, strict=False)]


def nearest_distances(points: np.ndarray, radius: float, device=None) -> np.ndarray:
    """Distance from each point to its nearest other point, searched within ``radius``.

    Points with no neighbour inside ``radius`` get ``inf``.
    """
    points = np.asarray(points, dtype=np.float64)
    x = _as_vec3(points, device)
    ng = NeighborGrid(points.shape[1], points.min(axis=0), points.max(axis=0), radius, device=device)
    ng.build(x)
    out = wp.zeros(len(points), dtype=float, device=device)
    wp.launch(_nearest_distance, dim=len(points), inputs=[ng.id, x, radius, out], device=device)
    d = out.numpy().astype(np.float64)
    d[d >= radius] = np.inf
    return d
