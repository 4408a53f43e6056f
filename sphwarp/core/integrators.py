"""Time integrators (paper Appendix (A1)-(A8) and the two variants of section 4).

Each integrator advances a :class:`System` by one step of ``dt``, leaving the step's start state
in ``x0, v0, rho0`` (for a rollback after a blow-up), using only ``system.evaluate`` (the
right-hand side), the linear-combination kernel :func:`lincomb` and the drift :func:`move`
(compensated summation of the positions), so the algorithms read like the paper's equations.
Every field "integrated like rho" (rho, and the deviatoric stress S of a solid; paper section 4)
is advanced by the same lines, over ``system.density_like()``, and every set of moving things
(the particles, and a scene's rigid bodies by their generalised coordinates) by the same lines
over ``system.motions()``.  Drift velocities are the XSPH ones (4.14) where the scene enables
XSPH (``move`` adds the correction), else the velocity itself.

``step(system, dt, valid)`` takes whether the start-of-step derivatives (F0, D0, ...) already
hold the right-hand side at the current state, and returns whether they do after the step.
"""

from functools import cache
from typing import Protocol

import warp as wp

wp.set_module_options({"enable_backward": False})


class DeviceDt:
    """A time step held on the device, in ``clock[index]`` (float64), written there by a kernel
    of the same captured step (the CFL rule): the integrators' lines multiply it like a number,
    ``0.5 * dt * dt``, building a :class:`Coefficient`."""

    def __init__(self, clock: wp.array, index: int):
        self.clock, self.index = clock, index

    def __mul__(self, other):
        return Coefficient(self.clock, self.index, float(other), 1) if _number(other) else NotImplemented

    __rmul__ = __mul__


class Coefficient:
    """``scale * dt**power`` with dt on the device (:class:`DeviceDt`)."""

    def __init__(self, clock: wp.array, index: int, scale: float, power: int):
        self.clock, self.index, self.scale, self.power = clock, index, scale, power

    def __mul__(self, other):
        if isinstance(other, DeviceDt):
            return Coefficient(self.clock, self.index, self.scale, self.power + 1)
        return (
            Coefficient(self.clock, self.index, self.scale * float(other), self.power)
            if _number(other)
            else NotImplemented
        )

    __rmul__ = __mul__


def _number(x) -> bool:
    return isinstance(x, (int, float))


@wp.struct
class Coef:
    """A kernel's coefficient: ``scale * clock[index]**power`` in float64 (``power`` 0: the
    constant ``scale``).  So a step with dt on the device and one with dt from the host compute
    the same coefficient, rounded once to the arrays' precision."""

    scale: wp.float64
    power: int
    index: int


@wp.func
def coef_value(k: Coef, clock: wp.array(dtype=wp.float64)):
    c = k.scale
    for _ in range(k.power):
        c = c * clock[k.index]
    return c


def _coef(c, clock: wp.array | None) -> tuple[Coef, wp.array | None]:
    """A host number or a device-dt :class:`Coefficient` as the kernels take it."""
    k = Coef()
    if isinstance(c, DeviceDt):
        c = Coefficient(c.clock, c.index, 1.0, 1)
    if isinstance(c, Coefficient):
        k.scale, k.power, k.index = c.scale, c.power, c.index
        return k, c.clock
    k.scale, k.power, k.index = float(c), 0, 0
    return k, clock


@cache
def _lincomb_kernel(dtype):
    """out = a + cb b + cc c for arrays of ``dtype``: one concrete kernel per type, not one generic
    kernel (Warp 1.19's CPU graph capture replays a generic kernel's overloads with one of them).
    The annotations must name ``dtype`` when the kernel is defined: this module therefore has no
    ``from __future__ import annotations``.  The coefficients are float32 for float32 arrays and
    float64 for the rigid bodies' float64 coordinates."""
    wide = dtype == wp.vec3d

    @wp.kernel(module="unique", enable_backward=False)
    def lincomb_kernel(
        out: wp.array(dtype=dtype),
        a: wp.array(dtype=dtype),
        b: wp.array(dtype=dtype),
        kb: Coef,
        c: wp.array(dtype=dtype),
        kc: Coef,
        clock: wp.array(dtype=wp.float64),
    ):
        i = wp.tid()
        if wp.static(wide):
            out[i] = a[i] + coef_value(kb, clock) * b[i] + coef_value(kc, clock) * c[i]
        else:
            cb = wp.float32(coef_value(kb, clock))
            cc = wp.float32(coef_value(kc, clock))
            out[i] = a[i] + cb * b[i] + cc * c[i]

    return lincomb_kernel


