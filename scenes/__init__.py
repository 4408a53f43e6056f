"""Built-in scenes: TOML parameter files beside small particle builders (installed as sphwarp.scenes)."""

from __future__ import annotations

from sphwarp.scenes import ball, box_tank, elliptical_drop, expansion_1d, lattice, rings

from sphwarp.config import Config
from sphwarp.core.particles import Particles


def build(config: Config) -> Particles:
    """Initial particles for a validated config."""
    builders = {
        "expansion_1d": expansion_1d.build,
        "disk": ball.build,
        "sphere": ball.build,
        "lattice": lattice.build,
        "elliptical_drop": elliptical_drop.build,
        "lattice_1d": lattice.build,
        "rings": rings.build,
        "box_tank": box_tank.build,
    }
    return builders[config.builder](config)
