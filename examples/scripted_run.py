"""Scripted runs from Python: two simulations side by side, a callback, and HDF5 output.

python examples/scripted_run.py
"""

from __future__ import annotations

import warp as wp

from sphwarp import Simulation
from sphwarp.analysis.metrics import clumping
from sphwarp.io import HDF5Writer

wp.config.log_level = wp.LOG_WARNING

# Two simulations of the same scene in one process: without and with the artificial pressure.
sims = {eps: Simulation.from_scene("disk", {"eps": eps}) for eps in (0.0, 0.2)}


def report(sim: Simulation) -> None:
    m = clumping(sim.positions(), sim.config.dp)
    print(
        f"eps={sim.eps:g}  step {sim.step_count:4d}  t={sim.t:.3f}  f05={m['f05']:.3f}  dmin={m['dmin']:.2f}"
    )


for eps, sim in sims.items():
    with HDF5Writer(f"disk_eps{eps:g}.h5", sim, force=True) as writer:

        def frame(s: Simulation, w: HDF5Writer = writer) -> None:
            w.write(s)  # a frame every 50 steps into the file
            if s.step_count % 250 == 0:
                report(s)  # and a printed line every 250

        sim.run(steps=1000, every=50, callback=frame)

x = sims[0.2].positions()  # (N, 2) NumPy array in the original particle order
print("final positions:", x.shape, "density range:", sims[0.2].densities().min(), sims[0.2].densities().max())
