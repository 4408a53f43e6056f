"""Dispersion relation (paper section 3, (3.12)-(3.27)): the paper's numbers, the known discrepancy,
the direct linearisation of the real solver, a dynamic check with the stepper, and the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sphwarp.analysis import dispersion as disp
from sphwarp.experiments import linearise as lin
from sphwarp.ui.cli import main

BASE = disp.Lattice(rho=0.95, h=1.3, n=4.0, eps=0.2)


@pytest.mark.parametrize("n", [2, 4, 6])
def test_chain_short_wavelength_eps(n, report):
    """(3.18)-(3.19): 1D, h = dp, k = pi/dp: eps_crit = 2/(3n + 2)."""
    p = disp.Lattice(rho=0.95, h=1.0, n=n, dim=1)
    a, b = disp.omega2_parts(p, np.array([math.pi]))
    assert -a[0] / b[0] == pytest.approx(2.0 / (3 * n + 2), rel=1e-12)
    c = disp.critical_eps(p)
    assert c.eps_crit == pytest.approx(2.0 / (3 * n + 2), rel=1e-9)
    assert c.k_bind == pytest.approx(math.pi)
    report[f"dispersion 1D h=dp n={n} eps_crit"] = c.eps_crit


def test_square_short_wavelength_h_dp(report):
    """(3.16)-(3.17): 2D, h = dp, k = pi along x, n = 4: laplacian 5.716 and 0.219; directional 0.209."""
    lap = BASE.with_(h=1.0, hessian="laplacian")
    fp, fr = disp.short_wavelength_factors(lap)
    assert fp == pytest.approx(5.716, abs=5e-4)
    # the (1 + 3n) bracket plus the next-nearest-neighbour term 2 (2 - sqrt 2)^(3n+1) (...)
    assert 13.0 < fr < 13.05
    c_lap = disp.critical_eps(lap)
    assert round(c_lap.eps_crit, 3) == 0.219
    assert c_lap.eps_crit == pytest.approx(fp / (2 * fr), rel=1e-9)
    assert c_lap.k_bind == pytest.approx(math.pi)
    c_dir = disp.critical_eps(lap.with_(hessian="directional"))
    assert round(c_dir.eps_crit, 3) == 0.209
    fpd, frd = disp.short_wavelength_factors(lap.with_(hessian="directional"))
    assert fpd == pytest.approx(5.858, abs=5e-4)  # the correct factor; bracket 2 + 3n, not 1 + 3n
    assert 14.0 < frd < 14.05
    report["dispersion 2D h=dp laplacian factor"] = fp
    report["dispersion 2D h=dp eps_crit laplacian"] = c_lap.eps_crit
    report["dispersion 2D h=dp eps_crit directional"] = c_dir.eps_crit


@pytest.mark.parametrize(
    "hessian, expected", [("directional", 0.150), ("laplacian", 0.191)], ids=["directional", "laplacian"]
)
def test_critical_eps_h13(hessian, expected, report):
    """n = 4, rho = 0.95 rho0, along x, h = 1.3 dp (paper: ~0.19); closed form = bisection."""
    for r_model in disp.R_MODELS:
        c = disp.critical_eps(BASE.with_(hessian=hessian, r_model=r_model))
        assert round(c.eps_crit, 3) == expected
        assert c.eps_bisect == pytest.approx(c.eps_crit, rel=1e-8)
        assert c.k_bind == pytest.approx(math.pi)
    report[f"dispersion h=1.3 eps_crit {hessian}"] = c.eps_crit


def test_paper_figures_stability():
    """Fig 1 stable for all k; Fig 2 n = 2 unstable near pi, n = 4, 6 stable; Fig 6 h = dp unstable."""
    k = disp.k_grid(BASE, "pi", 400)
    for hessian in disp.HESSIANS:
        fig1 = BASE.with_(rho=1.05, eps=0.0, hessian=hessian)
        assert np.all(disp.omega2(fig1, k) > 0)
        n2 = disp.omega2(BASE.with_(n=2.0, hessian=hessian), k)
        assert n2[-1] < 0 and np.all(n2[k < 2.5] > 0)  # the instability sits near k = pi
        for n in (4.0, 6.0):
            assert np.all(disp.omega2(BASE.with_(n=n, hessian=hessian), k) > 0)
        assert disp.omega2(BASE.with_(h=1.0, hessian=hessian), k).min() < 0
        for h in (1.25, 1.5):
            assert np.all(disp.omega2(BASE.with_(h=h, hessian=hessian), k) > 0)
    # and the two forms do differ where the paper's numbers came from
    diff = disp.omega2(BASE, k) - disp.omega2(BASE.with_(hessian="laplacian"), k)
    assert np.abs(diff).max() > 0.01


def test_bloch_matrix_branches():
    """Along the axes the 2x2 matrix is diagonal: its eigenvalues are the two projections."""
    k = disp.k_grid(BASE, "zone", 50)
    D = disp.bloch_matrix(BASE, k)
    assert np.allclose(D[:, 0, 1], 0.0, atol=1e-12) and np.allclose(D, np.swapaxes(D, 1, 2))
    both = np.sort(np.stack([disp.omega2(BASE, k), disp.omega2(BASE, k, "transverse")], axis=1), axis=1)
    assert np.allclose(disp.bloch_branches(BASE, k), both, rtol=1e-12, atol=1e-14)
    # long waves: omega -> c_s k without artificial pressure (sums ~ integrals, (3.20); the lattice sums
    # of the cubic spline at h = 1.3 dp are 1.4 % off), plus the positive R rho Q k^2 term of (3.25)
    small = np.array([0.02])
    ratio0 = disp.omega2(BASE.with_(eps=0.0), small)[0] / (BASE.cs2 * small[0] ** 2)
    assert ratio0 == pytest.approx(1.0, rel=0.02)
    assert disp.omega2(BASE, small)[0] / (BASE.cs2 * small[0] ** 2) > ratio0 + 0.02


# Direct linearisation: (parameters, wavenumbers).  Both signs of P, several h, n, rho and angles,
# the chain and the linear EOS; n = 4 except one case (each n compiles its own kernel variant).
SOLVER_CASES = [
    (dict(rho=0.95, h=1.3, n=4.0), (0.4, 1.7, math.pi)),
    (dict(rho=0.95, h=1.0, n=4.0), (0.7, 2.2, math.pi)),
    (dict(rho=0.9, h=1.5, n=4.0, angle=30.0), (0.5, 2.0, "zone")),
    (dict(rho=1.05, h=1.3, n=4.0, angle=45.0), (0.5, 1.5, 3.0)),
    (dict(rho=0.95, h=1.25, n=2.0, angle=20.0), (0.6, 2.4)),
    (dict(rho=0.97, h=1.2, n=4.0, dim=1, eps=0.3), (0.8, 2.0, math.pi)),
    (dict(rho=1.02, h=1.2, n=4.0, angle=60.0, eos="linear"), (0.9, 2.5)),
]


@pytest.mark.parametrize("case, ks", SOLVER_CASES, ids=lambda c: str(c) if isinstance(c, dict) else "")
def test_direct_linearisation_matches_directional(case, ks, device, report):
    """The real solver's F, D (Warp kernels, float32) linearised by finite differences agree with the
    directional form to 1e-4 (relative; absolute 1e-4 x the size of the terms where |omega^2| is below 5%
    of it), and the constant-R model with R frozen; the laplacian form does not."""
    case = dict(case)
    p = disp.Lattice(eps=case.pop("eps", 0.2), **case)
    sim = lin.lattice_simulation(p, device=device)
    worst = 0.0
    lap_worst = 0.0
    for k in ks:
        k = p.zone_edge if k == "zone" else k
        r = lin.solver_bloch_matrix(p, k, sim=sim)
        for model, Dm in (("perturbed", r.D), ("constant", r.D_constant)):
            q = p.with_(r_model=model)
            D = disp.bloch_matrix(q, [k])[0]
            Dl = disp.bloch_matrix(q.with_(hessian="laplacian"), [k])[0]
            kh = q.direction
            units = [kh] if p.dim == 1 else [kh, np.array([-kh[1], kh[0]])]
            scale = _term_scale(q, k)
            for i, u in enumerate(units):
                want, got = u @ D @ u, u @ Dm @ u
                if i == 0:  # longitudinal branch: the one the paper analyses
                    lap_worst = max(lap_worst, abs(u @ Dl @ u - want) / max(abs(want), 1e-300))
                err = abs(got - want)
                if abs(want) >= 0.05 * scale:
                    assert err <= 1e-4 * abs(want), (model, k, i, got, want)
                    worst = max(worst, err / abs(want))
                else:
                    assert err <= 1e-4 * scale, (model, k, i, got, want, scale)
            if p.dim == 2:  # the coupling (off-diagonal) too, where the direction is off-axis
                assert abs(Dm[0, 1] - D[0, 1]) <= 1e-4 * scale
    if p.dim == 2:  # (in 1D the two forms coincide)
        assert lap_worst > 1e-3  # the laplacian form is measurably off the real solver
    tag = ",".join(f"{k}={v}" for k, v in case.items())
    report[f"dispersion solver-vs-directional max rel [{tag}]"] = worst
    report[f"dispersion laplacian-vs-directional max rel [{tag}]"] = lap_worst


def _term_scale(p, k) -> float:
    """|2P/rho S1| + |eps-part| + rho^2 A' S3^2: the size of the terms of (3.12) at k."""
    _, b = disp.omega2_parts(p, np.array([k]))
    S = disp.lattice_sums(p, np.array([k]))
    kh = p.direction
    s1 = abs(2 * p.pressure / p.rho * (kh @ S.M1[0] @ kh))
    s3 = (p.cs2 - 2 * p.pressure / p.rho) * (kh @ S.S3[0]) ** 2
    return float(s1 + abs(p.eps * b[0]) + s3)


