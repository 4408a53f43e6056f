"""A simulation object: validated config -> particle state on the device -> stepping.

No global state: every :class:`Simulation` owns its arrays and hash grid, so several can live in
one process (kernels are compiled once per feature set and shared).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})

from . import integrators
from .config import Config, load_scene
from .kernels import cubic_w_np, kernel_norm
from .neighbors import NeighborGrid
from .rhs import Features, eos_kernel, fluid_rhs_kernel, signal_kernel


class SimulationError(RuntimeError):
    """The state became invalid (non-finite values): the run cannot continue."""


def default_device() -> str:
    """``cuda:0`` when a GPU is present, else ``cpu``."""
    wp.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


def features_for(c: Config, eps: float | None = None) -> Features:
    """The terms a configuration needs (a term whose coefficients are all zero is not computed)."""
    eps = c.eps if eps is None else eps
    return Features(
        viscosity=c.alpha > 0.0 or c.beta > 0.0,
        visc_all_pairs=c.visc_all_pairs,
        artificial_pressure=eps > 0.0 or c.pos_rule,
        xsph=c.xsph,
        body_force=any(gk != 0.0 for gk in c.g),
        n_int=int(c.n) if float(c.n).is_integer() and 1 <= c.n <= 16 else 0,
    )


class Buffers:
    """Device arrays of the state and the integrator's work space (vec3 in every dimension)."""

    def __init__(self, n: int, device):
        def vec():
            return wp.zeros(n, dtype=wp.vec3, device=device)

        def sca():
            return wp.zeros(n, dtype=float, device=device)

        self.x, self.v, self.rho, self.m = vec(), vec(), sca(), sca()
        self.x0, self.v0, self.rho0 = vec(), vec(), sca()
        self.F0, self.D0, self.W0 = vec(), sca(), vec()  # derivatives at the step's start
        self.F, self.D, self.W = vec(), sca(), vec()  # derivatives at the predicted state
        self.p, self.pr2, self.cs = sca(), sca(), sca()  # EOS pass: P, P/rho^2, c_s

    def swap_derivatives(self) -> None:
        self.F0, self.F = self.F, self.F0
        self.D0, self.D = self.D, self.D0
        self.W0, self.W = self.W, self.W0


def _vec3(a: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0], 3), dtype=np.float32)
    out[:, : a.shape[1]] = a
    return out


