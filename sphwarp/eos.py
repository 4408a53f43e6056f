"""Equations of state (SPEC section 2).

Tait (2.2):    P = rho0 c0^2 / gamma * ((rho/rho0)^gamma - 1),  c_s^2 = c0^2 (rho/rho0)^(gamma-1)
Linear (4.1):  P = c0^2 (rho - rho0),                          c_s = c0
"""

from __future__ import annotations

import warp as wp

EOS_KINDS = ("tait", "linear")


@wp.func
def tait_pressure(rho: float, rho0: float, c0: float, gamma: float):
    """Tait equation of state (2.2)."""
    return rho0 * c0 * c0 / gamma * (wp.pow(rho / rho0, gamma) - 1.0)


@wp.func
def tait_sound_speed(rho: float, rho0: float, c0: float, gamma: float):
    """Sound speed of (2.2): c_s = c0 (rho/rho0)^((gamma-1)/2)."""
    return c0 * wp.pow(rho / rho0, 0.5 * (gamma - 1.0))


@wp.func
def linear_pressure(rho: float, rho0: float, c0: float, gamma: float):
    """Linear equation of state (4.1), (4.7); ``gamma`` unused (uniform signature)."""
    return c0 * c0 * (rho - rho0)


@wp.func
def linear_sound_speed(rho: float, rho0: float, c0: float, gamma: float):
    """Sound speed of (4.1): c0."""
    return c0


def eos_funcs(kind: str):
    """(pressure, sound_speed) device functions for an EOS name."""
    if kind == "tait":
        return tait_pressure, tait_sound_speed
    if kind == "linear":
        return linear_pressure, linear_sound_speed
    raise ValueError(f"unknown equation of state {kind!r}; accepted: {', '.join(EOS_KINDS)}")
