"""Colliding rubber rings (paper section 4, Figs 12-13): fracture with eps = 0,
bounce in one piece with eps = 0.2, at the paper's resolution; and the fragment metrics they use.

The solid's terms themselves are checked in tests/unit/test_solid_terms.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.analysis import rings as rm

# -- colliding rings (Figs 12-13) at the paper's resolution, to just past maximum compression --
# Fracture needs the paper's dp = 0.1: at dp = 0.125-0.2 the eps = 0 rings only shed single
# particles by t = 90.  At dp = 0.1 the eps = 0 rings break into pieces at t ~ 69 (maximum
# compression of the bouncing eps = 0.2 case: t = 69.5), so the runs stop at T_RINGS.
T_RINGS = 76.0
_RINGS: dict = {}


class _BrokenError(Exception):
    """Raised by the recorder to end a run at its first fracture."""


def rings_run(eps: float, until_broken: bool = False) -> dict:
    """Rings scene for ``eps`` to T_RINGS: pieces per ring and CoM x-velocities every time unit.

    ``until_broken``: stop at the first record with a ring in pieces (the rest of the run is not used).
    """
    if eps in _RINGS:
        return _RINGS[eps]
    sim = Simulation.from_scene("rings", {"eps": eps, "t_end": T_RINGS}, device="cpu", threads=2)
    body, m = sim.body, sim.masses()
    rec: dict = {"t": [], "pieces": [], "vcom": []}

    def record(s):
        x, v = s.positions(), s.velocities()
        rec["t"].append(s.t)
        sizes = [rm.fragments(x[body == k], 1.5 * s.config.dp) for k in (0, 1)]
        rec["pieces"].append([int(np.sum(z >= rm.MIN_PIECE)) for z in sizes])
        rec["vcom"].append([float(np.average(v[body == k, 0], weights=m[body == k])) for k in (0, 1)])
        if until_broken and max(rec["pieces"][-1]) > 1:
            raise _BrokenError

    try:
        sim.run(every=50, callback=record)
    except _BrokenError:
        pass
    out = {k: np.array(val) for k, val in rec.items()}
    out["finite"] = bool(np.all(np.isfinite(sim.velocities())) and np.all(np.isfinite(sim.stresses())))
    _RINGS[eps] = out
    return out


def test_rings_eps0_fracture_near_maximum_compression(report):
    r = rings_run(0.0, until_broken=True)
    broken = r["pieces"].max(axis=1) > 1
    assert broken.any(), "eps = 0: no ring broke into more than one piece"
    t_break = r["t"][np.argmax(broken)]
    report["rings eps=0 first fracture t (dp=0.1)"] = t_break
    assert 55.0 <= t_break <= T_RINGS  # near maximum compression (t ~ 70), not at first contact
    assert 62.0 <= t_break <= 72.0  # band: measured 67 (recorded every time unit)


def test_rings_eps02_bounce_in_one_piece(report):
    r = rings_run(0.2)
    assert r["finite"]
    assert np.all(r["pieces"] == 1), "eps = 0.2: a ring broke"
    v0, v1 = r["vcom"][:, 0], r["vcom"][:, 1]
    assert v0[0] > 0.05 and v1[0] < -0.05
    report["rings eps=0.2 CoM velocity at t=76"] = v0[-1]
    assert v0[-1] < 0.0 and v1[-1] > 0.0, "eps = 0.2: the centre-of-mass velocities did not reverse"
    assert v0[-1] < -0.0025 and v1[-1] > 0.0025  # band: measured -0.0074 (of 0.059 before contact)


def test_fragment_and_gap_metrics_on_known_sets():
    """Components of a chain, a separate cluster and a lone particle; the exact gap of two sets."""
    from sphwarp.analysis import rings as rm

    chain = np.stack([np.arange(30) * 0.1, np.zeros(30)], axis=1)  # links of 0.1: one component
    cluster = np.array([[5.0, 5.0], [5.05, 5.0], [5.0, 5.05]])
    lone = np.array([[-3.0, 2.0]])
    x = np.concatenate([chain, cluster, lone])
    sizes = rm.fragment_sizes(x, [0.099, 0.15])
    assert sizes[0.15].tolist() == [30, 3, 1]
    assert sizes[0.099].tolist()[:2] == [3, 1] and len(sizes[0.099]) == 32  # chain links break
    # only the 30-particle chain is a piece (>= MIN_PIECE): the cluster and the lone one are strays
    pieces = rm.in_pieces(rm.fragment_labels(x, [0.15])[0.15])
    assert pieces.tolist() == [True] * 30 + [False] * 4
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([[4.0, 3.0], [1.5, 2.0], [9.0, 0.0]])
    assert rm.min_gap(a, b) == pytest.approx(np.hypot(0.5, 2.0))
    # touching float32 sets whose defining pair sits exactly on the strip bounds
    a32 = np.array([[-0.05619969, 0.0], [-1.0, 0.0]], dtype=np.float32)
    b32 = np.array([[0.056199685, 0.0], [1.0, 0.0]], dtype=np.float32)
    assert rm.min_gap(a32, b32) == pytest.approx(0.05619969 + 0.056199685, rel=1e-6)
    # the cell search is exact: against all pairs, for apart, touching and interleaved sets
    rng = np.random.default_rng(4)
    for shift in ([3.0, 0.0], [1.02, 0.3], [0.0, 0.0], [-2.0, 1.5]):
        a = rng.random((300, 2)) * [1.0, 2.0]
        b = rng.random((200, 2)) * [1.5, 0.5] + shift
        brute = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min()
        assert rm.min_gap(a, b) == pytest.approx(brute, rel=1e-12)
