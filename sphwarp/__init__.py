"""sphwarp: SPH without a tensile instability (J.J. Monaghan, J. Comput. Phys. 159, 2000) on Warp.

The public names are imported on first use (PEP 562), so that the `sphwarp` command can set up
its signal handling (sphwarp/__main__.py) before Warp and NumPy load.
"""

from __future__ import annotations

import importlib

from sphwarp.version import __version__

__all__ = ["Simulation", "SimulationError", "ConfigError", "load_scene", "__version__"]
_HOMES = {
    "Simulation": "sphwarp.simulation",
    "SimulationError": "sphwarp.simulation",
    "ConfigError": "sphwarp.config",
    "load_scene": "sphwarp.config",
}


def __getattr__(name: str):
    if name in _HOMES:
        value = getattr(importlib.import_module(_HOMES[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'sphwarp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
