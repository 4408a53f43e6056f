"""Shared fixtures: CPU device, quiet Warp, and the expensive scene runs done once per session.

The paper's scenes (section 4: the disk, Figs 7-8, and the expansion, Figs 9-11) take seconds
each, so every run is made lazily the first time a test asks for it and cached for the rest of the
session; the measured threshold metrics are collected in ``METRICS`` and printed in the terminal
summary of every pytest run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING

from sphwarp import Simulation  # noqa: E402
from sphwarp.analysis import metrics as met  # noqa: E402

DEVICE = "cpu"  # the suite is device-independent in intent but must run on CI machines without GPUs

# Disk (Figs 7-8): clumping metrics recorded at these steps (dt = 0.2 h / c0 = 0.00104).
DISK_STEPS = (250, 500, 1000)
# Expansion (Figs 9-11): velocity errors at T_VEL, spacing metric adj at T_ADJ.
T_VEL = 2.26
T_ADJ = (3.0, 4.0, 5.0)
T_EXPANSION_END = 5.0

# name -> measured value; printed by pytest_terminal_summary.
METRICS: dict[str, float] = {}


def pytest_terminal_summary(terminalreporter):
    if not METRICS:
        return
    terminalreporter.section("sphwarp measured metrics")
    for name in sorted(METRICS):
        terminalreporter.write_line(f"{name:55s} {METRICS[name]:.6g}")


@pytest.fixture(scope="session")
def device() -> str:
    return DEVICE


@pytest.fixture(scope="session")
def report() -> dict[str, float]:
    """The dict of measured metrics printed in the terminal summary (name -> value)."""
    return METRICS


@pytest.fixture(scope="session")
def make_sim(device):
    """Factory: ``make_sim(scene, overrides)`` -> a fresh :class:`Simulation` on the test device."""

    def make(scene: str, overrides: dict | None = None) -> Simulation:
        return Simulation.from_scene(scene, overrides or {}, device=device)

    return make


@pytest.fixture(scope="session")
def disk_run(make_sim):
    """``disk_run(eps)``: the disk scene with its defaults for 1000 steps, run once per eps.

    Returns a dict with ``sim`` (the finished simulation) and ``records``: step -> dict of t and
    the clumping metrics f05, f07, dmin (nearest-neighbour distance in units of dp).
    """
    cache: dict[float, dict] = {}

    def get(eps: float) -> dict:
        if eps in cache:
            return cache[eps]
        sim = make_sim("disk", {"eps": eps})
        records: dict[int, dict] = {}

        def record(s):
            if s.step_count in DISK_STEPS:
                rec = {"t": s.t, **met.clumping(s.positions(), s.config.dp)}
                records[s.step_count] = rec
                for k in ("f05", "f07", "dmin"):
                    METRICS[f"disk eps={eps} step={s.step_count} t={s.t:.2f} {k}"] = rec[k]

        sim.run(steps=max(DISK_STEPS), every=math.gcd(*DISK_STEPS), callback=record)
        cache[eps] = {"sim": sim, "records": records}
        return cache[eps]

    return get


@pytest.fixture(scope="session")
def expansion_run(make_sim):
    """``expansion_run(eps, integrator="paper_pc", pc_evals=2)``: the 1D expansion to t = 5.

    Scene defaults (dp = 0.1, h following the expansion, noise 1e-3 dp, seed 1, dt = 0.01).
    Returns a dict with ``t`` and ``rho_err`` (central-particle relative density error after every
    step, including t = 0), ``vel80``/``vel90`` (velocity error over the central 80 % / 90 % at
    t = 2.26) and ``adj`` (time -> spacing metric of the central 80 %).
    """
    cache: dict[tuple, dict] = {}

    def get(eps: float, integrator: str = "paper_pc", pc_evals: int = 2) -> dict:
        key = (eps, integrator, pc_evals)
        if key in cache:
            return cache[key]
        sim = make_sim("expansion_1d", {"eps": eps, "integrator": integrator, "pc_evals": pc_evals})
        x0 = sim.initial.x.ravel().copy()
        L = sim.config.half_width
        zeta0 = sim.config.zeta0
        ic = met.central_index(x0)
        out: dict = {"t": [], "rho_err": [], "adj": {}}

        def record(s):
            t = s.t
            out["t"].append(t)
            out["rho_err"].append(met.expansion_density_error(s.densities()[ic], t, zeta0, s.config.rho0))
            if abs(t - T_VEL) < 1e-6:
                x, v = s.positions(), s.velocities()
                out["vel80"] = met.expansion_velocity_error(x, v, t, met.central_mask(x0, L, 0.8), zeta0, L)
                out["vel90"] = met.expansion_velocity_error(x, v, t, met.central_mask(x0, L, 0.9), zeta0, L)
            for ta in T_ADJ:
                if abs(t - ta) < 1e-6:
                    out["adj"][ta] = met.spacing_adjacency(s.positions(), x0, L)

        sim.run(t_end=T_EXPANSION_END, every=1, callback=record)
        out["t"] = np.array(out["t"])
        out["rho_err"] = np.array(out["rho_err"])
        out["sim"] = sim
        tag = f"expansion eps={eps} {integrator}" + (
            f" pc_evals={pc_evals}" if integrator == "paper_pc" else ""
        )
        METRICS[f"{tag} vel_err80 t=2.26"] = out.get("vel80", float("nan"))
        METRICS[f"{tag} vel_err90 t=2.26"] = out.get("vel90", float("nan"))
        METRICS[f"{tag} max|rho_err| t<=3"] = float(np.abs(out["rho_err"][out["t"] <= 3.0 + 1e-9]).max())
        METRICS[f"{tag} max|rho_err| t<=5"] = float(np.abs(out["rho_err"]).max())
        for ta, a in out["adj"].items():
            METRICS[f"{tag} adj t={ta:g}"] = a
        cache[key] = out
        return out

    return get
