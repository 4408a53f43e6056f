"""Hash-grid neighbour search (sphwarp.core.neighbors) against brute force.

The grid maps cells to buckets modulo its (capped) dimensions, so negative coordinates and
domains larger than the cap alias distant points into shared buckets; the search must stay exact.
Points are rounded to float32 first (the device's precision) and pairs whose distance lies within
a relative 1e-5 of the radius are left undecided, so the comparison is exact but not flaky.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from sphwarp.core.neighbors import NeighborList, grid_dims, nearest_distances, neighbor_lists

BAND = 1e-5  # relative band around the radius where float32 rounding may decide either way


def _vec3(points: np.ndarray, device) -> wp.array:
    p = np.zeros((len(points), 3), dtype=np.float32)
    p[:, : points.shape[1]] = points
    return wp.array(p, dtype=wp.vec3, device=device)


def _f32(points) -> np.ndarray:
    return np.asarray(points, dtype=np.float32).astype(np.float64)


def _pair_distances(points: np.ndarray, rows: slice) -> np.ndarray:
    d = points[rows, None, :] - points[None, :, :]
    return np.sqrt((d * d).sum(axis=-1))


def brute_force(points: np.ndarray, radius: float):
    """For each point: (indices surely inside, indices possibly inside), excluding itself."""
    sure, maybe = [], []
    chunk = 256
    for s in range(0, len(points), chunk):
        dist = _pair_distances(points, slice(s, s + chunk))
        for k, row in enumerate(dist):
            a = s + k
            row[a] = np.inf
            sure.append(np.flatnonzero(row < radius * (1.0 - BAND)))
            maybe.append(np.flatnonzero(row < radius * (1.0 + BAND)))
    return sure, maybe


def brute_nearest(points: np.ndarray) -> np.ndarray:
    out = np.empty(len(points))
    chunk = 256
    for s in range(0, len(points), chunk):
        dist = _pair_distances(points, slice(s, s + chunk))
        for k in range(dist.shape[0]):
            dist[k, s + k] = np.inf
        out[s : s + chunk] = dist.min(axis=1)
    return out


def check_lists(points: np.ndarray, radius: float, device: str) -> int:
    points = _f32(points)
    got = neighbor_lists(points, radius, device=device)
    sure, maybe = brute_force(points, radius)
    assert len(got) == len(points)
    pairs = 0
    for a, (g, s, m) in enumerate(zip(got, sure, maybe, strict=True)):
        assert np.all(np.diff(g) > 0), f"point {a}: list not sorted/unique"
        assert a not in g, f"point {a} lists itself"
        missing = np.setdiff1d(s, g)
        extra = np.setdiff1d(g, m)
        assert missing.size == 0, f"point {a} at {points[a]}: missed neighbours {missing[:5]}"
        assert extra.size == 0, f"point {a} at {points[a]}: spurious neighbours {extra[:5]}"
        pairs += len(s)
    return pairs


def check_nearest(points: np.ndarray, radius: float, device: str) -> None:
    points = _f32(points)
    got = nearest_distances(points, radius, device=device)
    exact = brute_nearest(points)
    inside = exact < radius * (1.0 - BAND)
    outside = exact >= radius * (1.0 + BAND)
    assert inside.any() and outside.any()
    np.testing.assert_allclose(got[inside], exact[inside], rtol=1e-5, atol=1e-7 * radius)
    assert np.all(np.isinf(got[outside]))


def clusters(rng, dim: int, centres: np.ndarray, per: int, spread: float) -> np.ndarray:
    return np.concatenate([c + rng.uniform(-spread, spread, size=(per, dim)) for c in centres])


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_random_points_negative_coordinates(dim, device):
    rng = np.random.default_rng(10 + dim)
    n = {1: 600, 2: 1500, 3: 2500}[dim]
    points = rng.uniform(-3.0, 2.0, size=(n, dim))  # mostly negative coordinates
    radius = {1: 0.02, 2: 0.15, 3: 0.4}[dim]
    assert check_lists(points, radius, device) > n  # the test has neighbours to find


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_large_domain_aliasing(dim, device):
    """Points over [-1000, 1000]: the grid is capped, so buckets wrap and alias distant points."""
    rng = np.random.default_rng(20 + dim)
    radius = 1e-3 if dim == 1 else 1.0  # 1D: 2e6 cells needed, more than the 1D cap
    lo, hi = -1000.0, 1000.0
    dims = grid_dims(dim, [lo] * dim, [hi] * dim, radius)
    cap = grid_dims(dim, [0.0] * dim, [1e12] * dim, 1.0)[0]  # the most cells per axis
    assert dims[0] == cap, "the test must exercise the capped grid"
    period = dims[0] * radius  # shifting by this lands in the same bucket
    centres = rng.uniform(-900.0, 900.0 - period if period < 1800 else 900.0, size=(12, dim))
    if period < 1800:
        centres = np.concatenate([centres, centres + period])  # exactly aliased partner clusters
    spread = 3.0 * radius
    points = np.concatenate(
        [
            rng.uniform(lo, hi, size=(1500, dim)),
            clusters(rng, dim, centres, 40, spread),
            [[lo] * dim, [hi] * dim],  # pin the extent so the cap applies as computed above
        ]
    )
    assert check_lists(points, radius, device) > 100


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_clustered_points(dim, device):
    """Dense clumps (many points per cell, duplicates) next to sparse background points."""
    rng = np.random.default_rng(30 + dim)
    radius = 0.1
    centres = rng.uniform(-2.0, 2.0, size=(8, dim))
    points = np.concatenate(
        [
            clusters(rng, dim, centres, 150, 0.3 * radius),
            rng.uniform(-2.0, 2.0, size=(300, dim)),
            np.repeat(centres[:2], 3, axis=0),  # exact duplicates (distance 0 counts as a neighbour)
        ]
    )
    assert check_lists(points, radius, device) > 1000


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_nearest_distances(dim, device):
    rng = np.random.default_rng(40 + dim)
    radius = {1: 0.01, 2: 0.1, 3: 0.3}[dim]
    points = np.concatenate(
        [
            rng.uniform(-2.0, 1.0, size=(800, dim)),
            clusters(rng, dim, rng.uniform(-2.0, 1.0, size=(5, dim)), 30, radius),
        ]
    )
    check_nearest(points, radius, device)


def test_nearest_distances_large_domain(device):
    rng = np.random.default_rng(50)
    points = np.concatenate([rng.uniform(-1000.0, 1000.0, size=(3000, 2)), [[5.0, 5.0], [5.5, 5.0]]])
    points = np.concatenate([points, points[:200] + 1024.0])  # aliased copies (2D cap 1024 cells)
    check_nearest(points, 1.0, device)


def test_lattice_neighbour_counts(device):
    """A 2D square lattice with radius 2h = 2.6 dp: interior points have exactly 20 neighbours."""
    dp = 0.004
    c = (np.arange(30) - 14.5) * dp
    points = np.stack(np.meshgrid(c, c, indexing="ij"), axis=-1).reshape(-1, 2)
    got = neighbor_lists(points, 2.6 * dp, device=device)
    interior = np.all(np.abs(points) < 10 * dp, axis=1)
    # lattice vectors with 0 < |r| < 2.6: (1,0)x4, (1,1)x4, (2,0)x4, (2,1)x8 -> 20
    assert {len(g) for g, i in zip(got, interior, strict=True) if i} == {20}


def _list_pairs(nl):
    counts = nl.counts.numpy()
    flat = nl.nbrs.numpy()
    pairs = set()
    for a, c in enumerate(counts):
        for j in range(c):
            k = j * nl.n + a if nl.col_major else a * nl.capacity + j
            pairs.add((a, int(flat[k])))
    return pairs


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_verlet_list_stays_exact_as_points_move(dim, device):
    """NeighborList.ensure keeps every pair closer than the support, rebuilding only when needed."""
    rng = np.random.default_rng(11 + dim)
    n = 400
    pts = rng.uniform(-3.0, 2.0, size=(n, dim))
    support = 0.9 if dim > 1 else 0.05
    nl = NeighborList(dim, pts.min(axis=0), pts.max(axis=0), support, n, device=device, skin=0.2)
    for step, scale in enumerate([0.0, 0.01, 0.02, 0.3, 0.001]):
        pts = pts + rng.uniform(-scale, scale, size=pts.shape) * support
        nl.ensure(_vec3(pts, device), support)
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
        true = {(a, b) for a, b in zip(*np.nonzero(d < support * (1 - 1e-5)), strict=True) if a != b}
        got = _list_pairs(nl)
        assert true <= got, f"step {step}: {len(true - got)} pairs missing"
        ref = nl.x_ref.numpy()[:, :dim]  # the list holds pairs closer than its radius at build time
        assert all(np.linalg.norm(ref[a] - ref[b]) < nl.radius * (1 + 1e-5) for a, b in got)
    assert 2 <= nl.builds <= 4  # rebuilt for the large move, not for the small ones


def test_verlet_list_capacity_grows(device):
    """A cluster denser than the first build's capacity enlarges the list instead of dropping pairs."""
    rng = np.random.default_rng(3)
    sparse = rng.uniform(0, 10, size=(300, 2))
    nl = NeighborList(2, [0, 0], [10, 10], 0.5, 300, device=device)
    nl.ensure(_vec3(sparse, device), 0.5)
    cap0 = nl.capacity
    dense = sparse.copy()
    dense[:200] = 5.0 + rng.uniform(-0.2, 0.2, size=(200, 2))
    nl.ensure(_vec3(dense, device), 0.5)
    assert nl.capacity > cap0
    d = np.linalg.norm(dense[:, None] - dense[None], axis=-1)
    assert nl.counts.numpy().tolist() == [int(np.sum((row < nl.radius) & (row > -1))) - 1 for row in d]


