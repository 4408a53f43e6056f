"""The one way an experiment runs a :class:`Simulation`: build it from a scene and overrides, run it
to an end time or for a number of steps with an optional observer, time it, and, where asked, turn
a :class:`SimulationError` (a blow-up) into fields of the experiment's row instead of raising.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from sphwarp.simulation import Simulation, SimulationError

Observer = Callable[[Simulation], object]


@dataclass
class Outcome:
    """How a run ended: wall seconds, and the first line of the blow-up's message (None: no blow-up)."""

    wall_s: float
    error: str | None = None
    t_error: float | None = None  # the simulated time the blow-up was reported at

    @property
    def blowup(self) -> bool:
        return self.error is not None


def simulation(scene: str, overrides: dict | None = None, device: str | None = None) -> Simulation:
    """The scene with the overrides applied, on ``device``."""
    return Simulation.from_scene(scene, overrides, device=device)


def warm(scene: str, overrides: dict | None = None, device: str | None = None) -> None:
    """Compile (or load) the kernels of this configuration with a few untimed steps."""
    simulation(scene, overrides, device).step(3)


def writer(sim: Simulation, path: str | None):
    """An HDF5 run file for the figures, or None."""
    if path is None:
        return None
    from sphwarp.io import HDF5Writer

    return HDF5Writer(path, sim, force=True)


def run(
    sim: Simulation,
    t_end: float | None = None,
    steps: int | None = None,
    observe: Observer | None = None,
    every: int = 1,
    interval: float | None = None,
    progress: Callable[[Simulation, float], None] | None = None,
    catch: bool = False,
    out=None,
    started: float | None = None,
) -> Outcome:
    """Run ``sim`` to ``t_end`` (default the scene's) or for ``steps`` steps.

    ``observe(sim)`` is called at the start, every ``every`` steps and at the end (as
    :meth:`Simulation.run`); with ``interval`` instead the run goes from landmark to landmark
    ``interval`` apart in simulated time (each one reached exactly) and ``observe`` is called at
    each, a true result ending the run.  ``catch``: a :class:`SimulationError` ends the run and is
    reported in the outcome instead of raised.  ``out``: a run-file writer, closed at the end.
    ``started``: the ``time.perf_counter()`` the wall time counts from (default: now).
    """
    t0 = time.perf_counter() if started is None else started
    res = Outcome(wall_s=0.0)
    try:
        if interval is None:
            sim.run(
                t_end=t_end, steps=steps, every=every if observe else 0, callback=observe, progress=progress
            )
        else:
            t_stop = float(sim.config.t_end if t_end is None else t_end)
            while sim.t < t_stop - 1e-9:
                sim.run(t_end=min(sim.t + interval, t_stop))
                if observe is not None and observe(sim):
                    break
    except SimulationError as e:
        if not catch:
            raise
        res.error, res.t_error = str(e).splitlines()[0], sim.t
    finally:
        if out is not None:
            out.close()
    res.wall_s = time.perf_counter() - t0
    return res
