"""`sphwarp stress` (issue 7): the sweeps' job lists, the linear-theory columns, the boundary table,
real jobs in this process (clumping, no clumping, blow-up, rings fragments), the CSV/PNG outputs,
the same jobs on a Dask LocalCluster, and the one-line errors of --scheduler."""

from __future__ import annotations

import csv
import math
import sys

import pytest

from sphwarp.experiments import stress
from sphwarp.ui.cli import main

# cheap real jobs: each a few seconds at most on one core
TODO = [
    {"sweep": "map", "kind": "disk", "overrides": {"eps": 0.0, "rho_init": 0.95}, "t_max": 0.3},
    {"sweep": "map", "kind": "disk", "overrides": {"eps": 0.2, "rho_init": 0.95}, "t_max": 0.3},
    {"sweep": "cfl", "kind": "expansion", "overrides": {"dp": 0.2, "cfl": 0.4}},
    {"sweep": "cfl", "kind": "expansion", "overrides": {"dp": 0.2, "cfl": 60.0}},
    {"sweep": "cfl", "kind": "rings", "overrides": {"eps": 0.2, "dp": 0.2, "cfl": 10.0, "t_end": 10.0}},
    {
        "sweep": "rings",
        "kind": "rings",
        "overrides": {"eps": 0.2, "dp": 0.2, "h_over_dp": 1.2, "dt": 0.032, "t_end": 2.0},
    },
    {"sweep": "map", "kind": "no-such-kind", "overrides": {"eps": 0.1}},
]


def _key(r: dict) -> tuple:
    return (r["sweep"], r["kind"], r.get("eps", -1), r.get("rho_init", -1), r.get("cfl", -1))


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("stress")
    rows = stress.run(out, processes=1, todo=[dict(j) for j in TODO], log=lambda m: None)
    return out, {_key(r): r for r in rows}


def test_sweeps_job_lists():
    full = stress.jobs()
    by = {s: [j for j in full if j["sweep"] == s] for s in stress.SWEEPS}
    assert len(by["map"]) == len(stress.EPS) * len(stress.RHOS)
    assert {(j["overrides"]["h_over_dp"], j["overrides"]["eps"]) for j in by["h"]} == {
        (h, e) for h in stress.H_OVER_DP for e in stress.EPS
    }
    for j in by["h"]:  # dt = 0.2 h / c0 as the scene
        assert j["overrides"]["dt"] == pytest.approx(0.2 * j["overrides"]["h_over_dp"] * stress.DISK_DP)
    assert {j["overrides"]["n"] for j in by["n"]} == set(stress.NS)
    assert {j["kind"] for j in by["cfl"]} == {"disk", "expansion", "rings"}
    grid = {(j["overrides"]["dp"], j["overrides"]["h_over_dp"]) for j in by["rings"]}
    assert grid == set(stress.RINGS_GRID)
    assert all(j["overrides"]["t_end"] == stress.RINGS_T for j in by["rings"])
    assert len(stress.jobs(quick=True)) < len(full) / 3
    with pytest.raises(stress.StressError, match="unknown sweep"):
        stress.jobs(["maps"])
    # the longest jobs are started first: the paper-resolution rings cost most
    assert max(full, key=stress.cost)["overrides"]["dp"] == 0.1


def test_linear_theory_columns():
    # docs/dispersion.md: directional form, rho = 0.98, h = 1.3 dp, n = 4, along x
    assert stress.critical(0.98, 1.3, 4.0, "longitudinal", 0.0) == pytest.approx(0.150, abs=0.002)
    assert math.isinf(stress.critical(0.98, 1.3, 4.0, "transverse", 0.0))  # no eps stabilises it
    lo, hi = stress.window(0.98, 1.1, 4.0, "transverse", 0.0)  # at h = 1.1 dp: stable below ~0.2
    assert lo == 0.0 and 0.15 < hi < 0.25
    assert stress.critical(0.98, 1.3, 8.0, "longitudinal", 0.0) < stress.critical(
        0.98, 1.3, 2.0, "longitudinal", 0.0
    )
    s0, mode0 = stress.growth(0.98, 1.3, 4.0, 0.0)
    s2, mode2 = stress.growth(0.98, 1.3, 4.0, 0.2)
    assert mode0 == "longitudinal 0 deg" and mode2 == "transverse 0 deg"
    assert 0.0 < s2 < s0
    assert stress.growth(1.0, 1.3, 4.0, 0.0) == (0.0, "-")  # P = 0: omega^2 = c_s^2 S3^2 >= 0


