"""sphwarp: SPH without a tensile instability (J.J. Monaghan, J. Comput. Phys. 159, 2000) on Warp."""

from __future__ import annotations

from pathlib import Path

__version__ = "0.1.0"

# Running from a source tree without installing: the built-in scenes live in ../scenes, which the
# installed package maps to sphwarp.scenes (pyproject.toml); make the same name resolve here.
_src_scenes = Path(__file__).resolve().parent.parent / "scenes"
if (_src_scenes / "__init__.py").is_file():
    __path__.append(str(_src_scenes.parent))  # noqa: F821 - package __path__

from sphwarp.config import ConfigError, load_scene  # noqa: E402
from sphwarp.simulation import Simulation, SimulationError  # noqa: E402

__all__ = ["Simulation", "SimulationError", "ConfigError", "load_scene", "__version__"]
