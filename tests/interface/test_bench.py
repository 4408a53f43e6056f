"""`sphwarp bench speed` (issue 7, speed): the JSON is well formed, every figure positive and finite,
N close to the one asked for, for the disk lattice and the rings; start-up counts Warp modules.

No timing is asserted: the machine running the tests may be loaded.
"""

from __future__ import annotations

import csv
import json
import math

from sphwarp.experiments.bench import CASES, startup_times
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
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    info = res["info"]
    assert info["device"] == "cpu" and info["warp_version"] and info["cpu_threads"] >= 1
    assert len(info["loadavg"]) == 3
    rows = res["rows"]
    assert [(r["case"], r["n_requested"]) for r in rows] == [(c, n) for c in CASES for n in sizes]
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
        (["--cases", "disk,sphere"], "--cases"),
        (["--baseline-n", "-1"], "--baseline-n"),
        (["--plot-with", str(tmp_path / "missing.json")], "missing.json"),
    ):
        assert main(["bench", "speed", "--device", "cpu", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("sphwarp: error:") and needle in err[0], err
