"""Property-based fuzzing of scene files and --set values: every bad input exits 2 with one line."""

from __future__ import annotations

import contextlib
import io
import math
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sphwarp.config import BUILDER_KEYS, COMMON_KEYS
from sphwarp.ui.cli import main

KEYS = {**COMMON_KEYS, **BUILDER_KEYS["disk"]}
ALLOWED = set(KEYS) | {"builder", "units"}


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return '"' + v.replace("\\", "").replace('"', "") + '"'


words = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=10)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])


@st.composite
def bad_assignment(draw):
    """(key, value) that the scene schema must reject."""
    kind = draw(st.sampled_from(["unknown", "value"]))
    if kind == "unknown":
        return draw(words.filter(lambda k: k not in ALLOWED)), draw(st.integers(0, 5))
    key = draw(st.sampled_from(sorted(k for k, s in KEYS.items() if s.kind != "str" or s.choices)))
    spec = KEYS[key]
    if spec.kind == "float":
        options = [non_finite, words, st.booleans(), st.lists(st.floats(0, 1), max_size=2)]
        if spec.lo is not None:
            options.append(
                st.floats(max_value=spec.lo, exclude_max=not spec.strict, allow_nan=False, width=32)
            )
        return key, draw(st.one_of(*options))
    if spec.kind == "int":
        bad_ints = st.integers(-1000, 1000).filter(lambda i: spec.choices and i not in spec.choices)
        options = [st.floats(0.1, 9.9).filter(lambda f: not f.is_integer()), words, non_finite, bad_ints]
        if spec.lo is not None:
            options.append(st.integers(max_value=int(spec.lo) - 1))
        return key, draw(st.one_of(*options))
    if spec.kind == "bool":
        return key, draw(st.one_of(st.integers(), words, st.floats(allow_nan=False)))
    if spec.kind == "vector":
        wrong_len = st.lists(st.floats(-10, 10), min_size=0, max_size=5).filter(lambda v: len(v) != 2)
        return key, draw(st.one_of(wrong_len, st.lists(non_finite, min_size=2, max_size=2), words))
    return key, draw(words.filter(lambda w: w not in spec.choices))  # str with choices


def _run(argv: list[str]) -> tuple[int, list[str]]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue().strip().splitlines()


def _assert_rejected(argv: list[str], out: Path) -> None:
    code, err = _run([*argv, "--out", str(out)])
    assert code == 2, (argv, err)
    assert len(err) == 1 and err[0].startswith("sphwarp: error:"), (argv, err)
    assert "Traceback" not in err[0]
    assert not out.exists() and not [p for p in out.parent.iterdir() if p.name.endswith((".part", ".lock"))]


FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(bad_assignment())
def test_bad_set_values_exit_2(kv):
    key, value = kv
    with tempfile.TemporaryDirectory() as d:
        _assert_rejected(["run", "disk", "--set", f"{key}={_toml(value)}"], Path(d) / "o.h5")


@settings(max_examples=60, deadline=None)
@given(bad_assignment(), st.sampled_from(["value", "garbage", "nobuilder"]))
def test_bad_scene_files_exit_2(kv, how):
    key, value = kv
    text = {
        "value": f"builder = 'disk'\ndt = 0.001\ndp = 0.004\n{key} = {_toml(value)}\n",
        "garbage": f"builder = 'disk'\n{key} = = {_toml(value)}\n[[\n",
        "nobuilder": f"dt = 0.001\n{key} = {_toml(value)}\n",
    }[how]
    with tempfile.TemporaryDirectory() as d:
        scene = Path(d) / "fuzz.toml"
        scene.write_text(text)
        _assert_rejected(["run", str(scene)], Path(d) / "o.h5")
