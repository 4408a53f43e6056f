"""Run issue 7's peers and sphwarp on this CPU and print one table (us per particle per full step).

    python tools/peers/run_peers.py [--peer-python /tmp/peervenv/bin/python] [--repeat 1]
                                    [--only sphwarp numpy numba pysph] [--lock /tmp/sphwarp-timing.lock]

Run it with the project's Python (sphwarp, warp; scipy for the NumPy baseline).  Numba and PySPH
run under ``--peer-python`` (default $PEER_PYTHON, else /tmp/peervenv/bin/python), a separate venv
made from tools/peers/requirements.txt (README.md, section Peers).  Every case is a fresh process wrapped in
``flock LOCK`` (the machine is shared) with the 1/5/15-min load averages read just before it;
with ``--repeat R`` each case runs R times and the fastest is kept.  Numba's threading layer
(OpenMP here) and PySPH's OpenMP run with OMP_WAIT_POLICY=PASSIVE (``--omp-wait``): on a shared
machine, GOMP's default spinning at each barrier made their 2-thread runs 2-3x slower than 1 thread.
A case that fails prints its last error line in the table instead of a number.

Cases: sphwarp `bench --n 160000` (the headline figure) and the same lattice on 1 thread and with
XSPH; the NumPy + cKDTree baseline (tools/baseline/numpy_step.py); the Numba cell-list peer
(tools/peers/numba_wcsph.py) on 1 and 2 threads, without and with XSPH; PySPH's elliptical drop
(--nx 100, 31k) serial and OpenMP with 2 threads (tools/peers/pysph_drop.py), beside sphwarp's
own elliptical_drop scene at the same N.  "ratio" = the case's time / the sphwarp row it is
compared with (the `vs` column).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def run_json(cmd: list[str], lock: str | None, env: dict | None = None) -> tuple[dict | None, str, str]:
    """Run ``cmd`` (printing one JSON line last) under the lock; (result or None, load, error)."""
    load = loadavg()
    cmd = ["sh", "-c", 'cat /proc/loadavg >&2; exec "$@"', "sh", *cmd]  # the load once the lock is held
    if lock and shutil.which("flock"):
        cmd = ["flock", lock, *cmd]
    env = dict(os.environ, **(env or {}))
    # the peer venv has no sphwarp installed: every case imports this tree's
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    r = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        check=False,
    )
    err_lines = r.stderr.strip().splitlines()
    if err_lines and len(err_lines[0].split()) >= 3:
        load = " ".join(err_lines[0].split()[:3])
    lines = [ln for ln in r.stdout.strip().splitlines() if ln.startswith(("{", "["))]
    if r.returncode != 0 or not lines:
        tail = (err_lines[-1:] or r.stdout.strip().splitlines()[-1:] or ["no output"])[0]
        return None, load, f"failed (rc {r.returncode}): {tail[:120]}"
    return json.loads(lines[-1]), load, ""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--peer-python", default=os.environ.get("PEER_PYTHON", "/tmp/peervenv/bin/python"))
    ap.add_argument("--n", type=int, default=160_000)
    ap.add_argument("--nx", type=int, default=100, help="PySPH drop resolution (100: 31k particles)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--only", nargs="+", default=["sphwarp", "numpy", "numba", "pysph"])
    ap.add_argument("--lock", default="/tmp/sphwarp-timing.lock", help="flock file ('' for none)")
    ap.add_argument("--json", default=None, help="also write all rows to this JSON file")
    ap.add_argument("--omp-wait", default="PASSIVE", help="OMP_WAIT_POLICY of Numba and PySPH ('' to leave)")
    a = ap.parse_args()
    py, peer = sys.executable, a.peer_python
    n, nx = str(a.n), str(a.nx)
    case = str(HERE / "sphwarp_case.py")
    drop_ref = "sphwarp elliptical_drop +XSPH"
    # (label, threads, command, kind of output, extra environment, label of the sphwarp row compared with)
    omp = {"OMP_WAIT_POLICY": a.omp_wait} if a.omp_wait else {}
    cases = []
    if "sphwarp" in a.only:
        bench = [py, "-m", "sphwarp", "bench", "--n", n, "--json", "--no-startup", "--cases", "disk"]
        bench += ["--baseline-n", "0"]
        lattice = [py, case, "lattice", "--n", n, "--json", "--threads"]
        cases += [
            ("sphwarp bench (lattice)", "2", bench, "bench", None, None),
            ("sphwarp lattice", "1", lattice + ["1"], "us", None, "bench"),
            ("sphwarp lattice +XSPH", "2", lattice + ["2", "--xsph"], "us", None, "bench"),
        ]
    if "numpy" in a.only:
        baseline = [py, str(ROOT / "tools/baseline/numpy_step.py"), "--n", n, "--numpy-only"]
        cases.append(("NumPy + cKDTree", "1", baseline, "numpy", None, "bench"))
    if "numba" in a.only:
        numba = [peer, str(HERE / "numba_wcsph.py"), "--n", n, "--threads", "1", "2", "--json"]
        cases += [
            ("Numba cell list", "1,2", numba, "numba", omp, "bench"),
            ("Numba cell list +XSPH", "1,2", numba + ["--xsph"], "numba", omp, "sphwarp lattice +XSPH"),
        ]
    if "sphwarp" in a.only or "pysph" in a.only:
        cases.append((drop_ref, "2", [py, case, "drop", "--nx", nx, "--xsph", "--threads", "2", "--json"],
                      "us", None, None))  # fmt: skip
    if "pysph" in a.only:
        drop = [peer, str(HERE / "pysph_drop.py"), "--nx", nx, "--json"]
        omp1, omp2 = dict(omp, OMP_NUM_THREADS="1"), dict(omp, OMP_NUM_THREADS="2")
        cubic = drop + ["--kernel", "CubicSpline"]
        cases += [
            ("PySPH elliptical_drop", "1", drop, "us", omp1, drop_ref),
            ("PySPH elliptical_drop --openmp", "2", drop + ["--openmp"], "us", omp2, drop_ref),
            ("PySPH drop, CubicSpline", "1", cubic, "us", omp1, drop_ref),
            ("PySPH drop, CubicSpline --openmp", "2", cubic + ["--openmp"], "us", omp2, drop_ref),
        ]

    rows = []  # dicts: label, threads, n, us, load, vs, error
    for label, threads, cmd, key, env, vs in cases:
        best: list[dict] = []
        for _ in range(a.repeat):
            res, load, err = run_json(cmd, a.lock or None, env)
            if res is None:
                got = [{"us": None, "error": err}]
            elif key == "bench":
                r = res["rows"][0] if isinstance(res, dict) and "rows" in res else res
                got = [{"n": r["n"], "us": 1e-3 * r["ns_per_particle_step"]}]
            elif key == "numpy":
                got = [{"n": res["n"], "us": 1e-3 * res["ns_per_particle_step"]}]
            elif key == "numba":
                note = f"{res['dtype']}, {res['threading_layer']}"
                got = [
                    {"threads": str(r["threads"]), "n": r["n"], "us": r["us_per_particle_step"], "note": note}
                    for r in res["runs"]
                ]
            else:
                got = [{"n": res["n"], "us": res["us_per_particle_step"]}]
            for g in got:
                g.update(
                    {k: v for k, v in (("label", label), ("threads", threads), ("n", None)) if k not in g}
                )
                g.update(load=load, vs=vs)
            if not best:
                best = got
            else:
                for i, g in enumerate(got):
                    if g["us"] is not None and (best[i]["us"] is None or g["us"] < best[i]["us"]):
                        best[i] = g
            shown = ", ".join(f"{g['us']:.3f}" if g["us"] else g.get("error", "-") for g in got)
            print(f"  {label}: {shown}  (load {load})", file=sys.stderr, flush=True)
        rows += best

    ref = {r["label"]: r["us"] for r in rows if r["label"].startswith("sphwarp") and r["threads"] != "1"}
    ref["bench"] = ref.get("sphwarp bench (lattice)")
    print("| case | threads | N | us/particle-step | ratio | vs | load 1/5/15 min |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        base = ref.get(r["vs"]) if r["vs"] else None
        us = f"{r['us']:.3f}" if r["us"] is not None else r.get("error", "-")
        ratio = f"{r['us'] / base:.2f}" if (r["us"] is not None and base) else ""
        vs = {"bench": "sphwarp bench"}.get(r["vs"], r["vs"] or "")
        label = r["label"] + (f" ({r['note']})" if r.get("note") else "")
        print(f"| {label} | {r['threads']} | {r['n'] or ''} | {us} | {ratio} | {vs} | {r['load']} |")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