def test_boundary_table_from_rows():
    rows = []
    for eps, onset, mode in ((0.0, 0.3, "longitudinal"), (0.1, 1.5, "transverse"), (0.2, None, None),
                             (0.3, 0.9, "longitudinal")):  # fmt: skip
        rows.append({"sweep": "h", "kind": "disk", "eps": eps, "h_over_dp": 1.3, "onset": onset,
                     "mode": mode, "blowup": False, "t_reached": onset or stress.T_MAX})  # fmt: skip
    rows.append({"sweep": "h", "kind": "disk", "eps": 0.4, "h_over_dp": 1.3, "blowup": True, "t_reached": 1})
    rows.append({"sweep": "h", "kind": "disk", "eps": 0.5, "h_over_dp": 1.3, "onset": None, "blowup": False,
                 "t_reached": stress.T_MAX})  # fmt: skip
    (line,) = stress.boundary_table(rows, "h")
    assert line["stable_t1.04"] == "0.1-0.2, 0.5"  # runs of consecutive eps
    assert line["stable_t2.08"] == "0.2, 0.5"
    assert line["disorder L"] == "0, 0.3" and line["disorder T"] == "0.1"
    assert line["no disorder by 2.08"] == "0.2, 0.5"
    assert stress.boundary_table([{**r, "mode": None} for r in rows], "h")[0]["disorder L"] == "none"
    assert line["eps_crit longitudinal 0 deg"] == pytest.approx(0.150, abs=0.002)
    assert line["earliest onset, eps >= eps_crit l0"] == 0.9
    assert line["latest onset (eps)"] == "none by 2.08"
    assert line["stable eps, transverse 0 deg"] == "never"
    rows[2]["onset"] = rows[2]["t_reached"] = 1.9  # now every eps clumps: eps = 0.2 the latest
    rows[5]["onset"] = rows[5]["t_reached"] = 1.2
    assert stress.boundary_table(rows, "h")[0]["latest onset (eps)"] == "1.90 (0.2)"
    assert "| h_over_dp |" in stress.markdown_table([line])


def test_jobs_in_process(local, report):
    out, rows = local
    for k, r in rows.items():
        for name in ("onset", "mode_onset", "verr80", "t_reached"):
            if isinstance(r.get(name), float):
                report[f"stress job {k[0]} {k[1]} eps={k[2]} rho={k[3]} cfl={k[4]} {name}"] = r[name]
    clump = rows[("map", "disk", 0.0, 0.95, -1)]
    calm = rows[("map", "disk", 0.2, 0.95, -1)]
    assert clump["onset"] is not None and clump["onset"] < 0.3 and not clump["blowup"]  # measured 0.25
    assert clump["mode"] == "longitudinal" and clump["mode_onset"] <= clump["onset"]  # eps = 0: L mode
    assert calm["onset"] is None and calm["t_reached"] == pytest.approx(0.3)
    assert clump["particles"] == 1976 and "n" not in clump  # the exponent's key is not overwritten
    assert clump["eps_crit_l0"] == pytest.approx(0.150, abs=0.002) and clump["sigma_lin"] > 0
    ok = rows[("cfl", "expansion", -1, -1, 0.4)]
    assert ok["blowup"] is False and ok["verr80"] < 0.01
    assert ok["verr80"] < 0.005  # band: measured 0.00219 (dp = 0.2, cfl = 0.4)
    assert rows[("cfl", "expansion", -1, -1, 60.0)]["blowup"] is True
    boom = rows[("cfl", "rings", 0.2, -1, 10.0)]
    assert boom["blowup"] is True and "blow-up" in boom["error"]
    ring = rows[("rings", "rings", 0.2, -1, -1)]
    assert ring["blowup"] is False and ring["pieces_max"] == 1 and ring["particles"] == 1096
    bad = rows[("map", "no-such-kind", 0.1, -1, -1)]
    assert "unknown job kind" in bad["error"]  # reported, the sweep went on
    with open(out / "stress.csv") as f:
        assert len(list(csv.DictReader(f))) == len(TODO)
    assert (out / "stability_maps.png").stat().st_size > 10_000
    assert "| rho_init |" in (out / "boundary.md").read_text()


def test_jobs_on_dask_local_cluster(local, tmp_path):
    """The same jobs through Client.map on a LocalCluster of two worker processes: the same rows."""
    distributed = pytest.importorskip("distributed")
    _, expected = local
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as cluster:
        rows = stress.run(tmp_path, scheduler=cluster.scheduler_address, todo=TODO, log=lambda m: None)
    assert len(rows) == len(TODO)
    for r in rows:  # the runs are deterministic: bit-identical rows but for the wall time
        e = expected[_key(r)]
        assert set(r) == set(e)
        for k in set(r) - {"seconds"}:
            assert r[k] == e[k] or (_isnan(r[k]) and _isnan(e[k])), k
    assert (tmp_path / "stress.csv").exists()


def _isnan(v) -> bool:
    return isinstance(v, float) and math.isnan(v)


def test_cli_scheduler_needs_distributed(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    out = tmp_path / "o"
    assert main(["stress", "--scheduler", "tcp://127.0.0.1:1", "--quick", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'sphwarp[dask]'" in err[0]
    assert not out.exists()  # nothing written
    assert main(["stress", "--sweep", "maps"]) == 2


def test_axis_modes_polarisation():
    """A k = pi mode along x of amplitude A reads A in its own component and 0 in the other; a
    uniform contraction (the disk's smooth motion) reads ~0."""
    import numpy as np

    dp = 0.1
    i, j = np.meshgrid(np.arange(20), np.arange(20), indexing="ij")
    x0 = np.stack([i.ravel() * dp, j.ravel() * dp], axis=1)
    sign = (-1.0) ** i.ravel()
    trans = x0 + 0.01 * dp * np.stack([0 * sign, sign], axis=1)
    long = x0 + 0.01 * dp * np.stack([sign, 0 * sign], axis=1)
    m_t, m_l = stress.axis_modes(trans, x0, dp), stress.axis_modes(long, x0, dp)
    # the mode is seen along x only: the RMS over both axes' second differences halves it
    assert m_t["trans"] == pytest.approx(0.01 / math.sqrt(2)) and m_t["long"] == pytest.approx(0.0, abs=1e-12)
    assert m_l["long"] == pytest.approx(0.01 / math.sqrt(2)) and m_l["trans"] == pytest.approx(0.0, abs=1e-12)
    assert max(stress.axis_modes(0.97 * x0, x0, dp).values()) < 1e-12