def test_dynamic_check(device, report):
    """The stepper on a lattice seeded with k = pi along x (rho 0.95, h 1.3 dp, n 4): grows below the
    critical eps (0.150), oscillates above it at the predicted omega; eps = 0.17 oscillates though the
    laplacian form (eps_crit 0.191) predicts growth."""
    p = BASE
    sim = lin.lattice_simulation(p, cells=61, device=device, dt=0.2)
    for eps in (0.1, 0.17):
        sim.set_eps(eps)
        q = p.with_(eps=eps)
        res = lin.dynamic_check(q, sim=sim, dt=0.2, probe=3)
        assert res.omega2_measured == pytest.approx(res.omega2_predicted, rel=0.02)
        report[f"dispersion dynamic eps={eps} omega2 measured"] = res.omega2_measured
        report[f"dispersion dynamic eps={eps} omega2 predicted"] = res.omega2_predicted
    assert disp.omega2(p.with_(eps=0.17, hessian="laplacian"), [math.pi])[0] < 0


def test_cli_json_and_errors(capsys):
    assert main(["dispersion", "critical", "--rho", "0.95", "--h", "1.3", "--n", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert round(out["eps_crit"], 3) == 0.150 and out["k_bind"] == pytest.approx(math.pi)
    argv = ["dispersion", "curve", "--rho", "0.95", "--h", "1.0", "--eps", "0.2", "--points", "8", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert not out["stable"] and out["k_unstable"] == [pytest.approx(math.pi)]
    for bad in (
        ["dispersion", "curve", "--rho", "-1"],
        ["dispersion", "curve", "--hessian", "paper"],
        ["dispersion", "critical", "--kmax", "x"],
        ["dispersion", "critical", "--dim", "1", "--branch", "transverse"],
        ["dispersion", "curve", "--csv", "no/such/dir/f.csv"],
    ):
        assert main(bad) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("sphwarp: error:") and "\n" not in err, (bad, err)
