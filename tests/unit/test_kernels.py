"""Cubic-spline kernel (Monaghan & Lattanzio 1985) and equations of state (the paper's (2.2), (4.1)).

Each property is checked on the device functions the solver uses (through tiny Warp kernels) and,
where the package has them, on the NumPy twins.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from sphwarp.core.eos import (
    eos_funcs,
    linear_pressure,
    linear_sound_speed,
    linear_state,
    tait_pressure,
    tait_sound_speed,
    tait_state,
)
from sphwarp.core.equations import tensile_factor, tensile_factor_int
from sphwarp.core.kernels import (
    SIGMA,
    cubic_dwdr,
    cubic_dwdr_np,
    cubic_w,
    cubic_w_dwdr,
    cubic_w_np,
    kernel_norm,
)

# whole-exponent f^n variants the solver compiles for integer n, built side by side (no clash)
_F1, _F2, _F4, _F6 = (tensile_factor_int(n) for n in (1, 2, 4, 6))


@wp.kernel
def _eval_kernel(
    r: wp.array(dtype=float), h: float, norm: float, w: wp.array(dtype=float), dw: wp.array(dtype=float)
):
    i = wp.tid()
    w[i] = cubic_w(r[i], h, norm)
    dw[i] = cubic_dwdr(r[i], h, norm)


@wp.kernel
def _eval_fused(
    r: wp.array(dtype=float), h: float, norm: float, w: wp.array(dtype=float), dw: wp.array(dtype=float)
):
    i = wp.tid()
    wi, dwi = cubic_w_dwdr(r[i], h, norm)
    w[i] = wi
    dw[i] = dwi


@wp.kernel
def _eval_tensile(f: wp.array(dtype=float), inv_w_dp: float, out: wp.array(dtype=float, ndim=2)):
    i = wp.tid()
    w = f[i] / inv_w_dp
    out[i, 0] = _F1(w, inv_w_dp, 1.0)
    out[i, 1] = _F2(w, inv_w_dp, 2.0)
    out[i, 2] = _F4(w, inv_w_dp, 4.0)
    out[i, 3] = _F6(w, inv_w_dp, 6.0)
    out[i, 4] = tensile_factor(w, inv_w_dp, 4.0)
    out[i, 5] = tensile_factor(w, inv_w_dp, 2.5)


@wp.kernel
def _eval_eos(
    rho: wp.array(dtype=float),
    rho0: float,
    c0: float,
    gamma: float,
    p_tait: wp.array(dtype=float),
    c_tait: wp.array(dtype=float),
    p_lin: wp.array(dtype=float),
    c_lin: wp.array(dtype=float),
):
    i = wp.tid()
    p_tait[i] = tait_pressure(rho[i], rho0, c0, gamma)
    c_tait[i] = tait_sound_speed(rho[i], rho0, c0, gamma)
    p_lin[i] = linear_pressure(rho[i], rho0, c0, gamma)
    c_lin[i] = linear_sound_speed(rho[i], rho0, c0, gamma)


def device_kernel(r, h: float, dim: int, device: str):
    """(W, dW/dr) from the device functions at the radii ``r`` (float32 on the device)."""
    ra = wp.array(np.asarray(r, dtype=np.float32), dtype=float, device=device)
    w = wp.zeros(len(r), dtype=float, device=device)
    dw = wp.zeros(len(r), dtype=float, device=device)
    wp.launch(_eval_kernel, dim=len(r), inputs=[ra, h, kernel_norm(dim, h), w, dw], device=device)
    return w.numpy().astype(np.float64), dw.numpy().astype(np.float64)


def device_fused(r, h: float, dim: int, device: str):
    """(W, dW/dr) from the fused device function the pair loop uses."""
    ra = wp.array(np.asarray(r, dtype=np.float32), dtype=float, device=device)
    w = wp.zeros(len(r), dtype=float, device=device)
    dw = wp.zeros(len(r), dtype=float, device=device)
    wp.launch(_eval_fused, dim=len(r), inputs=[ra, h, kernel_norm(dim, h), w, dw], device=device)
    return w.numpy().astype(np.float64), dw.numpy().astype(np.float64)


def device_eos(rho, rho0: float, c0: float, gamma: float, device: str) -> dict:
    ra = wp.array(np.asarray(rho, dtype=np.float32), dtype=float, device=device)
    outs = [wp.zeros(len(rho), dtype=float, device=device) for _ in range(4)]
    wp.launch(_eval_eos, dim=len(rho), inputs=[ra, rho0, c0, gamma, *outs], device=device)
    names = ("p_tait", "c_tait", "p_lin", "c_lin")
    return {k: o.numpy().astype(np.float64) for k, o in zip(names, outs, strict=True)}


def radial_integral(f_of_r, h: float, dim: int, n: int = 20001) -> float:
    """Integral of a radial function over R^dim (support 2h); Simpson on each spline piece."""
    total = 0.0
    for lo, hi in ((0.0, h), (h, 2.0 * h)):
        r = np.linspace(lo, hi, n)
        shell = {1: 2.0 * np.ones_like(r), 2: 2.0 * math.pi * r, 3: 4.0 * math.pi * r**2}[dim]
        y = shell * f_of_r(r)
        dr = r[1] - r[0]
        total += dr / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum())
    return total


# ---------------------------------------------------------------------------------------------
# kernel


def test_sigma_values():
    assert SIGMA[1] == pytest.approx(2.0 / 3.0, rel=1e-15)
    assert SIGMA[2] == pytest.approx(10.0 / (7.0 * math.pi), rel=1e-15)
    assert SIGMA[3] == pytest.approx(1.0 / math.pi, rel=1e-15)
    for dim in (1, 2, 3):
        assert kernel_norm(dim, 0.37) == pytest.approx(SIGMA[dim] / 0.37**dim, rel=1e-15)
    with pytest.raises(ValueError):
        kernel_norm(4, 1.0)


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("h", [0.013, 1.0, 2.7])
def test_normalisation_numpy(dim, h):
    assert radial_integral(lambda r: cubic_w_np(r, h, dim), h, dim) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("h", [0.013, 1.0, 2.7])
def test_normalisation_device(dim, h, device):
    def w_dev(r):
        return device_kernel(r, h, dim, device)[0]

    assert radial_integral(w_dev, h, dim) == pytest.approx(1.0, abs=5e-7)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_device_matches_numpy_twin(dim, device):
    h = 0.52
    r = np.concatenate([np.linspace(0.0, 2.5 * h, 2001), [h, 2.0 * h, 3.0 * h]])
    r32 = r.astype(np.float32).astype(np.float64)  # the device sees float32 radii
    w, dw = device_kernel(r32, h, dim, device)
    w_np, dw_np = cubic_w_np(r32, h, dim), cubic_dwdr_np(r32, h, dim)
    scale_w = kernel_norm(dim, h)
    np.testing.assert_allclose(w, w_np, rtol=0, atol=1e-6 * scale_w)
    np.testing.assert_allclose(dw, dw_np, rtol=0, atol=1e-6 * scale_w / h)
    # Compact support: exactly zero at and beyond 2h.
    assert np.all(w[r32 >= 2.0 * h] == 0.0) and np.all(dw[r32 >= 2.0 * h] == 0.0)
    assert np.all(w_np[r32 >= 2.0 * h] == 0.0)
    # Positive inside the support, monotonically decreasing.
    inside = r32 < 2.0 * h * (1.0 - 1e-5)  # float32 q = r/h may round up to 2 in the last ulps
    assert np.all(w[inside] > 0.0) and np.all(dw[inside] <= 0.0)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_fused_w_dwdr(dim, device):
    """cubic_w_dwdr (used by the pair loop when W is needed too) equals cubic_w and cubic_dwdr."""
    h = 0.013
    r = np.linspace(0.0, 2.3 * h, 1501)
    w, dw = device_kernel(r, h, dim, device)
    wf, dwf = device_fused(r, h, dim, device)
    np.testing.assert_allclose(wf, w, rtol=1e-6, atol=1e-7 * kernel_norm(dim, h))
    np.testing.assert_allclose(dwf, dw, rtol=1e-6, atol=1e-7 * kernel_norm(dim, h) / h)


def test_tensile_factor(device):
    """f^n = (W / W(dp))^n: the whole-n product variants and the pow variant against NumPy."""
    f = np.linspace(0.0, 2.3, 47).astype(np.float32)  # W/W(dp) spans [0, ~2.2] for h = 1.3 dp
    inv_w_dp = 37.5
    out = wp.zeros((len(f), 6), dtype=float, device=device)
    wp.launch(_eval_tensile, dim=len(f), inputs=[wp.array(f, device=device), inv_w_dp, out], device=device)
    o = out.numpy().astype(np.float64)
    f64 = f.astype(np.float64)
    for col, n in enumerate((1, 2, 4, 6, 4, 2.5)):
        np.testing.assert_allclose(o[:, col], f64**n, rtol=2e-6 * max(n, 1), atol=1e-30, err_msg=f"n = {n}")


def test_w0_over_wdp_2d(device):
    """Check values of the 2D cubic spline: W(0)/W(dp) = 4 at h = dp, 2.2 at h = 1.3 dp."""
    dp = 0.004
    for h_over_dp, expected in ((1.0, 4.0), (1.3, 2.2)):
        h = h_over_dp * dp
        w, _ = device_kernel([0.0, dp], h, 2, device)
        ratio = w[0] / w[1]
        q = 1.0 / h_over_dp
        exact = 1.0 / (1.0 - 1.5 * q**2 + 0.75 * q**3) if q < 1.0 else 4.0 / (2.0 - q) ** 3
        assert ratio == pytest.approx(exact, rel=1e-5)
        assert ratio == pytest.approx(expected, abs=0.005)
        assert w[0] == pytest.approx(10.0 / (7.0 * math.pi * h**2), rel=1e-6)


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("h", [0.8, 1.3])
def test_dwdr_finite_difference_device(dim, h, device):
    """dW/dr of the device function equals the central difference of the device W."""
    delta = 1e-3 * h
    r = np.linspace(2.0 * delta, 2.2 * h, 997)
    w_plus, _ = device_kernel(r + delta, h, dim, device)
    w_minus, _ = device_kernel(r - delta, h, dim, device)
    _, dw = device_kernel(r, h, dim, device)
    # float32 radii: use the spacing the device actually saw
    r_plus = (r + delta).astype(np.float32).astype(np.float64)
    r_minus = (r - delta).astype(np.float32).astype(np.float64)
    fd = (w_plus - w_minus) / (r_plus - r_minus)
    scale = np.abs(dw).max()
    assert scale > 0.0
    np.testing.assert_allclose(dw, fd, rtol=0, atol=1e-3 * scale)
    # also the exact slope at a few points: dW/dr(h) = -3/4 norm/h, dW/dr(0) = 0
    _, d = device_kernel([0.0, h], h, dim, device)
    assert d[0] == 0.0
    assert d[1] == pytest.approx(-0.75 * kernel_norm(dim, h) / h, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# equations of state


@pytest.mark.parametrize(("rho0", "c0", "gamma"), [(1.0, 1.0, 7.0), (1000.0, 10.0, 7.0), (1.0, 2.0, 1.4)])
def test_tait(rho0, c0, gamma, device):
    rho = rho0 * np.linspace(0.85, 1.15, 61)
    out = device_eos(np.concatenate([[rho0], rho]), rho0, c0, gamma, device)
    p, cs = out["p_tait"], out["c_tait"]
    assert p[0] == 0.0  # P(rho0) = 0
    assert cs[0] == pytest.approx(c0, rel=1e-6)
    rho32 = rho.astype(np.float32).astype(np.float64)
    exact = rho0 * c0**2 / gamma * ((rho32 / rho0) ** gamma - 1.0)
    np.testing.assert_allclose(p[1:], exact, rtol=0, atol=2e-6 * rho0 * c0**2)
    assert np.all(np.sign(p[1:]) == np.sign(rho32 - rho0))
    # c_s^2 = dP/drho by central differences of the device pressure
    d = 1e-3 * rho0
    pp = device_eos(rho + d, rho0, c0, gamma, device)["p_tait"]
    pm = device_eos(rho - d, rho0, c0, gamma, device)["p_tait"]
    span = (rho + d).astype(np.float32).astype(np.float64) - (rho - d).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(cs[1:] ** 2, (pp - pm) / span, rtol=1e-3)


@pytest.mark.parametrize(("rho0", "c0"), [(1.0, 1.0), (1000.0, 10.0)])
def test_linear_eos(rho0, c0, device):
    rho = rho0 * np.linspace(0.1, 1.9, 37)
    out = device_eos(rho, rho0, c0, 7.0, device)
    rho32 = rho.astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(out["p_lin"], c0**2 * (rho32 - rho0), rtol=0, atol=1e-6 * rho0 * c0**2)
    np.testing.assert_allclose(out["c_lin"], c0, rtol=1e-7)
    d = 1e-2 * rho0
    pp = device_eos(rho + d, rho0, c0, 7.0, device)["p_lin"]
    pm = device_eos(rho - d, rho0, c0, 7.0, device)["p_lin"]
    span = (rho + d).astype(np.float32).astype(np.float64) - (rho - d).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose((pp - pm) / span, out["c_lin"] ** 2, rtol=1e-3)


def test_eos_dispatch():
    assert eos_funcs("tait") == (tait_state, tait_sound_speed)
    assert eos_funcs("linear") == (linear_state, linear_sound_speed)
    with pytest.raises(ValueError):
        eos_funcs("ideal_gas")
