"""One-line errors everywhere (issue 15): hundreds of generated bad inputs across run, check, bench,
stress, dispersion, render, view and restart, each answered with exit code 2 and one line
``sphwarp: error: ...``: no traceback, no crash, no hang, no file clobbered, nothing left behind.

The cases (an explicit list from a seeded generator, counted below) run in two worker processes
(tests/interface/fuzz_worker.py: ``sphwarp.ui.cli.main`` in-process under an alarm, stdout and
stderr captured at the file descriptors); a worker that dies (a segfault) or stops answering names
the case it was on.  Every output a case names lies in one folder, WORLD, beside sentinel files
(an existing run file, movie, CSV, a folder, a FIFO, links); after every case WORLD holds exactly
the same files with the same bytes.  The kinds:

- arguments: bad numbers (0, -1, nan, inf, 1e308, 1e-300, 400 digits, words) for every numeric
  option of every command, unknown choices, sizes whose memory cannot exist;
- --set and scene files: TOML nesting (``units = {a=1}``, deep tables, arrays of tables, nested
  arrays), NUL bytes (raw and escaped), non-UTF-8 bytes, wrong types per key, huge sizes;
- paths: /proc, a path under a regular file, a folder given as a file, a missing folder, a name
  that is not UTF-8 (os.fsdecode of bytes), a FIFO as scene file or checkpoint (must not block),
  links at the output and at its lock, an existing output without --force;
- checkpoints, structure-aware: every dataset of three real checkpoints (fluid, solid, 1D)
  dropped, reshaped, retyped, filled with values out of range, stored externally, virtually,
  through an external or soft link, as a group; every scalar missing, mistyped, non-finite,
  negative, absurd; the config as a list, an int, not JSON, without its scene; ``state`` as a
  dataset; version and checksum faults.  Each is re-signed so that its own check refuses it;
- run files for render and view: missing or mis-shaped datasets, no frames, attributes wrong,
  external or virtual storage, declared but unwritten data, non-finite positions.
"""

from __future__ import annotations

import json
import os
import random
import socket
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.io import CHECKSUM_ATTR, state_checksum, write_checkpoint
from sphwarp.ui.cli import main

ROOT = Path(__file__).resolve().parents[2]
WORKER = Path(__file__).with_name("fuzz_worker.py")
SEED = 15
MIN_CASES = 500
BAD_NUMBERS = ["0", "-1", "nan", "inf", "-inf", "1e308", "-1e308", "1e-300", "9" * 400, "x", "", "1.5e"]
NON_UTF8 = os.fsdecode(b"\xff\xfe-name")


# -- the world: sentinel files every case must leave as they are -------------------------------------


WORLD = "@WORLD@"  # in the cases' arguments: each worker's own copy of the world (fuzz_worker.py)


def world_paths(world: Path) -> dict:
    """The sentinels and path traps of a world, by role."""
    return {
        "sentinel_h5": world / "sentinel.h5",
        "sentinel_gif": world / "sentinel.gif",
        "sentinel_csv": world / "sentinel.csv",
        "sentinel_png": world / "sentinel.png",
        "dir_h5": world / "adir.h5",
        "reg": world / "regular",
        "fifo_h5": world / "fifo.h5",
        "fifo_toml": world / "fifo.toml",
        "fifo_json": world / "fifo.json",
        "link_h5": world / "link.h5",
        "dangling_h5": world / "dangling.h5",
    }


def make_world(world: Path) -> dict:
    """Sentinels and path traps in ``world``; returns their paths by role."""
    world.mkdir()
    p = world_paths(world)
    for k in ("sentinel_h5", "sentinel_gif", "sentinel_csv", "sentinel_png", "reg"):
        p[k].write_bytes(b"precious " + k.encode())
    p["dir_h5"].mkdir()
    (p["dir_h5"] / "inside").write_text("kept")
    for k in ("fifo_h5", "fifo_toml", "fifo_json"):
        os.mkfifo(p[k])
    p["link_h5"].symlink_to(p["sentinel_h5"])
    p["dangling_h5"].symlink_to(world / "nowhere.h5")
    (world / "locked.h5.lock").symlink_to(p["sentinel_h5"])  # a link planted at a lock name
    return p


def bad_paths(world: Path, suffix: str) -> list[str]:
    """Output names that must be refused (or, for an existing file, refused without --force)."""
    return [
        f"/proc/sphwarp_fuzz{suffix}",
        f"/proc/self/fuzz{suffix}",
        f"/sys/fuzz{suffix}",
        str(world / "regular" / f"under_a_file{suffix}"),
        str(world / "missing_dir" / f"x{suffix}"),
        str(world / "adir.h5") if suffix == ".h5" else str(world / f"adir.h5/inside/x{suffix}"),
        "",
        " ",
    ]


# -- checkpoints and run files to mutate -------------------------------------------------------------


def resign(f: h5py.File) -> None:
    g = f["state"]
    f.attrs[CHECKSUM_ATTR] = state_checksum({k: g[k][()] for k in g}, dict(g.attrs))


