"""HDF5 output (h5py) with an XDMF companion for ParaView/VisIt.

Layout (one file per run):
  attributes  scene, config (resolved config as JSON), sphwarp_version, device, dim, n, units,
              complete (False until the run ends normally), interrupted
  t (F,) float64, step (F,) int64, h (F,) float64 -- per frame
  x, v (F, N, D) float32; rho, p (F, N) float32 -- per frame
  m (N,) float32; zeros (N,) float32 in 1D/2D (the XDMF file's missing coordinates)
  solid scenes only: body (N,) int32 (which body, e.g. ring, each particle belongs to) and
  S (F, N, D, D) float32, the deviatoric stress, per frame
  scenes with walls or rigid bodies: body (N,) int32 (0 fluid, 1 wall, 2 + k rigid body k) and,
  for B rigid bodies, rigid_x, rigid_v (F, B, D) float64 (centre and its velocity) and
  rigid_angle, rigid_omega (F, B) float64
Frames are appended and flushed one by one into ``NAME.part``, which is renamed to ``NAME``
when the writer closes (also after Ctrl-C), so a crash never leaves a half-written file in place
of a good one and an interrupted run still leaves a readable file with the frames so far.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from sphwarp.version import __version__

FRAME_FIELDS = {"x": 2, "v": 2, "rho": 1, "p": 1}  # dataset -> number of non-frame axes


class OutputExistsError(FileExistsError):
    pass


class HDF5Writer:
    """Append frames of a :class:`~sphwarp.simulation.Simulation` to an HDF5 file."""

    def __init__(self, path: str | os.PathLike, sim, force: bool = False):
        self.path = Path(path)
        if self.path.exists() and not force:
            raise OutputExistsError(f"output file {str(self.path)!r} exists: pass --force to overwrite it")
        if not self.path.parent.exists():
            raise FileNotFoundError(f"output folder {str(self.path.parent)!r} does not exist")
        self.part = self.path.with_name(self.path.name + ".part")
        self.sim = sim
        n, d = sim.n, sim.dim
        f = self.f = h5py.File(self.part, "w")
        c = sim.config
        f.attrs.update(
            scene=c.scene,
            config=c.to_json(),
            sphwarp_version=__version__,
            device=str(sim.device),
            dim=d,
            n=n,
            units=c.units,
            complete=False,
            interrupted=False,
        )
        f.create_dataset("m", data=sim.masses())
        if d < 3:  # the XDMF geometry's missing coordinates
            f.create_dataset("zeros", data=np.zeros(n, dtype=np.float32))
        f.create_dataset("t", shape=(0,), maxshape=(None,), dtype="f8")
        f.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8")
        f.create_dataset("h", shape=(0,), maxshape=(None,), dtype="f8")
        self.fields = dict(FRAME_FIELDS)
        if sim.body is not None:
            f.create_dataset("body", data=np.asarray(sim.body, dtype=np.int32))
        if c.solid:
            self.fields["S"] = 3
        for name, axes in self.fields.items():
            shape = {3: (n, d, d), 2: (n, d), 1: (n,)}[axes]
            f.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape), dtype="f4", chunks=(1, *shape))
        self.rigid = {}
        if sim.rigid is not None:
            nb = sim.rigid.count
            self.rigid = {"rigid_x": (nb, d), "rigid_v": (nb, d), "rigid_angle": (nb,), "rigid_omega": (nb,)}
            for name, shape in self.rigid.items():
                f.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape), dtype="f8")
            f["rigid_x"].attrs["units"] = "length (the scene's units)"
            f["rigid_angle"].attrs["units"] = "rad, counter-clockwise"
        self.frames = 0

    def write(self, sim=None) -> None:
        """Append the current state as one frame and flush it to disk."""
        sim = sim or self.sim
        if self.frames and self.f["step"][-1] == sim.step_count:
            return  # this step is written already
        data = {"x": sim.positions(), "v": sim.velocities(), "rho": sim.densities(), "p": sim.pressures()}
        if "S" in self.fields:
            data["S"] = sim.stresses()
        k = self.frames
        if self.rigid:
            r = sim.rigid
            data.update(rigid_x=r.q[:, :2], rigid_v=r.u[:, :2], rigid_angle=r.q[:, 2], rigid_omega=r.u[:, 2])
        for name in ("t", "step", "h", *self.fields, *self.rigid):
            self.f[name].resize(k + 1, axis=0)
        self.f["t"][k] = sim.t
        self.f["step"][k] = sim.step_count
        self.f["h"][k] = sim.h
        for name, arr in data.items():
            self.f[name][k] = arr
        self.frames += 1
        self.f.flush()

    def close(self, complete: bool = True, interrupted: bool = False) -> Path:
        """Finish the file (rename from .part) and write the XDMF beside it."""
        self.f.attrs["complete"] = complete
        self.f.attrs["interrupted"] = interrupted
        self.f.close()
        os.replace(self.part, self.path)
        write_xdmf(self.path)
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if self.f.id.valid:
            self.close(complete=exc_type is None, interrupted=exc_type is KeyboardInterrupt)
        return False


def read_run(path: str | os.PathLike) -> dict:
    """Load a run file into NumPy arrays plus its attributes (config parsed from JSON)."""
    with h5py.File(path, "r") as f:
        out = {k: f[k][()] for k in f.keys()}
        attrs = dict(f.attrs)
    attrs["config"] = json.loads(attrs["config"])
    out["attrs"] = attrs
    return out


def write_xdmf(path: str | os.PathLike) -> Path:
    """An XDMF 3 time series of particles (Polyvertex) referencing the HDF5 datasets."""
    path = Path(path)
    with h5py.File(path, "r") as f:
        t = f["t"][()]
        n = int(f.attrs["n"])
        d = int(f.attrs["dim"])
        if d < 3 and "zeros" not in f:
            pass
    if d < 3:
        with h5py.File(path, "a") as f:
            if "zeros" not in f:
                f.create_dataset("zeros", data=np.zeros(n, dtype=np.float32))
    h5 = path.name
    axes = "xyz"

    def slab(name, frame, comp=None, ncomp=None):
        if comp is None:
            return (
                f'<DataItem ItemType="HyperSlab" Dimensions="{n}" Type="HyperSlab">'
                f'<DataItem Dimensions="3 2" Format="XML">{frame} 0 1 1 1 {n}</DataItem>'
                f'<DataItem Dimensions="{len(t)} {n}" NumberType="Float" Precision="4" Format="HDF">'
                f"{h5}:/{name}</DataItem></DataItem>"
            )
        return (
            f'<DataItem ItemType="HyperSlab" Dimensions="{n}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 3" Format="XML">{frame} 0 {comp} 1 1 1 1 {n} 1</DataItem>'
            f'<DataItem Dimensions="{len(t)} {n} {ncomp}" NumberType="Float" Precision="4" Format="HDF">'
            f"{h5}:/{name}</DataItem></DataItem>"
        )

    zeros = f'<DataItem Dimensions="{n}" NumberType="Float" Precision="4" Format="HDF">{h5}:/zeros</DataItem>'
    grids = []
    for k, tk in enumerate(t):
        geo = "".join(slab("x", k, c, d) if c < d else zeros for c in range(3))
        attrs = [
            f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">{slab(name, k)}</Attribute>'
            for name in ("rho", "p")
        ]
        attrs += [
            f'<Attribute Name="v{axes[c]}" AttributeType="Scalar" Center="Node">'
            f"{slab('v', k, c, d)}</Attribute>"
            for c in range(d)
        ]
        grids.append(
            f'<Grid Name="frame{k}" GridType="Uniform"><Time Value="{tk:.9g}"/>'
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
            f'<Geometry GeometryType="X_Y_Z">{geo}</Geometry>{"".join(attrs)}</Grid>'
        )
    xml = (
        '<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
        '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
        + "\n".join(grids)
        + "\n</Grid></Domain></Xdmf>\n"
    )
    out = path.with_suffix(".xdmf")
    tmp = out.with_name(out.name + ".part")
    tmp.write_text(xml)
    os.replace(tmp, out)
    return out


CHECKPOINT_KIND = "sphwarp-checkpoint"


def write_checkpoint(path: str | os.PathLike, sim) -> Path:
    """Everything needed to resume ``sim`` bit for bit, written atomically (temp name + rename).

    The file holds the resolved config, the device arrays in their internal (cell-sorted) order,
    the integrator's start-of-step derivatives where they carry over, the neighbour list, and
    t, step, h, dp, eps.  The run's only randomness is the scene's initial noise, rebuilt from
    ``seed`` in the config.
    """
    path = Path(path)
    arrays, scalars = sim.snapshot()
    tmp = path.with_name(path.name + ".part")
    with h5py.File(tmp, "w") as f:
        f.attrs.update(
            kind=CHECKPOINT_KIND,
            scene=sim.config.scene,
            config=sim.config.to_json(),
            units=sim.config.units,
            sphwarp_version=__version__,
            device=str(sim.device),
            integrator=sim.config.integrator,
        )
        g = f.create_group("state")
        for k, v in scalars.items():
            g.attrs[k] = v
        for k, a in arrays.items():
            g.create_dataset(k, data=a)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | os.PathLike) -> tuple[dict, str, dict, dict]:
    """(config as a dict, units, arrays, scalars) of a checkpoint; ValueError if it is not one."""
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("kind") != CHECKPOINT_KIND or "state" not in f:
                raise ValueError(f"{str(path)!r} is not a sphwarp checkpoint (written by --checkpoint-every)")
            config = json.loads(f.attrs["config"])
            units = str(f.attrs["units"])
            g = f["state"]
            arrays = {k: g[k][()] for k in g.keys()}
            scalars = {k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()}
    except OSError as e:
        raise ValueError(f"cannot read checkpoint {str(path)!r}: {e}") from None
    return config, units, arrays, scalars
