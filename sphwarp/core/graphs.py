"""Whole steps captured once into a Warp graph and replayed (APIC replay on the CPU, a CUDA graph
on a GPU), so that a small scene's step costs its kernels, not one Python launch per kernel.

A captured step is the integrator's kernels and the health check's, with every pointer and
scalar baked in.  So a graph is kept per *arrangement*: the data pointers and shapes of the
state's arrays (the integrators exchange x and x0 every step, the cell sort exchanges more), of
the neighbour list and of the half lists' rows, and the scalars of the launches (dt, h, dp, eps).
Capturing runs nothing: the step's Python side (the exchanges of the arrays) happens once while
recording, is undone, and is applied again after every replay, exactly as a plain step applies
it.  A replay therefore computes bit for bit what the plain step computes.

What a captured step cannot do is decide on the host: it assumes the Verlet list stays valid
(the caller reads the list's moved flag after the replay and, if it is set, takes the step back
and does it the plain way, with a rebuild), and it cannot split a pass over CPU threads
(:class:`~sphwarp.core.passes.UncapturableError`: such an arrangement is remembered and stepped
the plain way).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable

import warp as wp

from sphwarp.core.passes import UncapturableError


def array_refs(obj) -> dict[str, wp.array]:
    """The Warp arrays an object holds as attributes, by name."""
    return {k: a for k, a in vars(obj).items() if isinstance(a, wp.array)}


def arrangement(*objs) -> tuple:
    """Where the arrays of ``objs`` live: (name, data pointer, shape) of each."""
    return tuple((k, a.ptr, a.shape) for obj in objs for k, a in sorted(array_refs(obj).items()))


class StepGraphs:
    """Captured steps by arrangement, at most ``capacity`` of them (the oldest is dropped)."""

    def __init__(self, device, capacity: int = 8):
        self.device = device
        self.capacity = capacity
        self._graphs: OrderedDict = OrderedDict()
        self.captures = 0
        self.replays = 0
        self.takebacks = 0  # replayed steps taken back because the list went stale (counted by the caller)

    def run(self, key: Hashable, state, record: Callable[[], None]) -> bool:
        """Replay the graph of ``key`` (capturing ``record()`` first if there is none), then
        exchange ``state``'s arrays as the recorded step did.  False, with nothing run, where the
        step cannot be captured (remembered for ``key``)."""
        entry = self._graphs.get(key, ())
        if entry is None:
            return False
        if not entry:
            before = array_refs(state)
            wp.capture_begin(device=self.device)
            try:
                record()
            except UncapturableError:
                entry = None
            finally:
                graph = wp.capture_end(device=self.device)
                after = array_refs(state)
                vars(state).update(before)  # recording ran nothing: the arrays are as they were
            self._graphs[key] = entry if entry is None else (graph, after)
            if len(self._graphs) > self.capacity:
                self._graphs.popitem(last=False)
            if entry is None:
                return False
            self.captures += 1
            entry = self._graphs[key]
        graph, after = entry
        wp.capture_launch(graph)
        vars(state).update(after)
        self.replays += 1
        return True
