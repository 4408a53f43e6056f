"""A simulation's complete state as arrays and scalars, and back (the content of a checkpoint
file, which :mod:`sphwarp.io` writes and reads).

The arrays are the device state in its internal (cell-sorted) order, the integrator's
start-of-step derivatives where they carry over to the next step, the Verlet list, and the rigid
bodies' generalised coordinates; the scalars t, step, h, dp, eps and the list's bookkeeping.
Restoring them into a simulation of the same config continues the run bit for bit.
"""

from __future__ import annotations

import numpy as np


def snapshot(sim) -> tuple[dict[str, np.ndarray], dict]:
    """(arrays, scalars) of a :class:`sphwarp.simulation.Simulation`."""
    arrays = sim.state.snapshot(sim.derivatives_valid)
    nl_arrays, nl_scalars = sim.nlist.snapshot()
    arrays.update(nl_arrays)
    scalars = {
        "t": sim.t,
        "step_count": sim.step_count,
        "dp": sim.dp,
        "h": sim.h,
        "eps": sim.eps,
        "derivatives_valid": sim.derivatives_valid,
        **nl_scalars,
    }
    if sim.rigid is not None:
        arrays.update({"rigid_" + k: a for k, a in sim.rigid.state().items()})
    return arrays, scalars


def restore(sim, arrays: dict[str, np.ndarray], scalars: dict) -> None:
    """Load a :func:`snapshot` into ``sim`` (a simulation of the same config)."""
    if arrays["x"].shape[0] != sim.n:
        raise ValueError(f"snapshot has {arrays['x'].shape[0]} particles, this simulation {sim.n}")
    sim.derivatives_valid = bool(scalars["derivatives_valid"])
    sim.state.restore(arrays, sim.derivatives_valid)
    sim.nlist.restore(arrays, scalars)
    if sim.rigid is not None:
        sim.rigid.load({k: arrays["rigid_" + k] for k in ("q", "u", "A0")})
    sim.t = float(scalars["t"])
    sim.step_count = int(scalars["step_count"])
    sim.rhs.dp = float(scalars["dp"])
    sim.rhs.h = float(scalars["h"])
    sim.rhs.eps = float(scalars["eps"])
