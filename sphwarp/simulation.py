"""A simulation object: validated config -> particle state on the device -> stepping.

No global state: every :class:`Simulation` owns its arrays and hash grid, so several can live in
one process (kernels are compiled once per feature set and shared).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
import warp as wp

from sphwarp.config import BOUNDARY_BUILDERS, Config, load_scene
from sphwarp.core import integrators
from sphwarp.core.kernels import cubic_w_np, kernel_norm
from sphwarp.core.neighbors import NeighborList
from sphwarp.core.passes import (
    Features,
    eos_kernel,
    finish_kernel,
    fluid_rhs_kernel,
    signal_kernel,
    solid_stress_kernel,
)
from sphwarp.core.rigid import RigidBodies, update_body_maps

wp.set_module_options({"enable_backward": False})


class SimulationError(RuntimeError):
    """The state became invalid (non-finite values): the run cannot continue."""


def default_device() -> str:
    """``cuda:0`` when a GPU is present, else ``cpu``."""
    wp.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


def features_for(c: Config, eps: float | None = None, half: bool = False) -> Features:
    """The terms a configuration needs (a term whose coefficients are all zero is not computed).

    ``half``: a fluid's pair loop takes each pair once from a half Verlet list (the CPU's default;
    a GPU gathers over full lists instead, with no scattered writes).
    """
    eps = c.eps if eps is None else eps
    verlet = c.neighbour_search == "verlet"
    return Features(
        viscosity=c.alpha > 0.0 or c.beta > 0.0,
        visc_all_pairs=c.visc_all_pairs,
        artificial_pressure=eps > 0.0 or c.pos_rule,
        xsph=c.xsph,
        body_force=any(gk != 0.0 for gk in c.g),
        n_int=int(c.n) if float(c.n).is_integer() and 1 <= c.n <= 16 else 0,
        verlet=verlet,
        solid=c.solid,
        dim=c.dim if c.solid else 0,
        boundary=c.builder in BOUNDARY_BUILDERS,
        half=half and verlet and not c.solid,
    )


class Motion(NamedTuple):
    """One set of moving things for the integrators: positions x, velocities v, their step-start
    copies x0, v0, the positions' compensation xc, xc0, accelerations at the step's start F0 and
    at the predicted state F, and the XSPH drift corrections W0, W (None where unused).  The
    particles are one set (device arrays); a scene's rigid bodies another (host float64 arrays of
    generalised coordinates)."""

    x: Any
    x0: Any
    xc: Any  # the compensation of x and x0 (integrators.move), None for host float64 arrays
    xc0: Any
    v: Any
    v0: Any
    F0: Any
    F: Any
    W0: Any
    W: Any


class Buffers:
    """Device arrays of the state and the integrator's work space (vec3 in every dimension).

    Solids (``solid``) add the deviatoric stress S (mat33 in every dimension, like the vec3
    positions) with its start-of-step copy S0 and rates dS0, dS, and the momentum pass's inputs
    sig = sigma/rho^2 and rart = R (4.12); fluids allocate none of them (1-element placeholders
    for sig and rart, which the fluid kernel never reads).
    """

    def __init__(self, n: int, device, xsph: bool = True, solid: bool = False, boundary: bool = False):
        def vec():
            return wp.zeros(n, dtype=wp.vec3, device=device)

        def sca():
            return wp.zeros(n, dtype=float, device=device)

        self.x, self.v, self.rho, self.m = vec(), vec(), sca(), sca()
        self.x0, self.v0, self.rho0 = vec(), vec(), sca()
        # rounding error of x and of x0 (compensated drift, integrators.move): x + xc is the position
        self.xc, self.xc0 = vec(), vec()
        # XSPH corrections W only where used (else 1-element placeholders the kernels never touch)
        wvec = vec if xsph else (lambda: wp.zeros(1, dtype=wp.vec3, device=device))
        self.F0, self.D0, self.W0 = vec(), sca(), wvec()  # derivatives at the step's start
        self.F, self.D, self.W = vec(), sca(), wvec()  # derivatives at the predicted state
        self.p = sca()  # EOS pass: P and the packed neighbour data (m, rho, P/rho^2, c_s)
        self.aux = wp.zeros(n, dtype=wp.vec4, device=device)
        self.m_tmp = sca()

        def ten(k=n):
            return wp.zeros(k, dtype=wp.mat33, device=device)

        self.solid = solid
        if solid:
            self.S, self.S0, self.dS0, self.dS = ten(), ten(), ten(), ten()
            self.sig, self.rart = ten(), ten()
        else:
            self.S = self.S0 = self.dS0 = self.dS = None
            self.sig, self.rart = ten(1), ten(1)
        # Slot k holds particle perm[k]: the arrays are kept sorted by grid cell for locality.
        self.perm = wp.array(np.arange(n, dtype=np.int32), device=device)
        self.perm_tmp = wp.zeros(n, dtype=int, device=device)
        # body code (fluid, wall, rigid body k) of the particle in each slot, for boundary scenes
        self.kind = wp.zeros(n if boundary else 1, dtype=int, device=device)

    def swap_start(self) -> None:
        """The state becomes the step's start state (x0, xc0, v0, rho0, S0); x etc. become work space."""
        self.x0, self.x = self.x, self.x0
        self.xc0, self.xc = self.xc, self.xc0
        self.v0, self.v = self.v, self.v0
        self.rho0, self.rho = self.rho, self.rho0
        if self.solid:
            self.S0, self.S = self.S, self.S0

    def swap_derivatives(self) -> None:
        self.F0, self.F = self.F, self.F0
        self.D0, self.D = self.D, self.D0
        self.W0, self.W = self.W, self.W0
        self.dS0, self.dS = self.dS, self.dS0

    def density_like(self) -> list[tuple]:
        """The fields integrated "like rho" (SPEC section 4): (q, q0, dq/dt at start, dq/dt predicted).

        rho always; the deviatoric stress S for solids.
        """
        out = [(self.rho, self.rho0, self.D0, self.D)]
        if self.solid:
            out.append((self.S, self.S0, self.dS0, self.dS))
        return out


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

    def __init__(
        self,
        config: Config,
        device: str | None = None,
        sort_every: int = 25,
        half_lists: bool | None = None,
        block_dim: int = 256,
        threads: int | None = None,
    ):
        from sphwarp.scenes import build  # the builders live beside the scene files

        self.config = config
        self.device = wp.get_device(device or default_device())
        self.dim = config.dim
        self.initial = build(config)
        self.n = self.initial.n
        self.state = Buffers(
            self.n, self.device, xsph=config.xsph, solid=config.solid, boundary=self.initial.boundary
        )
        self._g = wp.vec3(*(list(config.g) + [0.0] * (3 - self.dim)))
        self.rigid = None
        if self.initial.boundary:
            self._codes = wp.array(self.initial.body.astype(np.int32), dtype=int, device=self.device)
            if self.initial.rigid:
                self.rigid = RigidBodies(self.initial, config.g, self.device)
        self.eps = float(config.eps)
        # each pair once (half Verlet lists; fluids only): the CPU's default, not a GPU's
        self.half_lists = self.device.is_cpu if half_lists is None else bool(half_lists)
        # pair passes launched before the list check's answer (evaluate); pays where launches are async
        self.speculate = self.device.is_cuda
        self.sort_every = sort_every
        self.block_dim = block_dim  # CUDA threads per block of the pair loop
        # CPU threads for the pair loop: by default all cores (up to 8) for sets large enough to pay
        if threads is None:
            threads = min(os.cpu_count() or 1, 8) if self.initial.n >= 8192 else 1
        self.threads = threads if self.device.is_cpu else 1
        self._pool = None
        self._bounds = [int(k) for k in np.linspace(0, self.n, self.threads + 1)]  # _split's ranges
        if self.threads > 1:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="sphwarp")
        self.integrator = integrators.make_integrator(config.integrator, config.pc_evals)
        self._eos = eos_kernel(config.eos, self.initial.boundary)
        self._signal = signal_kernel(config.eos)
        self._reduce = wp.zeros(3, dtype=float, device=self.device)
        self._bad = wp.zeros(5, dtype=int, device=self.device)
        self.check_every = 1  # blow-up detection every step (0: off)
        self.last_dt = 0.0
        x0 = self.initial.x
        pad = 4.0 * config.h
        lo, hi = x0.min(axis=0) - pad, x0.max(axis=0) + pad
        half = self.features.half
        self.nlist = NeighborList(self.dim, lo, hi, 2.0 * config.h, self.n, self.device, half=half)
        # half lists: each CPU thread sums pair shares into its own row (rhs.fluid_rhs_kernel)
        rows, xsph_n = (self.threads, self.n), (self.threads, self.n if config.xsph else 1)
        self._parts = (
            wp.zeros(rows if half else (1, 1), dtype=wp.vec3, device=self.device),
            wp.zeros(rows if half else (1, 1), dtype=float, device=self.device),
            wp.zeros(xsph_n if half else (1, 1), dtype=wp.vec3, device=self.device),
        )
        self._health_bounds()
        self.reset()
        self.dt_limit0 = self.dt_limit()

    def __del__(self):
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)

    @classmethod
    def from_scene(
        cls, scene: str, overrides: dict | None = None, device: str | None = None, **options
    ) -> Simulation:
        """Build from a built-in scene name or a TOML path, with key overrides."""
        return cls(load_scene(scene, overrides), device=device, **options)

    # -- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial state at t = 0."""
        p = self.initial
        b = self.state
        x32 = _vec3(p.x)
        b.x.assign(wp.array(x32, dtype=wp.vec3, device=self.device))
        # the float64 remainder of the initial positions starts the drift's compensation
        b.xc.assign(wp.array(_vec3(p.x - x32[:, : self.dim]), dtype=wp.vec3, device=self.device))
        b.v.assign(wp.array(_vec3(p.v), dtype=wp.vec3, device=self.device))
        b.rho.assign(p.rho.astype(np.float32))
        b.m.assign(p.m.astype(np.float32))
        if b.solid:
            b.S.zero_()
        b.perm.assign(np.arange(self.n, dtype=np.int32))
        if self.rigid is not None:
            self.rigid.reset()
        self._update_body_maps()
        self.nlist.invalidate()
        self.t = 0.0
        self.step_count = 0
        self.derivatives_valid = False
        self.dp = float(self.config.dp)
        self.h = float(self.config.h)

    def _update_body_maps(self) -> None:
        """Slot-order body codes and rigid-particle slots (after a reset, reorder or restore),
        and the rigid particles put on their bodies."""
        if not self.initial.boundary:
            return
        update_body_maps(self.state.perm, self._codes, self.state.kind, self.rigid)
        if self.rigid is not None:
            self.rigid.pose(self.state.x, self.state.v)

    def motions(self) -> list[Motion]:
        """What the integrators move: the particles, then the rigid bodies if any."""
        b = self.state
        out = [Motion(b.x, b.x0, b.xc, b.xc0, b.v, b.v0, b.F0, b.F, self.xsph(b.W0), self.xsph(b.W))]
        if self.rigid is not None:
            r = self.rigid
            out.append(Motion(r.q, r.q0, None, None, r.u, r.u0, r.A0, r.A, None, None))
        return out

    def swap_start(self) -> None:
        """The state becomes the step's start state (particles and bodies); see integrators.save_start."""
        self.state.swap_start()
        if self.rigid is not None:
            self.rigid.swap_start()

    def swap_derivatives(self) -> None:
        """The predicted-state derivatives become the next step's start ones (particles and bodies)."""
        self.state.swap_derivatives()
        if self.rigid is not None:
            self.rigid.swap()

    def _host(self, arr: wp.array) -> np.ndarray:
        """A device array in the particles' original order (undoing the cell sort)."""
        a = arr.numpy()
        out = np.empty_like(a)
        out[self.state.perm.numpy()] = a
        return out

    def positions(self) -> np.ndarray:
        return self._host(self.state.x)[:, : self.dim]

    def velocities(self) -> np.ndarray:
        return self._host(self.state.v)[:, : self.dim]

    def densities(self) -> np.ndarray:
        return self._host(self.state.rho)

    def masses(self) -> np.ndarray:
        return self._host(self.state.m)

    def stresses(self) -> np.ndarray:
        """The deviatoric stress S, (N, D, D) in the original order (solid scenes only)."""
        if not self.state.solid:
            raise ValueError(f"scene {self.config.scene!r} is not a solid: it has no stress")
        return self._host(self.state.S)[:, : self.dim, : self.dim]

    @property
    def body(self) -> np.ndarray | None:
        """Which body each particle belongs to ((N,) int, original order), or None."""
        return self.initial.body

    def pressures(self) -> np.ndarray:
        """P from the current densities (the EOS pass is run afresh)."""
        b = self.state
        self._eos_pass(b.rho, b.x)
        return self._host(b.p)

    def set_state(self, x=None, v=None, rho=None, m=None, S=None) -> None:
        """Overwrite positions, velocities, densities, masses or stresses (original order).

        Shapes (N, D) for x, v; (N,) for rho, m; (N, D, D) for the deviatoric stress S (solids).
        Derivatives are re-evaluated at the next step.
        """
        b = self.state
        perm = b.perm.numpy()
        if S is not None:
            if not b.solid:
                raise ValueError("S is only defined for solid scenes")
            S = np.asarray(S, dtype=np.float64)
            if S.shape != (self.n, self.dim, self.dim) or not np.all(np.isfinite(S)):
                raise ValueError(f"S must be a finite array of shape {(self.n, self.dim, self.dim)}")
            host = np.zeros((self.n, 3, 3), dtype=np.float32)
            host[:, : self.dim, : self.dim] = S
            b.S.assign(host[perm])
        for name, value, arr in (("x", x, b.x), ("v", v, b.v), ("rho", rho, b.rho), ("m", m, b.m)):
            if value is None:
                continue
            value = np.asarray(value, dtype=np.float64)
            shape = (self.n, self.dim) if name in ("x", "v") else (self.n,)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be a finite array of shape {shape}, got {value.shape}")
            host = _vec3(value) if name in ("x", "v") else value.astype(np.float32)
            arr.assign(host[perm])
            if name == "x":  # the float64 remainder becomes the drift's compensation
                b.xc.assign(_vec3(value - host[:, : self.dim])[perm])
        self.derivatives_valid = False
        self.nlist.invalidate()

    def derivatives(self) -> dict[str, np.ndarray]:
        """The right-hand side at the current state, in the original order, as float64.

        ``dvdt`` (N, D) = (2.1) (or (4.11) for solids) + g, ``drhodt`` (N,) = (3.2), and where the
        scene uses them ``xsph`` (N, D) = the XSPH correction (4.14) and ``dSdt`` (N, D, D) = the
        Jaumann rate (4.8).  Computed in the predicted-state work arrays: the state is not changed.
        """
        b = self.state
        self.evaluate(b.x, b.v, b.rho, b.F, b.D, b.W, b.S, b.dS)
        d = self.dim
        out = {"dvdt": self._host(b.F)[:, :d], "drhodt": self._host(b.D)}
        if self.config.xsph:
            out["xsph"] = self._host(b.W)[:, :d]
        if b.solid:
            out["dSdt"] = self._host(b.dS)[:, :d, :d]
        return {k: v.astype(np.float64) for k, v in out.items()}

    def precompile(self, eps: float | None = None) -> None:
        """Compile (or load from the cache) every kernel this simulation runs at ``eps`` (default: its
        own), so that switching the artificial pressure on or off later does not stall a step."""
        f = self.features_at(self.eps if eps is None else eps)
        kernels = [fluid_rhs_kernel(f)] + ([finish_kernel(f)] if f.half else [])
        if f.solid:
            kernels.append(solid_stress_kernel(f))
        for k in kernels:
            wp.load_module(k.module, device=self.device)

    def set_eps(self, eps: float) -> None:
        """Change the artificial-pressure epsilon from the next evaluation on."""
        if not (math.isfinite(eps) and eps >= 0.0):
            raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
        self.eps = float(eps)
        self.derivatives_valid = False

    @property
    def features(self) -> Features:
        return self.features_at(self.eps)

    def features_at(self, eps: float) -> Features:
        """The kernel variant this simulation runs at the artificial-pressure ``eps``."""
        return features_for(self.config, eps, self.half_lists)

    # -- right-hand side -----------------------------------------------------------------------
    def _follow_expansion(self, x: wp.array, rho: wp.array) -> None:
        """SPEC section 7: one global h = h_over_dp x the current mean spacing, dp in W(dp) = that spacing.

        The mean spacing is, in 1D, the mean gap between neighbours, (x_max - x_min) / (N - 1); in
        2D/3D, (mean m/rho)^(1/D).  The 1D extent is unaffected by clumping (the mean of m/rho
        rises where particles pair up, shrinking h).  Both lag the interior a little: the free
        edges of the expanding chain trail the exact motion (by ~12% of the extent at t = 5), so
        the interior runs at h ~ 1.3-1.4 of its own spacing late in the expansion.
        """
        self._reduce.assign(np.array([np.inf, -np.inf, 0.0], dtype=np.float32))
        wp.launch(_extent_and_volume, self.n, inputs=[x, self.state.m, rho, self._reduce], device=self.device)
        lo, hi, vol = (float(r) for r in self._reduce.numpy())
        self.dp = (hi - lo) / (self.n - 1) if self.dim == 1 else (vol / self.n) ** (1.0 / self.dim)
        self.h = self.config.h_over_dp * self.dp

    def evaluate(self, x, v, rho, F, D, W, S=None, dS=None, A=None) -> None:
        """F = dv/dt, D = d rho/dt and W = XSPH correction at the state (x, v, rho).

        Solids: also dS = dS/dt (4.8) at the stress S, from a first pass over the neighbours.
        Rigid bodies: their particles are first put on the bodies' current pose, and A (default
        the bodies' predicted-state accelerations) gets (F/M + g, tau/I) from the pair loop.
        """
        if self.rigid is not None:
            self.rigid.pose(x, v)
        if self.config.h_mode == "follow":
            self._follow_expansion(x, rho)
        nl, support = self.nlist, 2.0 * self.h
        limit2 = None
        if self.config.neighbour_search != "verlet":
            nl.grid.build(x, support)
        else:
            limit2 = nl.tolerance2(support)
            if limit2 is None:
                nl.rebuild(x, support)
        self._eos_pass(rho, x, limit2)  # also checks the list, when it was not just built
        # On a GPU the pair passes are launched before the check's answer arrives (so the device
        # never waits for the host); if a particle has moved too far, the list is rebuilt and
        # they run again, overwriting every output.  The CPU reads the answer first.
        speculate = limit2 is not None and self.speculate
        if limit2 is not None:
            nl.request()
            if not speculate and nl.moved():
                nl.rebuild(x, support)
        self._pair_passes(x, v, F, D, W, S, dS)
        if speculate and nl.moved():
            nl.rebuild(x, support)
            self._pair_passes(x, v, F, D, W, S, dS)
        if self.rigid is not None:
            self.rigid.accelerations(x, self.state.m, F, self.rigid.A if A is None else A)

    def _pair_passes(self, x, v, F, D, W, S, dS) -> None:
        if self.state.solid:
            self._solid_pass(x, v, S, dS)
        self._interact(x, v, F, D, W)

    def _eos_pass(self, rho: wp.array, x: wp.array, limit2: float | None = None) -> None:
        """The EOS pass; with ``limit2``, also the Verlet list's displacement check at ``x``."""
        c = self.config
        b = self.state
        nl = self.nlist
        check = [x, nl.x_ref, -1.0 if limit2 is None else limit2, nl.moved_flag]
        args = [rho, b.m, b.kind, c.rho0, c.c0, c.gamma, *check, b.p, b.aux]

        def launch(lo: int, hi: int) -> None:
            wp.launch(self._eos, hi - lo, inputs=[lo, *args], device=self.device)

        self._split(launch)  # compute-bound (a power per particle): worth both CPU threads

    def _split(self, launch: Callable[[int, int], None]) -> None:
        """Run ``launch(lo, hi)`` over the particles, split over the CPU threads when there are several."""
        if self._pool is None:
            launch(0, self.n)
            return
        b = self._bounds
        for f in [self._pool.submit(launch, lo, hi) for lo, hi in zip(b[:-1], b[1:], strict=True)]:
            f.result()

    def _slot(self, lo: int) -> int:
        """Which of :meth:`_split`'s launches starts at particle ``lo`` (its thread's row of shares)."""
        return self._bounds.index(lo)

    def _solid_pass(self, x, v, S, dS) -> None:
        """Velocity gradient, dS/dt (4.8), sigma/rho^2 and the artificial stress R (4.12) per particle."""
        b, nl = self.state, self.nlist
        kernel = solid_stress_kernel(self.features)
        args = [x, v, b.aux, b.p, S, self.h, kernel_norm(self.dim, self.h), float(self.config.mu), self.eps]

        def launch(lo: int, hi: int) -> None:
            wp.launch(
                kernel,
                hi - lo,
                inputs=[
                    nl.grid.id,
                    nl.counts,
                    nl.nbrs,
                    nl.capacity,
                    nl.col_major,
                    lo,
                    *args,
                    dS,
                    b.sig,
                    b.rart,
                ],
                device=self.device,
                block_dim=self.block_dim,
            )

        self._split(launch)

    def _interact(self, x, v, F, D, W) -> None:
        """The pair loop alone (grid and EOS pass already done for this state).

        On the CPU, Warp runs a launch on one thread and releases the GIL, so large sets are split
        into ``threads`` launches over disjoint particle ranges run concurrently.  With full lists
        (GPU) every particle's sum is computed by one thread in the same order; with the CPU's half
        lists each thread sums its pairs' shares into its own row of ``_parts``, and one more pass
        adds the rows up (the result depends on the thread count at round-off level only).
        """
        c = self.config
        h = self.h
        norm = kernel_norm(self.dim, h)
        inv_w_dp = 1.0 / float(cubic_w_np(self.dp, h, self.dim))
        f = self.features
        kernel = fluid_rhs_kernel(f)
        nl = self.nlist
        args = [x, v, self.state.aux, self.state.kind, h, norm, inv_w_dp, self.eps, c.n, int(c.pos_rule)]
        args += [c.alpha, c.beta]
        args += [c.xsph_eps, self._g, self.state.sig, self.state.rart]
        if f.half:
            for part in self._parts:
                part.zero_()

        def launch(lo: int, hi: int) -> None:
            wp.launch(
                kernel,
                hi - lo,
                inputs=[nl.grid.id, nl.counts, nl.nbrs, nl.capacity, nl.col_major, lo, *args]
                + [self._slot(lo), *self._parts, F, D, W],
                device=self.device,
                block_dim=self.block_dim,
            )

        self._split(launch)
        if f.half:
            inputs = [*self._parts, self.state.kind, self._g, c.xsph_eps, F, D, W]
            wp.launch(finish_kernel(f), self.n, inputs=inputs, device=self.device)

    def xsph(self, W: wp.array):
        """The XSPH correction array for a drift, or None when the scene does not use XSPH."""
        return W if self.config.xsph else None

    # -- stepping --------------------------------------------------------------------------------
    def stable_dt(self) -> float:
        """The time step: the scene's fixed dt, or the CFL rule

            dt = cfl * h / (c_max + v_max + 1.2 (alpha c_max + 2 beta v_max))

        (Monaghan 1992's viscous condition with |mu_ab| <= |v_ab| <= 2 v_max), every step.
        """
        c = self.config
        if c.dt is not None:
            return float(c.dt)
        self._reduce.zero_()
        wp.launch(
            self._signal,
            self.n,
            inputs=[self.state.v, self.state.rho, c.rho0, c.c0, c.gamma, self._reduce],
            device=self.device,
        )
        cmax, vmax, _ = (float(r) for r in self._reduce.numpy())
        return float(c.cfl) * self.h / (cmax + vmax + 1.2 * (c.alpha * cmax + 2.0 * c.beta * vmax))

    def sort_by_cell(self) -> None:
        """Reorder the particle arrays into hash-grid cell order so neighbours sit close in memory.

        Physics is unchanged up to summation order; :meth:`positions` etc. undo the order.
        """
        b = self.state
        grid = self.nlist.grid
        grid.build(b.x, 2.0 * self.h)
        gid = wp.uint64(grid.id)
        pairs = [(b.x, b.x0), (b.xc, b.xc0), (b.v, b.v0), (b.rho, b.rho0), (b.m, b.m_tmp)]
        pairs.append((b.perm, b.perm_tmp))
        if b.solid:
            pairs.append((b.S, b.S0))
        if self.derivatives_valid:
            pairs += [(b.F0, b.F), (b.D0, b.D)] + ([(b.W0, b.W)] if self.config.xsph else [])
            pairs += [(b.dS0, b.dS)] if b.solid else []
        for src, dst in pairs:
            wp.launch(_gather, self.n, inputs=[gid, src, dst], device=self.device)
        b.swap_start()  # the sorted copies (in x0, v0, ...) become the state
        b.m, b.m_tmp = b.m_tmp, b.m
        b.perm, b.perm_tmp = b.perm_tmp, b.perm
        if self.derivatives_valid:
            b.swap_derivatives()
        self._update_body_maps()
        self.nlist.invalidate()  # its indices refer to the old order

    def step(self, n: int = 1, dt: float | None = None) -> None:
        """Advance ``n`` steps (of ``dt``, default :meth:`stable_dt`)."""
        for _ in range(n):
            if self.sort_every and self.step_count % self.sort_every == 0:
                self.sort_by_cell()
            h = dt if dt is not None else self.stable_dt()
            self.integrator.step(self, h)
            if self.rigid is not None:
                self.rigid.pose(self.state.x, self.state.v)  # the integrator moved them as if free
            self.t += h
            self.step_count += 1
            self.last_dt = h
            if self.check_every and self.step_count % self.check_every == 0:
                try:
                    self.check_health()
                except SimulationError:
                    self.rollback()  # leave the last good state in place
                    raise

    def _health_bounds(self) -> None:
        """Bounds of a sane state, far outside any physical run of the scene (blow-up detection)."""
        p, c = self.initial, self.config
        lo, hi = p.x.min(axis=0), p.x.max(axis=0)
        margin = 10.0 * max(float(np.max(hi - lo)), 10.0 * c.h)
        pad = [0.0] * (3 - self.dim)
        self._lo = wp.vec3(*(list(lo - margin) + pad))
        self._hi = wp.vec3(*(list(hi + margin) + pad))
        self._vmax = 10.0 * (c.c0 + float(np.max(np.linalg.norm(p.v, axis=1))))
        self._rho_range = (0.01 * c.rho0, 100.0 * c.rho0)

    def check_health(self) -> None:
        """Raise :class:`SimulationError` if the state is not sane; one device pass (two for solids),
        5 ints back.

        Causes, in order: non-finite x, v or rho; speed above 10 (c0 + initial max speed); density
        outside [0.01, 100] rho0; a particle 10 domain widths outside the initial box; for solids,
        a non-finite stress S.
        """
        self._bad.fill_(self.n)
        lo, hi = self._rho_range
        b = self.state
        wp.launch(
            _health,
            self.n,
            inputs=[b.x, b.v, b.rho, lo, hi, self._vmax, self._lo, self._hi, self._bad],
            device=self.device,
        )
        if b.solid:  # on the device: copying S to the host was most of a 4M-particle GPU step
            wp.launch(_health_stress, self.n, inputs=[b.S, self._bad], device=self.device)
        bad = self._bad.numpy()
        if np.all(bad >= self.n):
            return
        cause = int(np.argmax(bad < self.n))
        if cause == 4:
            raise SimulationError(
                f"blow-up: non-finite stress S at step {self.step_count}, t = {self.t:.6g}; "
                f"likely cause: time step too large (dt = {self.last_dt:.3g})"
            )
        particle = int(b.perm.numpy()[bad[cause]])
        what = (
            "non-finite position, velocity or density",
            f"speed above {self._vmax:.3g}",
            f"density outside [{lo:.3g}, {hi:.3g}]",
            "particle left the domain",
        )[cause]
        raise SimulationError(
            f"blow-up: {what} at particle {particle}, step {self.step_count}, t = {self.t:.6g}; "
            f"likely cause: time step too large (dt = {self.last_dt:.3g}; stable bound at the start "
            f"~{self.dt_limit0:.3g})"
        )

    def rollback(self) -> None:
        """Return to the start of the last step (its state is kept in x0, v0, rho0)."""
        b = self.state
        wp.copy(b.x, b.x0)
        wp.copy(b.xc, b.xc0)
        wp.copy(b.v, b.v0)
        wp.copy(b.rho, b.rho0)
        if b.solid:
            wp.copy(b.S, b.S0)
        if self.rigid is not None:
            self.rigid.q[:] = self.rigid.q0
            self.rigid.u[:] = self.rigid.u0
            self.rigid.pose(b.x, b.v)
        self.t -= self.last_dt
        self.step_count -= 1
        self.derivatives_valid = False
        self.nlist.invalidate()

    def dt_limit(self) -> float:
        """A stable-step estimate: 0.4 h / (c_max (1 + 1.2 alpha) + 2.4 beta v_max) at the current state.

        About twice the usual CFL safety of 0.2-0.3 (the sound and viscous conditions of Monaghan
        1992), so a fixed dt above it is refused by ``sphwarp run`` unless ``--unsafe-dt``.
        """
        c = self.config
        self._reduce.zero_()
        b = self.state
        wp.launch(
            self._signal, self.n, inputs=[b.v, b.rho, c.rho0, c.c0, c.gamma, self._reduce], device=self.device
        )
        cmax, vmax, _ = (float(r) for r in self._reduce.numpy())
        return 0.4 * self.h / (cmax * (1.0 + 1.2 * c.alpha) + 2.4 * c.beta * vmax)

    def memory_bytes(self) -> dict:
        """Device bytes held by this simulation: state and work arrays (with the half lists' rows of
        shares), neighbour list, hash grid."""
        b, nl = self.state, self.nlist
        arrays = [v for v in vars(b).values() if isinstance(v, wp.array)]
        state = sum(a.capacity for a in arrays) + sum(a.capacity for a in self._parts)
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
        """Everything needed to continue this run bit for bit: device arrays (slot order) and scalars."""
        b, nl = self.state, self.nlist
        arrays = {"x": b.x, "xc": b.xc, "v": b.v, "rho": b.rho, "m": b.m, "perm": b.perm}
        if b.solid:
            arrays["S"] = b.S
        if self.derivatives_valid:
            arrays.update(F0=b.F0, D0=b.D0, W0=b.W0)
            if b.solid:
                arrays["dS0"] = b.dS0
        if nl.valid:
            arrays.update(nl_counts=nl.counts, nl_nbrs=nl.nbrs, nl_x_ref=nl.x_ref)
        scalars = {
            "t": self.t,
            "step_count": self.step_count,
            "dp": self.dp,
            "h": self.h,
            "eps": self.eps,
            "derivatives_valid": self.derivatives_valid,
            "nl_valid": nl.valid,
            "nl_radius": nl.radius,
            "nl_capacity": nl.capacity,
            "nl_builds": nl.builds,
        }
        out = {k: a.numpy().copy() for k, a in arrays.items()}  # on the CPU numpy() is a view
        if self.rigid is not None:
            out.update({"rigid_" + k: a for k, a in self.rigid.state().items()})
        return out, scalars

    def restore(self, arrays: dict, scalars: dict) -> None:
        """Load a :meth:`snapshot` (of a simulation of the same config)."""
        b, nl = self.state, self.nlist
        if arrays["x"].shape[0] != self.n:
            raise ValueError(f"snapshot has {arrays['x'].shape[0]} particles, this simulation {self.n}")
        for name in ("x", "v", "rho", "m", "perm") + (("S",) if b.solid else ()):
            getattr(b, name).assign(arrays[name])
        if "xc" in arrays:  # checkpoints before the compensated drift have none: 0
            b.xc.assign(arrays["xc"])
        else:
            b.xc.zero_()
        self.derivatives_valid = bool(scalars["derivatives_valid"])
        if self.derivatives_valid:
            b.F0.assign(arrays["F0"])
            b.D0.assign(arrays["D0"])
            b.W0.assign(arrays["W0"])
            if b.solid:
                b.dS0.assign(arrays["dS0"])
        nl.valid = bool(scalars["nl_valid"])
        if nl.valid:
            nl.capacity = int(scalars["nl_capacity"])
            nl.nbrs = wp.array(arrays["nl_nbrs"], dtype=int, device=self.device)
            nl.counts = wp.array(arrays["nl_counts"], dtype=int, device=self.device)
            nl.x_ref = wp.array(arrays["nl_x_ref"], dtype=wp.vec3, device=self.device)
            nl.radius = float(scalars["nl_radius"])
        nl.builds = int(scalars["nl_builds"])
        if self.rigid is not None:
            self.rigid.load({k: arrays["rigid_" + k] for k in ("q", "u", "A0")})
        if self.initial.boundary:
            update_body_maps(b.perm, self._codes, b.kind, self.rigid)
        self.t = float(scalars["t"])
        self.step_count = int(scalars["step_count"])
        self.dp = float(scalars["dp"])
        self.h = float(scalars["h"])
        self.eps = float(scalars["eps"])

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
                callback(self)
                last_cb = self.step_count
            if progress:
                progress(self, frac)
        if callback and last_cb != self.step_count:
            callback(self)


