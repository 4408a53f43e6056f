"""Signals that always stop: SIGTERM and SIGINT at random moments to `sphwarp run` subprocesses.

    python tools/signal_soak.py --runs 50            # 50 SIGTERM + 50 SIGINT, prints the tally
    python tools/signal_soak.py --runs 20 --json     # the CI subset (tests/interface/test_signal_soak.py)

Each run is `python -m sphwarp run expansion_1d` (201 particles, every velocity but one non-zero,
so a zero-filled row is visible) with --every/--checkpoint-every drawn from a few patterns, half
of them writing a frame and a checkpoint every step.  The signal comes at a random moment: for
about a fifth of the runs while Python still imports Warp and sphwarp or the run is being set up
(0 to 0.45 s after sphwarp's first line installed its handler, seen in /proc/PID/status, before
any output exists), for the others at a random time after the output's temporary file appeared;
one run in eight gets a second signal soon after the first.  Python's own start-up before that
first line (tens of ms; the ``handler_after`` figures) is beyond any program's reach: a signal
there has the system's default effect (the process ends, having written nothing).

A run passes when it exits 130 within 2 s of the (first) signal, prints no traceback, leaves no
``.part`` or ``.lock``, and, where it had started writing, leaves an output whose frames are whole
(status interrupted, every frame dataset as long as the index, the last frame finite, with
non-zero x, v, p and rho > 0) and a checkpoint that restarts (`run --restart ... --steps 1`, in
this process).  Several runs go at once (``--jobs``) to keep the wall time down.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BOUND_S = 2.0  # exit within this long after the signal (the bound)
PATTERNS = [(1, 1), (5, None), (1, 1), (3, 7)]  # (--every, --checkpoint-every)


def _child_setup() -> None:
    """Default dispositions in the child, even where the caller runs with SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def _handler_installed(pid: int) -> bool:
    """Whether the process catches SIGTERM (/proc/PID/status SigCgt): only sphwarp's own code
    installs a SIGTERM handler, first thing when it starts (sphwarp/__main__.py)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            line = next(ln for ln in fh if ln.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))


def plan(runs: int, seed: int) -> list[dict]:
    """``runs`` SIGTERM and ``runs`` SIGINT deliveries, interleaved, each with its moment."""
    rng = random.Random(seed)
    out = []
    for k in range(2 * runs):
        every, ckpt = PATTERNS[k // 2 % len(PATTERNS)]
        early = rng.random() < 0.2
        out.append(
            {
                "id": k,
                "signal": "SIGTERM" if k % 2 == 0 else "SIGINT",
                "every": every,
                "checkpoint_every": ckpt,
                "early": early,
                "delay": rng.uniform(0.0, 0.45) if early else rng.uniform(0.0, 0.8),
                "twice": rng.random() < 0.125,
                "second_after": rng.uniform(0.0, 0.05),
            }
        )
    return out


def _run_one(case: dict, folder: Path) -> dict:
    out = folder / "o.h5"
    argv = [sys.executable, "-m", "sphwarp", "run", "expansion_1d", "--steps", "1000000"]
    argv += ["--device", "cpu", "--every", str(case["every"]), "--out", str(out)]
    if case["checkpoint_every"]:
        argv += ["--checkpoint-every", str(case["checkpoint_every"])]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=_child_setup
    )
    started_writing = False
    t0 = time.monotonic()
    deadline = t0 + 60
    while time.monotonic() < deadline and proc.poll() is None and not _handler_installed(proc.pid):
        time.sleep(0.002)
    handler_s = time.monotonic() - t0  # Python's own start-up, before any line of sphwarp runs
    if not case["early"]:  # wait for the output's temporary file, then a random moment more
        while time.monotonic() < deadline and proc.poll() is None:
            if any(_size(p) > 0 for p in folder.glob(".o.h5.*.part")):  # not the empty probe of setup
                started_writing = True
                break
            time.sleep(0.01)
    time.sleep(case["delay"])
    sig = getattr(signal, case["signal"])
    sent = time.monotonic()
    alive = proc.poll() is None
    proc.send_signal(sig)
    if case["twice"]:
        time.sleep(case["second_after"])
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60)
        took = time.monotonic() - sent
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        took = float("inf")
    return {
        **case,
        "rc": proc.returncode,
        "alive_at_signal": alive,
        "started_writing": started_writing,
        "handler_s": round(handler_s, 3),
        "stop_s": round(took, 3),
        "stderr_tail": err.strip().splitlines()[-3:],
        "traceback": "Traceback" in err or "Exception ignored" in err,
    }


def _check_files(r: dict, folder: Path) -> list[str]:
    """What is wrong with the files a run left (empty: nothing)."""
    import numpy as np

    from sphwarp.io import read_run

    faults = [f"left {p.name}" for p in folder.iterdir() if p.name.endswith((".part", ".lock"))]
    out = folder / "o.h5"
    if r["started_writing"] and not out.exists():
        faults.append("no output although it had started writing")
    if out.exists():
        try:
            d = read_run(out)
        except Exception as e:  # any unreadable file is the fault being looked for
            return [*faults, f"output unreadable: {type(e).__name__}: {e}"]
        frames = len(d["step"])
        if d["attrs"].get("status") != "interrupted":
            faults.append(f"status {d['attrs'].get('status')!r}")
        if frames < 1 or any(len(d[k]) != frames for k in ("t", "h", "x", "v", "rho", "p")):
            faults.append("frame datasets of unequal length")
        elif not all(np.isfinite(d[k][-1]).all() for k in ("x", "v", "rho", "p")):
            faults.append("non-finite last frame")
        elif not ((d["rho"][-1] > 0).all() and d["v"][-1].any() and d["x"][-1].any()):
            faults.append("zero-filled last frame")
        elif not d["p"][-1].any() and (d["rho"][-1] != d["attrs"]["config"]["rho0"]).any():
            faults.append("zero-filled pressure in the last frame")  # p = 0 only where rho = rho0
    ckpt = folder / "o.ckpt.h5"
    if ckpt.exists():
        from sphwarp.ui.cli import main

        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(["run", "--restart", str(ckpt), "--steps", "1", "--device", "cpu"])
        if rc != 0:
            faults.append(f"checkpoint does not restart: {err.getvalue().strip().splitlines()[-1:]}")
    return faults


def soak(runs: int, seed: int, jobs: int, keep: Path | None = None) -> dict:
    """Run the plan; returns the tally and every run's record."""
    base = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="sphwarp_soak_"))
    cases = plan(runs, seed)
    folders = {c["id"]: base / f"run{c['id']:03d}" for c in cases}
    for f in folders.values():
        f.mkdir(parents=True)
    t0 = time.monotonic()
    lock = threading.Lock()
    done: list[dict] = []

    def go(case):
        r = _run_one(case, folders[case["id"]])
        with lock:
            done.append(r)
        return r

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(go, cases))
    runs_s = time.monotonic() - t0
    for r in done:  # file checks and restarts in this (main) thread, after the runs
        faults = []
        if r["rc"] != 130:
            faults.append(f"exit {r['rc']}")
        if r["stop_s"] > BOUND_S:
            faults.append(f"stopped {r['stop_s']} s after the signal")
        if r["traceback"]:
            faults.append("traceback")
        r["faults"] = faults + _check_files(r, folders[r["id"]])
    if not keep:
        shutil.rmtree(base, ignore_errors=True)
    done.sort(key=lambda r: r["id"])
    tally = {
        "runs": len(done),
        "passed": sum(not r["faults"] for r in done),
        "sigterm": sum(r["signal"] == "SIGTERM" for r in done),
        "sigint": sum(r["signal"] == "SIGINT" for r in done),
        "every_1_checkpoint_every_1": sum(r["every"] == 1 and r["checkpoint_every"] == 1 for r in done),
        "early": sum(r["early"] for r in done),
        "twice": sum(r["twice"] for r in done),
        "exit_130": sum(r["rc"] == 130 for r in done),
        "max_stop_s": max(r["stop_s"] for r in done),
        "handler_after_s": sorted(r["handler_s"] for r in done)[len(done) // 2],
        "handler_after_max_s": max(r["handler_s"] for r in done),
        "wrote_output": sum((folders[r["id"]] / "o.h5").exists() or r["started_writing"] for r in done),
        "seconds": round(time.monotonic() - t0, 1),
        "runs_seconds": round(runs_s, 1),
    }
    return {"tally": tally, "failures": [r for r in done if r["faults"]], "records": done}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=50, help="runs per signal (default 50)")
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--jobs", type=int, default=4, help="runs at once (default 4)")
    ap.add_argument("--keep", type=Path, help="keep the runs' folders here")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON object")
    args = ap.parse_args(argv)
    res = soak(args.runs, args.seed, args.jobs, args.keep)
    if args.json:
        print(json.dumps({k: res[k] for k in ("tally", "failures")}))
    else:
        t = res["tally"]
        print(
            f"{t['passed']} of {t['runs']} runs passed ({t['sigterm']} SIGTERM, {t['sigint']} SIGINT; "
            f"{t['every_1_checkpoint_every_1']} with --every 1 --checkpoint-every 1, {t['early']} signalled "
            f"during start-up, {t['twice']} signalled twice): {t['exit_130']} exited 130, slowest stop "
            f"{t['max_stop_s']:.2f} s after the signal (bound {BOUND_S:g} s); {t['wrote_output']} had "
            f"started writing; {t['seconds']:.0f} s in all.  Python's start-up before sphwarp's handler: "
            f"median {t['handler_after_s']:.3f} s, at most {t['handler_after_max_s']:.3f} s"
        )
        for r in res["failures"]:
            print(f"FAIL run {r['id']} {r['signal']} {r}")
    return 0 if not res["failures"] else 1


if __name__ == "__main__":
    sys.exit(main())