# -- the simulation's Verlet list at the edge of its tolerance ---------------------------------------


def _move(sim, moves: dict[int, np.ndarray]) -> None:
    """Displace particles on the device behind the list's back (set_state would invalidate it)."""
    perm = sim.state.perm.numpy()
    raw = sim.state.x.numpy().copy()
    for p, d in moves.items():
        slot = int(np.flatnonzero(perm == p)[0])
        raw[slot, : sim.dim] += np.asarray(d, dtype=np.float32)
    sim.state.x.assign(raw)


def _edge_of_list(device):
    """Three particles in tension (rho = 0.95 rho0): 0 and 2 neighbours at 1 dp; 1 just outside the
    list radius from 0 (so not in the list, and beyond the support)."""
    from sphwarp import Simulation

    sim = Simulation.from_scene("lattice", {"nx": 3, "ny": 1, "alpha": 0.0, "beta": 0.0}, device=device)
    sim.derivatives()
    support, radius = 2.0 * sim.h, sim.nlist.radius
    assert radius > support
    x = np.array([[0.0, 0.0], [radius * (1.0 + 1e-4), 0.0], [-1.0, 0.0]])
    sim.set_state(x=x)
    d0 = sim.derivatives()
    assert np.abs(d0["dvdt"][1]).max() == 0.0  # 1 is out of reach
    return sim, support, radius


