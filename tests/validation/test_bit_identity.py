"""The physics is bit-identical to arrays recorded before the code was restructured.

``tools/bit_identity.py --check`` reruns four fixed CPU runs (disk 1000 steps, rings 500,
box_tank 200, expansion_1d to t = 2.26) and compares the SHA-256 of every final array (x, v,
rho, S, the rigid bodies' q and u) with ``tests/data/bit_identity.json``.  A change that alters
any result by one bit fails here; one that does so on purpose records the file anew
(``--record``) and says why in its commit.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_final_arrays_are_bit_identical_to_the_record():
    cmd = [
        sys.executable,
        str(ROOT / "tools" / "bit_identity.py"),
        "--check",
        str(ROOT / "tests" / "data" / "bit_identity.json"),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    report = [line for line in proc.stdout.splitlines() if line.strip()]
    assert proc.returncode == 0, "\n".join(report) + proc.stderr[-2000:]
    assert sum(line.endswith("bit-identical") for line in report) == 4, report
