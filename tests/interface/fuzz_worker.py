"""Runs fuzz cases of tests/interface/test_fuzz_commands.py in one process (one Python start-up for
hundreds of cases): ``python fuzz_worker.py CASES.json WORLD INPUTS``.

For each case it calls :func:`sphwarp.ui.cli.main` under an alarm (a hang becomes a fault), with
the process's stdout and stderr (file descriptors 1 and 2, so C libraries' output too) sent to a
file, and prints one JSON line: what came out, any exception that escaped ``main``, and what
changed in the folders WORLD (every file's bytes) and INPUTS (the names).  A line ``start K`` goes
out before case K, so that the test knows which case a crash (segfault) or a hang took down.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

TOKEN = "@WORLD@"  # tests/interface/test_fuzz_commands.py's WORLD


class CaseTimeout(BaseException):  # not an Exception: no `except Exception` in the code swallows it
    pass


def _alarm(signum, frame):
    raise CaseTimeout


def snapshot(folder: Path, contents: bool = True) -> dict:
    """name -> what it is (a file's SHA-256, a link's target, a folder's or FIFO's kind), recursively."""
    out = {}
    for root, dirs, files in os.walk(os.fsencode(folder)):
        for name in dirs + files:
            p = os.path.join(root, name)
            key = os.fsdecode(os.path.relpath(p, os.fsencode(folder)))
            if os.path.islink(p):
                out[key] = "link:" + os.fsdecode(os.readlink(p))
            elif os.path.isdir(p):
                out[key] = "dir"
            elif not os.path.isfile(p):
                out[key] = "special"
            elif contents:
                with open(p, "rb") as fh:
                    out[key] = hashlib.sha256(fh.read()).hexdigest()
            else:
                out[key] = "file"
    return out


def diff(before: dict, after: dict) -> list[str]:
    changes = [f"new {k}" for k in sorted(set(after) - set(before))]
    changes += [f"gone {k}" for k in sorted(set(before) - set(after))]
    changes += [f"changed {k}" for k in sorted(set(before) & set(after)) if before[k] != after[k]]
    return changes


def run_case(main, case: dict, world: Path, inputs: Path) -> dict:
    """One case: exit code, output lines, escaped exception, changes to the folders."""
    before, names = snapshot(world), snapshot(inputs, contents=False)
    own = {p: hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in case.get("inputs", [])}
    saved = os.dup(1), os.dup(2)
    with tempfile.TemporaryFile() as cap:
        os.dup2(cap.fileno(), 1)
        os.dup2(cap.fileno(), 2)
        sys.stdout = io.TextIOWrapper(os.fdopen(os.dup(1), "wb"), write_through=True)
        sys.stderr = io.TextIOWrapper(
            os.fdopen(os.dup(2), "wb"), write_through=True, errors="backslashreplace"
        )
        escaped, rc, t0 = None, None, time.monotonic()
        signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(int(case.get("timeout", 30)))
        try:
            rc = main(case["argv"])
        except CaseTimeout:
            escaped = f"hang: no answer within {case.get('timeout', 30)} s"
        except BaseException as e:  # what the test looks for: anything that escapes main
            escaped = "".join(traceback.format_exception(type(e), e, e.__traceback__))
        finally:
            signal.alarm(0)
            for stream in (sys.stdout, sys.stderr):
                stream.flush()
            sys.stdout.close()
            sys.stderr.close()
            sys.stdout, sys.stderr = sys.__stdout__, sys.__stderr__
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
        secs = time.monotonic() - t0
        cap.seek(0)
        text = cap.read().decode("utf-8", "backslashreplace")
    after = snapshot(world)
    changes = diff(before, after)
    changes += [c for c in diff(names, snapshot(inputs, contents=False)) if not c.startswith("changed")]
    changes += [
        f"changed input {p}" for p, h in own.items() if hashlib.sha256(Path(p).read_bytes()).hexdigest() != h
    ]
    return {"id": case["id"], "rc": rc, "escaped": escaped, "output": text, "changes": changes, "secs": secs}


def main_worker(argv: list[str]) -> int:
    cases_file, world, inputs = argv[1], Path(argv[2]), Path(argv[3])
    with open(cases_file) as fh:
        cases = json.load(fh)
    out = os.fdopen(os.dup(1), "w", buffering=1)  # the report goes to the real stdout
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    from sphwarp.ui.cli import main

    for case in cases:
        print(f"start {case['id']}", file=out, flush=True)
        case = {  # the world's name in the arguments is this worker's own copy of it
            **case,
            "argv": [a.replace(TOKEN, str(world)) for a in case["argv"]],
            "inputs": [a.replace(TOKEN, str(world)) for a in case.get("inputs", [])],
        }
        print(json.dumps(run_case(main, case, world, inputs)), file=out, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main_worker(sys.argv))
