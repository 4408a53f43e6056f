"""`sphwarp export FILE.h5 --vtu DIR`: one .vtu per frame and a .pvd; the same data as read_run."""

from __future__ import annotations

import base64
import os
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.io import HDF5Writer, read_run
from sphwarp.ui.cli import main

_TYPES = {"Float32": "<f4", "Float64": "<f8", "Int32": "<i4", "Int64": "<i8", "UInt8": "u1"}


def _read_vtu(path) -> dict:
    """Points and point data of a .vtu with inline base64 binary arrays (UInt64 header)."""
    root = ET.parse(path).getroot()
    assert root.get("type") == "UnstructuredGrid" and root.get("header_type") == "UInt64"

    def values(a):
        raw = base64.b64decode(a.text)
        size = int(np.frombuffer(raw[:8], "<u8")[0])
        out = np.frombuffer(raw[8 : 8 + size], _TYPES[a.get("type")])
        comps = int(a.get("NumberOfComponents", "1"))
        return out.reshape(-1, comps) if comps > 1 else out

    piece = root.find("UnstructuredGrid/Piece")
    out = {"x": values(piece.find("Points/DataArray"))}
    out.update({a.get("Name"): values(a) for a in piece.find("PointData")})
    cells = {a.get("Name"): values(a) for a in piece.find("Cells")}
    n = int(piece.get("NumberOfPoints"))
    assert out["x"].shape == (n, 3) and int(piece.get("NumberOfCells")) == n
    assert (cells["types"] == 1).all() and (cells["connectivity"] == np.arange(n)).all()
    out["t"] = values(root.find("UnstructuredGrid/FieldData/DataArray"))[0]
    return out


@pytest.mark.parametrize("scene", ["disk", "rings"])
def test_vtu_round_trip(tmp_path, scene, capsys):
    run = tmp_path / f"{scene}.h5"
    sim = Simulation.from_scene(scene, {}, device="cpu")
    with HDF5Writer(run, sim) as w:
        sim.run(steps=4, every=2, callback=w.write)
    d = read_run(run)
    out = tmp_path / "vtk"
    assert main(["export", str(run), "--vtu", str(out)]) == 0
    pvd = ET.parse(out / f"{scene}.pvd").getroot()
    sets = pvd.findall("Collection/DataSet")
    assert len(sets) == len(d["t"]) == 3
    for k, ds in enumerate(sets):
        assert float(ds.get("timestep")) == d["t"][k]
        v = _read_vtu(out / ds.get("file"))
        assert v["t"] == d["t"][k]
        np.testing.assert_array_equal(v["x"][:, :2], d["x"][k])
        assert not v["x"][:, 2].any()
        np.testing.assert_array_equal(v["v"][:, :2], d["v"][k])
        for name in ("rho", "p"):
            np.testing.assert_array_equal(v[name], d[name][k])
        np.testing.assert_array_equal(v["m"], d["m"])
        if "body" in d:
            np.testing.assert_array_equal(v["body"], d["body"])
        if scene == "rings":
            np.testing.assert_array_equal(v["S"], d["S"][k].reshape(sim.n, 4))
        else:
            assert "S" not in v
    assert "units" in (out / f"{scene}.pvd").read_text()
    assert not [p for p in os.listdir(out) if p.startswith(".")]
    # no overwrite without --force; with it, fine
    capsys.readouterr()
    assert main(["export", str(run), "--vtu", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0]
    assert main(["export", str(run), "--vtu", str(out), "--force"]) == 0


def test_export_bad_inputs(tmp_path, capsys):
    text = tmp_path / "a.h5"
    text.write_text("not hdf5")
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["x"] = np.zeros(3)
    locked = tmp_path / "ro"
    locked.mkdir()
    locked.chmod(0o500)
    run = tmp_path / "r.h5"
    assert main(["run", "disk", "--steps", "1", "--out", str(run)]) == 0
    bad_m, no_frames = tmp_path / "bad_m.h5", tmp_path / "no_frames.h5"
    for bad in (bad_m, no_frames):
        bad.write_bytes(run.read_bytes())
    with h5py.File(bad_m, "a") as f:
        del f["m"]
        f["m"] = np.zeros(3)
    with h5py.File(no_frames, "a") as f:
        for k in ("t", "step", "h", "x", "v", "rho", "p"):
            f[k].resize(0, axis=0)
    capsys.readouterr()
    cases = [
        ([str(tmp_path / "none.h5"), "--vtu", str(tmp_path / "o")], "does not exist"),
        ([str(text), "--vtu", str(tmp_path / "o")], "not an HDF5 file"),
        ([str(plain), "--vtu", str(tmp_path / "o")], "not a sphwarp run file"),
        ([str(run), "--vtu", str(tmp_path / "no" / "o")], "does not exist"),
        ([str(bad_m), "--vtu", str(tmp_path / "o")], "m is not a dataset"),
        ([str(no_frames), "--vtu", str(tmp_path / "o")], "no frames"),
        ([str(run), "--vtu", str(text)], "not a folder"),
    ]
    if os.geteuid() != 0:
        cases.append(([str(run), "--vtu", str(locked)], "cannot"))
    for argv, words in cases:
        assert main(["export", *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], (argv, err)
    locked.chmod(0o700)
    assert not (tmp_path / "o").exists()


def test_meshio_reads_vtu(tmp_path):
    meshio = pytest.importorskip("meshio")
    run = tmp_path / "d.h5"
    assert main(["run", "disk", "--steps", "2", "--out", str(run)]) == 0
    assert main(["export", str(run), "--vtu", str(tmp_path / "v")]) == 0
    m = meshio.read(tmp_path / "v" / "d_00000.vtu")
    np.testing.assert_array_equal(m.points[:, :2], read_run(run)["x"][0])
