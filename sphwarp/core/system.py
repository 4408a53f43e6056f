"""What the integrators advance: the particles' device state, the scene's rigid bodies, and the
right-hand side at the current state (:class:`sphwarp.core.integrators.System`)."""

from __future__ import annotations

from sphwarp.core.evaluation import RightHandSide
from sphwarp.core.rigid import RigidBodies
from sphwarp.core.state import DeviceState, Motion


class ParticleSystem:
    """The particles, their rigid bodies (or None) and their right-hand side, as one system."""

    def __init__(self, state: DeviceState, rigid: RigidBodies | None, rhs: RightHandSide):
        self.state = state
        self.rigid = rigid
        self.rhs = rhs

    def motions(self) -> list[Motion]:
        """What the integrators move: the particles, then the rigid bodies if any."""
        out = [self.state.particle_motion()]
        if self.rigid is not None:
            r = self.rigid
            out.append(Motion(r.q, r.q0, None, None, r.u, r.u0, r.A0, r.A, None, None))
        return out

    def density_like(self) -> list[tuple]:
        return self.state.density_like()

    def swap_start(self) -> None:
        """The state becomes the step's start state (particles and bodies)."""
        self.state.swap_start()
        if self.rigid is not None:
            self.rigid.swap_start()

    def swap_derivatives(self) -> None:
        """The predicted-state derivatives become the next step's start ones (particles and bodies)."""
        self.state.swap_derivatives()
        if self.rigid is not None:
            self.rigid.swap()

    def evaluate(self, start: bool) -> None:
        """The right-hand side at the current state into the start-of-step (F0, D0, W0, dS0, rigid
        A0) or the predicted-state (F, D, W, dS, rigid A) derivatives."""
        s = self.state
        A = None if self.rigid is None else (self.rigid.A0 if start else self.rigid.A)
        if start:
            self.rhs.evaluate(s.x, s.v, s.rho, s.F0, s.D0, s.W0, s.S, s.dS0, A=A)
        else:
            self.rhs.evaluate(s.x, s.v, s.rho, s.F, s.D, s.W, s.S, s.dS, A=A)

    def place_rigid(self) -> None:
        """Put the rigid particles on their bodies (after a step moved them as if free)."""
        if self.rigid is not None:
            self.rigid.pose(self.state.x, self.state.v)

    def restore_start(self) -> None:
        """Back to the start of the last step (particles and bodies)."""
        self.state.restore_start()
        if self.rigid is not None:
            self.rigid.restore_start()
            self.rigid.pose(self.state.x, self.state.v)
