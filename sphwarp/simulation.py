"""A simulation: validated config -> particle state on the device -> stepping.

:class:`Simulation` orchestrates; the work is done by the core: the device state
(:mod:`sphwarp.core.state`), the right-hand side (:mod:`sphwarp.core.evaluation`), the
integrators (:mod:`sphwarp.core.integrators`), the blow-up check (:mod:`sphwarp.core.health`);
checkpoints by :mod:`sphwarp.checkpoint`.  No global state: every simulation owns its arrays and
hash grid, so several can live in one process (kernels are compiled once per feature set and
shared).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable

import numpy as np
import warp as wp

import sphwarp.checkpoint as checkpoint
from sphwarp.config import Config, ConfigError, load_scene, particles_config
from sphwarp.core import integrators, quiet
from sphwarp.core.choices import KERNELS, SHIFTINGS
from sphwarp.core.clock import DT, Clock
from sphwarp.core.evaluation import Physics, RightHandSide
from sphwarp.core.graphs import (
    FAULT,
    HEALTH,
    KEPT,
    OVERFLOW,
    REBUILDS,
    STALE,
    STEPS,
    StepGraphs,
    arrangement,
    close_step,
)
from sphwarp.core.health import HealthCheck, SimulationError
from sphwarp.core.integrators import DeviceDt
from sphwarp.core.particles import WALL, Particles
from sphwarp.core.passes import Features
from sphwarp.core.remedies import Remedies
from sphwarp.core.rigid import RigidBodies, update_body_maps
from sphwarp.core.state import DeviceState
from sphwarp.core.system import ParticleSystem
from sphwarp.core.total_lagrangian import TotalLagrangian
from sphwarp.resources import check_memory
from sphwarp.scenes import build
from sphwarp.scenes.user import particles_from_arrays

wp.set_module_options({"enable_backward": False})

__all__ = ["Simulation", "SimulationError", "default_device", "physics_of"]


def checkpoint_particles(ck, config: Config) -> Particles | None:
    """The initial particles a checkpoint of a ``particles`` run carries (``ck`` an open
    :class:`sphwarp.io.CheckpointFile`), checked as :meth:`Simulation.from_particles` checks
    arrays; None for scenes that build their own."""
    a = ck.initial(config)
    if not a:
        return None
    return particles_from_arrays(
        *(a.get(f"initial_{k}") for k in checkpoint.INITIAL),
        dim=config.dim,
        dp=config.dp,
        rho0=config.rho0,
        solid=config.solid,
        where="checkpoint",
    )


def default_device() -> str:
    """``cuda:0`` when a GPU is present, else ``cpu``."""
    quiet.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


# Config parameters the right-hand side takes under the same name.
_PHYSICS_KEYS = ("eos", "rho0", "c0", "gamma", "alpha", "beta", "visc_all_pairs", "n", "pos_rule", "xsph")
_PHYSICS_KEYS += ("xsph_eps", "xsph_bodies", "solid", "mu", "h_over_dp", "kernel", "tic", "solid_formulation")


def _end_tolerance(t_end: float) -> float:
    """How close to ``t_end`` a run counts as there (-inf for no end: never there)."""
    return 1e-9 * max(abs(t_end), 1.0) if t_end < math.inf else -math.inf


def physics_of(c: Config, boundary: bool, rigid: bool = False) -> Physics:
    """The right-hand side's constants from a validated config (``rigid``: the scene has rigid
    bodies)."""
    return Physics(
        dim=c.dim,
        g=tuple(c.g),
        verlet=c.neighbour_search == "verlet",
        boundary=boundary,
        follow=c.h_mode == "follow",
        wall_pressure=boundary and c.wall == "adami",
        body_pressure=rigid and c.body_wall == "adami",
        **{k: c.params[k] for k in _PHYSICS_KEYS},
    )


def _total_lagrangian(rhs: RightHandSide, c: Config, p: Particles) -> TotalLagrangian:
    """The total-Lagrangian solid of a scene (docs/remedies.md): one elastic body per ``body`` id, or,
    in a scene with boundaries, one body whose wall particles are held (a clamp); lambda from the
    linear EOS's bulk modulus rho0 c0^2 and mu; contact between bodies of range dp."""
    if p.boundary:
        if np.any(p.body > WALL):
            raise ConfigError("solid_formulation = 'total_lagrangian' has no rigid bodies: remove them")
        body, held = np.zeros(p.n, dtype=np.int32), p.body == WALL
    else:
        body = np.zeros(p.n, dtype=np.int32) if p.body is None else p.body
        held = np.zeros(p.n, dtype=bool)
    lam = c.rho0 * c.c0**2 - 2.0 * c.mu / 3.0
    k = c.contact * c.c0**2 / c.dp**2.5
    return TotalLagrangian(rhs, p.x, p.m / p.rho, body, held, lam, c.mu, c.hourglass, c.dp, k)


