"""Signals that always stop (issue 15): 50 SIGTERM and 50 SIGINT at random moments, including
during Python's import of Warp and sphwarp, to `sphwarp run` subprocesses, half of them with
--every 1 --checkpoint-every 1 (tools/signal_soak.py, four runs at a time; about a minute on two
cores).  Every run exits 130 within 2 s of the signal with no traceback and no .part, its last
frame whole, its checkpoint restartable."""

from __future__ import annotations

import json
import os
import subprocess
import sys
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
