"""Signals that always stop (issue 15): 50 SIGTERM and 50 SIGINT at random moments, including
during Python's import of Warp and sphwarp, to `sphwarp run` subprocesses, half of them with
--every 1 --checkpoint-every 1 (tools/signal_soak.py, four runs at a time; about a minute on two
cores).  Every run exits 130 within 2 s of the signal with no traceback and no .part, its last
frame whole, its checkpoint restartable."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RUNS = 50  # per signal


@pytest.mark.soak
def test_fifty_sigterm_and_fifty_sigint_all_stop_cleanly():
    r = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "signal_soak.py"), "--runs", str(RUNS), "--json"],
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    res = json.loads(r.stdout.strip().splitlines()[-1])
    tally, failures = res["tally"], res["failures"]
    print(tally)
    assert not failures, [(f["id"], f["signal"], f["faults"], f["stderr_tail"], f["delay"]) for f in failures]
    assert r.returncode == 0, r.stderr[-2000:]
    assert tally["sigterm"] == RUNS and tally["sigint"] == RUNS and tally["exit_130"] == 2 * RUNS
    assert tally["every_1_checkpoint_every_1"] >= RUNS // 2 and tally["early"] >= 5 and tally["twice"] >= 5
    assert tally["max_stop_s"] <= 2.0  # the bound (the tool checks each run against it too)
    assert tally["wrote_output"] >= RUNS  # most runs were stopped while writing


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "sigint"])
def test_signal_under_view_closes_the_output(tmp_path, sig):
    """`run --view --out`: SIGTERM or Ctrl-C closes the file (exit 130), no .part or .lock left."""
    pytest.importorskip("viser")
    from sphwarp.io import read_run

    out = tmp_path / "v.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sphwarp", "run", "lattice_1d", "--view", "--port", "0", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None and not list(tmp_path.glob(".v.h5.*.part")):
        time.sleep(0.05)
    time.sleep(1.0)  # a few frames
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith((".part", ".lock"))]
    d = read_run(out)
    assert d["attrs"]["status"] == "interrupted" and len(d["step"]) >= 1