def stable_limit(config: Config, h: float, c_max: float, v_max: float) -> float:
    """:meth:`Simulation.dt_limit`'s estimate from the signal maxima c_max, v_max."""
    return 0.4 * h / (c_max * (1.0 + 1.2 * config.alpha) + 2.4 * config.beta * v_max)


class Simulation:
    """An SPH run of one scene.

    >>> sim = Simulation.from_scene("disk", {"eps": 0.0})
    >>> sim.run(steps=10)
    >>> x = sim.positions()   # (N, D) NumPy array
    """

    def __init__(
        self,
        config: Config,
        device: str | None = None,
        sort_every: int | None = None,
        half_lists: bool | None = None,
        block_dim: int = 256,
        threads: int | None = None,
        graphs: bool | None = None,
        particles: Particles | None = None,
        memory_check: bool = True,
    ):
        self.config = config
        if particles is not None and particles.dim != config.dim:
            raise ConfigError(f"the particles are {particles.dim}D, the config dim = {config.dim}")
        # (memory_check False: a rank of a distributed run, holding a share of the scene's estimate)
        if memory_check:
            check_memory(config, device)  # the host's share, before Warp starts or the builder runs
        quiet.init()  # Warp without its greeting and missing-CUDA warning (sphwarp.core.quiet)
        self.device = wp.get_device(device or default_device())
        on_cpu = self.device.is_cpu
        if sort_every is None:  # (a GPU's: the plain sort step, then two 16-step blocks)
            sort_every = 25 if on_cpu else 33
        if memory_check:
            check_memory(config, str(self.device), None if on_cpu else self.device.free_memory)
        self.dim = config.dim
        self.initial = build(config) if particles is None else particles
        p = self.initial
        self.n = p.n
        remedies = config.tic or config.shifting != "off"
        # body codes per slot: boundaries need them, and so does XSPH restricted by body
        self._bodies = p.boundary or (config.xsph and config.xsph_bodies != "all")
        self.state = DeviceState(
            self.n, self.device, xsph=config.xsph, solid=config.solid, bodies=self._bodies, surface=remedies
        )
        self.rigid = None
        if self._bodies:
            codes = p.body if p.body is not None else np.zeros(self.n)  # no bodies: one body
            self._codes = wp.array(codes.astype(np.int32), dtype=int, device=self.device)
            if p.rigid:
                self.rigid = RigidBodies(p, config.g, self.device)
        self.rhs = RightHandSide(
            physics_of(config, p.boundary, self.rigid is not None),
            self.state,
            self.rigid,
            p.x,
            h=config.h,
            dp=config.dp,
            eps=config.eps,
            threads=threads,
            half_lists=half_lists,
            block_dim=block_dim,
        )
        if config.solid and config.solid_formulation == "total_lagrangian":
            self.rhs.tl = _total_lagrangian(self.rhs, config, p)
            sort_every = 0  # the reference neighbours index slots: the particles keep their order
        self.remedies = Remedies(self.rhs, config.shifting, config.shift_a, config.tic)
        self.system = ParticleSystem(self.state, self.rigid, self.rhs)
        self.nlist = self.rhs.nlist
        self.sort_every = sort_every
        self.integrator = integrators.make_integrator(config.integrator, config.pc_evals)
        self.health = HealthCheck(p.x, p.v, config.h, config.c0, config.rho0, self.device)
        self.check_every = 1  # blow-up detection every step (0: off)
        self._sorted_at = -1  # the step count at the last cell sort (reset, restore: none)
        self._redo_plainly = False  # a block's step was taken back: the next step is plain
        self.clock = Clock(self.device)
        # steps in one captured block at most (one host read per block); on the CPU fewer where
        # the particles are many, so that a block (and the wait for a Ctrl-C) stays short
        self.block_steps = 16 if not on_cpu else max(1, min(16, 500_000 // self.n))
        # blocks of steps replayed from captured graphs where the scene allows (on by default)
        use_graphs = True if graphs is None else bool(graphs)
        self.graphs = StepGraphs(self.device, capacity=32) if use_graphs else None
        self.last_dt = 0.0
        self.reset()
        self.dt_limit0 = self.dt_limit()

    def __del__(self):
        rhs = getattr(self, "rhs", None)
        if rhs is not None:
            rhs.close()

    @classmethod
    def from_scene(
        cls, scene: str, overrides: dict | None = None, device: str | None = None, **options
    ) -> Simulation:
        """Build from a built-in scene name or a TOML path, with key overrides."""
        return cls(load_scene(scene, overrides), device=device, **options)

    @classmethod
    def from_particles(
        cls,
        x: np.ndarray,
        v: np.ndarray | None = None,
        rho: np.ndarray | None = None,
        m: np.ndarray | None = None,
        body: np.ndarray | None = None,
        config: dict | str | tuple | None = None,
        device: str | None = None,
        **options,
    ) -> Simulation:
        """Your own particles: ``x`` (N, D) and optionally ``v`` (N, D), ``rho``, ``m``, ``body``
        (N,) (defaults v = 0, rho = rho0, m = rho0 dp^D, body 0 = fluid; 1 = wall particles, or
        in a solid scene the body ids).  ``config``: a dict of the same keys as ``--set``, a scene
        name or TOML path (its physics keys; its geometry is replaced), or (scene, dict).  dp
        defaults to (m / rho)^(1/D) where ``m`` is given; cfl to 0.25 where no time step is."""
        xa = np.asarray(x, dtype=np.float64) if np.ndim(x) == 2 else np.asarray(x)
        if xa.ndim != 2 or xa.shape[1] not in (1, 2, 3) or xa.shape[0] == 0:
            raise ConfigError(f"x has shape {xa.shape}, expected (N, D) with N >= 1 and D in 1, 2, 3")
        n, dim = xa.shape
        try:
            c = particles_config(dim, n, config)
        except ConfigError as e:
            if not str(e).startswith("dp is required"):
                raise
            if m is None:
                raise ConfigError(
                    "dp is required: give it in config (e.g. {'dp': 0.01}), or m (dp = (m / rho)^(1/D))"
                ) from None
            ref = particles_config(dim, n, config, dp=1.0).rho0 if rho is None else rho
            volume = np.asarray(m, dtype=np.float64) / np.asarray(ref, dtype=np.float64)
            if volume.shape not in ((n,), ()) or not np.all(np.isfinite(volume)) or not np.all(volume > 0):
                raise ConfigError(f"from_particles: m / rho must be N = {n} finite numbers > 0") from None
            c = particles_config(dim, n, config, dp=float(np.median(volume)) ** (1.0 / dim))
        p = particles_from_arrays(
            xa, v, rho, m, body, dim=dim, dp=c.dp, rho0=c.rho0, solid=c.solid, where="from_particles"
        )
        return cls(c, device=device, particles=p, **options)

    @classmethod
    def from_checkpoint(cls, path: str, device: str | None = None, **options) -> Simulation:
        """The run a checkpoint (``--checkpoint-every``, :func:`sphwarp.io.write_checkpoint`)
        holds, restored to continue bit for bit: its config, and for your own particles
        (:meth:`from_particles`) the initial set it carries.  CheckpointError (one line) if the
        file is not a sound checkpoint of this version."""
        from sphwarp.config import config_from_dict
        from sphwarp.io import CheckpointFile

        with CheckpointFile(path) as ck:
            config = config_from_dict(ck.config, ck.units)
            sim = cls(config, device=device, particles=checkpoint_particles(ck, config), **options)
            sim.restore(ck.read(checkpoint.layout(sim, ck.scalars)), ck.scalars)
        return sim

    # -- what the right-hand side holds ------------------------------------------------------------
    @property
    def eps(self) -> float:
        """The artificial-pressure epsilon (2.8) in use."""
        return self.rhs.eps

    @property
    def h(self) -> float:
        """The smoothing length in use (it follows the spacing where ``h_mode = "follow"``)."""
        return self.rhs.h

    @property
    def dp(self) -> float:
        """The spacing of W(dp) in f_ab (2.6) in use."""
        return self.rhs.dp

    @property
    def threads(self) -> int:
        """CPU threads the passes are split over (1 on a GPU)."""
        return self.rhs.split.threads

    @property
    def half_lists(self) -> bool:
        return self.rhs.half_lists

    @property
    def speculate(self) -> bool:
        """Whether the pair passes are launched before the list check's answer (a GPU's default;
        settable, e.g. to test on the CPU that it changes nothing)."""
        return self.rhs.speculate

    @speculate.setter
    def speculate(self, on: bool) -> None:
        self.rhs.speculate = bool(on)

    @property
    def features(self) -> Features:
        return self.rhs.features

    def features_at(self, eps: float) -> Features:
        """The kernel variant this simulation runs at the artificial-pressure ``eps``."""
        return self.rhs.features_at(eps)

    # -- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial state at t = 0."""
        self.state.load(self.initial)
        if self.rigid is not None:
            self.rigid.reset()
        self._update_body_maps()
        self.nlist.invalidate()
        self.t = 0.0
        self.step_count = 0
        self._sorted_at = -1
        self.derivatives_valid = False
        self.rhs.dp = float(self.config.dp)
        self.rhs.h = float(self.config.h)

    def _update_body_maps(self) -> None:
        """Slot-order body codes and rigid-particle slots (after a reset, reorder or restore),
        and the rigid particles put on their bodies."""
        if not self._bodies:
            return
        update_body_maps(self.state.perm, self._codes, self.state.kind, self.rigid)
        self.system.place_rigid()

    def positions(self) -> np.ndarray:
        return self.state.to_host(self.state.x)[:, : self.dim]

    def velocities(self) -> np.ndarray:
        return self.state.to_host(self.state.v)[:, : self.dim]

    def densities(self) -> np.ndarray:
        return self.state.to_host(self.state.rho)

    def masses(self) -> np.ndarray:
        return self.state.to_host(self.state.m)

    def stresses(self) -> np.ndarray:
        """The deviatoric stress S, (N, D, D) in the original order (solid scenes only; the
        total-Lagrangian solid's is the deviator of its Cauchy stress, evaluated afresh)."""
        if not self.state.solid:
            raise ValueError(f"scene {self.config.scene!r} is not a solid: it has no stress")
        if self.rhs.tl is not None:
            sigma = self._cauchy()
            tr = np.trace(sigma, axis1=1, axis2=2)
            return (sigma - tr[:, None, None] / 3.0 * np.eye(3))[:, : self.dim, : self.dim]
        return self.state.to_host(self.state.S)[:, : self.dim, : self.dim]

    def _cauchy(self) -> np.ndarray:
        """The total-Lagrangian solid's Cauchy stress (N, 3, 3) at the current state (original order)."""
        self.system.evaluate(start=False)  # into the predicted-state work arrays: the state is kept
        return self.state.to_host(self.rhs.tl.cur.sigma).astype(np.float64)

    @property
    def body(self) -> np.ndarray | None:
        """Which body each particle belongs to ((N,) int, original order), or None."""
        return self.initial.body

    def pressures(self) -> np.ndarray:
        """P from the current densities (the EOS pass is run afresh); the total-Lagrangian solid's is
        -tr(sigma)/3 of its Cauchy stress."""
        if self.rhs.tl is not None:
            return -np.trace(self._cauchy(), axis1=1, axis2=2) / 3.0
        self.rhs.eos(self.state.rho, self.state.x)
        return self.state.to_host(self.state.p)

    def set_state(self, x=None, v=None, rho=None, m=None, S=None) -> None:
        """Overwrite positions, velocities, densities, masses or stresses (original order).

        Shapes (N, D) for x, v; (N,) for rho, m; (N, D, D) for the deviatoric stress S (solids).
        Derivatives are re-evaluated at the next step.
        """
        if S is not None:
            if not self.state.solid:
                raise ValueError("S is only defined for solid scenes")
            S = np.asarray(S, dtype=np.float64)
            if S.shape != (self.n, self.dim, self.dim) or not np.all(np.isfinite(S)):
                raise ValueError(f"S must be a finite array of shape {(self.n, self.dim, self.dim)}")
        fields = {}
        for name, value in (("x", x), ("v", v), ("rho", rho), ("m", m)):
            if value is None:
                continue
            value = np.asarray(value, dtype=np.float64)
            shape = (self.n, self.dim) if name in ("x", "v") else (self.n,)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be a finite array of shape {shape}, got {value.shape}")
            fields[name] = value
        self.state.assign(self.dim, S=S, **fields)
        self.derivatives_valid = False
        self.nlist.invalidate()

    def derivatives(self) -> dict[str, np.ndarray]:
        """The right-hand side at the current state, in the original order, as float64.

        ``dvdt`` (N, D) = (2.1) (or (4.11) for solids) + g, ``drhodt`` (N,) = (3.2), and where the
        scene uses them ``xsph`` (N, D) = the XSPH correction (4.14) and ``dSdt`` (N, D, D) = the
        Jaumann rate (4.8) (the total-Lagrangian solid: (T5) and (T7), no dSdt; docs/remedies.md).
        Computed in the predicted-state work arrays: the state is not changed.
        """
        b = self.state
        self.remedies.before_step()
        self.system.evaluate(start=False)
        d = self.dim
        out = {"dvdt": b.to_host(b.F)[:, :d], "drhodt": b.to_host(b.D)}
        if self.config.xsph:
            out["xsph"] = b.to_host(b.W)[:, :d]
        if b.solid and self.rhs.tl is None:  # the total-Lagrangian stress is a function of F: no rate
            out["dSdt"] = b.to_host(b.dS)[:, :d, :d]
        return {k: v.astype(np.float64) for k, v in out.items()}

    def precompile(self, eps: float | None = None, remedies: bool = False) -> None:
        """Compile (or load from the cache) every kernel this simulation runs at ``eps`` (default: its
        own), so that switching the artificial pressure on or off later does not stall a step.
        ``remedies``: also every variant :meth:`set_remedy` can switch to (each kernel, shifting
        law and TIC on and off; the state is left as it was)."""
        eps = self.eps if eps is None else eps
        if not remedies:
            for k in self.rhs.kernels(eps) + self.remedies.kernels():
                wp.load_module(k.module, device=self.device)
            return
        solid = self.config.solid
        mine = self.remedy
        for kernel, shifting, tic in itertools.product(
            KERNELS, ("off",) if solid else SHIFTINGS, (False,) if solid else (False, True)
        ):
            self.set_remedy(kernel=kernel, shifting=shifting, tic=tic)
            self.precompile(eps)
        self.set_remedy(**mine)

    @property
    def remedy(self) -> dict:
        """The remedy in use: ``{"kernel": ..., "shifting": ..., "tic": ...}`` (docs/remedies.md)."""
        return {"kernel": self.rhs.phys.kernel, "shifting": self.remedies.shifting, "tic": self.remedies.tic}

    def set_remedy(
        self, kernel: str | None = None, shifting: str | None = None, tic: bool | None = None
    ) -> None:
        """Switch the smoothing kernel, the particle shifting or TIC from the next step on (None: kept).

        Everything that follows from the kernel follows it (its normalisation, W(dp) of f_ab (2.6)
        and of the shifting laws); ``config`` then holds the settings in use.  ValueError (one
        line) for a setting the scene keys refuse.  Back at the settings of the start, the run
        steps as one that never switched (the derivatives carried over are recomputed once)."""
        new = {
            **self.remedy,
            **{k: v for k, v in (("kernel", kernel), ("shifting", shifting), ("tic", tic)) if v is not None},
        }
        config = self.config.replace(**new)  # the scene keys' own checks (ConfigError, a ValueError)
        if new == self.remedy:
            return
        self.config = config
        self.rhs.phys = dataclasses.replace(self.rhs.phys, kernel=new["kernel"], tic=new["tic"])
        if (new["tic"] or new["shifting"] != "off") and self.state.lam.shape[0] != self.n:
            self.state.lam = wp.ones(self.n, dtype=float, device=self.device)
        self.remedies = Remedies(self.rhs, new["shifting"], self.config.shift_a, new["tic"])
        self.derivatives_valid = False  # those carried over are the old kernel's

    def set_eps(self, eps: float) -> None:
        """Change the artificial-pressure epsilon from the next evaluation on."""
        if not (math.isfinite(eps) and eps >= 0.0):
            raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
        if self.rhs.tl is not None and eps > 0.0:
            raise ValueError("the total-Lagrangian solid has no artificial stress: eps stays 0")
        self.rhs.eps = float(eps)
        self.derivatives_valid = False

    # -- stepping --------------------------------------------------------------------------------
    def stable_dt(self) -> float:
        """The time step: the scene's fixed dt, or the CFL rule

            dt = cfl * h / (c_max + v_max + 1.2 (alpha c_max + 2 beta v_max))

        (Monaghan 1992's viscous condition with |mu_ab| <= |v_ab| <= 2 v_max), every step.
        """
        c = self.config
        if c.dt is not None:
            return float(c.dt)
        self.clock.set(self.t, 0.0, math.inf)
        self._cfl_step(-math.inf)  # the same device kernel as a captured step's, so the same dt
        return float(self.clock.read()[DT])

    def _cfl_step(self, tol: float, status: wp.array | None = None, signal: wp.array | None = None) -> None:
        """The CFL rule's dt into the clock, from ``signal`` (c_max, v_max on the device; default
        this simulation's own particles')."""
        c = self.config
        signal = self.rhs.launch_signal() if signal is None else signal
        self.clock.cfl_step(signal, float(c.cfl), self.h, float(c.alpha), float(c.beta), tol, status)

    def dt_limit(self) -> float:
        """A stable-step estimate: 0.4 h / (c_max (1 + 1.2 alpha) + 2.4 beta v_max) at the current state.

        About twice the usual CFL safety of 0.2-0.3 (the sound and viscous conditions of Monaghan
        1992), so a fixed dt above it is refused by ``sphwarp run`` unless ``--unsafe-dt``.
        """
        return stable_limit(self.config, self.h, *self.rhs.max_signal())

    def sort_by_cell(self) -> None:
        """Reorder the particle arrays into hash-grid cell order so neighbours sit close in memory.

        Physics is unchanged up to summation order; :meth:`positions` etc. undo the order.
        """
        self._sort(in_block=False)

    def _sort(self, in_block: bool) -> None:
        if self.rhs.tl is not None:  # its reference neighbours index slots: the order stays
            return
        self.state.sort_by_cell(self.nlist.grid, 2.0 * self.h, self.derivatives_valid)
        self._update_body_maps()
        self._sorted_at = self.step_count
        if in_block:  # the list's indices refer to the old order: rebuilt at the next evaluation
            self.nlist.mark_stale()
        else:
            self.nlist.invalidate()

    def step(self, n: int = 1, dt: float | None = None) -> None:
        """Advance ``n`` steps (of ``dt``, default :meth:`stable_dt`)."""
        self._steps(n, dt, math.inf)

    def _steps(self, n: int, dt: float | None, t_end: float) -> int:
        """Up to ``n`` steps (of ``dt``, else the scene's rule, not past ``t_end``): fewer only where
        a CFL block reached ``t_end``.  Returns the steps done."""
        done = 0
        tol = _end_tolerance(t_end)
        while done < n and t_end - self.t > tol:
            sort = self.sort_every and self.step_count % self.sort_every == 0
            sort = sort and self._sorted_at != self.step_count  # (not again after a step taken back)
            ran = self._replay_block(n - done, dt, t_end, sort)  # (which sorts first, where it runs)
            if ran < 0:  # a CFL block found t_end reached
                break
            if ran == 0:
                if sort and self._sorted_at != self.step_count:
                    self.sort_by_cell()
                h = dt if dt is not None else self.stable_dt()
                self._plain_step(min(h, t_end - self.t))
                ran = 1
            done += ran
        return done

    def _plain_step(self, h: float) -> None:
        """One step launched kernel by kernel, deciding on the host."""
        self.remedies.before_step()
        self.derivatives_valid = self.integrator.step(self.system, h, self.derivatives_valid)
        self.system.place_rigid()  # the integrator moved them as if free
        if self.remedies.after_step(h):
            self.derivatives_valid = False  # the derivatives carried over were at unshifted positions
        self._advance(h)
        if self.check_every and self.step_count % self.check_every == 0:
            try:
                self.check_health()
            except SimulationError:
                self.rollback()  # leave the last good state in place
                raise

    def _advance(self, h: float) -> None:
        self.t += h
        self.step_count += 1
        self.last_dt = h

    def _block_length(self, n: int, dt: float | None) -> int:
        """How many of the next ``n`` steps one captured block (:mod:`sphwarp.core.graphs`) can run:
        0 where this scene or state needs the host inside a step.  A block needs the scene's own
        dt rule (a fixed dt, or the CFL rule computed on the device), h not following the spacing,
        a valid Verlet list and blow-up checks every step (or none); it starts with the cell sort
        where one is due and ends before the next."""
        c, nl = self.config, self.nlist
        if (
            self.graphs is None
            or self.remedies.active
            or self.rhs.tl is not None
            or (dt is not None and dt != c.dt)
            or self.rhs.phys.follow
            or not self.rhs.phys.verlet
            or self.check_every not in (0, 1)
            or nl.tolerance2(2.0 * self.h) is None
        ):
            return 0
        # a power of two that divides the step's offset from the last sort (from the step after
        # it where the sort is a plain step: a GPU's): so blocks fall on the same offsets after
        # every sort, and few distinct blocks are ever captured
        offset = self.step_count % self.sort_every if self.sort_every else self.step_count
        k = min(n, self.block_steps)
        if self.sort_every:
            k = min(k, self.sort_every - offset)
        phase = offset - 1 if self.sort_every and not self.graphs.grid_in_graph else offset
        k = 1 << (k.bit_length() - 1)
        while phase % k:
            k //= 2
        return k

    def _replay_block(self, n: int, dt: float | None, t_end: float, sort: bool) -> int:
        """Up to ``n`` steps replayed from one captured block (the cell sort first, with ``sort``);
        the number of steps it advanced (0: none, step plainly; -1: none, a CFL block found
        ``t_end`` reached)."""
        k = self._block_length(n, dt)
        redo, self._redo_plainly = self._redo_plainly, False  # (a step just taken back)
        if k == 0 or redo or (sort and not self.graphs.grid_in_graph):  # (a sort builds a grid)
            return 0
        c, rhs, nl, graphs = self.config, self.rhs, self.nlist, self.graphs
        fixed = c.dt is not None
        h = float(c.dt) if fixed else DeviceDt(self.clock.array, DT)
        tol = _end_tolerance(t_end)
        status = graphs.status
        valid = [self.derivatives_valid]  # the derivatives' validity before each recorded step
        carries = self.integrator.evals == 1  # (the integrators that reuse derivatives across steps)
        holders = [self.state] + ([self.rigid] if self.rigid is not None else [])
        key = (arrangement(*holders, nl, rhs.rows), k, valid[0], c.dt, self.h, self.dp, self.eps)
        key += (rhs.phys.kernel,)  # (set_remedy: the kernel's variant is recorded in the graph)
        key += (nl.capacity, self.check_every, tol, sort, graphs.grid_in_graph)

        def one_step() -> None:
            valid.append(self.integrator.step(self.system, h, valid[-1]))
            if valid[-1] != carries:
                raise RuntimeError("integrator's evals do not tell whether it carries derivatives")
            self.system.place_rigid()  # the integrator moved them as if free
            if self.check_every:
                self.health.launch(self.state)
            # (checks off: no index is below 0, so the stale verdict never stops the block)
            n_check = self.health.n if self.check_every else 0
            close_step(status, self.health.bad, n_check, nl.overflow, nl.moved_flag, self.clock.array)

        def record(step: Callable[[], None]) -> Callable[[], None]:
            def recorded() -> None:
                rhs.capturing, rhs.split.capturing = status, True
                rhs.rebuild_in_block = graphs.grid_in_graph
                try:
                    step()
                finally:
                    rhs.capturing, rhs.split.capturing = None, False
                    rhs.rebuild_in_block = True

            return recorded

        def sort_and_step() -> None:
            self._sort(in_block=True)
            one_step()

        steps = [record(sort_and_step if sort else one_step)] + [record(one_step)] * (k - 1)
        prelude = None if fixed else (lambda: self._cfl_step(tol, status))
        self.clock.set(self.t, float(c.dt) if fixed else 0.0, t_end)
        start, sorted_at = self.step_count, self._sorted_at
        result = graphs.run(key, holders, steps, prelude)
        # (recording ran nothing: whether the sort ran is whether the block's first step did)
        self._sorted_at = start if sort and result is not None and result[STEPS] else sorted_at
        if result is None:
            return 0
        ran, fault = int(result[STEPS]), int(result[FAULT])
        takeback = fault in (OVERFLOW, STALE)
        nl.builds += int(result[KEPT if takeback else REBUILDS])
        t_prev = self.t
        if fixed:
            for _ in range(ran):
                t_prev = self.t
                self._advance(c.dt)
        elif ran:
            t, last_dt, _, t_prev = (float(r) for r in self.clock.read())
            self.t, self.step_count, self.last_dt = t, self.step_count + ran, last_dt
        if ran:
            self.derivatives_valid = carries
        if takeback:
            # the last step's list did not fit (the plain step redoes the step, growing the list),
            # or went stale where the graph cannot rebuild it: nothing rebuilt it then, so it
            # stands, and the plain step checks and rebuilds it where a plain run would
            self.rollback(t_prev, keep_list=fault == STALE)
            # the start derivatives are as valid as before that step: if it evaluated them itself
            # (on a list it then found stale or overflowing), the redo evaluates them afresh
            self.derivatives_valid = valid[0] if ran == 1 else carries
            self._redo_plainly = ran > 1  # (none left in this block: the caller steps plainly now)
            graphs.takebacks += 1
            return ran - 1
        if fault == HEALTH:
            try:
                self.health.verdict(self.state, self.step_count, self.t, self.last_dt, self.dt_limit0)
            except SimulationError:
                self.rollback()  # leave the last good state in place
                raise
            raise RuntimeError("a block stopped on a health fault that its verdict does not see")
        if ran == 0 and not fixed:
            return -1  # (the only way a CFL block runs no step: t_end reached)
        return ran

    def check_health(self) -> None:
        """Raise :class:`SimulationError` if the state is not sane (:class:`HealthCheck`)."""
        self.health.check(self.state, self.step_count, self.t, self.last_dt, self.dt_limit0)

    def rollback(self, t: float | None = None, keep_list: bool = False) -> None:
        """Return to the start of the last step (its state is kept in x0, v0, rho0), at time ``t``
        (default: t - the last dt, which may differ from the step's start t in the last bit).
        ``keep_list``: the Verlet list was not rebuilt in the step, so it stands (its moved flag
        cleared, to be checked again); otherwise it is rebuilt at the next evaluation.

        An integrator that carries derivatives across steps swapped the step's start ones into
        the work arrays, which nothing wrote since: they are swapped back (evaluated again at the
        start state they would differ: they come from the step before's predicted state)."""
        self.system.restore_start()
        if self.derivatives_valid:
            self.system.swap_derivatives()
        self.t = self.t - self.last_dt if t is None else t
        self.step_count -= 1
        if keep_list:
            self.nlist.moved_flag.zero_()
        else:
            self.nlist.invalidate()

    def memory_bytes(self) -> dict:
        """Device bytes held by this simulation: state and work arrays (with the half lists' rows of
        shares), neighbour list, hash grid."""
        nl = self.nlist
        state = sum(a.capacity for a in self.state.arrays()) + self.rhs.rows.nbytes
        nlist = nl.counts.capacity + nl.nbrs.capacity + nl.x_ref.capacity
        dims = nl.grid.dims
        # Warp's hash grid: cell starts/ends per cell, and ids, cells and sort scratch per point
        grid = 8 * dims[0] * dims[1] * dims[2] + 4 * 4 * self.n
        total = state + nlist + grid
        return {
            "state": state,
            "neighbour_list": nlist,
            "hash_grid": grid,
            "total": total,
            "per_particle": total / self.n,
            "list_capacity": nl.capacity,
        }

    # -- checkpoints -------------------------------------------------------------------------------
    def snapshot(self) -> tuple[dict, dict]:
        """Everything needed to continue this run bit for bit (:func:`sphwarp.checkpoint.snapshot`)."""
        return checkpoint.snapshot(self)

    def restore(self, arrays: dict, scalars: dict) -> None:
        """Load a :meth:`snapshot` (of a simulation of the same config)."""
        checkpoint.restore(self, arrays, scalars)
        self._sorted_at = -1
        if self._bodies:
            update_body_maps(self.state.perm, self._codes, self.state.kind, self.rigid)

    # -- the run loop ------------------------------------------------------------------------------
    def _whole_steps_before(self, t_end: float) -> int:
        """How many of the next steps (at most a block's) take the scene's fixed dt in full on the
        way to ``t_end`` (0 with the CFL rule): the run loop's own float sums, done ahead."""
        dt = self.config.dt
        if dt is None:
            return 0
        t, k, tol = self.t, 0, _end_tolerance(t_end)
        while k < self.block_steps and t_end - t > tol and t_end - t >= dt:
            t += dt
            k += 1
        return k

    def reached(self, t_end: float) -> bool:
        """Whether the run is at (or past) ``t_end``, within the run loop's tolerance."""
        return t_end - self.t <= _end_tolerance(t_end)

    def advance(self, t_end: float = math.inf, most: int | None = None) -> int:
        """One block of the run loop (:meth:`run`, and the live viewer's): up to ``most`` steps (at
        most a captured block's) towards ``t_end``; with a fixed dt the step that would pass
        ``t_end`` is shortened to land on it.  Returns the steps taken (0: ``t_end`` reached)."""
        if self.reached(t_end):
            return 0
        remaining = t_end - self.t
        if t_end == math.inf:
            n, dt = most or self.block_steps, None
        elif self.config.dt is None:  # the CFL rule: blocks stop at t_end on the device
            n, dt = self.block_steps, None
        else:
            n, dt = self._whole_steps_before(t_end), self.config.dt
            if n == 0:  # the last step, shortened to land on t_end
                n, dt = 1, remaining
        if most is not None:
            n = min(n, most)
        return self._steps(max(1, self._block_length(n, dt)), dt, t_end)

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
        ``progress(sim, fraction)`` after every block of steps (at most ``block_steps``).  With a
        fixed dt the last step is shortened to land on ``t_end`` exactly.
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
            most = None
            if steps is not None:
                most = steps - (self.step_count - start_step)
                if most <= 0:
                    break
            elif self.reached(t_end):
                break
            if callback and every:
                cap = every - (self.step_count - start_step) % every
                most = cap if most is None else min(most, cap)
            self.advance(math.inf if steps is not None else t_end, most)
            if callback and every and (self.step_count - start_step) % every == 0:
                callback(self)
                last_cb = self.step_count
            if progress:
                if steps is not None:
                    progress(self, (self.step_count - start_step) / steps)
                else:
                    progress(self, (self.t - start_t) / max(t_end - start_t, 1e-300))
        if callback and last_cb != self.step_count:
            callback(self)
