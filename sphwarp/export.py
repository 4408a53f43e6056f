"""Export a run file (HDF5, :mod:`sphwarp.io`) to VTK: one XML UnstructuredGrid (``.vtu``) per
frame plus a ``.pvd`` time series, written with NumPy alone (base64 binary, VTK_VERTEX cells).

Point fields: ``v`` (3 components, zero-padded in 1D/2D), ``rho``, ``p``, ``m`` and, where the
file has them, ``body`` (Int32) and ``S`` (D x D components).  The points are ``x`` (zero-padded
to 3 coordinates).  The units (the run's ``units`` attribute) are in a comment of the ``.pvd``.
Every file is written under an exclusive temporary name and renamed into place when whole.
"""

from __future__ import annotations

import base64
import os
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import h5py
import numpy as np

from sphwarp.io import OutputError, RunFileError, _replace_text, check_run_file, claim

_VTK_TYPES = {"f4": "Float32", "f8": "Float64", "i4": "Int32", "i8": "Int64", "u1": "UInt8"}


class ExportError(ValueError):
    """Bad input or output for an export; the message is one line."""


def _array(name: str, a: np.ndarray, components: int = 1) -> str:
    a = np.ascontiguousarray(a)
    kind = _VTK_TYPES[a.dtype.str[1:]]
    raw = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
    blob = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    comps = f' NumberOfComponents="{components}"' if components > 1 else ""
    return f'<DataArray type="{kind}" Name={quoteattr(name)}{comps} format="binary">{blob}</DataArray>'


def _pad3(a: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0], 3), dtype=a.dtype)
    out[:, : a.shape[1]] = a
    return out


def vtu_text(x: np.ndarray, fields: dict[str, np.ndarray], t: float) -> str:
    """A VTK XML UnstructuredGrid of particles at ``x`` (N, D) with the point ``fields`` (each
    (N,) or (N, ...), flattened to (N, components)) and the time ``t`` as field data TimeValue."""
    n = x.shape[0]
    data = []
    for name, a in fields.items():
        a = np.asarray(a)
        comps = int(np.prod(a.shape[1:])) if a.ndim > 1 else 1
        data.append(_array(name, a.reshape(n, comps) if comps > 1 else a, comps))
    return (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">'
        f"<UnstructuredGrid><FieldData>{_array('TimeValue', np.array([t], dtype='f8'))}</FieldData>"
        f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">'
        f"<PointData>{''.join(data)}</PointData>"
        f"<Points>{_array('Points', _pad3(x), 3)}</Points>"
        f"<Cells>{_array('connectivity', np.arange(n, dtype='i8'))}"
        f"{_array('offsets', np.arange(1, n + 1, dtype='i8'))}"
        f"{_array('types', np.ones(n, dtype='u1'))}</Cells>"
        "</Piece></UnstructuredGrid></VTKFile>\n"
    )


def export_vtu(path: str | os.PathLike, folder: str | os.PathLike, force: bool = False) -> Path:
    """Write ``folder/STEM_00000.vtu`` ... (one per frame) and ``folder/STEM.pvd`` from the run
    file ``path`` (STEM its name without suffix).  ``folder`` is created if its parent exists.
    Without ``force`` no existing file is overwritten (:class:`ExportError`, nothing written).
    Returns the .pvd's path."""
    path, folder = Path(path), Path(folder)
    if not path.is_file():
        raise ExportError(f"run file {str(path)!r} does not exist" + (" as a file" if path.exists() else ""))
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise ExportError(f"{str(path)!r} is not an HDF5 file") from None
    with f:
        try:
            info = check_run_file(f)
        except RunFileError as e:
            raise ExportError(f"{str(path)!r}: {e}") from None
        nf, n = info["frames"], info["n"]
        for name in ("m", "body"):
            ds = f.get(name)
            if ds is not None and (
                not isinstance(ds, h5py.Dataset) or ds.shape != (n,) or ds.dtype.kind not in "iuf"
            ):
                raise ExportError(f"{str(path)!r}: {name} is not a dataset of {n} numbers")
        if folder.exists() and not folder.is_dir():
            raise ExportError(f"--vtu {str(folder)!r} is not a folder")
        if not folder.exists():
            if not folder.parent.is_dir():
                raise ExportError(f"folder {str(folder.parent)!r} (above --vtu) does not exist")
            try:
                folder.mkdir()
            except OSError as e:
                raise ExportError(f"cannot create folder {str(folder)!r}: {e.strerror}") from None
        stem = path.stem
        names = [folder / f"{stem}_{k:05d}.vtu" for k in range(nf)]
        pvd = folder / f"{stem}.pvd"
        if not force:
            old = [p for p in (*names, pvd) if os.path.lexists(p)]
            if old:
                more = f" (and {len(old) - 1} more)" if len(old) > 1 else ""
                raise ExportError(f"{str(old[0])!r}{more} exists: pass --force to overwrite")
        try:
            lock = claim(pvd, force=True)  # also: the folder is writable
        except OutputError as e:
            raise ExportError(str(e)) from None
        try:
            t = f["t"][()]
            fixed = {"m": f["m"][()]} if "m" in f else {}
            if "body" in f:
                fixed["body"] = f["body"][()].astype("i4")
            for k in range(nf):
                fields = {"v": _pad3(f["v"][k]), "rho": f["rho"][k], "p": f["p"][k], **fixed}
                if "S" in f:
                    fields["S"] = f["S"][k]
                _replace_text(names[k], vtu_text(f["x"][k], fields, float(t[k])))
            units = f.attrs.get("units", "")
            units = units.decode("utf-8", "replace") if isinstance(units, bytes) else str(units)
            comment = escape(" ".join(units.split())).replace("--", "- -")
            entries = "\n".join(
                f'    <DataSet timestep="{t[k]:.17g}" part="0" file={quoteattr(names[k].name)}/>'
                for k in range(nf)
            )
            _replace_text(
                pvd,
                '<?xml version="1.0"?>\n'
                f"<!-- sphwarp run {escape(path.name)}; units: {comment}; point fields: "
                "v (velocity), rho (density), p (pressure), m (mass), body, S (deviatoric stress) -->\n"
                '<VTKFile type="Collection" version="1.0" byte_order="LittleEndian">\n<Collection>\n'
                f"{entries}\n</Collection>\n</VTKFile>\n",
            )
        finally:
            lock.release()
    return pvd
