"""Checkpoints are checked before a byte of them is used (issue "Nothing lost, nothing let in").

Structure-aware mutations of a real checkpoint, each re-signed with a fresh checksum where the
point is the check behind it (so that check, not the checksum, refuses it): every one makes
``sphwarp run --restart`` exit 2 with one line ``sphwarp: error: checkpoint FILE: ...``, no
traceback, no output file and nothing left in the folder.  Each run is a subprocess under a
3 GB RLIMIT_AS and a timeout, so a check that fails cannot take the machine down.
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.checkpoint import CheckpointError
from sphwarp.io import CHECKSUM_ATTR, read_checkpoint, state_checksum, write_checkpoint

ROOT = Path(__file__).resolve().parents[2]
LIMIT_AS = 3 << 30


def limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_AS, LIMIT_AS))


def sphwarp(*args, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "sphwarp", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=limit_memory,
    )


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    """A disk checkpoint after 30 steps (a valid Verlet list, a cell sort behind it)."""
    sim = Simulation.from_scene("disk", device="cpu")
    sim.run(steps=30)
    return write_checkpoint(tmp_path_factory.mktemp("ck") / "disk.ckpt.h5", sim)


def resign(f: h5py.File) -> None:
    g = f["state"]
    arrays = {k: g[k][()] for k in g}
    f.attrs[CHECKSUM_ATTR] = state_checksum(arrays, dict(g.attrs))


def replace(g, name, data=None, **kw) -> None:
    del g[name]
    g.create_dataset(name, data=data, **kw)


def set_entry(name, index, value):
    def mutate(f, tmp):
        a = f["state"][name][()]
        a.flat[index] = value
        replace(f["state"], name, a)

    return mutate


def set_all(name, value):
    def mutate(f, tmp):
        a = f["state"][name][()]
        a[...] = value
        replace(f["state"], name, a)

    return mutate


def set_attr(name, value, group="state"):
    def mutate(f, tmp):
        (f[group] if group else f).attrs[name] = value

    return mutate


def external_m(f, tmp):
    host = tmp / "host_secret.bin"
    host.write_bytes(np.full(f["state/m"].shape, 7.0, dtype=np.float32).tobytes())
    n = f["state/m"].shape[0]
    del f["state/m"]
    f["state"].create_dataset("m", shape=(n,), dtype="f4", external=[(str(host), 0, 4 * n)])


def virtual_m(f, tmp):
    n = f["state/m"].shape[0]
    src = tmp / "src.h5"
    with h5py.File(src, "w") as s:
        s.create_dataset("m", data=np.ones(n, dtype=np.float32))
    layout = h5py.VirtualLayout(shape=(n,), dtype="f4")
    layout[:] = h5py.VirtualSource(str(src), "m", shape=(n,))
    del f["state/m"]
    f["state"].create_virtual_dataset("m", layout)


def oversized_nbrs(f, tmp):  # 6 GB declared, never written: the file stays small
    del f["state/nl_nbrs"]
    f["state"].create_dataset("nl_nbrs", shape=(1_500_000_000,), dtype="i4")


def linked_m(f, tmp):
    src = tmp / "src.h5"
    with h5py.File(src, "w") as s:
        s.create_dataset("m", data=np.ones(f["state/m"].shape[0], dtype=np.float32))
    del f["state/m"]
    f["state/m"] = h5py.ExternalLink(str(src), "m")


def drop(name):
    def mutate(f, tmp):
        del f["state"][name]

    return mutate


def add_junk(f, tmp):
    f["state"].create_dataset("junk", data=np.zeros(3))


def reshape(name, shape):
    def mutate(f, tmp):
        a = f["state"][name][()]
        replace(f["state"], name, np.resize(a, shape))

    return mutate


def retype(name, dtype):
    def mutate(f, tmp):
        replace(f["state"], name, f["state"][name][()].astype(dtype))

    return mutate


def tamper(f, tmp):  # a change the checksum alone catches
    a = f["state/x"][()]
    a[0, 0] += 1e-3
    replace(f["state"], "x", a)


# (id, mutation, re-sign, what the message says)
MUTATIONS = [
    ("nbrs_huge", set_entry("nl_nbrs", 5, 100_000_000), True, "nl_nbrs holds an index outside"),
    ("nbrs_negative", set_entry("nl_nbrs", 5, -100_000_000), True, "nl_nbrs holds an index outside"),
    ("counts_over_capacity", set_entry("nl_counts", 3, 10_000), True, "nl_counts holds a count outside"),
    ("counts_negative", set_entry("nl_counts", 3, -1), True, "nl_counts holds a count outside"),
    ("capacity_huge", set_attr("nl_capacity", 100_000_000), True, "nl_capacity"),
    ("capacity_other", set_attr("nl_capacity", 30), True, "nl_nbrs has shape"),
    ("capacity_negative", set_attr("nl_capacity", -1), True, "nl_capacity = -1 is negative"),
    ("perm_zeros", set_all("perm", 0), True, "perm is not a permutation"),
    ("perm_out_of_range", set_entry("perm", 0, 10**6), True, "perm is not a permutation"),
    ("mass_negative", set_entry("m", 7, -1.0), True, "state/m holds a value <= 0"),
    ("mass_nan", set_entry("m", 7, np.nan), True, "state/m holds a value that is not finite"),
    ("x_inf", set_entry("x", 4, np.inf), True, "state/x holds a value that is not finite"),
    ("t_nan", set_attr("t", np.nan), True, "t = nan is not finite"),
    ("h_zero", set_attr("h", 0.0), True, "h = 0 is not positive"),
    ("eps_negative", set_attr("eps", -0.1), True, "eps = -0.1 is negative"),
    ("step_negative", set_attr("step_count", -5), True, "step_count = -5 is negative"),
    ("step_float", set_attr("step_count", 2.5), True, "step_count = 2.5 is not a int"),
    ("t_array", set_attr("t", np.zeros(3)), True, "t is not a single float"),
    ("derivatives_claimed", set_attr("derivatives_valid", True), True, "state/F0 is missing"),
    ("x_shape", reshape("x", (1975, 3)), True, "state/x has shape (1975, 3), expected (1976, 3)"),
    ("rho_dtype", retype("rho", np.float64), True, "state/rho has dtype float64, expected float32"),
    ("missing_perm", drop("perm"), True, "state/perm is missing"),
    ("extra_dataset", add_junk, True, "unexpected dataset state/junk"),
    ("external_storage", external_m, False, "external storage"),
    ("virtual_dataset", virtual_m, False, "virtual dataset"),
    ("external_link", linked_m, False, "ExternalLink"),
    ("oversized_unwritten", oversized_nbrs, False, "declares 6000000000 bytes but stores 0"),
    ("wrong_checksum", tamper, False, "checksum mismatch"),
    ("bogus_checksum", set_attr(CHECKSUM_ATTR, "0" * 64, group=None), False, "checksum mismatch"),
    ("future_version", set_attr("sphwarp_version", "99", group=None), True, "written by sphwarp 99"),
    ("next_minor", set_attr("sphwarp_version", "0.2.0", group=None), True, "written by sphwarp 0.2.0"),
    ("config_not_json", set_attr("config", "{", group=None), True, "config is not JSON"),
    (
        "config_bad_key",
        set_attr("config", '{"scene": "disk", "builder": "disk", "dp": -1}', group=None),
        True,
        "dp",
    ),
]


@pytest.mark.parametrize("mutate,sign,what", [m[1:] for m in MUTATIONS], ids=[m[0] for m in MUTATIONS])
def test_mutated_checkpoint_is_refused(tmp_path, pristine, mutate, sign, what):
    ck = tmp_path / "c.ckpt.h5"
    shutil.copy(pristine, ck)
    with h5py.File(ck, "a") as f:
        mutate(f, tmp_path)
        if sign:
            resign(f)
    before = sorted(os.listdir(tmp_path))
    r = sphwarp(
        "run",
        "--restart",
        ck.name,
        "--steps",
        "3",
        "--out",
        "out.h5",
        "--checkpoint-every",
        "1",
        "--checkpoint",
        "next.ckpt.h5",
        cwd=tmp_path,
    )
    lines = r.stderr.strip().splitlines()
    errors = [ln for ln in lines if ln.startswith("sphwarp: error:")]
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(errors) == 1 and errors[0] == lines[-1], r.stderr
    assert errors[0].startswith(f"sphwarp: error: checkpoint {ck.name}: "), errors[0]
    assert what in errors[0], errors[0]
    assert sorted(os.listdir(tmp_path)) == before  # no output, no temporary or lock file


def test_untouched_checkpoint_restarts(tmp_path, pristine):
    ck = tmp_path / "c.ckpt.h5"
    shutil.copy(pristine, ck)
    r = sphwarp("run", "--restart", ck.name, "--steps", "2", "--out", "o.h5", cwd=tmp_path)
    assert r.returncode == 0 and "sphwarp: warning" not in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["c.ckpt.h5", "o.h5", "o.xdmf"]


def test_checkpoint_without_checksum_is_accepted_with_a_warning(tmp_path, pristine):
    ck = tmp_path / "c.ckpt.h5"
    shutil.copy(pristine, ck)
    with h5py.File(ck, "a") as f:
        del f.attrs[CHECKSUM_ATTR]
    r = sphwarp("run", "--restart", ck.name, "--steps", "2", cwd=tmp_path)
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("sphwarp: warning:")]
    assert r.returncode == 0 and len(warnings) == 1 and "no checksum" in warnings[0], r.stderr
    with h5py.File(ck, "a") as f:  # still checked
        f["state/perm"][0] = f["state/perm"][1]
    r = sphwarp("run", "--restart", ck.name, "--steps", "2", cwd=tmp_path)
    assert r.returncode == 2 and "perm is not a permutation" in r.stderr.splitlines()[-1], r.stderr


def test_restore_checks_before_touching_the_simulation(pristine):
    """The API too: Simulation.restore refuses a bad state and leaves the simulation as it was."""
    cfg, units, arrays, scalars = read_checkpoint(pristine)
    sim = Simulation.from_scene("disk", device="cpu")
    x = sim.positions()
    bad = dict(arrays, nl_nbrs=np.full_like(arrays["nl_nbrs"], sim.n))
    with pytest.raises(CheckpointError, match="nl_nbrs"):
        sim.restore(bad, scalars)
    with pytest.raises(CheckpointError, match="is missing"):
        sim.restore({k: a for k, a in arrays.items() if k != "rho"}, scalars)
    assert sim.step_count == 0 and np.array_equal(sim.positions(), x)
    sim.restore(arrays, scalars)
    after, _ = sim.snapshot()
    assert all(np.array_equal(after[k], arrays[k]) for k in arrays)  # bit for bit


def test_rigid_arrays_are_required(tmp_path):
    """A scene with a rigid body needs its rigid_* arrays; a scene without refuses them."""
    sim = Simulation.from_scene("box_tank", {"dp": 0.02}, device="cpu")
    sim.run(steps=2)
    arrays, scalars = sim.snapshot()
    assert {"rigid_q", "rigid_u", "rigid_A0"} <= set(arrays)
    with pytest.raises(CheckpointError, match="rigid_q is missing"):
        sim.restore({k: a for k, a in arrays.items() if k != "rigid_q"}, scalars)
    disk = Simulation.from_scene("disk", device="cpu")
    d_arrays, d_scalars = disk.snapshot()
    with pytest.raises(CheckpointError, match="unexpected dataset state/rigid_q"):
        disk.restore(dict(d_arrays, rigid_q=arrays["rigid_q"]), d_scalars)
