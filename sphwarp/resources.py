"""The memory a scene needs, estimated from its config before anything is built, and the memory
this process may still take; :func:`check_memory` refuses a scene that cannot fit.

Why here, and called from where: the estimate needs the validated config (layer 4) and each
builder's particle count, which :func:`particle_count` computes from the builder's own keys
(cheaply, in closed form) instead of running it; the check belongs where memory is about to be
taken, :class:`sphwarp.simulation.Simulation`'s construction, before the builder runs (and there
on the device the run uses).  So this module sits in the simulation's layer and imports only
the schema's error, and ``load_scene`` (which only validates: a config for a bigger machine is a
valid config) stays as it was.

Bytes per particle (device arrays, measured with ``Simulation.memory_bytes()`` on the CPU after a
few steps, tools/memory_report.py): a fluid 166 (hash-grid search) / 197 + 16 + 4 x list capacity
(Verlet: counts, reference positions, and a row of indices per particle; 2D disk 337 at capacity
31, 3D sphere 677 at 116); a solid 407 / 535 + 16 + 4 x capacity (rings: 695 at capacity 36).  The
builders' float64 host arrays add about 48 D + 64 bytes per particle (x, v, rho, m and the copies
the simulation keeps), and the lattice a body is cut from (2 x D float64 coordinates and the
masking's temporaries per lattice point) is counted at its full size.
"""

from __future__ import annotations

import math
import os
import resource
from typing import TYPE_CHECKING

from sphwarp.scenes import BUILDERS
from sphwarp.schema import ConfigError

if TYPE_CHECKING:
    from sphwarp.config import Config

FIXED_BYTES = 64 << 20  # the hash grid's cells and the like, independent of N
LIST_RADIUS = 2.3  # the Verlet list's radius / h (support 2h, skin 0.15)


class MemoryLimitError(ConfigError):
    """A scene that needs more memory than this process can take (one line: N, need, available)."""


def _cells(length: float, dp: float) -> int | float:
    """round(length / dp) as an int, or inf where that is too large to be one (e.g. 1e308 / 1e-3)."""
    cells = length / dp
    return max(int(round(cells)), 0) if math.isfinite(cells) else math.inf


def _count(x: float) -> int | float:
    """A particle count: an int where finite, else inf (refused by :func:`check_memory`)."""
    return int(x) if math.isfinite(x) else math.inf


def particle_count(c: Config) -> tuple[int, int]:
    """(N, lattice points the builder lays out on the host) for a validated config, in closed form."""
    b, dp, d = c.builder, c.dp, c.dim
    count = BUILDERS[b].count if b in BUILDERS else None
    if count is not None:
        return count(c)
    if b in ("disk", "sphere", "elliptical_drop"):
        cells = float(_cells(2.0 * c.radius, dp))
        ball = math.pi / 4 if d == 2 else math.pi / 6
        return _count(ball * cells**d) + 1, _count(cells**d)
    if b == "rings":
        cells = float(_cells(2.0 * c.r_outer, dp))
        one = math.pi * ((c.r_outer / dp) ** 2 - (c.r_inner / dp) ** 2)
        return 2 * _count(one) + 2, 2 * _count(cells**2)
    if b in ("lattice", "lattice_1d"):
        n = c.nx * (c.ny if d == 2 else 1)
        return n, n
    if b == "expansion_1d":
        n = _cells(2.0 * c.half_width, dp) + 1
        return n, n
    if b == "box_tank":
        k, length, height = c.wall_layers, c.tank_length, c.tank_height
        fluid = _cells(length, dp) * _cells(c.depth, dp)
        walls = _cells(length + 2 * k * dp, dp) * k + 2 * k * _cells(height, dp)
        box = _cells(c.box_width, dp) * _cells(c.box_height, dp) if c.box else 0
        return fluid + walls + box, fluid + walls + box
    raise ConfigError(f"builder {b!r}: no particle count known (add it to sphwarp.resources)")


