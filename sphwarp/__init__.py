"""sphwarp: SPH without a tensile instability (J.J. Monaghan, J. Comput. Phys. 159, 2000) on Warp."""

from __future__ import annotations

__version__ = "0.1.0"

from sphwarp.config import ConfigError, load_scene
from sphwarp.simulation import Simulation, SimulationError

__all__ = ["Simulation", "SimulationError", "ConfigError", "load_scene", "__version__"]