@wp.kernel
def _health(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    rho: wp.array(dtype=float),
    rho_lo: float,
    rho_hi: float,
    vmax: float,
    lo: wp.vec3,
    hi: wp.vec3,
    bad: wp.array(dtype=int),
):
    i = wp.tid()
    xi = x[i]
    vi = v[i]
    r = rho[i]
    if not (wp.isfinite(xi) and wp.isfinite(vi) and wp.isfinite(r)):
        wp.atomic_min(bad, 0, i)
    elif wp.length(vi) > vmax:
        wp.atomic_min(bad, 1, i)
    elif r < rho_lo or r > rho_hi:
        wp.atomic_min(bad, 2, i)
    elif wp.min(xi - lo) < 0.0 or wp.max(xi - hi) > 0.0:
        wp.atomic_min(bad, 3, i)


@wp.kernel
def _health_stress(S: wp.array(dtype=wp.mat33), bad: wp.array(dtype=int)):
    i = wp.tid()
    if not wp.isfinite(S[i]):
        wp.atomic_min(bad, 4, i)


@wp.kernel
def _gather(grid: wp.uint64, src: wp.array(dtype=Any), dst: wp.array(dtype=Any)):
    i = wp.tid()
    dst[i] = src[wp.hash_grid_point_id(grid, i)]


@wp.kernel
def _extent_and_volume(
    x: wp.array(dtype=wp.vec3),
    m: wp.array(dtype=float),
    rho: wp.array(dtype=float),
    out: wp.array(dtype=float),
):
    i = wp.tid()
    wp.atomic_min(out, 0, x[i][0])
    wp.atomic_max(out, 1, x[i][0])
    wp.atomic_add(out, 2, m[i] / rho[i])