def device_bytes_per_particle(c: Config) -> float:
    """Device bytes per particle for this config (the figures in the module's doc)."""
    solid = bool(c.params.get("solid"))
    if c.params.get("neighbour_search") != "verlet":
        return 407.0 if solid else 166.0
    r = LIST_RADIUS * c.h_over_dp  # the list's radius in particle spacings
    ball = {1: 2 * r, 2: math.pi * r * r, 3: 4 / 3 * math.pi * r**3}[c.dim]
    capacity = math.ceil(1.25 * ball) + 1
    return (535.0 if solid else 197.0) + 16.0 + 4.0 * capacity


def estimate(c: Config) -> dict:
    """N, lattice points, and host and device bytes the scene needs (inf where sizes as large as
    1e308 / 1e-300 overflow: such a scene fits nowhere)."""
    try:
        n, points = particle_count(c)
    except OverflowError:
        n = points = math.inf
    n, points = _size(n), _size(points)
    host = _size((48 * c.dim + 64) * n + (16 * c.dim + 16) * points + FIXED_BYTES)
    return {"n": n, "lattice_points": points, "host": host, "device": _size(device_bytes_per_particle(c) * n)}


def _size(x: int | float) -> int | float:
    """x where it is an int a float holds, else inf (a count that overflowed, or inf x 0 = nan)."""
    try:
        f = float(x)
    except OverflowError:
        return math.inf
    return x if math.isfinite(f) else math.inf


def _proc_kb(path: str, key: str) -> int | None:
    """A ``key: <n> kB`` line of a /proc file, in bytes (None where there is none)."""
    try:
        with open(path) as fh:
            lines = [ln for ln in fh if ln.startswith(key + ":")]
        return int(lines[0].split()[1]) * 1024 if lines else None
    except (OSError, ValueError, IndexError):
        return None


def _cgroup_left() -> int | None:
    try:
        with open("/sys/fs/cgroup/memory.max") as fh:
            top = fh.read().strip()
        if top == "max":
            return None
        with open("/sys/fs/cgroup/memory.current") as fh:
            return int(top) - int(fh.read().strip())
    except (OSError, ValueError):
        return None


def available_memory() -> tuple[int, str]:
    """(bytes this process may still take, what limits it): the smallest of the system's
    available memory (MemAvailable, else free pages x page size), the cgroup's limit and the
    process's RLIMIT_AS less its current virtual size."""
    avail = _proc_kb("/proc/meminfo", "MemAvailable")
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError):
            avail = 1 << 62
    options = [(avail, "available memory")]
    left = _cgroup_left()
    if left is not None:
        options.append((left, "left under the cgroup's memory limit"))
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        options.append(
            (
                soft - (_proc_kb("/proc/self/status", "VmSize") or 0),
                f"left under RLIMIT_AS ({soft / 1e9:.3g} GB)",
            )
        )
    return min(options)


def _gb(b: float) -> str:
    return f"{b / 1e9:.3g} GB"


def _n(n: float) -> str:
    return f"{n:.3g}" if math.isfinite(n) else "over 1e308"


def _from(e: dict) -> str:
    points = e["lattice_points"]
    more = math.isfinite(points) and points > 1.01 * e["n"]
    return f" (cut from {_n(points)} lattice points)" if more else ""


def check_memory(c: Config, device: str | None = None, device_free: int | None = None) -> dict:
    """Refuse (:class:`MemoryLimitError`) a scene whose estimate does not fit: host arrays
    plus, on the CPU (``device`` cpu), the device arrays against :func:`available_memory`; on a
    GPU the device arrays against ``device_free`` bytes where given.  Returns the estimate."""
    e = estimate(c)
    on_host = e["host"] + (e["device"] if device == "cpu" else 0)
    free, what = available_memory()
    if on_host > free:
        raise MemoryLimitError(
            f"scene {c.scene!r} would have N = {_n(e['n'])} particles{_from(e)} and need about "
            f"{_gb(on_host)} of memory; {_gb(max(free, 0))} {what}: use a larger dp or fewer particles"
        )
    if device_free is not None and device != "cpu" and e["device"] > device_free:
        raise MemoryLimitError(
            f"scene {c.scene!r} would have N = {_n(e['n'])} particles and need about "
            f"{_gb(e['device'])} on {device}; {_gb(device_free)} free there: "
            "use a larger dp or fewer particles"
        )
    return e