def test_list_tolerance_is_half_the_skin(device):
    """Two particles closing in on each other by d each close their gap by 2 d: the list radius
    covers the support while 2 d <= radius - support, so the tolerated d is (radius - support) / 2."""
    sim, support, radius = _edge_of_list(device)
    assert sim.nlist.tolerance2(support) == pytest.approx((0.5 * (radius - support)) ** 2, rel=1e-12)
    assert sim.nlist.tolerance2(radius * 1.01) is None  # a support beyond the radius: rebuild


def test_moves_within_the_tolerance_keep_the_list_and_the_physics(device):
    """Particles 0 and 1 each moved 0.99 x the tolerance towards each other (their gap shrinks by
    1.98 x): the list is kept, and the derivatives equal those of a freshly built list."""
    sim, support, _ = _edge_of_list(device)
    d = 0.99 * np.sqrt(sim.nlist.tolerance2(support))
    builds = sim.nlist.builds
    _move(sim, {0: [d, 0.0], 1: [-d, 0.0]})
    kept = sim.derivatives()
    assert sim.nlist.builds == builds and sim.nlist.valid
    sim.set_state(x=sim.positions())  # the same positions, the list invalidated
    fresh = sim.derivatives()
    assert sim.nlist.builds == builds + 1
    for k in ("dvdt", "drhodt"):
        np.testing.assert_allclose(kept[k], fresh[k], rtol=0, atol=1e-6 * np.abs(fresh["dvdt"]).max())
    assert np.abs(fresh["dvdt"][0]).max() > 0.0


def test_a_move_beyond_the_tolerance_rebuilds(device):
    """One particle moved 1.01 x the tolerance from where the list was built: rebuilt at once, and a
    pair it brought into reach is in the new list."""
    sim, support, radius = _edge_of_list(device)
    tol = np.sqrt(sim.nlist.tolerance2(support))
    builds = sim.nlist.builds
    _move(sim, {1: [-1.01 * tol, 0.0]})
    sim.derivatives()
    assert sim.nlist.builds == builds + 1
    # now 1 is within the support of 0 (moved into reach without a tolerance check would miss it)
    _move(sim, {1: [-(radius - support), 0.0]})
    d = sim.derivatives()
    assert np.linalg.norm(sim.positions()[1] - sim.positions()[0]) < support
    assert np.abs(d["dvdt"][1]).max() > 0.0
