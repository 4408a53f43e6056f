"""Rigid bodies made of boundary particles, coupled both ways to the fluid (paper section 5; docs/paper.md).

A body's particles interact with the fluid (and with the walls) like the dynamic boundary
particles of the tank (:mod:`sphwarp.core.passes`): the pair loop gives each of them the acceleration
``a_j`` the fluid exerts on it, which by the symmetry of (2.1) is minus the fluid's reaction.
The body then moves by Newton-Euler in 2D (Monaghan, Kos & Issa 2003; Monaghan 2005 section 6)::

    M dV/dt = sum_j m_j a_j + M g,        I d omega/dt = sum_j (r_j - X) x m_j a_j,

(a degree of freedom can be held, like a box in guide rails), and its particles are placed
rigidly on it, r_j = X + R(theta) r_j0, v_j = V + omega x (r_j - X).
M and I are the body's own (from its size and weight), not the sum of the particles' SPH masses.

The generalised coordinates q = (X, Y, theta), velocities u = (V_x, V_y, omega) and accelerations
A = (F/M + g, tau/I) are float64 device arrays (float64 keeps a free fall exact to round-off), so
a step never waits for the host.  The integrators advance them with the same lines as the
particles (:meth:`sphwarp.core.system.ParticleSystem.motions`).  Sums run over each body's
particles in a fixed order in one thread, so results are deterministic on every device.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from sphwarp.core.particles import RIGID, Particles

wp.set_module_options({"enable_backward": False})


@wp.kernel
def _index_maps(
    perm: wp.array(dtype=int),
    codes: wp.array(dtype=int),
    first_rigid: int,
    kind: wp.array(dtype=int),
    slot: wp.array(dtype=int),
):
    """kind[k] = body code of the particle in slot k; slot[j] = slot of rigid particle j."""
    k = wp.tid()
    i = perm[k]
    c = codes[i]
    kind[k] = c
    if c >= RIGID:
        slot[i - first_rigid] = k


@wp.kernel
def _pose(
    slot: wp.array(dtype=int),
    owner: wp.array(dtype=int),
    r0: wp.array(dtype=wp.vec3d),
    q: wp.array(dtype=wp.vec3d),
    u: wp.array(dtype=wp.vec3d),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """Place rigid particle j on its body: r = X + R(theta) r0, v = V + omega x (r - X)."""
    j = wp.tid()
    b = owner[j]
    qb = q[b]
    ub = u[b]
    c = wp.cos(qb[2])
    s = wp.sin(qb[2])
    rj = r0[j]
    rx = c * rj[0] - s * rj[1]
    ry = s * rj[0] + c * rj[1]
    k = slot[j]
    x[k] = wp.vec3(wp.float32(qb[0] + rx), wp.float32(qb[1] + ry), 0.0)
    v[k] = wp.vec3(wp.float32(ub[0] - ub[2] * ry), wp.float32(ub[1] + ub[2] * rx), 0.0)


@wp.kernel
def _accelerations(
    start: wp.array(dtype=int),
    slot: wp.array(dtype=int),
    x: wp.array(dtype=wp.vec3),
    m: wp.array(dtype=float),
    acc: wp.array(dtype=wp.vec3),
    q: wp.array(dtype=wp.vec3d),
    mass: wp.array(dtype=wp.float64),
    inertia: wp.array(dtype=wp.float64),
    g: wp.vec3d,
    free: wp.array(dtype=wp.vec3d),
    out: wp.array(dtype=wp.vec3d),
):
    """out[b] = (F_x / M + g_x, F_y / M + g_y, tau / I), zero on a held degree of freedom: from
    the fluid's (and walls') force F and torque tau on body b.

    One block of threads per body (``wp.launch_tiled``): each thread sums every block_dim-th of
    the body's particles, the block adds the threads' sums (a fixed tree: the same bits every
    run).  One thread per block (the CPU's) is the plain loop over the body's particles."""
    b, lane = wp.tid()
    qb = q[b]
    fx = wp.float64(0.0)
    fy = wp.float64(0.0)
    tau = wp.float64(0.0)
    for j in range(start[b] + lane, start[b + 1], wp.block_dim()):
        k = slot[j]
        f = m[k] * acc[k]
        gx = wp.float64(f[0])
        gy = wp.float64(f[1])
        rx = wp.float64(x[k][0]) - qb[0]
        ry = wp.float64(x[k][1]) - qb[1]
        fx += gx
        fy += gy
        tau += rx * gy - ry * gx
    fx = wp.tile_sum(wp.tile(fx))[0]
    fy = wp.tile_sum(wp.tile(fy))[0]
    tau = wp.tile_sum(wp.tile(tau))[0]
    if lane == 0:
        a = wp.vec3d(fx / mass[b] + g[0], fy / mass[b] + g[1], tau / inertia[b])
        out[b] = wp.cw_mul(a, free[b])


def box_bottom(y, angle, half_size) -> np.ndarray:
    """Lowest point of a box centred at height y, tilted by angle, of half extents (hx, hy):
    y - hy |cos angle| - hx |sin angle| (arrays broadcast)."""
    hx, hy = half_size[..., 0], half_size[..., 1]
    return y - hy * np.abs(np.cos(angle)) - hx * np.abs(np.sin(angle))


def update_body_maps(perm: wp.array, codes: wp.array, kind: wp.array, rigid: RigidBodies | None) -> None:
    """After a reorder: the body code of every slot, and the slot of every rigid particle."""
    slot = rigid.slot if rigid is not None else kind  # no rigid particle: never written
    first = rigid.first if rigid is not None else perm.shape[0]
    wp.launch(_index_maps, perm.shape[0], inputs=[perm, codes, first, kind, slot], device=perm.device)


class RigidBodies:
    """The rigid bodies of a scene: their state q, u, A (float64, on the device) and the maps to
    their particles."""

    def __init__(self, p: Particles, g, device):
        if p.dim != 2:
            raise ValueError("rigid bodies are implemented in 2D only")
        bodies = p.rigid
        self.device = device
        self.count = len(bodies)
        mass = np.array([b.mass for b in bodies], dtype=np.float64)
        inertia = np.array([b.inertia for b in bodies], dtype=np.float64)
        self.g = wp.vec3d(float(g[0]), float(g[1]), 0.0)
        self.half_size = np.array([b.half_size for b in bodies], dtype=np.float64)
        free = np.array([b.dofs for b in bodies], dtype=np.float64)
        self.first = bodies[0].first
        n_rigid = sum(b.count for b in bodies)
        if bodies[-1].first + bodies[-1].count != p.n:
            raise ValueError("rigid-body particles must come last")
        self.q_init = np.array([[*b.centre, b.angle] for b in bodies], dtype=np.float64)
        self.u_init = np.array(
            [[*(b.v if b.v is not None else (0.0, 0.0)), b.omega] for b in bodies], dtype=np.float64
        )
        r0 = np.zeros((n_rigid, 3))
        owner = np.zeros(n_rigid, dtype=np.int32)
        start = [0]
        for k, b in enumerate(bodies):
            lo, hi = b.first - self.first, b.first - self.first + b.count
            if lo != start[-1]:
                raise ValueError("rigid-body particle ranges must be contiguous, in body order")
            d = p.x[b.first : b.first + b.count] - np.asarray(b.centre)
            c, s = np.cos(b.angle), np.sin(b.angle)
            r0[lo:hi, 0] = c * d[:, 0] + s * d[:, 1]  # into the body frame: R(-theta) d
            r0[lo:hi, 1] = -s * d[:, 0] + c * d[:, 1]
            owner[lo:hi] = k
            start.append(hi)
        self.r0 = wp.array(r0, dtype=wp.vec3d, device=device)
        self.owner = wp.array(owner, dtype=int, device=device)
        self.start = wp.array(np.array(start, dtype=np.int32), dtype=int, device=device)
        self.slot = wp.zeros(n_rigid, dtype=int, device=device)
        self.mass = wp.array(mass, dtype=wp.float64, device=device)
        self.inertia = wp.array(inertia, dtype=wp.float64, device=device)
        self.free = wp.array(free, dtype=wp.vec3d, device=device)

        def vec():
            return wp.zeros(self.count, dtype=wp.vec3d, device=device)

        self.q, self.u, self.q0, self.u0, self.A0, self.A = (vec() for _ in range(6))
        self.reset()

    def reset(self) -> None:
        self.q.assign(self.q_init)
        self.u.assign(self.u_init)
        self.A0.zero_()
        self.A.zero_()

    def pose(self, x: wp.array, v: wp.array) -> None:
        """Put every rigid particle on its body at the current q, u."""
        inputs = [self.slot, self.owner, self.r0, self.q, self.u, x, v]
        wp.launch(_pose, self.slot.shape[0], inputs=inputs, device=self.device)

    def accelerations(self, x: wp.array, m: wp.array, acc: wp.array, out: wp.array) -> None:
        """out = (F/M + g, tau/I) per body from the particles' pair accelerations ``acc``, with the
        lever arms from the current pose (which ``RightHandSide.evaluate`` puts the particles on first)."""
        inputs = [self.start, self.slot, x, m, acc, self.q, self.mass, self.inertia, self.g, self.free, out]
        # a GPU's block per body: the sum over its few hundred particles was one thread's serial
        # loop (59 us of a small scene's step on an H100)
        block = 1 if self.device.is_cpu else 128
        wp.launch_tiled(_accelerations, dim=[self.count], inputs=inputs, block_dim=block, device=self.device)

    def swap(self) -> None:
        self.A0, self.A = self.A, self.A0

    def swap_start(self) -> None:
        self.q0, self.q = self.q, self.q0
        self.u0, self.u = self.u, self.u0

    def restore_start(self) -> None:
        """Back to the step's start (q0, u0)."""
        wp.copy(self.q, self.q0)
        wp.copy(self.u, self.u0)

    def coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, u) on the host: (B, 3) float64 each, (X, Y, theta) and (V_x, V_y, omega)."""
        return self.q.numpy().astype(np.float64), self.u.numpy().astype(np.float64)

    def bottom(self) -> np.ndarray:
        """Lowest point of each (box-shaped) body (:func:`box_bottom`)."""
        q = self.q.numpy()
        return box_bottom(q[:, 1], q[:, 2], self.half_size)

    def state(self) -> dict:
        """q, u and both accelerations (A: the latest, which the moving walls' pass reads)."""
        return {k: getattr(self, k).numpy().copy() for k in ("q", "u", "A0", "A")}

    def load(self, d: dict) -> None:
        """The arrays of :meth:`state`; A absent (an older checkpoint): 0."""
        for k in ("q", "u", "A0", "A"):
            getattr(self, k).assign(np.asarray(d.get(k, np.zeros((self.count, 3))), dtype=np.float64))
