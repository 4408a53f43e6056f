"""`sphwarp bench speed` (issue 7, speed): the JSON is well formed, every figure positive and finite,
N close to the one asked for, for the disk lattice, the rings and the 3D ball (with the neighbour
count of a cubic lattice inside it); start-up counts Warp modules. `sphwarp bench scenes`: a row per
scene asked for, at the scene's own N.

No timing is asserted: the machine running the tests may be loaded.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import warp as wp

from sphwarp import Simulation
from sphwarp.experiments.bench import _list_rows, startup_times
from sphwarp.ui.cli import main


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_bench_speed_json(capsys, tmp_path):
    sizes = (2500, 4000)
    plot, table = tmp_path / "speed.png", tmp_path / "speed.csv"
    argv = ["bench", "speed", "--device", "cpu", "--json", "--no-startup", "--n", *map(str, sizes)]
    argv += ["--cases", "disk,rings", "--baseline-n", "2500", "--csv", str(table)]
    try:
        import matplotlib  # noqa: F401

        argv += ["--plot", str(plot)]
    except ImportError:
        plot = None
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)  # stdout is only the JSON (the table: stderr)
    info = res["info"]
    assert info["device"] == "cpu" and info["warp_version"] and info["cpu_threads"] >= 1
    assert len(info["loadavg"]) == 3
    rows = res["rows"]
    assert [(r["case"], r["n_requested"]) for r in rows] == [(c, n) for c in ("disk", "rings") for n in sizes]
    for r in rows:
        assert abs(r["n"] - r["n_requested"]) <= 0.05 * r["n_requested"], r
        for key in ("ms_per_rhs", "ms_per_step", "ns_per_particle_step"):
            assert _positive(r[key]), (key, r)
        assert math.isclose(r["ns_per_particle_step"], 1e6 * r["ms_per_step"] / r["n"], rel_tol=1e-9)
        assert r["evals_per_step"] == 2
    base = res["baseline"]
    assert base["n_requested"] == 2500
    if "skipped" not in base:  # the tool needs scipy, which sphwarp does not depend on
        assert base["n"] == rows[0]["n"]
        assert _positive(base["ns_per_particle_step"]) and _positive(base["ratio"])
    assert res["targets"] == []  # no target size in this run
    with open(table) as f:
        assert len(list(csv.DictReader(f))) == len(rows)
    if plot is not None:
        assert plot.stat().st_size > 0


def test_startup_counts_modules():
    st = startup_times("cpu", "disk")
    assert _positive(st["cold_start_s"]) and _positive(st["warm_start_s"])
    assert st["cold_modules_loaded"] == st["warm_modules_loaded"] == len(st["modules"]) > 0
    assert st["cold_binaries_compiled"] >= st["cold_modules_loaded"]
    assert st["warm_binaries_compiled"] == 0  # the warm start reads every module from the cache


def test_bench_speed_bad_input_is_one_line_exit_2(capsys, tmp_path):
    for argv, needle in (
        (["--cases", "disk,spheres"], "--cases"),
        (["--baseline-n", "-1"], "--baseline-n"),
        (["--plot-with", str(tmp_path / "missing.json")], "missing.json"),
    ):
        assert main(["bench", "speed", "--device", "cpu", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("sphwarp: error:") and needle in err[0], err


def _lattice_neighbours(dim: int, radius: float) -> int:
    """Points of the unit square or cubic lattice at 0 < r < ``radius`` from one of them."""
    k = np.arange(-int(radius) - 1, int(radius) + 2)
    r = np.linalg.norm(np.stack(np.meshgrid(*[k] * dim), axis=-1).reshape(-1, dim), axis=1)
    return int(((r > 0) & (r < radius)).sum())


def test_bench_speed_sphere_neighbours(capsys):
    argv = ["bench", "speed", "--device", "cpu", "--json", "--no-startup", "--baseline-n", "0"]
    assert main([*argv, "--cases", "sphere", "--n", "4000"]) == 0
    (r,) = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rows"]
    assert r["case"] == "sphere" and r["dim"] == 3
    assert abs(r["n"] - 4000) <= 400, r
    for key in ("ms_per_rhs", "ms_per_step", "ns_per_particle_step"):
        assert _positive(r[key]), (key, r)
    expected = _lattice_neighbours(3, 2.6)  # support 2h = 2.6 dp
    assert expected == 80
    assert r["list_half"] is True and r["neighbours_rows"] == r["n"]  # the CPU's half list, read whole
    assert r["neighbours_interior_rows"] > 0.1 * r["n"]
    assert r["neighbours_2h_interior"] == expected, r
    assert 0.5 * expected < r["neighbours_2h_mean"] < expected  # the surface's particles have fewer
    assert r["list_per_particle"] > r["neighbours_2h_mean"]  # the list holds the skin's pairs too


def test_list_rows_reads_both_layouts():
    """The GPU's column-major list reads back as the CPU's row-major one (both built here on a CPU)."""
    n, cap = 5, 3
    rows = np.arange(n * cap, dtype=np.int32).reshape(n, cap)

    class List:
        def __init__(self, flat, col_major):
            self.n, self.capacity, self.col_major = n, cap, col_major
            self.counts = wp.array(np.array([3, 1, 0, 2, 3], dtype=np.int32), device="cpu")
            self.nbrs = wp.array(flat, device="cpu")

    for nl in (List(rows.ravel(), 0), List(rows.T.ravel(), 1)):
        counts, got = _list_rows(nl, 1, 4)
        assert counts.tolist() == [1, 0, 2]
        assert np.array_equal(got, rows[1:4])


def test_bench_scenes_json(capsys, tmp_path):
    scenes = ("disk", "expansion_1d", "sphere")
    table = tmp_path / "scenes.csv"
    argv = ["bench", "scenes", "--device", "cpu", "--json", "--seconds", "0.2", "--csv", str(table)]
    assert main([*argv, "--scenes", ",".join(scenes)]) == 0
    captured = capsys.readouterr()
    res = json.loads(captured.out)  # stdout is only the JSON
    err = captured.err.splitlines()
    assert res["info"]["device"] == "cpu" and res["seconds_per_scene"] == 0.2
    rows = res["rows"]
    assert [r["scene"] for r in rows] == list(scenes)
    for r in rows:
        assert r["n"] == Simulation.from_scene(r["scene"], device="cpu").n, r
        assert r["error"] is None and r["steps_timed"] >= 1, r
        assert _positive(r["ms_per_step"]) and _positive(r["ns_per_particle_step"]), r
        assert math.isclose(r["ns_per_particle_step"], 1e6 * r["ms_per_step"] / r["n"], rel_tol=1e-9)
    assert r["dim"] == 3 and rows[1]["dim"] == 1
    assert any(line.startswith("sphere") for line in err)  # the table, on stderr
    with open(table) as f:
        assert [line["scene"] for line in csv.DictReader(f)] == list(scenes)


def test_bench_scenes_bad_input_is_one_line_exit_2(capsys):
    for argv, needle in (
        (["--scenes", "disk,dsik"], "did you mean 'disk'"),
        (["--scenes", ","], "--scenes"),
        (["--seconds", "0"], "--seconds"),
        (["--device", "cuda:7"], "cuda:7"),
    ):
        assert main(["bench", "scenes", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("sphwarp: error:") and needle in err[0], err
