"""HDF5 output: round trip, interruption, no clobbering, XDMF companion."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.io import HDF5Writer, OutputExistsError, read_run


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("io") / "disk.h5"
    sim = Simulation.from_scene("disk", {"eps": 0.2}, device="cpu")
    with HDF5Writer(path, sim) as w:
        sim.run(steps=7, every=3, callback=w.write)
    return path, sim


def test_round_trip_equals_state(small_run):
    path, sim = small_run
    d = read_run(path)
    # frames: first, every 3 steps, and the last
    assert list(d["step"]) == [0, 3, 6, 7]
    assert d["t"][-1] == pytest.approx(sim.t, rel=0, abs=1e-12)
    np.testing.assert_array_equal(d["x"][-1], sim.positions())
    np.testing.assert_array_equal(d["v"][-1], sim.velocities())
    np.testing.assert_array_equal(d["rho"][-1], sim.densities())
    np.testing.assert_array_equal(d["p"][-1], sim.pressures())
    np.testing.assert_array_equal(d["m"], sim.masses())
    np.testing.assert_array_equal(d["x"][0], sim.initial.x.astype(np.float32))
    a = d["attrs"]
    assert a["scene"] == "disk" and a["dim"] == 2 and a["n"] == sim.n and a["complete"]
    assert a["config"]["eps"] == 0.2 and a["config"]["dp"] == sim.config.dp
    assert "rho0" in a["units"] and a["sphwarp_version"] and a["device"] == "cpu"


def test_xdmf_references_every_frame(small_run):
    path, _ = small_run
    root = ET.parse(path.with_suffix(".xdmf")).getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    times = [float(g.find("Time").get("Value")) for g in grids]
    with h5py.File(path) as f:
        np.testing.assert_allclose(times, f["t"][()], rtol=1e-8)
        for g in grids:
            for item in g.iter("DataItem"):
                if item.get("Format") == "HDF":
                    name = item.text.split(":/")[1]
                    assert name in f
                    assert [int(s) for s in item.get("Dimensions").split()] == list(f[name].shape)


def test_interrupted_run_leaves_readable_file(tmp_path):
    path = tmp_path / "int.h5"
    sim = Simulation.from_scene("disk", {"eps": 0.2}, device="cpu")

    def stop(s):
        if s.step_count == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        with HDF5Writer(path, sim) as w:
            sim.run(steps=10, every=2, callback=lambda s: (w.write(s), stop(s)))
    assert path.exists() and not [p for p in path.parent.iterdir() if p.name.endswith((".part", ".lock"))]
    d = read_run(path)
    assert list(d["step"]) == [0, 2, 4]
    assert not d["attrs"]["complete"] and d["attrs"]["interrupted"]


def test_no_clobber(tmp_path):
    path = tmp_path / "keep.h5"
    path.write_bytes(b"precious")
    sim = Simulation.from_scene("disk", {}, device="cpu")
    with pytest.raises(OutputExistsError):
        HDF5Writer(path, sim)
    assert path.read_bytes() == b"precious"


def test_config_json_is_complete(small_run):
    path, sim = small_run
    with h5py.File(path) as f:
        cfg = json.loads(f.attrs["config"])
    assert set(sim.config.params) <= set(cfg)
