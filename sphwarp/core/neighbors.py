"""Neighbour search on ``wp.HashGrid``, and Verlet neighbour lists built from it.

Warp's hash grid maps a cell coordinate to a bucket modulo the grid dimensions, so points
outside the sized domain (or at negative coordinates) alias into buckets shared with distant
points; every query therefore filters candidates by distance, which makes the search exact
anywhere in space.  The dimensions are sized from the domain and
2h, capped so the bucket arrays stay small; unused axes get one cell.
"""

from __future__ import annotations

import math
from typing import Any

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
def _build_list(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    radius: float,
    half: int,
    capacity: int,
    col_major: int,
    counts: wp.array(dtype=int),
    nbrs: wp.array(dtype=int),
    most: wp.array(dtype=int),
    overflow: wp.array(dtype=int),
):
    a = wp.tid()
    n = x.shape[0]
    xa = x[a]
    c = int(0)
    for b in wp.hash_grid_query(grid, xa, radius):
        d = xa - x[b]
        if (b > a or (half == 0 and b != a)) and wp.dot(d, d) < radius * radius:
            if c < capacity:
                k = a * capacity + c
                if col_major != 0:
                    k = c * n + a
                nbrs[k] = b
            c += 1
    counts[a] = wp.min(c, capacity)
    wp.atomic_max(most, 0, c)
    if c > capacity:  # rare: a plain store
        overflow[0] = 1


@wp.kernel
def _increment(counter: wp.array(dtype=int), slot: int):
    counter[slot] = counter[slot] + 1


@wp.kernel
def _raise_flag(flag: wp.array(dtype=int)):
    flag[0] = 1


@wp.func
def flag_if_moved(x: wp.vec3, x_ref: wp.vec3, limit2: float, flag: wp.array(dtype=int)):
    """Set flag[0] when a particle has moved further than sqrt(limit2) since the list was built."""
    d = x - x_ref
    if wp.dot(d, d) > limit2:  # rare: a plain store, no atomic traffic from every thread
        flag[0] = 1


@wp.kernel
def _moved_beyond(
    x: wp.array(dtype=wp.vec3), x_ref: wp.array(dtype=wp.vec3), limit2: float, flag: wp.array(dtype=int)
):
    i = wp.tid()
    flag_if_moved(x[i], x_ref[i], limit2, flag)


@wp.func
def list_index(a: int, j: int, n: int, capacity: int, col_major: int):
    """Slot of the j-th neighbour of particle a (column-major on GPUs for coalesced loads)."""
    if col_major != 0:
        return j * n + a
    return a * capacity + j


@wp.struct
class Neighbours:
    """What a pair loop needs to find the neighbours of a particle (:func:`pair_loop`): the
    positions ``x`` and body codes ``kind`` of every slot, and the hash grid (plain grid queries)
    or the Verlet list's rows (``counts``, ``nbrs``, their ``capacity`` and layout)."""

    x: wp.array(dtype=wp.vec3)
    kind: wp.array(dtype=int)
    grid: wp.uint64
    counts: wp.array(dtype=int)
    nbrs: wp.array(dtype=int)
    capacity: int
    col_major: int


def pair_loop(verlet: bool, boundary: bool, visit):
    """The one neighbour loop of every pass: a ``@wp.func`` that folds ``visit`` over the neighbours
    b of particle a with 0 < |r_ab| < 2h.

    ``visit(pa, acc, b, r_ab, r2, ctx) -> acc``: ``pa`` holds what the pass knows of a, ``acc`` its
    running sums, ``ctx`` its inputs (any Warp structs the pass defines).  Neighbours come from the
    Verlet list (``verlet``: it holds no self-pair) or from a hash-grid query (which finds a itself,
    skipped).  With ``boundary``, two particles of one boundary body (a wall, or one rigid body)
    never interact: ``nb.kind`` holds each slot's body code (0 for fluid, which interacts with all).
    """

    @wp.func
    def loop(nb: Neighbours, a: int, h: float, pa: Any, acc: Any, ctx: Any):
        x = nb.x
        kind = nb.kind
        xa = x[a]
        support2 = 4.0 * h * h
        k_a = int(0)
        if wp.static(boundary):
            k_a = kind[a]
        if wp.static(verlet):
            n_all = x.shape[0]
            # the list's fields as locals, read once, not from the struct at every neighbour
            nbrs = nb.nbrs
            capacity = nb.capacity
            col_major = nb.col_major
            for j in range(nb.counts[a]):
                b = nbrs[list_index(a, j, n_all, capacity, col_major)]
                r_ab = xa - x[b]
                r2 = wp.dot(r_ab, r_ab)
                if wp.static(boundary):
                    if k_a != 0 and kind[b] == k_a:
                        continue  # no self-interaction of a wall or a box
                # skip, rather than visit under an if: the sums then stay in registers
                if not (r2 < support2 and r2 > 0.0):  # (and a NaN distance: no pair)
                    continue
                acc = visit(pa, acc, b, r_ab, r2, ctx)
        else:
            for b in wp.hash_grid_query(nb.grid, xa, 2.0 * h):
                if b == a:
                    continue
                r_ab = xa - x[b]
                r2 = wp.dot(r_ab, r_ab)
                if wp.static(boundary):
                    if k_a != 0 and kind[b] == k_a:
                        continue
                if not (r2 < support2 and r2 > 0.0):  # (and a NaN distance: no pair)
                    continue
                acc = visit(pa, acc, b, r_ab, r2, ctx)
        return acc

    return loop


