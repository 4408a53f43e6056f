"""The paper's SPH terms, one device function per physical term (SPEC section 2).

Each function computes the contribution of one neighbour b to particle a.  The stepper never
sees these: :mod:`sphwarp.rhs` assembles the enabled ones into a single fused kernel.
Notation: r_ab = r_a - r_b, v_ab = v_a - v_b, ``pr2`` = P/rho^2.
"""

from __future__ import annotations

import warp as wp


@wp.func
def continuity_term(m_b: float, v_ab: wp.vec3, grad_w: wp.vec3):
    """Continuity equation (3.2): d rho_a/dt += m_b v_ab . grad_a W_ab."""
    return m_b * wp.dot(v_ab, grad_w)


@wp.func
def pressure_term(pr2_a: float, pr2_b: float):
    """Symmetric pressure coefficient of the momentum equation (2.1): P_a/rho_a^2 + P_b/rho_b^2."""
    return pr2_a + pr2_b


@wp.func
def artificial_viscosity(
    vr: float,
    r2: float,
    h: float,
    c_a: float,
    c_b: float,
    rho_a: float,
    rho_b: float,
    alpha: float,
    beta: float,
):
    """Monaghan artificial viscosity Pi_ab (Monaghan 1992; the paper's refs [17, 18]).

    mu_ab = h v_ab.r_ab / (r^2 + 0.01 h^2),  Pi_ab = (-alpha c_ab mu_ab + beta mu_ab^2) / rho_ab,
    with pair means c_ab and rho_ab.  The caller applies the v_ab.r_ab < 0 switch (or not, for the
    expansion's "all pairs" variant, paper section 4).
    """
    mu = h * vr / (r2 + 0.01 * h * h)
    return (-alpha * 0.5 * (c_a + c_b) * mu + beta * mu * mu) / (0.5 * (rho_a + rho_b))


@wp.func
def artificial_pressure_r(pr2: float, eps: float):
    """Per-particle artificial pressure (2.8): R_a = eps |P_a| / rho_a^2 if P_a < 0, else 0."""
    return eps * wp.max(-pr2, 0.0)


@wp.func
def artificial_pressure_pair(pr2_a: float, pr2_b: float, eps: float, pos_rule: int):
    """Pair coefficient R_ab (2.7), (2.9).

    R_ab = R_a + R_b; where both pressures are positive and the 0.01 rule is on,
    R_ab = 0.01 (P_a/rho_a^2 + P_b/rho_b^2) instead (2.9).
    """
    if pos_rule != 0 and pr2_a > 0.0 and pr2_b > 0.0:
        return 0.01 * (pr2_a + pr2_b)
    return artificial_pressure_r(pr2_a, eps) + artificial_pressure_r(pr2_b, eps)


@wp.func
def tensile_factor(w: float, inv_w_dp: float, n: float):
    """f_ab^n with f_ab = W(r_ab) / W(dp) (2.5), (2.6), for any real n."""
    return wp.pow(w * inv_w_dp, n)


def tensile_factor_int(n: int):
    """f_ab^n of (2.6) specialised for a whole exponent n >= 1 (n - 1 products, no pow)."""

    @wp.func
    def tensile_factor_n(w: float, inv_w_dp: float, n_unused: float):
        f = w * inv_w_dp
        out = f
        for _k in range(wp.static(n - 1)):
            out = out * f
        return out

    return tensile_factor_n


@wp.func
def xsph_term(m_b: float, rho_a: float, rho_b: float, v_ab: wp.vec3, w: float):
    """XSPH velocity correction (4.14) without its factor: m_b / rho_ab (v_b - v_a) W_ab."""
    return (-m_b / (0.5 * (rho_a + rho_b)) * w) * v_ab