@wp.func
def _two_sum(a: wp.vec3, b: wp.vec3):
    """a + b rounded, and its exact rounding error (Knuth's TwoSum, componentwise)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _drift_kernel(xsph: bool):
    """The compensated drift kernel, with or without the XSPH velocity correction dv (4.14)."""

    @wp.kernel(module="unique", enable_backward=False)
    def drift(
        out: wp.array(dtype=wp.vec3),
        out_c: wp.array(dtype=wp.vec3),
        x: wp.array(dtype=wp.vec3),
        x_c: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        dv: wp.array(dtype=wp.vec3),
        kv: Coef,
        f: wp.array(dtype=wp.vec3),
        kf: Coef,
        clock: wp.array(dtype=wp.float64),
    ):
        i = wp.tid()
        w = v[i]
        if wp.static(xsph):
            w = w + dv[i]
        cv = wp.float32(coef_value(kv, clock))
        cf = wp.float32(coef_value(kf, clock))
        s, e = _two_sum(x[i], cv * w + cf * f[i] + x_c[i])
        out[i] = s
        out_c[i] = e

    return drift


_DRIFT = {False: _drift_kernel(False), True: _drift_kernel(True)}


def _launch_combination(kernel, out, arrays_and_coefs: list) -> None:
    """Launch ``kernel`` over ``out`` with arrays and coefficients in order (each coefficient a
    host number or a device-dt one), then the clock they read (one per launch)."""
    # (no device-dt coefficient: a null array, never read; no allocation, which a CUDA graph's
    # conditional body could not hold)
    clock = None
    inputs = []
    for item in arrays_and_coefs:
        if isinstance(item, wp.array) or item is None:
            inputs.append(item)
        else:
            k, clock = _coef(item, clock)  # (a device-dt coefficient names the clock to pass)
            inputs.append(k)
    wp.launch(kernel, dim=out.shape[0], inputs=[*inputs, clock], device=out.device)


def lincomb(out, a, b, cb, c, cc) -> None:
    """out = a + cb * b + cc * c, elementwise (``out`` may alias ``a``); the coefficients host
    numbers or device-dt ones (:class:`DeviceDt`)."""
    _launch_combination(_lincomb_kernel(out.dtype), out, [out, a, b, cb, c, cc])


def move(out, out_c, x, x_c, v, dv, cv, f, cf) -> None:
    """out = x + cv (v + dv) + cf f: a drift with velocity v plus the XSPH correction dv (or None).

    Compensated (Kahan) summation: a position is the float32 pair (x, x_c), x_c holding the
    rounding error of x, so an increment far smaller than x is not lost to round-off step after
    step (the 1D expansion at dp = 0.00625, dt = 0.05 dp: |x| / dp ~ 1700 and 7232 steps; plain
    float32 sums pair the chain up, velocity error 12 %; README, `bench accuracy`).  The pair loop
    reads x alone.
    ``out``/``out_c`` may alias ``x``/``x_c``.  The rigid bodies' float64 coordinates need no
    compensation (``out_c``, ``x_c`` None): a plain float64 combination.
    """
    if out_c is None:
        lincomb(out, x, v, cv, f, cf)
        return
    _launch_combination(
        _DRIFT[dv is not None], out, [out, out_c, x, x_c, v, v if dv is None else dv, cv, f, cf]
    )


class System(Protocol):
    """What an integrator advances (:class:`sphwarp.core.system.ParticleSystem`)."""

    def motions(self) -> list: ...

    def density_like(self) -> list[tuple]: ...

    def evaluate(self, start: bool) -> None: ...

    def swap_start(self) -> None: ...

    def swap_derivatives(self) -> None: ...


def save_start(system: System) -> None:
    """x0 (with its compensation xc0), v0 of every motion set and q0 of every density-like q = the
    current state (the step's start).

    By exchanging the arrays, not copying them: every integrator below then writes x, xc, v and
    q afresh from the start state, never updating them in place first.
    """
    system.swap_start()


class PaperPC:
    """The paper's predictor-corrector (A4)-(A8).

    predictor: v = v0 + dt F0, r = r0 + dt v0 + dt^2/2 F0, rho = rho0 + dt D0;
    corrector: v += dt/2 (F - F0), rho += dt/2 (D - D0); r is not corrected.
    ``evals = 2`` evaluates F0, D0 afresh at the corrected state (two evaluations per step);
    ``evals = 1`` reuses this step's predicted-state F, D as the next F0, D0.
    """

    name = "paper_pc"

    def __init__(self, evals: int = 2):
        self.evals = evals

    def step(self, system: System, dt: float, valid: bool) -> bool:
        if not valid:
            system.evaluate(start=True)
        save_start(system)
        for m in system.motions():
            move(m.x, m.xc, m.x0, m.xc0, m.v0, m.W0, dt, m.F0, 0.5 * dt * dt)  # (A5)
            lincomb(m.v, m.v0, m.F0, dt, m.F0, 0.0)  # (A4)
        for q, q0, dq0, _ in system.density_like():
            lincomb(q, q0, dq0, dt, dq0, 0.0)  # (A6): rho = rho0 + dt D0 (and S likewise)
        system.evaluate(start=False)
        for m in system.motions():
            lincomb(m.v, m.v, m.F, 0.5 * dt, m.F0, -0.5 * dt)  # (A7)
        for q, _, dq0, dq in system.density_like():
            lincomb(q, q, dq, 0.5 * dt, dq0, -0.5 * dt)  # (A8): rho += dt/2 (D - D0)
        if self.evals == 1:
            system.swap_derivatives()
            return True
        return False


class MidpointPC:
    """Mid-point predictor-corrector (section 4's first alternative): two evaluations per step.

    half step: r = r0 + dt/2 w0, v = v0 + dt/2 F0, rho = rho0 + dt/2 D0, evaluate F, D, w there;
    full step: r = r0 + dt w, v = v0 + dt F, rho = rho0 + dt D  (w the drift velocity).
    """

    name = "midpoint"
    evals = 2

    def step(self, system: System, dt: float, valid: bool) -> bool:
        system.evaluate(start=True)
        save_start(system)
        for m in system.motions():
            move(m.x, m.xc, m.x0, m.xc0, m.v0, m.W0, 0.5 * dt, m.F0, 0.0)
            lincomb(m.v, m.v0, m.F0, 0.5 * dt, m.F0, 0.0)
        for q, q0, dq0, _ in system.density_like():
            lincomb(q, q0, dq0, 0.5 * dt, dq0, 0.0)
        system.evaluate(start=False)
        for m in system.motions():
            move(m.x, m.xc, m.x0, m.xc0, m.v, m.W, dt, m.F, 0.0)
            lincomb(m.v, m.v0, m.F, dt, m.F, 0.0)
        for q, q0, _, dq in system.density_like():
            lincomb(q, q0, dq, dt, dq, 0.0)
        return False


class LeapfrogPC:
    """Leap-frog (drift-kick-drift) predictor-corrector (section 4's second alternative).

    One evaluation per step, at the half step: r_1/2 = r0 + dt/2 w0, with v and rho predicted
    there from the previous step's derivatives (v* = v0 + dt/2 F_prev, rho* = rho0 + dt/2 D_prev);
    then v1 = v0 + dt F_1/2, rho1 = rho0 + dt D_1/2 and r1 = r_1/2 + dt/2 w1, where w1 is v1 plus
    the XSPH correction of the half step (w = v without XSPH).
    """

    name = "leapfrog"
    evals = 1

    def step(self, system: System, dt: float, valid: bool) -> bool:
        if not valid:  # first step: derivatives at the initial state
            system.evaluate(start=True)
        save_start(system)  # the step's start state, kept for a rollback
        for m in system.motions():
            move(m.x, m.xc, m.x0, m.xc0, m.v0, m.W0, 0.5 * dt, m.F0, 0.0)  # r_1/2
            lincomb(m.v, m.v0, m.F0, 0.5 * dt, m.F0, 0.0)
        for q, q0, dq0, _ in system.density_like():
            lincomb(q, q0, dq0, 0.5 * dt, dq0, 0.0)
        system.evaluate(start=False)
        for m in system.motions():
            lincomb(m.v, m.v0, m.F, dt, m.F, 0.0)
        for q, q0, _, dq in system.density_like():
            lincomb(q, q0, dq, dt, dq, 0.0)
        for m in system.motions():
            move(m.x, m.xc, m.x, m.xc, m.v, m.W, 0.5 * dt, m.F, 0.0)
        system.swap_derivatives()
        return True


def make_integrator(name: str, pc_evals: int = 2):
    if name == "paper_pc":
        return PaperPC(pc_evals)
    if name == "midpoint":
        return MidpointPC()
    if name == "leapfrog":
        return LeapfrogPC()
    raise ValueError(f"unknown integrator {name!r}")
