"""Steps replayed from captured blocks compute bit for bit what plain steps compute.

On the CPU a simulation replays blocks of steps from a Warp graph where it can
(sphwarp/core/graphs.py): fixed dt, no rigid body, h fixed, a valid Verlet list, no pass split
over threads.  These runs cross cell sorts, list rebuilds decided on the device inside a block,
steps taken back because a rebuilt list overflowed, and blow-ups that stop a block.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from sphwarp import Simulation, SimulationError


def _pair(scene: str, overrides: dict | None = None, grid_in_graph: bool = True, **options):
    """A simulation replaying blocks and one stepping plainly.  ``grid_in_graph=False`` records
    blocks as on a GPU: no grid built inside a graph, so a stale list stops the block and the
    step is taken back, and cell sorts are plain steps between blocks."""
    sims = [Simulation.from_scene(scene, overrides, device="cpu", graphs=g, **options) for g in (True, False)]
    sims[0].graphs.grid_in_graph = grid_in_graph
    return sims


def _same(a: Simulation, b: Simulation) -> None:
    np.testing.assert_array_equal(a.positions(), b.positions())
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    np.testing.assert_array_equal(a.densities(), b.densities())
    if a.config.solid:
        np.testing.assert_array_equal(a.stresses(), b.stresses())
    assert a.t == b.t and a.step_count == b.step_count
    # (a step redone after an overflow rebuilds its list at its start: one build more; a stale
    # list's redo rebuilds where the plain step does)
    if not a.graphs.takebacks or not a.graphs.grid_in_graph:
        assert a.nlist.builds == b.nlist.builds


@pytest.mark.parametrize("grid_in_graph", [True, False], ids=["cpu-graphs", "gpu-like"])
@pytest.mark.parametrize(
    ("scene", "overrides", "steps"),
    [
        ("disk", {"noise": 0.3, "seed": 2}, 300),
        ("lattice_1d", {"eps": 0.2}, 200),
        ("rings", {"r_inner": 1.0, "r_outer": 1.6, "x_centre": 1.7, "dp": 0.1}, 150),
    ],
)
def test_replayed_steps_are_bit_identical(scene, overrides, steps, grid_in_graph):
    graphed, plain = _pair(scene, overrides, grid_in_graph, threads=1)
    graphed.run(steps=steps)
    plain.run(steps=steps)
    _same(graphed, plain)
    assert graphed.graphs.steps > steps // 2  # most steps were replayed, not stepped plainly
    assert graphed.graphs.replays < graphed.graphs.steps  # several steps per block
    assert plain.graphs is None
    g = graphed.graphs
    if not grid_in_graph:  # the plain steps: the first, the cell sorts and the steps redone
        sorts = -(-steps // graphed.sort_every)
        assert steps - (g.steps - g.takebacks) <= 1 + sorts + g.takebacks


@pytest.mark.parametrize("grid_in_graph", [True, False], ids=["cpu-graphs", "gpu-like"])
def test_lists_rebuilt_inside_blocks(grid_in_graph):
    """A fast flow makes the list go stale inside replayed blocks: the device rebuilds it there,
    or (as on a GPU) the stale step is taken back and redone plainly, at its own start time."""
    graphed, plain = _pair("lattice", {"nx": 12, "ny": 12, "eps": 0.2, "rho_init": 1.02}, grid_in_graph)
    rng = np.random.default_rng(4)
    v = 0.3 * rng.standard_normal((graphed.n, 2))
    for s in (graphed, plain):
        s.set_state(v=v)
        s.run(steps=120)
    _same(graphed, plain)
    assert graphed.nlist.builds > 120 // graphed.sort_every + 2  # rebuilds beyond the sorts'
    assert graphed.graphs.steps > 60
    assert (graphed.graphs.takebacks > 0) == (not grid_in_graph)


def test_cfl_blocks_taken_back_keep_their_time():
    """A CFL-step scene with a rigid body (the box tank, coarse), recorded as on a GPU: the steps
    taken back on a stale list return to their start time exactly (the clock's t before the
    last step), so the replayed run matches the plain one bit for bit, t included."""
    graphed, plain = _pair("box_tank", {"dp": 0.02}, grid_in_graph=False)
    for s in (graphed, plain):
        s.run(steps=400)  # (the box's fall moves the list past its skin a few times)
    _same(graphed, plain)
    assert graphed.graphs.takebacks > 0 and graphed.graphs.steps > 300


@pytest.mark.parametrize("integrator", [{}, {"integrator": "leapfrog"}, {"pc_evals": 1}])
def test_an_overflowing_list_takes_the_step_back(integrator):
    """A list rebuilt inside a block that exceeds its capacity stops the block; the step is taken
    back and redone plainly, growing the list as the plain run does.  The integrators that carry
    derivatives across steps (leapfrog, one evaluation per step) get the taken-back step's start
    derivatives back: evaluated again at its start state they would differ (they were evaluated
    at the step before's predicted state)."""
    graphed, plain = _pair("lattice", {"nx": 12, "ny": 12, "eps": 0.2, "rho_init": 1.02, **integrator})
    rng = np.random.default_rng(5)
    v = 0.3 * rng.standard_normal((graphed.n, 2))
    for s in (graphed, plain):
        s.set_state(v=v)
        s.step(1)
        nl = s.nlist  # rebuilt with no room to spare: the next rebuild (in a block) overflows
        nl.capacity = int(nl.counts.numpy().max())
        nl.nbrs = wp.zeros(s.n * nl.capacity, dtype=int, device="cpu")
        nl.build(s.state.x, nl.radius)
        s.run(steps=23)  # (before the cell sort of step 25, which rebuilds the list plainly)
    assert graphed.graphs.takebacks > 0 and plain.graphs is None
    assert graphed.nlist.capacity == plain.nlist.capacity
    for f in (Simulation.positions, Simulation.velocities, Simulation.densities):
        np.testing.assert_array_equal(f(graphed), f(plain))


def test_taken_back_steps_evaluate_their_start_derivatives_afresh():
    """An integrator that carries derivatives (leapfrog), whose derivatives are invalidated
    between steps (set_eps, as the viewer does), recorded as on a GPU: a block's first step
    evaluates its start derivatives itself; where that step is taken back on a stale list, the
    redo must evaluate them again (with the rebuilt list), not reuse the stale-list ones."""
    ov = {"nx": 12, "ny": 12, "eps": 0.2, "rho_init": 1.02, "integrator": "leapfrog"}
    graphed, plain = _pair("lattice", ov, grid_in_graph=False, threads=1)
    v = 0.3 * np.random.default_rng(4).standard_normal((graphed.n, 2))
    for s in (graphed, plain):
        s.set_state(v=v)
        s.step(3)
    for _ in range(80):  # (every step: a stale-list F0 shows for a few steps, then rounds away)
        for s in (graphed, plain):
            s.set_eps(s.eps)
            s.step(1)
        _same(graphed, plain)
        np.testing.assert_array_equal(graphed.state.F0.numpy(), plain.state.F0.numpy())
    assert graphed.graphs.takebacks > 0


@pytest.mark.parametrize("grid_in_graph", [True, False], ids=["cpu-graphs", "gpu-like"])
def test_blow_up_in_a_replayed_step_is_reported_like_a_plain_one(grid_in_graph):
    graphed, plain = _pair("disk", {"dt": 0.05}, grid_in_graph)
    messages = []
    for s in (graphed, plain):
        with pytest.raises(SimulationError) as e:
            s.run(steps=400)
        messages.append(str(e.value))
    assert messages[0] == messages[1]
    _same(graphed, plain)  # both rolled back to the same last good state


@pytest.mark.parametrize(
    ("scene", "overrides"),
    [
        ("disk", {"noise": 0.3, "seed": 2}),
        ("box_tank", {"dp": 0.02}),
        ("rings", {"r_inner": 1.0, "r_outer": 1.6, "x_centre": 1.7, "dp": 0.1}),
        ("sphere", {"dp": 0.025}),
    ],
)
def test_blocks_allocate_nothing_while_recorded(scene, overrides, monkeypatch):
    """A CUDA graph's conditional body may hold kernels, copies and fills, not allocations: a
    block recorded as on a GPU asks the allocator for nothing (arrays made inside a step would
    also be graph-owned memory).  Counted on the CPU's allocator, around each recording."""
    sim = Simulation.from_scene(scene, overrides, device="cpu", threads=1)
    sim.graphs.grid_in_graph = False
    allocator, recording, allocations = sim.device.get_allocator(), [False], []
    alloc = allocator.allocate

    def counted(size, *args, **kwargs):
        if recording[0]:
            allocations.append(size)
        return alloc(size, *args, **kwargs)

    capture = sim.graphs._capture

    def recorded(*args, **kwargs):
        recording[0] = True
        try:
            return capture(*args, **kwargs)
        finally:
            recording[0] = False

    monkeypatch.setattr(allocator, "allocate", counted)
    monkeypatch.setattr(sim.graphs, "_capture", recorded)
    sim.run(steps=60)
    assert sim.graphs.captures > 0 and sim.graphs.steps > 20
    assert allocations == []
