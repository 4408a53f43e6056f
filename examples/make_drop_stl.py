"""Write examples/drop.stl, the sphere of examples/drop_3d.toml (a watertight icosphere of
radius 0.1 m centred 0.25 m above the origin), with trimesh.

    python examples/make_drop_stl.py && sphwarp run examples/drop_3d.toml --out drop.h5
"""

from __future__ import annotations

import sys
from pathlib import Path

import trimesh


def main(path: Path) -> None:
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    mesh.apply_translation([0.0, 0.0, 0.25])
    mesh.export(path)
    print(f"{path}: {len(mesh.faces)} triangles, watertight {mesh.is_watertight}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("drop.stl"))