class Simulation:
    """An SPH run of one scene.

    >>> sim = Simulation.from_scene("disk", {"eps": 0.0})
    >>> sim.run(steps=10)
    >>> x = sim.positions()   # (N, D) NumPy array
    """

    def __init__(self, config: Config, device: str | None = None):
        from sphwarp.scenes import build  # the builders live beside the scene files

        self.config = config
        self.device = wp.get_device(device or default_device())
        self.dim = config.dim
        self.initial = build(config)
        self.n = self.initial.n
        self.buf = Buffers(self.n, self.device)
        self.eps = float(config.eps)
        self.integrator = integrators.make_integrator(config.integrator, config.pc_evals)
        self._eos = eos_kernel(config.eos)
        self._signal = signal_kernel(config.eos)
        self._reduce = wp.zeros(3, dtype=float, device=self.device)
        self._g = wp.vec3(*(list(config.g) + [0.0] * (3 - self.dim)))
        x0 = self.initial.x
        pad = 4.0 * config.h
        self.grid = NeighborGrid(self.dim, x0.min(axis=0) - pad, x0.max(axis=0) + pad, 2.0 * config.h, self.device)
        self.reset()

    @classmethod
    def from_scene(cls, scene: str, overrides: dict | None = None, device: str | None = None) -> Simulation:
        """Build from a built-in scene name or a TOML path, with key overrides."""
        return cls(load_scene(scene, overrides), device=device)

    # -- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial state at t = 0."""
        p = self.initial
        b = self.buf
        b.x.assign(wp.array(_vec3(p.x), dtype=wp.vec3, device=self.device))
        b.v.assign(wp.array(_vec3(p.v), dtype=wp.vec3, device=self.device))
        b.rho.assign(p.rho.astype(np.float32))
        b.m.assign(p.m.astype(np.float32))
        self.t = 0.0
        self.step_count = 0
        self.derivatives_valid = False
        self.dp = float(self.config.dp)
        self.h = float(self.config.h)

    def positions(self) -> np.ndarray:
        return self.buf.x.numpy()[:, : self.dim]

    def velocities(self) -> np.ndarray:
        return self.buf.v.numpy()[:, : self.dim]

    def densities(self) -> np.ndarray:
        return self.buf.rho.numpy()

    def masses(self) -> np.ndarray:
        return self.buf.m.numpy()

    def pressures(self) -> np.ndarray:
        """P from the current densities (the EOS pass is run afresh)."""
        b = self.buf
        c = self.config
        wp.launch(self._eos, self.n, inputs=[b.rho, c.rho0, c.c0, c.gamma, b.p, b.pr2, b.cs], device=self.device)
        return b.p.numpy()

    def set_eps(self, eps: float) -> None:
        """Change the artificial-pressure epsilon from the next evaluation on."""
        if not (math.isfinite(eps) and eps >= 0.0):
            raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
        self.eps = float(eps)
        self.derivatives_valid = False

    @property
    def features(self) -> Features:
        return features_for(self.config, self.eps)

    # -- right-hand side -----------------------------------------------------------------------
    def _follow_expansion(self, rho: wp.array) -> None:
        """SPEC section 7: one global h = h_over_dp x the current mean spacing (mean m/rho)^(1/D)."""
        self._reduce.zero_()
        wp.launch(_mean_volume, self.n, inputs=[self.buf.m, rho, self._reduce], device=self.device)
        vol = float(self._reduce.numpy()[0]) / self.n
        self.dp = vol ** (1.0 / self.dim)
        self.h = self.config.h_over_dp * self.dp

    def evaluate(self, x, v, rho, F, D, W) -> None:
        """F = dv/dt, D = d rho/dt and W = XSPH correction at the state (x, v, rho)."""
        c = self.config
        b = self.buf
        if c.h_mode == "follow":
            self._follow_expansion(rho)
        h = self.h
        norm = kernel_norm(self.dim, h)
        inv_w_dp = 1.0 / float(cubic_w_np(self.dp, h, self.dim))
        self.grid.build(x, 2.0 * h)
        wp.launch(self._eos, self.n, inputs=[rho, c.rho0, c.c0, c.gamma, b.p, b.pr2, b.cs], device=self.device)
        wp.launch(
            fluid_rhs_kernel(self.features),
            self.n,
            inputs=[
                self.grid.id, x, v, rho, b.m, b.pr2, b.cs, h, norm, inv_w_dp, self.eps, c.n,
                int(c.pos_rule), c.alpha, c.beta, c.xsph_eps, self._g, F, D, W,
            ],
            device=self.device,
        )

    def xsph(self, W: wp.array):
        """The XSPH correction array for a drift, or None when the scene does not use XSPH."""
        return W if self.config.xsph else None

    # -- stepping --------------------------------------------------------------------------------
    def stable_dt(self) -> float:
        """The time step: the scene's fixed dt, or cfl * h / (c_max + v_max) (stated CFL rule)."""
        c = self.config
        if c.dt is not None:
            return float(c.dt)
        self._reduce.zero_()
        wp.launch(
            self._signal, self.n, inputs=[self.buf.v, self.buf.rho, c.rho0, c.c0, c.gamma, self._reduce],
            device=self.device,
        )
        cmax, vmax, _ = self._reduce.numpy()
        return float(c.cfl) * self.h / (float(cmax) + float(vmax))

    def step(self, n: int = 1, dt: float | None = None) -> None:
        """Advance ``n`` steps (of ``dt``, default :meth:`stable_dt`)."""
        for _ in range(n):
            h = dt if dt is not None else self.stable_dt()
            self.integrator.step(self, h)
            self.t += h
            self.step_count += 1

    def check_finite(self) -> None:
        """Raise :class:`SimulationError` if any position, velocity or density is not finite."""
        for name, arr in (("x", self.buf.x), ("v", self.buf.v), ("rho", self.buf.rho)):
            a = arr.numpy()
            if not np.all(np.isfinite(a)):
                bad = int(np.argwhere(~np.isfinite(a))[0][0])
                raise SimulationError(
                    f"non-finite {name} at particle {bad}, step {self.step_count}, t = {self.t:.6g} "
                    "(time step too large or a parameter out of range?)"
                )

    def run(
        self,
        t_end: float | None = None,
        steps: int | None = None,
        every: int = 0,
        callback: Callable[[Simulation], None] | None = None,
        progress: Callable[[Simulation, float], None] | None = None,
    ) -> None:
        """Run to ``t_end`` (default the scene's) or for ``steps`` steps.

        ``callback(sim)`` is called at the start, every ``every`` steps and at the end;
        ``progress(sim, fraction)`` after every step.  With a fixed dt the last step is shortened
        to land on ``t_end`` exactly.
        """
        if t_end is not None and steps is not None:
            raise ValueError("give t_end or steps, not both")
        if steps is None:
            t_end = float(self.config.t_end if t_end is None else t_end)
        start_step, start_t = self.step_count, self.t
        last_cb = -1
        if callback:
            callback(self)
            last_cb = self.step_count
        while True:
            if steps is not None:
                if self.step_count - start_step >= steps:
                    break
                dt = None
                frac = (self.step_count - start_step + 1) / steps
            else:
                remaining = t_end - self.t
                if remaining <= 1e-9 * max(abs(t_end), 1.0):
                    break
                dt = min(self.stable_dt(), remaining)
                frac = (self.t + dt - start_t) / max(t_end - start_t, 1e-300)
            self.step(1, dt)
            if callback and every and (self.step_count - start_step) % every == 0:
                self.check_finite()
                callback(self)
                last_cb = self.step_count
            if progress:
                progress(self, frac)
        self.check_finite()
        if callback and last_cb != self.step_count:
            callback(self)


@wp.kernel
def _mean_volume(m: wp.array(dtype=float), rho: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    wp.atomic_add(out, 0, m[i] / rho[i])