class NeighborList:
    """Verlet neighbour list built from hash-grid queries (cell width = the list radius).

    The list holds every pair closer than ``radius`` = support x (1 + skin) when built; it stays
    exact while support + 2 x (largest displacement since the build) <= radius.  So the grid is
    rebuilt every few steps, not every evaluation, and the pair loop visits about (1 + skin)^D
    times the true neighbours instead of the 3^D cells of a hash-grid query.  The capacity per
    particle grows on demand (clumped particles have more neighbours).  A ``half`` list holds each
    pair once, as b > a in a's row (for pair loops that give b its share themselves).

    The displacement check is one pass that sets ``moved[0]`` (:func:`flag_if_moved`): either
    :meth:`ensure`'s own kernel, or fused into a pass the caller runs anyway (the simulation's
    EOS pass) with :meth:`tolerance2` as the limit, followed by :meth:`request` and
    :meth:`moved`.  The flag is cleared by every build, so it only ever needs setting.
    """

    def __init__(
        self, dim: int, lo, hi, support: float, n: int, device=None, skin: float = 0.15, half: bool = False
    ):
        self.device = wp.get_device(device)
        self.skin = skin
        self.half = half
        self.n = n
        self.grid = NeighborGrid(dim, lo, hi, support * (1.0 + skin), device=self.device)
        self.col_major = 0 if self.device.is_cpu else 1
        self.capacity = 0
        # allocated at the first build (a simulation using plain grid queries never builds)
        self.counts = wp.zeros(1, dtype=int, device=self.device)
        self.nbrs = wp.zeros(1, dtype=int, device=self.device)
        self.x_ref = wp.zeros(1, dtype=wp.vec3, device=self.device)
        self._most = wp.zeros(1, dtype=int, device=self.device)
        self.moved_flag = wp.zeros(1, dtype=int, device=self.device)
        self.overflow = wp.zeros(1, dtype=int, device=self.device)  # a build found more than capacity
        # the flag's host copy: pinned, so reading it waits only for the pass that set it
        self._moved_host = None
        self._moved_event = None
        if self.device.is_cuda:
            self._moved_host = wp.zeros(1, dtype=int, device="cpu", pinned=True)
            self._moved_event = wp.Event(self.device)
        self.radius = 0.0
        self.valid = False
        self.builds = 0
        self.entries = 0  # pairs held after the last CPU build (the thread rule's measure of work)

    def invalidate(self) -> None:
        self.valid = False

    def neighbours(self, x: wp.array, kind: wp.array) -> Neighbours:
        """The current list (or, before any build, the grid alone) as a pair loop reads it, for
        particles at ``x`` with body codes ``kind``."""
        nb = Neighbours()
        nb.x, nb.kind = x, kind
        nb.grid = self.grid.id
        nb.counts = self.counts
        nb.nbrs = self.nbrs
        nb.capacity = self.capacity
        nb.col_major = self.col_major
        return nb

    def snapshot(self) -> tuple[dict, dict]:
        """The list as a checkpoint keeps it: arrays (only while valid) and scalars."""
        arrays = {}
        if self.valid:
            arrays = {"nl_counts": self.counts, "nl_nbrs": self.nbrs, "nl_x_ref": self.x_ref}
        scalars = {"nl_valid": self.valid, "nl_radius": self.radius, "nl_capacity": self.capacity}
        scalars["nl_builds"] = self.builds
        return {k: a.numpy().copy() for k, a in arrays.items()}, scalars

    def restore(self, arrays: dict, scalars: dict) -> None:
        """Load a :meth:`snapshot`."""
        self.valid = bool(scalars["nl_valid"])
        if self.valid:
            self.capacity = int(scalars["nl_capacity"])
            self.nbrs = wp.array(arrays["nl_nbrs"], dtype=int, device=self.device)
            self.counts = wp.array(arrays["nl_counts"], dtype=int, device=self.device)
            self.x_ref = wp.array(arrays["nl_x_ref"], dtype=wp.vec3, device=self.device)
            self.radius = float(scalars["nl_radius"])
            self.entries = int(np.sum(arrays["nl_counts"]))
        self.builds = int(scalars["nl_builds"])

    def build(self, x: wp.array, radius: float) -> None:
        """All pairs closer than ``radius`` at positions ``x`` (the capacity grows to fit)."""
        if self.counts.shape[0] != self.n:
            self.counts = wp.zeros(self.n, dtype=int, device=self.device)
            self.x_ref = wp.zeros(self.n, dtype=wp.vec3, device=self.device)
        while True:
            self._fill(x, radius)
            most = int(self._most.numpy()[0])
            if most <= self.capacity:
                break
            self.capacity = int(math.ceil(1.25 * most)) + 1
            self.nbrs = wp.zeros(self.n * self.capacity, dtype=int, device=self.device)
        self.overflow.zero_()
        if self.device.is_cpu:  # (a GPU does not split its passes: no host copy there)
            self.entries = int(self.counts.numpy().sum())
        self.radius = float(radius)
        self.valid = True
        self.builds += 1

    def _fill(self, x: wp.array, radius: float) -> None:
        """The grid and the list at the current capacity (``overflow`` set if it does not fit)."""
        self.grid.build(x, radius)
        self._most.zero_()
        wp.launch(
            _build_list,
            self.n,
            inputs=[self.grid.id, x, radius, int(self.half), self.capacity, self.col_major, self.counts]
            + [self.nbrs, self._most, self.overflow],
            device=self.device,
        )
        wp.copy(self.x_ref, x)
        self.moved_flag.zero_()

    def mark_stale(self) -> None:
        """Inside a captured graph: the list no longer fits the particles (they were reordered),
        so the next :meth:`rebuild_if_moved` rebuilds it (a kernel: it is part of the graph)."""
        wp.launch(_raise_flag, 1, inputs=[self.moved_flag], device=self.device)

    def rebuild_if_moved(self, x: wp.array, support: float, counter: wp.array, slot: int) -> None:
        """Inside a captured graph: rebuild the list at its capacity if the last check set the
        moved flag (a device-side condition), counting the rebuild in ``counter[slot]``; one that
        does not fit sets ``overflow`` (the caller then takes the step back)."""

        def rebuild() -> None:
            self._fill(x, self.radius)
            wp.launch(_increment, 1, inputs=[counter, slot], device=self.device)

        if support * (1.0 + self.skin) != self.radius:
            raise ValueError("a captured rebuild keeps the list's radius")
        wp.capture_if(self.moved_flag, on_true=rebuild)

    def tolerance2(self, support: float) -> float | None:
        """Squared displacement the list tolerates for ``support``; None if it must be rebuilt."""
        if not self.valid or support > self.radius:
            return None
        limit = 0.5 * (self.radius - support)
        return limit * limit

    def request(self) -> None:
        """Start copying the moved flag to the host (after the pass that checks it is launched)."""
        if self._moved_host is not None:
            wp.copy(self._moved_host, self.moved_flag)
            self.device.stream.record_event(self._moved_event)

    def moved(self) -> bool:
        """Whether the last check found a particle outside the tolerance (waits for that check)."""
        if self._moved_host is None:
            return bool(self.moved_flag.numpy()[0])
        wp.synchronize_event(self._moved_event)
        return bool(self._moved_host.numpy()[0])

    def rebuild(self, x: wp.array, support: float) -> None:
        self.build(x, support * (1.0 + self.skin))

    def ensure(self, x: wp.array, support: float) -> None:
        """Make the list cover every pair closer than ``support`` at positions ``x``."""
        limit2 = self.tolerance2(support)
        if limit2 is not None:
            inputs = [x, self.x_ref, limit2, self.moved_flag]
            wp.launch(_moved_beyond, self.n, inputs=inputs, device=self.device)
            self.request()
            if not self.moved():
                return
        self.rebuild(x, support)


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

    ``points`` is (N, D) with D in 1..3; used by tests and analysis.
    """
    points = np.asarray(points, dtype=np.float64)
    nl = NeighborList(points.shape[1], points.min(axis=0), points.max(axis=0), radius, len(points), device)
    nl.col_major = 0
    nl.build(_as_vec3(points, device), radius)
    counts = nl.counts.numpy()
    flat = nl.nbrs.numpy()
    return [np.sort(flat[a * nl.capacity : a * nl.capacity + c]) for a, c in enumerate(counts)]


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
