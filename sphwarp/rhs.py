"""Right-hand side of the fluid equations, assembled from :mod:`sphwarp.equations`.

One kernel factory builds a fused per-particle gather loop over the Verlet neighbour list
(:class:`sphwarp.neighbors.NeighborList`) (momentum (2.1) with (2.4),
continuity (3.2), XSPH (4.14)) specialised at compile time by ``wp.static`` on the features a
scene enables, so a disabled term costs nothing.  Positions are ``vec3`` in every dimension
(unused components stay 0), which keeps a single source for 1D, 2D and 3D; the dimension only
enters the kernel normalisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from .eos import eos_funcs
from .equations import (
    artificial_pressure_pair,
    artificial_stress_2d,
    artificial_stress_3d,
    artificial_viscosity,
    continuity_term,
    jaumann_stress_rate,
    pressure_term,
    stress_tensor,
    tensile_factor,
    tensile_factor_int,
    velocity_gradient_term,
    xsph_term,
)
from .kernels import cubic_dwdr, cubic_w_dwdr
from .neighbors import list_index

wp.set_module_options({"enable_backward": False})


@dataclass(frozen=True)
class Features:
    """Which terms a kernel computes; each distinct value compiles one kernel."""

    viscosity: bool = True
    visc_all_pairs: bool = False
    artificial_pressure: bool = True
    xsph: bool = False
    body_force: bool = False
    n_int: int = 0  # whole exponent n of f^n compiled in (0: any real n, via pow)
    verlet: bool = True  # neighbours from the Verlet list (else hash-grid queries)
    solid: bool = False  # elastic solid (4.6)-(4.13): stress tensors from solid_stress_kernel
    dim: int = 0  # solid only: the dimension (picks the principal-frame rule of the artificial stress)


_EOS_CACHE: dict = {}
_RHS_CACHE: dict = {}


def eos_kernel(kind: str):
    """Kernel filling P and the packed neighbour data aux = (m, rho, P/rho^2, c_s) per particle.

    One pass evaluates the EOS (2.2) or (4.1) once per particle; packing what the pair loop
    reads of a neighbour into one vec4 makes that one load instead of four.
    """
    if kind in _EOS_CACHE:
        return _EOS_CACHE[kind]
    pressure, sound_speed = eos_funcs(kind)

    @wp.kernel(module="unique", enable_backward=False)
    def eos_pass(
        rho: wp.array(dtype=float),
        m: wp.array(dtype=float),
        rho0: float,
        c0: float,
        gamma: float,
        p: wp.array(dtype=float),
        aux: wp.array(dtype=wp.vec4),
    ):
        i = wp.tid()
        r = rho[i]
        pi = pressure(r, rho0, c0, gamma)
        p[i] = pi
        aux[i] = wp.vec4(m[i], r, pi / (r * r), sound_speed(r, rho0, c0, gamma))

    _EOS_CACHE[kind] = eos_pass
    return eos_pass


def fluid_rhs_kernel(f: Features):
    """The fused fluid right-hand side for a feature set (cached per set).

    Outputs dv/dt (2.1)+(2.4)+g and d rho/dt (3.2); with XSPH on, also the XSPH velocity
    correction ``xsph_eps`` times the sum of (4.14), so dr/dt = v_a + dxsph_a.  Neighbours come
    from the Verlet list (``f.verlet``) or straight from hash-grid queries (less memory).
    """
    if f in _RHS_CACHE:
        return _RHS_CACHE[f]
    f_n = tensile_factor_int(f.n_int) if f.n_int > 0 else tensile_factor

    @wp.func
    def pair(
        r_ab: wp.vec3,
        r2: float,
        va: wp.vec3,
        rho_a: float,
        pr2_a: float,
        c_a: float,
        vb: wp.vec3,
        aux_b: wp.vec4,
        h: float,
        norm: float,
        inv_w_dp: float,
        eps: float,
        n: float,
        pos_rule: int,
        alpha: float,
        beta: float,
        b: int,
        sig: wp.array(dtype=wp.mat33),
        rart: wp.array(dtype=wp.mat33),
        sig_a: wp.mat33,
        r_a: wp.mat33,
    ):
        """Neighbour b's share of dv_a/dt, d rho_a/dt and the XSPH sum (0 < r < 2h).

        Solids (``f.solid``): momentum (4.11) with ``sig`` = sigma/rho^2 and ``rart`` = R per
        particle (from :func:`solid_stress_kernel`) in place of P/rho^2 and R_ab of (2.1).
        """
        r = wp.sqrt(r2)
        m_b = aux_b[0]  # aux = (m, rho, P/rho^2, c_s)
        v_ab = va - vb
        w = float(0.0)
        if wp.static(f.artificial_pressure or f.xsph):
            w, dwdr = cubic_w_dwdr(r, h, norm)
        else:
            dwdr = cubic_dwdr(r, h, norm)
        grad_w = (dwdr / r) * r_ab
        pr2_b = aux_b[2]
        coef = float(0.0)
        tens = wp.vec3(0.0)
        if wp.static(f.solid):
            sig_ab = sig_a + sig[b]  # sigma_a/rho_a^2 + sigma_b/rho_b^2 (4.11)
            if wp.static(f.artificial_pressure):
                sig_ab += f_n(w, inv_w_dp, n) * (r_a + rart[b])  # f_ab^n (R_a + R_b) (4.12)
            tens = sig_ab * grad_w
        else:
            coef = pressure_term(pr2_a, pr2_b)
            if wp.static(f.artificial_pressure):
                coef += artificial_pressure_pair(pr2_a, pr2_b, eps, pos_rule) * f_n(w, inv_w_dp, n)
        if wp.static(f.viscosity):
            vr = wp.dot(v_ab, r_ab)
            if wp.static(f.visc_all_pairs):
                coef += artificial_viscosity(vr, r2, h, c_a, aux_b[3], rho_a, aux_b[1], alpha, beta)
            else:
                if vr < 0.0:
                    coef += artificial_viscosity(vr, r2, h, c_a, aux_b[3], rho_a, aux_b[1], alpha, beta)
        xs = wp.vec3(0.0)
        if wp.static(f.xsph):
            xs = xsph_term(m_b, rho_a, aux_b[1], v_ab, w)
        acc = -(m_b * coef) * grad_w
        if wp.static(f.solid):
            acc += m_b * tens  # (4.11): sum_b m_b (sigma/rho^2 terms - Pi_ab I) . grad_a W_ab
        return acc, continuity_term(m_b, v_ab, grad_w), xs

    @wp.kernel(module="unique", enable_backward=False)
    def fluid_rhs(
        grid: wp.uint64,
        counts: wp.array(dtype=int),
        nbrs: wp.array(dtype=int),
        capacity: int,
        col_major: int,
        offset: int,
        x: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        aux: wp.array(dtype=wp.vec4),
        h: float,
        norm: float,
        inv_w_dp: float,
        eps: float,
        n: float,
        pos_rule: int,
        alpha: float,
        beta: float,
        xsph_eps: float,
        g: wp.vec3,
        sig: wp.array(dtype=wp.mat33),
        rart: wp.array(dtype=wp.mat33),
        dvdt: wp.array(dtype=wp.vec3),
        drhodt: wp.array(dtype=float),
        dxsph: wp.array(dtype=wp.vec3),
    ):
        a = offset + wp.tid()  # offset: this launch's share of the particles (CPU threads)
        xa = x[a]
        va = v[a]
        aux_a = aux[a]
        rho_a = aux_a[1]
        pr2_a = aux_a[2]
        c_a = aux_a[3]
        sig_a = wp.mat33(0.0)
        r_a = wp.mat33(0.0)
        if wp.static(f.solid):
            sig_a = sig[a]
            r_a = rart[a]
        support2 = 4.0 * h * h
        acc = wp.vec3(0.0)
        drho = float(0.0)
        xs = wp.vec3(0.0)
        if wp.static(f.verlet):
            n_all = x.shape[0]
            for j in range(counts[a]):
                b = nbrs[list_index(a, j, n_all, capacity, col_major)]
                r_ab = xa - x[b]
                r2 = wp.dot(r_ab, r_ab)
                if r2 < support2 and r2 > 0.0:
                    da, dr, dx = pair(r_ab, r2, va, rho_a, pr2_a, c_a, v[b], aux[b],
                                      h, norm, inv_w_dp, eps, n, pos_rule, alpha, beta,
                                      b, sig, rart, sig_a, r_a)  # fmt: skip
                    acc += da
                    drho += dr
                    xs += dx
        else:
            for b in wp.hash_grid_query(grid, xa, 2.0 * h):
                r_ab = xa - x[b]
                r2 = wp.dot(r_ab, r_ab)
                if b != a and r2 < support2 and r2 > 0.0:
                    da, dr, dx = pair(r_ab, r2, va, rho_a, pr2_a, c_a, v[b], aux[b],
                                      h, norm, inv_w_dp, eps, n, pos_rule, alpha, beta,
                                      b, sig, rart, sig_a, r_a)  # fmt: skip
                    acc += da
                    drho += dr
                    xs += dx
        if wp.static(f.body_force):
            acc += g
        dvdt[a] = acc
        drhodt[a] = drho
        if wp.static(f.xsph):
            dxsph[a] = xsph_eps * xs

    _RHS_CACHE[f] = fluid_rhs
    return fluid_rhs


_SOLID_CACHE: dict = {}


def solid_stress_kernel(f: Features):
    """The elastic solid's first pass over neighbours (paper section 4), one kernel per feature set.

    Per particle a: the SPH velocity gradient, then dS/dt by the Jaumann rate (4.8)-(4.10), the
    stress sigma = -P I + S (4.6) with P from the EOS pass (the linear EOS (4.7) for the paper's
    rings), and the artificial stress R_a (4.12)-(4.13)
    in sigma's principal frame (2D: the paper's rotation by theta; 3D: eigenframe).
    Outputs ``dsdt``, ``sig`` = sigma_a / rho_a^2 and ``rart`` = R_a for the momentum pass (4.11).
    """
    key = (f.verlet, f.dim, f.artificial_pressure)
    if key in _SOLID_CACHE:
        return _SOLID_CACHE[key]
    art_stress = artificial_stress_2d if f.dim == 2 else artificial_stress_3d

    @wp.kernel(module="unique", enable_backward=False)
    def solid_stress(
        grid: wp.uint64,
        counts: wp.array(dtype=int),
        nbrs: wp.array(dtype=int),
        capacity: int,
        col_major: int,
        offset: int,
        x: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        aux: wp.array(dtype=wp.vec4),
        p: wp.array(dtype=float),
        s: wp.array(dtype=wp.mat33),
        h: float,
        norm: float,
        mu: float,
        eps: float,
        dsdt: wp.array(dtype=wp.mat33),
        sig: wp.array(dtype=wp.mat33),
        rart: wp.array(dtype=wp.mat33),
    ):
        a = offset + wp.tid()
        xa = x[a]
        va = v[a]
        support2 = 4.0 * h * h
        grad_v = wp.mat33(0.0)
        if wp.static(f.verlet):
            n_all = x.shape[0]
            for j in range(counts[a]):
                b = nbrs[list_index(a, j, n_all, capacity, col_major)]
                r_ab = xa - x[b]
                r2 = wp.dot(r_ab, r_ab)
                if r2 < support2 and r2 > 0.0:
                    r = wp.sqrt(r2)
                    aux_b = aux[b]
                    grad_w = (cubic_dwdr(r, h, norm) / r) * r_ab
                    grad_v += velocity_gradient_term(aux_b[0], aux_b[1], va - v[b], grad_w)
        else:
            for b in wp.hash_grid_query(grid, xa, 2.0 * h):
                r_ab = xa - x[b]
                r2 = wp.dot(r_ab, r_ab)
                if b != a and r2 < support2 and r2 > 0.0:
                    r = wp.sqrt(r2)
                    aux_b = aux[b]
                    grad_w = (cubic_dwdr(r, h, norm) / r) * r_ab
                    grad_v += velocity_gradient_term(aux_b[0], aux_b[1], va - v[b], grad_w)
        aux_a = aux[a]
        rho_a = aux_a[1]
        s_a = s[a]
        dsdt[a] = jaumann_stress_rate(s_a, grad_v, mu)
        sigma = stress_tensor(p[a], s_a)
        sig[a] = sigma / (rho_a * rho_a)
        if wp.static(f.artificial_pressure):
            rart[a] = art_stress(sigma, rho_a, eps)

    _SOLID_CACHE[key] = solid_stress
    return solid_stress


_SIGNAL_CACHE: dict = {}


def signal_kernel(kind: str):
    """Kernel for the CFL rule: out[0] = max c_s, out[1] = max |v| (atomic maxima)."""
    if kind in _SIGNAL_CACHE:
        return _SIGNAL_CACHE[kind]
    _, sound_speed = eos_funcs(kind)

    @wp.kernel(module="unique", enable_backward=False)
    def max_signal(
        v: wp.array(dtype=wp.vec3),
        rho: wp.array(dtype=float),
        rho0: float,
        c0: float,
        gamma: float,
        out: wp.array(dtype=float),
    ):
        i = wp.tid()
        wp.atomic_max(out, 0, sound_speed(rho[i], rho0, c0, gamma))
        wp.atomic_max(out, 1, wp.length(v[i]))

    _SIGNAL_CACHE[kind] = max_signal
    return max_signal
