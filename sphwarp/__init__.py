"""sphwarp: SPH without a tensile instability (J.J. Monaghan, J. Comput. Phys. 159, 2000) on Warp."""

from __future__ import annotations

from sphwarp.config import ConfigError, load_scene
from sphwarp.simulation import Simulation, SimulationError
from sphwarp.version import __version__

__all__ = ["Simulation", "SimulationError", "ConfigError", "load_scene", "__version__"]
