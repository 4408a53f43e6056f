"""Blocks of whole steps captured once into a Warp graph and replayed (APIC replay on the CPU, a
CUDA graph on a GPU), so that a small scene's step costs its kernels, not one Python launch per
kernel and a host round trip per decision.

A block is k steps, each under a device-side condition (``wp.capture_if`` on ``status[GO]``):
a step runs only while every step before it in the block was sane.  Inside a step, the Verlet
list's validity is decided on the device too, and the step ends with :func:`close_step`, which
counts it and, if the health check found a bad value, the list overflowed its capacity or went
stale, clears ``GO`` so that the rest of the block does nothing.  Where a graph may build a hash
grid (:attr:`StepGraphs.grid_in_graph`: Warp's CPU graphs, which record each build with its own
grid and width), the right-hand side puts the list's rebuild under ``wp.capture_if`` on its
moved flag.  A CUDA graph may not: in a conditional body the grid's radix sort makes a graph
allocation, which CUDA refuses there, and anywhere in a CUDA graph a build's descriptor update
is a copy from one static host struct shared by every grid (Warp 1.19's
``hash_grid_update_device``), so a replay would copy whatever grid was built last on the host,
another simulation's included.  On a GPU the list's moved flag therefore stops the block: that
step is taken back and redone plainly (the rebuild runs from the host), and the cell sort is a
plain step between blocks.  The host reads five ints per block,
and after a failure the state is exactly the one a plain step-by-step run would have stopped at.

Every pointer and scalar is baked into a graph, so one is kept per *arrangement*: the data
pointers and shapes of the arrays (the integrators exchange x and x0 every step, the cell sort
exchanges more), the block's length and the launches' scalars.  Recording runs nothing: the
steps' Python side (the exchanges) happens once while recording and is undone; after a replay
the exchanges of the steps that ran are applied, as plain steps would have applied them.  A
replay therefore computes bit for bit what plain steps compute.

A block cannot split a pass over CPU threads (:class:`~sphwarp.core.passes.UncapturableError`:
such an arrangement is remembered and stepped the plain way).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence

import numpy as np
import warp as wp

from sphwarp.core.passes import UncapturableError

wp.set_module_options({"enable_backward": False})

# status: [GO, STEPS (run in this block), FAULT, REBUILDS (of the list in this block), and KEPT:
# the rebuilds of the steps before the last (those that stand when the last is taken back)]
GO, STEPS, FAULT, REBUILDS, KEPT = 0, 1, 2, 3, 4
# FAULT codes: the health check failed; the list overflowed its capacity; the list went stale
# where it cannot be rebuilt inside the graph (the last two take the step back)
HEALTH, OVERFLOW, STALE = 1, 2, 3
# the clock's float64 entries (sphwarp.core.clock): t, the step's dt, the end time, and t before
# the last step of a block (a step taken back returns to it exactly)
T, DT, T_END, T_PREV = 0, 1, 2, 3


@wp.kernel
def _open_block(status: wp.array(dtype=int)):
    status[GO] = 1
    status[STEPS] = 0
    status[FAULT] = 0
    status[REBUILDS] = 0
    status[KEPT] = 0


@wp.kernel
def _close_step(
    bad: wp.array(dtype=int),
    n: int,
    overflow: wp.array(dtype=int),
    stale: wp.array(dtype=int),
    status: wp.array(dtype=int),
    clock: wp.array(dtype=wp.float64),
):
    status[STEPS] = status[STEPS] + 1
    clock[T_PREV] = clock[T]  # (a step taken back returns to this t exactly)
    clock[T] = clock[T] + clock[DT]
    fault = int(0)
    for k in range(bad.shape[0]):
        if bad[k] < n:
            fault = HEALTH
    if stale[0] != 0:
        fault = STALE  # (set only where the list is not rebuilt inside the graph)
    if overflow[0] != 0:
        fault = OVERFLOW  # first: the step is taken back and redone with a larger list
    if fault != 0:
        status[GO] = 0
        status[FAULT] = fault
    else:
        status[KEPT] = status[REBUILDS]


def close_step(
    status: wp.array, bad: wp.array, n: int, overflow: wp.array, stale: wp.array, clock: wp.array
) -> None:
    """The last launch of a step in a block: count it, advance the clock's t by its dt; stop the
    block on a bad state (``bad``: the health check's first bad particle per cause, ``n`` where
    none), an overflowed list or a stale one (``stale``: the list's moved flag, cleared by every
    rebuild)."""
    wp.launch(_close_step, 1, inputs=[bad, n, overflow, stale, status, clock], device=status.device)


def array_refs(obj) -> dict[str, wp.array]:
    """The Warp arrays an object holds as attributes, by name."""
    return {k: a for k, a in vars(obj).items() if isinstance(a, wp.array)}


def arrangement(*objs) -> tuple:
    """Where the arrays of ``objs`` live: (name, data pointer, shape) of each."""
    return tuple((k, a.ptr, a.shape) for obj in objs for k, a in sorted(array_refs(obj).items()))


class StepGraphs:
    """Captured blocks by arrangement, at most ``capacity`` of them (the oldest is dropped)."""

    def __init__(self, device, capacity: int = 8, grid_in_graph: bool | None = None):
        self.device = device
        self.capacity = capacity
        # whether a graph may build a hash grid (see the module's docstring): Warp's CPU graphs,
        # not a CUDA graph
        self.grid_in_graph = device.is_cpu if grid_in_graph is None else bool(grid_in_graph)
        self.status = wp.zeros(5, dtype=int, device=device)
        self._graphs: OrderedDict = OrderedDict()
        self.captures = 0
        self.replays = 0  # blocks replayed
        self.steps = 0  # steps run inside replayed blocks
        self.takebacks = 0  # steps taken back because their list overflowed (counted by the caller)

    def run(
        self,
        key: Hashable,
        holders: Sequence,
        steps: Sequence[Callable[[], None]],
        prelude: Callable[[], None] | None = None,
    ) -> np.ndarray | None:
        """Replay the block of ``key``, capturing it first if there is none: ``steps`` are
        callables each recording one step's launches, ``prelude`` (if given) records launches that
        run before each step's condition is read (e.g. the CFL rule, which may stop the block).
        Then exchange the arrays of ``holders`` (objects holding the state's arrays) as the steps
        that ran did.  Returns the status read back (:data:`GO`, :data:`STEPS`, :data:`FAULT`,
        :data:`REBUILDS`, :data:`KEPT`), or None, with nothing run, where the block cannot be
        captured (remembered for ``key``)."""
        entry = self._graphs.get(key, ())
        if entry is None:
            return None
        if not entry:
            entry = self._capture(holders, steps, prelude)
            self._graphs[key] = entry
            if len(self._graphs) > self.capacity:
                self._graphs.popitem(last=False)
            if entry is None:
                return None
            self.captures += 1
        graph, afters = entry
        wp.capture_launch(graph)
        status = self.status.numpy().copy()  # the block's one host read (waits for the block)
        ran = int(status[STEPS])
        if ran:
            for holder, refs in zip(holders, afters[ran - 1], strict=True):
                vars(holder).update(refs)
        self.replays += 1
        self.steps += ran
        return status

    def replay_cost(self, repeats: int = 20, before: Callable[[], None] | None = None) -> tuple[float, int]:
        """For benchmarks: (seconds per step, steps) of the longest captured block replayed
        ``repeats`` times back to back, each replay synchronised, with no host bookkeeping: the
        device's own time per step (``before``, if given, runs before each replay, e.g. to clear
        the list's moved flag, which would otherwise stop every replay after its first step).  A
        replay stopped early still pays for its skipped steps' conditional nodes: an upper bound.
        The simulation's arrays are left as the replays leave them (not a state the simulation
        knows): use it last."""
        blocks = [(len(e[1]), e[0]) for e in self._graphs.values() if e]
        if not blocks:
            return math.nan, 0
        k, graph = max(blocks, key=lambda b: b[0])
        steps, seconds = 0, 0.0
        for _ in range(repeats):
            if before is not None:
                before()
            wp.synchronize_device(self.device)
            t0 = time.perf_counter()
            wp.capture_launch(graph)
            wp.synchronize_device(self.device)
            seconds += time.perf_counter() - t0
            steps += int(self.status.numpy()[STEPS])
        return seconds / max(steps, 1), k

    def _capture(self, holders: Sequence, steps: Sequence[Callable[[], None]], prelude):
        before = [array_refs(h) for h in holders]
        afters = []
        wp.capture_begin(device=self.device)
        try:
            wp.launch(_open_block, 1, inputs=[self.status], device=self.device)
            for step in steps:
                if prelude is not None:
                    prelude()
                wp.capture_if(self.status, on_true=step)  # status[GO] is its first element
                afters.append([array_refs(h) for h in holders])
        except UncapturableError:
            afters = None
        finally:
            graph = wp.capture_end(device=self.device)
            for holder, refs in zip(holders, before, strict=True):
                vars(holder).update(refs)  # recording ran nothing: the arrays are as they were
        return None if afters is None else (graph, afters)
