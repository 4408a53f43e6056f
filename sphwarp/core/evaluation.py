"""One evaluation of the right-hand side at a state: neighbours, then the passes of
:mod:`sphwarp.core.passes` in order, then the rigid bodies' accelerations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from sphwarp.core.graphs import REBUILDS
from sphwarp.core.kernels import kernel, kernel_norm, shape_dim
from sphwarp.core.neighbors import NeighborList
from sphwarp.core.passes import (
    Derivatives,
    Features,
    HalfListRows,
    PairParams,
    Split,
    UncapturableError,
    eos_kernel,
    extent_and_volume,
    finish_kernel,
    fluid_rhs_kernel,
    launch_eos,
    launch_pairs,
    launch_solid,
    material,
    no_rows,
    signal_kernel,
    solid_finish_kernel,
    solid_stress_kernel,
)
from sphwarp.core.rigid import RigidBodies
from sphwarp.core.state import DeviceState
from sphwarp.core.walls import launch_wall_pressure, wall_kernels


@dataclass(frozen=True)
class Physics:
    """The constants of a scene that the right-hand side uses (taken from its validated config)."""

    dim: int
    eos: str  # "tait" (2.2) or "linear" (4.1)
    rho0: float
    c0: float
    gamma: float
    alpha: float  # viscosity (2.4)
    beta: float
    visc_all_pairs: bool
    n: float  # exponent of f_ab^n (2.6)
    pos_rule: bool  # the 0.01 rule (2.9)
    xsph: bool
    xsph_eps: float
    xsph_bodies: str  # XSPH (4.14) from all neighbours, the own body's, or those approaching (Features)
    g: tuple[float, ...]
    solid: bool
    mu: float  # shear modulus (4.8)
    verlet: bool  # neighbours from a Verlet list (else hash-grid queries)
    boundary: bool  # walls or rigid bodies of boundary particles
    h_over_dp: float
    follow: bool  # h follows the mean spacing (the 1D expansion)
    kernel: str = "cubic_spline"  # the smoothing kernel (sphwarp.core.kernels)
    tic: bool = False  # tensile instability control (docs/remedies.md (R6))
    wall_pressure: bool = False  # wall = "adami": fixed walls' pressure from the fluid (core.walls)
    body_pressure: bool = False  # body_wall = "adami": the rigid bodies' too, with their acceleration
    # elastic solids: "updated" (the paper's) or "total_lagrangian" (sphwarp.core.total_lagrangian)
    solid_formulation: str = "updated"

    @property
    def wall_targets(self) -> tuple[bool, bool]:
        """(fixed walls, rigid bodies): which boundaries take their pressure from the fluid."""
        return self.wall_pressure, self.body_pressure

    def features(self, eps: float, half: bool) -> Features:
        """The terms to compile at the artificial-pressure ``eps`` (a term whose coefficients are
        all zero is not computed).  ``half``: each pair once, from a half Verlet list (fluids and
        solids; the grid-query path always gathers)."""
        return Features(
            viscosity=self.alpha > 0.0 or self.beta > 0.0,
            visc_all_pairs=self.visc_all_pairs,
            artificial_pressure=eps > 0.0 or self.pos_rule,
            xsph=self.xsph,
            xsph_bodies=self.xsph_bodies if self.xsph else "all",
            body_force=any(gk != 0.0 for gk in self.g),
            n_int=int(self.n) if float(self.n).is_integer() and 1 <= self.n <= 16 else 0,
            verlet=self.verlet,
            solid=self.solid,
            dim=self.dim if self.solid else shape_dim(self.kernel, self.dim),
            kernel=self.kernel,
            tic=self.tic,
            boundary=self.boundary,
            half=half and self.verlet,
            frozen=self.wall_targets if self.boundary else (False, False),
        )


class RightHandSide:
    """dv/dt, d rho/dt, the XSPH correction (and dS/dt, the rigid bodies' accelerations) at a state.

    Holds what changes between evaluations: the neighbour list, the artificial-pressure ``eps``,
    and h and dp (which follow the mean spacing in ``follow`` mode).
    """

    def __init__(
        self,
        phys: Physics,
        state: DeviceState,
        rigid: RigidBodies | None,
        x0: np.ndarray,
        h: float,
        dp: float,
        eps: float,
        threads: int | None = None,
        half_lists: bool | None = None,
        block_dim: int = 256,
    ):
        self.phys = phys
        self.state = state
        self.rigid = rigid
        self.device = state.device
        self.h, self.dp, self.eps = float(h), float(dp), float(eps)
        self.split = Split(state.n, self.device, threads, block_dim)
        # each pair once (half Verlet lists): the CPU's default, not a GPU's
        self.half_lists = self.device.is_cpu if half_lists is None else bool(half_lists)
        # pair passes launched before the list check's answer (evaluate); pays where launches are async
        self.speculate = self.device.is_cuda
        # while a block of steps is recorded into a graph: the block's status array
        # (sphwarp.core.graphs), where list rebuilds are counted; no host reads then
        self.capturing: wp.array | None = None
        # whether such a block may rebuild the list itself (StepGraphs.grid_in_graph, set with
        # capturing); if not, a moved flag stops the block and the step is redone plainly
        self.rebuild_in_block = True
        self._body_a = rigid.A0 if rigid is not None else None  # see evaluate
        self.mat = material(phys.rho0, phys.c0, phys.gamma)
        self.g = wp.vec3(*(list(phys.g) + [0.0] * (3 - phys.dim)))
        self._eos = eos_kernel(phys.eos, phys.boundary)
        self._signal = signal_kernel(phys.eos)
        self._reduce = wp.zeros(3, dtype=float, device=self.device)
        pad = 4.0 * h
        lo, hi = x0.min(axis=0) - pad, x0.max(axis=0) + pad
        half = self.features.half
        self.nlist = NeighborList(phys.dim, lo, hi, 2.0 * h, state.n, self.device, half=half)
        # half lists: each CPU thread sums pair shares into its own row
        self.rows = (
            HalfListRows(self.split.threads, state.n, phys.xsph, self.device, solid=phys.solid)
            if half
            else no_rows(self.device)
        )
        # the total-Lagrangian solid's passes (sphwarp.core.total_lagrangian), set by the simulation
        self.tl = None

    def close(self) -> None:
        self.split.close()

    @property
    def features(self) -> Features:
        return self.features_at(self.eps)

    def features_at(self, eps: float) -> Features:
        """The kernel variant run at the artificial-pressure ``eps``."""
        return self.phys.features(eps, self.half_lists)

    def kernels(self, eps: float) -> list:
        """Every kernel an evaluation at ``eps`` launches (to compile them ahead)."""
        f = self.features_at(eps)
        if self.tl is not None:
            return [self._eos, self._signal] + self.tl.kernels()
        out = [self._eos, self._signal, fluid_rhs_kernel(f)]
        if any(self.phys.wall_targets):
            out += wall_kernels(f.verlet, f.half, self.phys.eos, *self.phys.wall_targets)
        if f.half:
            out.append(finish_kernel(f))
        if f.solid:
            out.append(solid_stress_kernel(f))
            if f.half:
                out.append(solid_finish_kernel(f))
        return out

    def params(self) -> PairParams:
        p, h = self.phys, self.h
        prm = PairParams()
        prm.h, prm.norm = h, kernel_norm(p.dim, h, p.kernel)
        prm.inv_w_dp = 1.0 / float(kernel(p.kernel, p.dim).w_np(self.dp, h))
        prm.eps, prm.n, prm.pos_rule = self.eps, p.n, int(p.pos_rule)
        prm.alpha, prm.beta, prm.xsph_eps, prm.g = p.alpha, p.beta, p.xsph_eps, self.g
        return prm

    # -- the evaluation ------------------------------------------------------------------------------
    def evaluate(self, x, v, rho, F, D, W, S=None, dS=None, A=None) -> None:
        """F = dv/dt, D = d rho/dt and W = XSPH correction at the state (x, v, rho).

        Solids: also dS = dS/dt (4.8) at the stress S, from a first pass over the neighbours.
        Rigid bodies: their particles are first put on the bodies' current pose, and A (default
        the bodies' predicted-state accelerations) gets (F/M + g, tau/I) from the pair loop.
        """
        if self.rigid is not None:
            self.rigid.pose(x, v)
        if self.phys.follow:
            self.follow_expansion(x, rho)
        if self.tl is not None:  # its neighbours are the reference's: no list of the current positions
            self.eos(rho, x)
            self.tl.evaluate(x, v, F, D, dS)
            return
        nl, support = self.nlist, 2.0 * self.h
        limit2 = None
        if not self.phys.verlet:
            nl.grid.build(x, support)
        else:
            limit2 = nl.tolerance2(support)
            if limit2 is None:
                if self.capturing is not None:
                    raise UncapturableError("the list must be valid when a block is recorded")
                nl.rebuild(x, support)
        self.eos(rho, x, limit2)  # also checks the list, when it was not just built
        # Inside a captured block the device decides: the rebuild sits under a conditional node
        # (or, where a graph cannot build a grid there, the flag stops the block: close_step).
        # Otherwise, on a GPU the pair passes are launched before the check's answer arrives (so
        # the device does not wait for the host); if a particle has moved too far, the list is
        # rebuilt and they run again, overwriting every output.  The CPU reads the answer first.
        checked, in_block = limit2 is not None, self.capturing is not None
        if checked and in_block:
            if self.rebuild_in_block:
                nl.rebuild_if_moved(x, support, self.capturing, REBUILDS)
        elif checked:
            nl.request()
            if not self.speculate and nl.moved():
                nl.rebuild(x, support)
        out_a = None
        if self.rigid is not None:
            out_a = self.rigid.A if A is None else A
            # the bodies' latest evaluated accelerations: the other of (A0, A) than this one's
            self._body_a = self.rigid.A0 if out_a is self.rigid.A else self.rigid.A
        self.pair_passes(x, v, F, D, W, S, dS)
        if checked and not in_block and self.speculate and nl.moved():
            nl.rebuild(x, support)
            self.pair_passes(x, v, F, D, W, S, dS)
        if self.rigid is not None:
            self.rigid.accelerations(x, self.state.m, F, out_a)

    def eos(self, rho: wp.array, x: wp.array, limit2: float | None = None) -> None:
        """The EOS pass into ``state.p`` and ``state.aux``; with ``limit2``, also the Verlet list's
        displacement check at ``x``."""
        nl = self.nlist
        check = -1.0 if limit2 is None else limit2
        launch_eos(self.split, self._eos, self.state, self.mat, rho, x, nl.x_ref, check, nl.moved_flag)

    def pair_passes(self, x, v, F, D, W, S=None, dS=None) -> None:
        """The stress pass (solids) and the pair pass, with the EOS pass already done at this state."""
        f, prm, nb = self.features, self.params(), self.nlist.neighbours(x, self.state.kind)
        # the passes' work for the thread rule (Split): the list's pairs; grid queries visit the
        # 3^D cells, some 4x the pairs within 2h of a 2D particle (counted as 30)
        entries = self.nlist.entries if f.verlet else 30 * self.state.n
        targets = self.phys.wall_targets
        if any(targets):
            r = self.rigid
            bodies = (r.q, r.u, self._body_a) if targets[1] else None
            args = (self.state, prm, self.mat, self.rows, entries, bodies)
            launch_wall_pressure(self.split, f.verlet, f.half, self.phys.eos, targets, nb, *args)
        if f.solid:
            launch_solid(self.split, f, nb, self.state, v, S, dS, prm, self.phys.mu, self.rows, entries)
        out = Derivatives()
        out.dvdt, out.drhodt, out.dxsph = F, D, W
        launch_pairs(self.split, f, nb, self.state, v, prm, self.rows, out, entries)

    # -- reductions ------------------------------------------------------------------------------------
    def max_signal(self) -> tuple[float, float]:
        """(max c_s, max |v|) at the current state, for the time-step rules."""
        cmax, vmax, _ = (float(r) for r in self.launch_signal().numpy())
        return cmax, vmax

    def launch_signal(self) -> wp.array:
        """The device pass of :meth:`max_signal`: its answer (c_max, v_max, -) stays on the device."""
        self._reduce.zero_()
        s = self.state
        wp.launch(self._signal, s.n, inputs=[s.v, s.rho, self.mat, self._reduce], device=self.device)
        return self._reduce

    def follow_expansion(self, x: wp.array, rho: wp.array) -> None:
        """One global h = h_over_dp x the current mean spacing, dp in W(dp) = that spacing.

        The mean spacing is, in 1D, the mean gap between neighbours, (x_max - x_min) / (N - 1); in
        2D/3D, (mean m/rho)^(1/D).  The 1D extent is unaffected by clumping (the mean of m/rho
        rises where particles pair up, shrinking h).  Both lag the interior a little: the free
        edges of the expanding chain trail the exact motion (by ~12% of the extent at t = 5), so
        the interior runs at h ~ 1.3-1.4 of its own spacing late in the expansion.
        """
        n, dim = self.state.n, self.phys.dim
        self._reduce.assign(np.array([np.inf, -np.inf, 0.0], dtype=np.float32))
        wp.launch(extent_and_volume, n, inputs=[x, self.state.m, rho, self._reduce], device=self.device)
        lo, hi, vol = (float(r) for r in self._reduce.numpy())
        self.dp = (hi - lo) / (n - 1) if dim == 1 else (vol / n) ** (1.0 / dim)
        self.h = self.phys.h_over_dp * self.dp