def replace(g, name, data=None, **kw) -> None:
    del g[name]
    g.create_dataset(name, data=data, **kw)


def dataset_mutations(name: str, a: np.ndarray, n: int) -> list[tuple[str, object, bool]]:
    """(label, mutate(f, aux), re-sign) for one state dataset: each must be refused."""

    def with_array(b):
        return lambda f, aux: replace(f["state"], name, b)

    out = []
    if name != "xc":  # xc is optional (older checkpoints): dropping it is allowed
        out.append(("drop", lambda f, aux: f["state"].__delitem__(name), True))
    out.append(("one_more_row", with_array(np.concatenate([a, a[:1]])), True))
    if a.shape[0] > 1:
        out.append(("one_row_less", with_array(a[:-1]), True))
    out.append(("extra_axis", with_array(a[..., None]), True))
    if a.ndim > 1:
        out.append(("flattened", with_array(a.reshape(-1)), True))
    out.append(("empty", with_array(a[:0]), True))
    for dt in ("f8", "i8", "i1", "u4", "c8", "?") if a.dtype.kind == "f" else ("i8", "f4", "u1", "?"):
        if np.dtype(dt) != a.dtype:
            out.append((f"dtype_{dt}", with_array(a.astype(dt)), True))
    out.append(("strings", with_array(np.array([b"x"] * max(a.shape[0], 1))), True))
    if a.dtype.kind == "f":
        for label, v in (("nan", np.nan), ("inf", np.inf), ("neg_inf", -np.inf)):
            b = a.copy()
            b.flat[len(b.flat) // 2] = v
            out.append((label, with_array(b), True))
    if name in ("m", "rho"):
        for label, v in (("zero", 0.0), ("negative", -1.0)):
            b = a.copy()
            b.flat[0] = v
            out.append((label, with_array(b), True))
    if name in ("perm", "nl_nbrs", "nl_counts"):
        for label, v in (("minus_one", -1), ("n", n), ("huge", 2**31 - 1), ("min", -(2**31))):
            b = a.copy()
            b.flat[len(b.flat) // 3] = v
            out.append((label, with_array(b), True))
    if name == "perm":
        out.append(("all_zero", with_array(np.zeros_like(a)), True))

    def external(f, aux):
        host = aux / f"host_{name}.bin"
        host.write_bytes(a.tobytes())
        del f["state"][name]
        f["state"].create_dataset(name, shape=a.shape, dtype=a.dtype, external=[(str(host), 0, a.nbytes)])

    def virtual(f, aux):
        src = aux / f"src_{name}.h5"
        with h5py.File(src, "w") as s:
            s.create_dataset(name, data=a)
        layout = h5py.VirtualLayout(shape=a.shape, dtype=a.dtype)
        layout[...] = h5py.VirtualSource(str(src), name, shape=a.shape)
        del f["state"][name]
        f["state"].create_virtual_dataset(name, layout)

    def external_link(f, aux):
        src = aux / f"link_{name}.h5"
        with h5py.File(src, "w") as s:
            s.create_dataset(name, data=a)
        del f["state"][name]
        f["state"][name] = h5py.ExternalLink(str(src), name)

    def soft_link(f, aux):
        f["copy_" + name] = a
        del f["state"][name]
        f["state"][name] = h5py.SoftLink("/copy_" + name)

    def group(f, aux):
        del f["state"][name]
        f["state"].create_group(name)

    def chunked(f, aux):
        replace(f["state"], name, a, chunks=True, compression="gzip")

    def unwritten(f, aux):  # declared 1000x larger, never written: the file stays small
        del f["state"][name]
        f["state"].create_dataset(name, shape=(a.shape[0] * 1000, *a.shape[1:]), dtype=a.dtype)

    out += [
        ("external_storage", external, False),
        ("virtual", virtual, False),
        ("external_link", external_link, False),
        ("soft_link", soft_link, False),
        ("group", group, True),
        ("chunked_gzip", chunked, False),
        ("unwritten", unwritten, False),
    ]
    return out


def scalar_mutations(name: str, kind: str) -> list[tuple[str, object, bool]]:
    def set_to(v):
        def mutate(f, aux):
            f["state"].attrs[name] = v

        return mutate

    def doubled(f, aux):  # in range, but not this config's
        f["state"].attrs[name] = 2 * f["state"].attrs[name]

    out = [
        ("missing", lambda f, aux: f["state"].attrs.__delitem__(name), True),
        ("string", set_to("1"), True),
        ("array", set_to(np.zeros(3)), True),
    ]
    if kind == "float":
        out += [
            ("nan", set_to(np.nan), True),
            ("inf", set_to(np.inf), True),
            ("negative", set_to(-1.0), True),
        ]
        if name in ("h", "dp"):
            out += [
                ("zero", set_to(0.0), True),
                ("huge", set_to(1e300), True),
                ("tiny", set_to(1e-300), True),
                (
                    "double",
                    lambda f, aux: f["state"].attrs.__setitem__(name, 2 * f["state"].attrs[name]),
                    True,
                ),
            ]
        if name == "nl_radius":
            out.append(("huge", set_to(1e300), True))
    elif kind == "int":
        out += [("negative", set_to(-5), True), ("float", set_to(2.5), True), ("bool", set_to(True), True)]
    else:
        out += [("int", set_to(7), True), ("float", set_to(0.5), True)]
    return out


def header_mutations() -> list[tuple[str, object, bool]]:
    def attr(name, v, resign_it=True):
        def mutate(f, aux):
            f.attrs[name] = v

        return (f"attr_{name}_{str(v)[:12]}", mutate, resign_it)

    def drop_attr(name):
        return (f"no_{name}", lambda f, aux: f.attrs.__delitem__(name), True)

    def config_edit(label, edit):
        def mutate(f, aux):
            d = json.loads(f.attrs["config"])
            f.attrs["config"] = json.dumps(edit(d))

        return (f"config_{label}", mutate, True)

    def state_as_dataset(f, aux):
        del f["state"]
        f["state"] = np.zeros(4)

    def state_missing(f, aux):
        del f["state"]

    def state_external(f, aux):
        src = aux / "state_src.h5"
        with h5py.File(src, "w") as s:
            f.copy("state", s)
        del f["state"]
        f["state"] = h5py.ExternalLink(str(src), "state")

    def state_extra_group(f, aux):
        f["state"].create_group("more")

    def state_extra_dataset(f, aux):
        f["state"]["junk"] = np.zeros(3)

    return [
        attr("config", "[1, 2, 3]"),
        attr("config", "7"),
        attr("config", "not json {"),
        attr("config", "null"),
        attr("config", np.zeros(2)),
        attr("config", '{"scene": "x"}'),
        config_edit("no_scene", lambda d: {k: v for k, v in d.items() if k != "scene"}),
        config_edit("scene_list", lambda d: {**d, "scene": ["disk"]}),
        config_edit("builder_list", lambda d: {**d, "builder": ["disk"]}),
        config_edit("builder_table", lambda d: {**d, "builder": {"a": 1}}),
        config_edit("unknown_key", lambda d: {**d, "zzz": 1}),
        config_edit("dp_huge", lambda d: {**d, "dp": 1e-300}),
        config_edit("eps_string", lambda d: {**d, "eps": "x"}),
        attr("units", np.arange(3)),
        attr("units", np.bytes_(b"a\x00b")),
        attr("kind", "something else"),
        drop_attr("kind"),
        drop_attr("config"),
        drop_attr("units"),
        drop_attr("sphwarp_version"),
        attr("sphwarp_version", "99"),
        attr("sphwarp_version", "banana"),
        attr("sphwarp_version", np.int64(0)),
        attr(CHECKSUM_ATTR, "0" * 64, False),
        attr(CHECKSUM_ATTR, np.zeros(4), False),
        ("state_as_dataset", state_as_dataset, False),
        ("state_missing", state_missing, False),
        ("state_external_link", state_external, False),
        ("state_extra_group", state_extra_group, True),
        ("state_extra_dataset", state_extra_dataset, True),
    ]


def run_file_mutations() -> list[tuple[str, object]]:
    def drop(name):
        return (f"no_{name}", lambda f, aux: f.__delitem__(name))

    def reshape(name, shape_of):
        def mutate(f, aux):
            a = f[name][()]
            del f[name]
            f[name] = np.resize(a, shape_of(a.shape))

        return (f"shape_{name}", mutate)

    def attr(name, v):
        def mutate(f, aux):
            f.attrs[name] = v

        return (f"attr_{name}_{str(v)[:10]}", mutate)

    def no_frames(f, aux):
        for k in ("t", "step", "h", "x", "v", "rho", "p"):
            f[k].resize(0, axis=0)

    def nan_positions(f, aux):
        f["x"][-1] = np.nan

    def external_x(f, aux):
        a = f["x"][()]
        host = aux / "host_x.bin"
        host.write_bytes(a.tobytes())
        del f["x"]
        f.create_dataset("x", shape=a.shape, dtype=a.dtype, external=[(str(host), 0, a.nbytes)])

    def virtual_x(f, aux):
        a = f["x"][()]
        src = aux / "src_x.h5"
        with h5py.File(src, "w") as s:
            s["x"] = a
        layout = h5py.VirtualLayout(shape=a.shape, dtype=a.dtype)
        layout[...] = h5py.VirtualSource(str(src), "x", shape=a.shape)
        del f["x"]
        f.create_virtual_dataset("x", layout)

    def unwritten(f, aux):
        s = f["p"].shape
        del f["p"]
        f.create_dataset("p", shape=s, dtype="f4", chunks=(1, s[1]), maxshape=(None, s[1]))
        f["p"].resize(s[0], axis=0)

    def huge_frames(f, aux):
        for k in ("t", "step", "h", "x", "v", "rho", "p"):
            f[k].resize(10**9, axis=0)

    def x_strings(f, aux):
        s = f["x"].shape
        del f["x"]
        f["x"] = np.full(s[:2], b"ab")

    def link_x(f, aux):
        f["x_copy"] = f["x"][()]
        del f["x"]
        f["x"] = h5py.SoftLink("/x_copy")

    return [
        *(drop(k) for k in ("x", "v", "rho", "p", "t", "step")),
        reshape("x", lambda s: (s[0], s[1] - 1, s[2])),
        reshape("x", lambda s: (s[0], s[1])),
        reshape("p", lambda s: (s[0], s[1] + 1)),
        reshape("t", lambda s: (s[0] + 1,)),
        reshape("rho", lambda s: (s[0] - 1, s[1])),
        attr("dim", 7),
        attr("dim", "two"),
        attr("n", -1),
        attr("n", 10**6),
        attr("config", "not json"),
        attr("config", "[1]"),
        ("no_dim", lambda f, aux: f.attrs.__delitem__("dim")),
        ("no_config", lambda f, aux: f.attrs.__delitem__("config")),
        ("no_frames", no_frames),
        ("nan_positions", nan_positions),
        ("external_x", external_x),
        ("virtual_x", virtual_x),
        ("unwritten_p", unwritten),
        ("huge_frames", huge_frames),
        ("x_strings", x_strings),
        ("soft_link_x", link_x),
    ]


# -- the cases -------------------------------------------------------------------------------------


def generate_cases(world: Path, inputs: Path, p: dict, ckpts: dict, runfile: Path) -> list[dict]:
    rng = random.Random(SEED)
    cases: list[dict] = []
    out_h5 = str(world / "new.h5")

    def add(kind, argv, timeout=30, inputs_=(), label=""):
        cases.append(
            {
                "id": len(cases),
                "kind": kind,
                "label": label,
                "argv": list(argv),
                "timeout": timeout,
                "inputs": list(inputs_),
            }
        )

    run = ["run", "lattice_1d", "--device", "cpu", "--steps", "1"]
    # arguments of run
    valid = {"--t-end": ("1e308", "1e-300"), "--every": ("9" * 400,), "--checkpoint-every": ("9" * 400,)}
    valid["--steps"] = ("9" * 400,)  # a run of 10^400 steps, or to t = 1e308, is long, not wrong
    for opt in ("--steps", "--t-end", "--every", "--checkpoint-every"):
        for v in (v for v in BAD_NUMBERS if v not in valid[opt]):
            extra = ["--checkpoint-every", "1"] if opt != "--checkpoint-every" else []
            argv = ["run", "lattice_1d", "--device", "cpu", "--out", out_h5, opt, v] + extra
            if opt != "--steps" and opt != "--t-end":
                argv += ["--steps", "1"]
            add("run-args", argv)
    for v in ("gpu", "cuda:x", "cuda:99", "cpu0", "", "CPU"):
        add("run-args", [*run, "--out", out_h5, "--device", v])
    for scene in ("no_such_scene", "disk.toml", "", NON_UTF8, str(world / "regular"), str(p["dir_h5"])):
        add("run-args", ["run", scene, "--steps", "1", "--out", out_h5])
    add("run-args", ["run", "--steps", "1", "--out", out_h5])
    add("run-args", ["run", "lattice_1d", "--every", "2", "--steps", "1"])
    add("run-args", ["run", "lattice_1d", "--steps", "1", "--t-end", "1", "--out", out_h5])
    add("run-args", [*run, "--checkpoint", str(world / "c.h5")])
    add("run-args", [*run, "--out", out_h5, "--checkpoint-every", "1", "--checkpoint", out_h5])
    add("run-args", [*run, "--view", "--checkpoint-every", "1", "--out", out_h5])
    add("run-args", [*run, "--view", "--port", "70000"])
    add("run-args", [*run, "--view", "--host", "0.0.0.0", "--port", "0"])
    add("run-args", [*run, "--view", "--host", "no-such-host.invalid", "--port", "0"], timeout=20)
    # --set values: TOML nesting, wrong types, sizes whose memory cannot exist
    sets = [
        'builder=["disk"]',
        "builder={a=1}",
        "builder=1",
        "units={a=1}",
        "units=SI",
        "eps={a=1}",
        "eps=[[1]]",
        "eps=" + "[" * 600 + "]" * 600,
        "eps=" + "{a=" * 300 + "1" + "}" * 300,
        "g=[[0],[1]]",
        "g=[{a=1},{b=2}]",
        "g=[1e308, 1e308]",
        "dt=1e308",
        "c0=1e101",
        "noeq",
        "=1",
        "eps=0.1",
    ]
    sizes = {
        "lattice_1d": ["nx=1000000000000000", "dp=1e-300", "dp=1e308"],
        "lattice": ["nx=100000000000", "ny=100000000000", "nx=-1"],
        "disk": ["dp=1e-300", "radius=1e308", "radius=1e300", "dp=1e-5"],
        "sphere": ["dp=1e-300", "radius=1e308"],
        "elliptical_drop": ["radius=1e308", "dp=1e-300"],
        "expansion_1d": ["half_width=1e308", "dp=1e-300"],
        "rings": ["r_outer=1e300", "dp=1e-300", "r_inner=5", "x_centre=1e308"],
        "box_tank": ["tank_length=1e308", "dp=1e-300", "depth=1e308", "box_width=1e308"],
    }
    for s in sets:
        extra = ["--set", "eps=0.2"] if s == "eps=0.1" else []  # the last: a key given twice
        add("set", ["run", "lattice_1d", "--steps", "1", "--out", out_h5, "--set", s, *extra])
    for scene, items in sizes.items():
        for s in items:
            add("set-size", ["run", scene, "--steps", "1", "--device", "cpu", "--out", out_h5, "--set", s])
    add("set", ["run", "disk", "--steps", "1", "--set", "c0=1e308", "--out", out_h5])
    add("set", ["run", "disk", "--steps", "1", "--set", "dt=1e308", "--out", out_h5])
    # scene files: nesting, NUL, encodings, per-key types
    base = "builder = 'lattice_1d'\ndp = 1.0\ndt = 0.02\n"
    texts = {
        "units_table": base + "units = {a=1}\n",
        "units_array": base + "units = ['a']\n",
        "units_nul": base + 'units = "a\\u0000b"\n',
        "units_long": base + "units = '" + "u" * 500 + "'\n",
        "units_newline": base + 'units = "a\\nb"\n',
        "deep_table": base + "[a.b.c.d.e.f.g]\nx = 1\n",
        "table": base + "[dp]\nx = 1\n",
        "array_of_tables": base + "[[eps]]\nx = 1\n[[eps]]\nx = 2\n",
        "nested_arrays": base + "eps = " + "[" * 800 + "]" * 800 + "\n",
        "nested_tables": base + "eps = " + "{a=" * 400 + "1" + "}" * 400 + "\n",
        "raw_nul": base + "eps = 0.1\x00\n",
        "nul_comment": base + "# \x00\n",
        "nul_key": "builder\x00 = 'disk'\n",
        "builder_table": "builder = {name='disk'}\ndp = 1.0\ndt = 0.02\n",
        "builder_aot": "[[builder]]\nname = 'disk'\n",
        "date": base + "t_end = 1979-05-27\n",
        "time": base + "t_end = 07:32:00\n",
        "dup_key": base + "dp = 2.0\n",
        "bom": "\ufeff" + base,
        "empty": "",
        "only_comment": "# nothing\n",
        "huge_int": base + "nx = 99999999999999999999999\n",
        "g_wrong": base + "g = {x=1}\n",
        "title_table": base + "title = {a=1}\n",
    }
    for key in ("eps", "alpha", "c0", "rho0", "gamma", "dt", "t_end", "nx", "h_over_dp", "seed", "noise"):
        for label, v in (
            ("str", "'x'"),
            ("table", "{}"),
            ("bool", "true"),
            ("array", "[1, 2]"),
            ("nan", "nan"),
        ):
            texts[f"{key}_{label}"] = base.replace("dt = 0.02\n", "") + (
                f"dt = 0.02\n{key} = {v}\n" if key != "dt" else f"dt = {v}\n"
            )
    scenes = inputs / "scenes"
    scenes.mkdir()
    for label, text in texts.items():
        f = scenes / f"{label}.toml"
        f.write_text(text, encoding="utf-8")
        add("scene-file", ["run", str(f), "--steps", "1", "--out", out_h5], inputs_=[str(f)])
    latin = scenes / "latin1.toml"
    latin.write_bytes(base.encode() + b"title = '\xff\xfe'\n")
    add("scene-file", ["run", str(latin), "--steps", "1", "--out", out_h5], inputs_=[str(latin)])
    # paths: outputs and inputs of run
    for path in bad_paths(world, ".h5") + [
        str(p["sentinel_h5"]),
        str(p["link_h5"]),
        str(p["dangling_h5"]),
        str(world / "locked.h5"),
        str(p["fifo_h5"]),
        str(world / (NON_UTF8 + ".h5")),
        str(world / "x.txt"),
    ]:
        add("path-out", [*run, "--out", path])
        add("path-ckpt", [*run, "--checkpoint-every", "1", "--checkpoint", path])
    for path in bad_paths(world, ".h5")[:6]:
        add("path-out-force", [*run, "--out", path, "--force"])
    add(
        "path-ckpt",
        [*run, "--out", out_h5, "--checkpoint-every", "1", "--checkpoint", str(p["dir_h5"]), "--force"],
    )
    for path in (
        p["fifo_h5"],
        p["fifo_toml"],
        p["dir_h5"],
        p["reg"],
        p["sentinel_h5"],
        p["link_h5"],
        p["dangling_h5"],
        world / "missing.h5",
        "/proc/self/status",
        "/proc/self/mem",
        "/dev/zero",
        world / (NON_UTF8 + ".h5"),
        "",
    ):
        add("path-restart", ["run", "--restart", str(path), "--steps", "1", "--out", out_h5], timeout=15)
    add("path-scene", ["run", str(p["fifo_toml"]), "--steps", "1", "--out", out_h5], timeout=15)
    add("path-scene", ["run", str(world / (NON_UTF8 + ".toml")), "--steps", "1"], timeout=15)
    add("path-scene", ["run", "/proc/self/mem", "--steps", "1"], timeout=15)
    # checkpoints: structure-aware mutations of real ones
    aux = inputs / "aux"
    aux.mkdir()
    ck_dir = inputs / "checkpoints"
    ck_dir.mkdir()
    for ck_name, ck in ckpts.items():
        with h5py.File(ck, "r") as f:
            arrays = {k: f["state"][k][()] for k in f["state"]}
            scalars = dict(f["state"].attrs)
            n = int(json.loads(f.attrs["config"]).get("nx", 0)) or len(arrays["m"])
        muts = [
            (f"{k}_{label}", m, r) for k, a in arrays.items() for label, m, r in dataset_mutations(k, a, n)
        ]
        muts += [
            (f"{k}_{label}", m, r)
            for k, v in scalars.items()
            for label, m, r in scalar_mutations(k, _kind(v))
        ]
        muts += header_mutations() if ck_name == "lattice_1d" else rng.sample(header_mutations(), 8)
        for k, (label, mutate, sign) in enumerate(muts):
            target = ck_dir / f"{ck_name}-{k:03d}.ckpt.h5"
            target.write_bytes(ck.read_bytes())
            with h5py.File(target, "a") as f:
                mutate(f, aux)
                if sign and "state" in f and isinstance(f.get("state", getlink=True), h5py.HardLink):
                    if isinstance(f["state"], h5py.Group):
                        try:
                            resign(f)
                        except (OSError, TypeError, ValueError, KeyError):
                            pass  # a member that cannot be read: its own check refuses it
            add(
                "checkpoint",
                ["run", "--restart", str(target), "--steps", "1", "--device", "cpu", "--out", out_h5],
                inputs_=[str(target)],
                label=f"{ck_name}: {label}",
            )
    # run files for render and view
    rf_dir = inputs / "runfiles"
    rf_dir.mkdir()
    free_port = _free_port()
    for k, (label, mutate) in enumerate(run_file_mutations()):
        target = rf_dir / f"{k:03d}.h5"
        target.write_bytes(runfile.read_bytes())
        with h5py.File(target, "a") as f:
            mutate(f, aux)
        argvs = (
            ["render", str(target), "--out", str(world / "movie.gif")],
            ["render", str(target), "--out", str(world / "frames")],
            ["view", str(target), "--port", str(free_port)],
        )
        for argv in argvs:
            add(argv[0], argv, timeout=20, inputs_=[str(target)], label=label)
    # render and view arguments and paths
    good = str(runfile)
    for opt, values in (("--fps", BAD_NUMBERS), ("--size", [*BAD_NUMBERS, "100000", "8"])):
        for v in values:
            add("render-args", ["render", good, "--out", str(world / "m.gif"), opt, v])
    for r in (("1", "0"), ("nan", "1"), ("0", "inf"), ("x", "1"), ("1", "1")):
        add("render-args", ["render", good, "--out", str(world / "m.gif"), "--range", *r])
    add("render-args", ["render", good, "--out", str(world / "m.gif"), "--field", "temperature"])
    for path in [
        *bad_paths(world, ".gif"),
        str(world / "m.avi"),
        str(p["reg"]),
        str(world / (NON_UTF8 + ".gif")),
    ]:
        add("render-path", ["render", good, "--out", path])
    add("render-path", ["render", good, "--out", good])
    for src in (
        p["fifo_h5"],
        p["dir_h5"],
        p["reg"],
        p["sentinel_h5"],
        world / "missing.h5",
        "/proc/self/status",
    ):
        add("render-path", ["render", str(src), "--out", str(world / "m.gif")], timeout=15)
        add("view-path", ["view", str(src), "--port", str(free_port)], timeout=15)
    for v in ("-1", "65536", "x", "1e308"):
        add("view-args", ["view", "lattice_1d", "--port", v])
    for v in ("0", "-1", "nan", "21", "1e308"):
        add("view-args", ["view", "lattice_1d", "--fps", v, "--port", "0"])
    add("view-args", ["view", good, "--set", "eps=0", "--port", "0"])
    add("view-args", ["view", "lattice_1d", "--set", "units={a=1}", "--port", "0"])
    add("view-args", ["view", "lattice_1d", "--host", "0.0.0.0", "--port", "0"])
    add("view-args", ["view", "lattice_1d", "--host", "256.1.1.1", "--port", "0"], timeout=20)
    # check
    for case in ("disk", "rings", "expansion_1d", "box_tank"):
        for s in (
            "dp=1e-300",
            "eps=-1",
            "units={a=1}",
            'builder=["disk"]',
            "zzz=1",
            "eps=" + "[" * 600 + "]" * 600,
        ):
            add("check", ["check", case, "--device", "cpu", "--set", s])
    add("check", ["check", "lattice", "--device", "cpu"])
    add("check", ["check", "disk", "--device", "cuda:7"])
    add("check", ["check", "disk", "--set", "eps=0", "--set", "eps=0.2"])
    # bench
    for v in BAD_NUMBERS:
        add("bench", ["bench", "--n", v, "--no-startup", "--baseline-n", "0"])
        if v != "1e-300":
            add("bench", ["bench", "scenes", "--seconds", v])
        if v != "0":
            add("bench", ["bench", "--baseline-n", v, "--no-startup", "--n", "100"])
    add("bench", ["bench", "--n", "10000000000000", "--no-startup", "--baseline-n", "0"])
    add("bench", ["bench", "--baseline-n", "99999999999999", "--no-startup", "--n", "100"])
    for v in ("disk,nope", ",", "", "DISK"):
        add("bench", ["bench", "--cases", v, "--no-startup", "--baseline-n", "0"])
        add("bench", ["bench", "scenes", "--scenes", v])
    for path in [*bad_paths(world, ".csv"), str(world / (NON_UTF8 + ".csv"))]:
        add("bench-path", ["bench", "--csv", path, "--n", "100", "--no-startup", "--baseline-n", "0"])
        add("bench-path", ["bench", "scenes", "--csv", path, "--scenes", "lattice_1d", "--seconds", "0.01"])
    for path in [*bad_paths(world, ".png"), str(world / "plot.txt")]:
        add("bench-path", ["bench", "--plot", path, "--n", "100", "--no-startup", "--baseline-n", "0"])
    for path in (p["fifo_json"], p["sentinel_csv"], world / "missing.json", p["dir_h5"], "/proc/self/mem"):
        add(
            "bench-path",
            ["bench", "--plot", str(world / "p.png"), "--plot-with", str(path), "--n", "100", "--no-startup"],
            timeout=15,
        )
    folders = [x for x in bad_paths(world, "") if "missing_dir" not in x]  # a missing folder is made
    for path in [*folders, str(p["sentinel_csv"]), str(world / NON_UTF8)]:
        add("bench-path", ["bench", "accuracy", "--quick", "--out", path])
        add("stress-path", ["stress", "--quick", "--out", path])
    add("bench", ["bench", "accuracy", "--case", "nope"])
    add("bench", ["bench", "nope"])
    # stress
    for v in ("0", "-1", "x", "1e308", "nan"):
        add("stress", ["stress", "--quick", "--processes", v, "--out", str(world / "st")])
    for v in ("nope", "", "MAP"):
        add("stress", ["stress", "--quick", "--sweep", v, "--out", str(world / "st")])
    # dispersion
    for sub in ("curve", "critical"):
        for opt in ("--rho", "--h", "--n", "--gamma", "--angle", "--kmax"):
            for v in (*(v for v in BAD_NUMBERS if v != "1e-300" or opt == "--h"), "1e5", "-1e5"):
                if opt == "--angle" and v in ("0", "-1", "1.5e") or (opt == "--kmax" and v == "1.5e"):
                    continue  # angle 0 and -1 are fine; "1.5e" is checked once below
                add("dispersion", ["dispersion", sub, opt, v])
        for opt, v in (
            ("--dim", "3"),
            ("--hessian", "x"),
            ("--r-model", "x"),
            ("--branch", "x"),
            ("--eos", "x"),
        ):
            add("dispersion", ["dispersion", sub, opt, v])
        add("dispersion", ["dispersion", sub, "--dim", "1", "--branch", "transverse"])
        add("dispersion", ["dispersion", sub, "--dim", "1", "--angle", "30"])
    for v in BAD_NUMBERS:
        if v not in ("0", "1e-300"):
            add("dispersion", ["dispersion", "curve", "--eps", v])
        add("dispersion", ["dispersion", "curve", "--points", v])
    add("dispersion", ["dispersion", "curve", "--points", "1000000000"])
    for path in [*bad_paths(world, ".csv"), str(world / "x.txt"), str(world / (NON_UTF8 + ".csv"))]:
        add("dispersion-path", ["dispersion", "curve", "--csv", path])
    for path in [*bad_paths(world, ".png"), str(world / "x.jpg")]:
        add("dispersion-path", ["dispersion", "curve", "--png", path])
    # the commands themselves
    for argv in (["nope"], [], ["run", "--nope"], ["scenes", "extra"], ["dispersion"], ["dispersion", "x"]):
        add("command", argv)
    return cases


def _kind(v) -> str:
    v = v.item() if hasattr(v, "item") else v
    return "bool" if isinstance(v, bool) else "int" if isinstance(v, int) else "float"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- running them ------------------------------------------------------------------------------------


def run_workers(cases: list[dict], inputs: Path, tmp: Path, workers: int = 2) -> dict:
    """id -> result, over ``workers`` processes at once; a worker that dies or hangs is restarted
    after the case it was on, which is recorded as a crash or a hang."""
    results: dict[int, dict] = {}
    chunks = [cases[k::workers] for k in range(workers)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    pending = [list(c) for c in chunks if c]
    while pending:
        procs = []
        for k, todo in enumerate(pending):
            f = tmp / f"cases_{k}.json"
            f.write_text(json.dumps(todo))
            world = tmp / f"world{k}"
            if not world.exists():
                make_world(world)
            cmd = [sys.executable, str(WORKER), str(f), str(world), str(inputs)]
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
            procs.append((todo, proc))
        pending = []
        for todo, proc in procs:
            budget = 60 + sum(c["timeout"] for c in todo)  # every case bounded by its alarm
            try:
                out, err = proc.communicate(timeout=budget)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
            current = None
            for line in out.splitlines():
                if line.startswith("start "):
                    current = int(line.split()[1])
                elif line.startswith("{"):
                    r = json.loads(line)
                    results[r["id"]] = r
                    current = None
            if current is not None:  # the case the worker died (or hung) on
                what = "hang" if proc.returncode in (-9, None) else f"crash (exit {proc.returncode})"
                results[current] = {
                    "id": current,
                    "rc": None,
                    "escaped": what,
                    "output": err[-2000:],
                    "changes": [],
                }
                rest = [c for c in todo if c["id"] not in results]
                if rest:
                    pending.append(rest)
            elif len([c for c in todo if c["id"] in results]) < len(todo):
                raise AssertionError(f"worker stopped early (exit {proc.returncode}): {err[-3000:]}")
    return results


def fault(case: dict, r: dict) -> str | None:
    """Why a case's result is not a one-line exit 2 that left everything as it was (None if it is)."""
    lines = [ln for ln in r["output"].splitlines() if ln.strip() and not ln.startswith("Warp CUDA warning")]
    if r["escaped"]:
        return f"escaped: {r['escaped'][-600:]}"
    if "Traceback" in r["output"] or "Exception ignored" in r["output"]:
        return f"traceback in the output: {r['output'][-600:]}"
    if r["rc"] != 2:
        return f"exit {r['rc']}: {lines[-3:]}"
    if len(lines) != 1 or not lines[0].startswith("sphwarp: error: "):
        return f"not one line `sphwarp: error: ...`: {lines[:4]}"
    if r["changes"]:
        return f"files changed: {r['changes'][:5]}"
    return None


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    inputs = tmp / "inputs"
    inputs.mkdir()
    ck_src = tmp / "ck"
    ck_src.mkdir()
    ckpts = {}
    for name, scene, over, steps in (
        ("lattice_1d", "lattice_1d", {}, 3),
        ("disk", "disk", {"dp": 0.02}, 12),
        ("rings", "rings", {"r_inner": 0.5, "r_outer": 1.0}, 2),
    ):
        sim = Simulation.from_scene(scene, over, device="cpu")
        sim.run(steps=steps)
        ckpts[name] = write_checkpoint(ck_src / f"{name}.ckpt.h5", sim)
    runfile = inputs / "good_run.h5"
    assert (
        main(["run", "lattice_1d", "--steps", "4", "--every", "2", "--out", str(runfile), "--device", "cpu"])
        == 0
    )
    world = Path(WORLD)
    cases = generate_cases(world, inputs, world_paths(world), ckpts, runfile)
    results = run_workers(cases, inputs, tmp)
    return cases, results


def test_at_least_500_bad_inputs_across_every_command(fuzz):
    cases, results = fuzz
    kinds = {c["kind"].split("-")[0] for c in cases}
    assert len(cases) >= MIN_CASES, len(cases)
    assert {"run", "check", "bench", "stress", "dispersion", "render", "view", "checkpoint", "path"} <= kinds
    assert sum(c["kind"] == "checkpoint" for c in cases) >= 200
    assert len(results) == len(cases)


def test_every_bad_input_is_one_line_exit_2_and_touches_nothing(fuzz):
    cases, results = fuzz
    faults = {
        c["id"]: (f"{c['kind']} {c['label']}", c["argv"], why)
        for c in cases
        if (why := fault(c, results[c["id"]]))
    }
    print(
        f"{len(cases)} cases, {len(faults)} faults, {sum(r.get('secs', 0) for r in results.values()):.1f} s"
    )
    assert not faults, "\n".join(
        f"{k} {kind} {argv}: {why}" for k, (kind, argv, why) in list(faults.items())[:40]
    )


def test_the_harness_sees_faults(tmp_path):
    """The checks can fail: a command that succeeds and overwrites a sentinel, one that prints more
    than one line, one that never answers (a replay viewer waits for its browser)."""
    inputs = tmp_path / "i"
    inputs.mkdir()
    runfile = inputs / "r.h5"
    assert main(["run", "lattice_1d", "--steps", "2", "--out", str(runfile), "--device", "cpu"]) == 0
    world = Path(WORLD)
    cases = [
        {"id": 0, "argv": ["dispersion", "curve", "--csv", str(world / "sentinel.csv"), "--points", "2"]},
        {"id": 1, "argv": ["scenes"]},
        {"id": 2, "argv": ["view", str(runfile), "--port", "0"], "timeout": 5},
    ]
    for c in cases:
        c.setdefault("timeout", 30)
    results = run_workers(cases, inputs, tmp_path, workers=1)
    assert (
        fault(cases[0], results[0]).startswith("exit 0") and "changed sentinel.csv" in results[0]["changes"]
    )
    assert fault(cases[1], results[1]).startswith("exit 0")
    assert fault(cases[2], results[2]).startswith("escaped: hang")
