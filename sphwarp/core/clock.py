"""Simulated time on the device: t, the step dt and the end time, so that a step whose dt follows
the CFL rule needs no host round trip (the integrators read dt from here:
:class:`sphwarp.core.integrators.DeviceDt`)."""

from __future__ import annotations

import numpy as np
import warp as wp

from sphwarp.core.graphs import DT, GO, T_END, T_PREV, T

wp.set_module_options({"enable_backward": False})

__all__ = ["DT", "T", "T_END", "T_PREV", "Clock"]  # (the entries' layout is the graphs' module's)


@wp.kernel
def _set(clock: wp.array(dtype=wp.float64), t: wp.float64, dt: wp.float64, t_end: wp.float64):
    clock[T] = t
    clock[DT] = dt
    clock[T_END] = t_end


@wp.kernel
def _cfl_step(
    signal: wp.array(dtype=float),
    cfl: wp.float64,
    h: wp.float64,
    alpha: wp.float64,
    beta: wp.float64,
    tol: wp.float64,
    clock: wp.array(dtype=wp.float64),
    status: wp.array(dtype=int),
):
    """dt = cfl h / (c_max + v_max + 1.2 (alpha c_max + 2 beta v_max)), shortened to land on the end
    time; at the end time (within ``tol``) the block stops instead (status[GO] = 0)."""
    if status[GO] == 0:
        return  # an earlier step of the block failed or ended it: keep its dt
    cmax = wp.float64(signal[0])
    vmax = wp.float64(signal[1])
    dt = cfl * h / (cmax + vmax + wp.float64(1.2) * (alpha * cmax + wp.float64(2.0) * beta * vmax))
    remaining = clock[T_END] - clock[T]
    if remaining <= tol:
        status[GO] = 0
        return
    clock[DT] = wp.min(dt, remaining)


class Clock:
    """``t``, ``dt`` and ``t_end`` of the current step in one float64 device array (and the t
    before a block's last step)."""

    def __init__(self, device):
        self.device = device
        self.array = wp.zeros(4, dtype=wp.float64, device=device)
        self._go = wp.ones(1, dtype=int, device=device)  # (the plain CFL step: never stopped)

    def set(self, t: float, dt: float, t_end: float) -> None:
        wp.launch(_set, 1, inputs=[self.array, t, dt, t_end], device=self.device)

    def cfl_step(self, signal: wp.array, cfl: float, h: float, alpha: float, beta: float, tol: float,
                 status: wp.array | None = None) -> None:  # fmt: skip
        """dt from the right-hand side's signal maxima (c_max, v_max) into the clock (see
        :func:`_cfl_step`); ``status``: the block's, stopped at the end time."""
        inputs = [signal, cfl, h, alpha, beta, tol, self.array, self._go if status is None else status]
        wp.launch(_cfl_step, 1, inputs=inputs, device=self.device)

    def read(self) -> np.ndarray:
        """(t, dt, t_end, t before the last block step) on the host (waits for the kernels before)."""
        return self.array.numpy().astype(np.float64)
