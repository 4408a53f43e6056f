"""`sphwarp bench speed`: time one right-hand side and one full step of the disk lattice, the rings
and the 3D ball.

Cases (N particles each):

- ``disk``: the disk builder at h = 1.3 dp, eps = 0.2, alpha = 0.01 (fluid, Tait EOS), dp chosen
  so the particle count is close to N;
- ``rings``: the colliding rubber rings (elastic solid with the artificial stress, XSPH, linear
  EOS) with dp scaled so the two rings hold about N particles, the gap between them kept at
  2 dp and dt = 0.2 dp as in the scene (0.02 at dp = 0.1);
- ``sphere``: the sphere builder (a ball of fluid cut from a cubic lattice, the disk's 3D
  counterpart) at h = 1.3 dp, eps = 0.2, alpha = 0.01, dp chosen so the count is close to N.

Each row also counts the neighbours: the particles within the kernel support 2h of each particle,
taken from the Verlet list's rows (which hold the pairs within 2h (1 + skin) at the list's build)
by their distance now, as a mean over all particles and over the interior of the disk or ball.

Times are warm (kernels compiled, a few steps run first) and synchronised. A right-hand side is
the best mean of ``repeat`` batches of calls at one state (no neighbour-list rebuild); a step is
the best mean of batches of at least 25 steps, so the cell sort (every 25 steps) and the Verlet
list rebuilds it forces are amortised in it. The same run can time the plain NumPy + cKDTree
reference step (:mod:`sphwarp.experiments.numpy_baseline`, needs scipy) and the start-up with a
cold and a warm kernel cache, with the number of Warp modules compiled and loaded.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import warp as wp

from sphwarp.experiments import numpy_baseline as baseline
from sphwarp.experiments import runner
from sphwarp.experiments.output import cpu_name, pyplot

CASES = ("disk", "rings", "sphere")
DEFAULT_CASES = ("disk", "rings")  # without --cases
DEFAULT_CPU_SIZES = (2_500, 10_000, 40_000, 160_000, 640_000)
DEFAULT_GPU_SIZES = (1_000_000, 2_000_000, 4_000_000)
# Cases with sizes of their own without --n: {case: (CPU sizes, GPU sizes)}.
CASE_SIZES = {"sphere": ((40_000, 160_000, 640_000), (1_000_000, 2_000_000, 4_000_000, 8_000_000))}
NEIGHBOUR_SAMPLE = 1 << 17  # rows of a full list read back for the neighbour count at most
STEP_BATCH = 25  # steps per timed batch at least: one cell sort period
SOURCE_ROOT = Path(__file__).resolve().parents[2]  # the folder that holds this sphwarp package
# The targets: (case, requested N, device kind, row key, scale to the unit, limit, unit).
TARGETS = (
    ("disk", 160_000, "cpu", "ns_per_particle_step", 1e-3, 0.5, "us per particle-step"),
    ("disk", 4_000_000, "cuda", "ms_per_rhs", 1.0, 1.0, "ms per right-hand side"),
)


def lattice_overrides(n: int) -> dict:
    """Disk-builder keys for a 2D lattice of about ``n`` particles (the disk case)."""
    radius = 0.1
    dp = radius * math.sqrt(math.pi / n)
    return {"dp": dp, "radius": radius, "eps": 0.2, "alpha": 0.01, "h_over_dp": 1.3, "dt": 0.2 * 1.3 * dp}


def rings_overrides(n: int, r_inner: float = 3.0, r_outer: float = 4.0) -> dict:
    """Rings keys for about ``n`` particles in the two rings: dp from the area 2 pi (r_o^2 - r_i^2),
    the outer radii 2 dp apart and dt = 0.2 dp (the scene's 0.02 at dp = 0.1)."""
    dp = math.sqrt(2.0 * math.pi * (r_outer**2 - r_inner**2) / n)
    return {"dp": dp, "r_inner": r_inner, "r_outer": r_outer, "x_centre": r_outer + dp, "dt": 0.2 * dp}


def sphere_overrides(n: int, radius: float = 0.1) -> dict:
    """Sphere-builder keys for a ball of about ``n`` particles: dp from the volume 4/3 pi R^3,
    h = 1.3 dp and dt = 0.2 h (the scene's 0.0026 at dp = 0.01)."""
    dp = radius * (4.0 * math.pi / (3.0 * n)) ** (1.0 / 3.0)
    return {"dp": dp, "radius": radius, "eps": 0.2, "alpha": 0.01, "h_over_dp": 1.3, "dt": 0.2 * 1.3 * dp}


def case_overrides(case: str, n: int) -> dict:
    """The scene keys of a bench case at about ``n`` particles."""
    if case == "disk":
        return lattice_overrides(n)
    if case == "rings":
        return rings_overrides(n)
    if case == "sphere":
        return sphere_overrides(n)
    raise ValueError(f"unknown bench case {case!r} (expected one of {', '.join(CASES)})")


def timed(
    fn, device, min_time: float = 0.3, repeat: int = 3, min_calls: int = 1, max_time: float = 60.0
) -> float:
    """Best mean seconds per call over ``repeat`` batches of about ``min_time`` (and at least
    ``min_calls`` calls) each; fewer batches (at least one) where they would take over ``max_time``."""
    fn()
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    fn()
    wp.synchronize_device(device)
    once = max(time.perf_counter() - t0, 1e-6)
    calls = max(min_calls, int(min_time / once))
    repeat = max(1, min(repeat, int(max_time / (calls * once))))
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        wp.synchronize_device(device)
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


_timed = timed  # the old name, still imported by tools/


def default_sizes(case: str, device: str) -> tuple[int, ...]:
    """The particle counts a case is timed at without ``--n`` on ``device``."""
    cpu, gpu = CASE_SIZES.get(case, (DEFAULT_CPU_SIZES, DEFAULT_GPU_SIZES))
    return cpu if str(device) == "cpu" else gpu


def _list_rows(nl, a0: int, a1: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``a0:a1`` of a Verlet list on the host: their counts (a1 - a0,) and entries
    (a1 - a0, capacity), whatever the list's layout (row-major on a CPU, column-major on a GPU)."""
    n, cap = nl.n, nl.capacity
    counts = nl.counts[a0:a1].numpy()
    if nl.col_major:
        cols = [nl.nbrs[j * n + a0 : j * n + a1].numpy() for j in range(cap)]
        return counts, np.stack(cols, axis=1)
    return counts, nl.nbrs[a0 * cap : a1 * cap].numpy().reshape(a1 - a0, cap)


def neighbour_stats(sim, interior_radius: float | None = None, sample: int = NEIGHBOUR_SAMPLE) -> dict:
    """The number of other particles within the kernel support 2h of a particle, from the Verlet
    list's rows (each entry's distance now; the list also holds the skin's pairs), as a mean over
    all particles and over those within ``interior_radius`` of the origin (None: no interior).

    A half list (each pair once: the CPU's default) is read whole and each pair counted for both
    particles; of a full list (a GPU's) at most ``sample`` rows are read, in 8 blocks spread over
    the particles (in cell order, so each block is a compact region). ``list_per_particle``: the
    list's entries per particle as a full list would hold them (twice a half list's), skin included.
    """
    nl = sim.nlist
    if not nl.valid or nl.capacity == 0:
        return {}
    x = sim.state.x.numpy()[:, : sim.dim].astype(np.float64)
    support2 = (2.0 * sim.h) ** 2
    n = sim.n
    if nl.half or n <= sample:
        blocks = [(a, min(a + 32_768, n)) for a in range(0, n, 32_768)]
    else:
        size = sample // 8
        blocks = [(int(a), int(a) + size) for a in np.linspace(0, n - size, 8)]
    full = np.zeros(n, dtype=np.int64)
    seen = np.zeros(n, dtype=bool)
    entries = 0
    for a0, a1 in blocks:
        counts, nbrs = _list_rows(nl, a0, a1)
        entries += int(counts.sum())
        valid = np.arange(nl.capacity)[None, :] < counts[:, None]
        rows = np.repeat(np.arange(a0, a1), counts)
        cols = nbrs[valid]
        near = ((x[cols] - x[rows]) ** 2).sum(axis=1) < support2
        full += np.bincount(rows[near], minlength=n)
        if nl.half:
            full += np.bincount(cols[near], minlength=n)
        seen[a0:a1] = True
    out = {
        "list_half": bool(nl.half),
        "list_skin": nl.skin,
        "list_per_particle": (2 if nl.half else 1) * entries / int(seen.sum()),
        "neighbours_rows": int(seen.sum()),
        "neighbours_2h_mean": float(full[seen].mean()),
    }
    if interior_radius is not None:
        inner = seen & (np.linalg.norm(x, axis=1) <= interior_radius)
        out["neighbours_2h_interior"] = float(full[inner].mean()) if inner.any() else None
        out["neighbours_interior_rows"] = int(inner.sum())
    return out


def bench_size(n: int, device: str | None = None, repeat: int = 3, case: str = "disk") -> dict:
    """ms per right-hand side, ms per step and ns per particle-step of one case at about ``n``."""
    wall = time.perf_counter()
    keys = case_overrides(case, n)
    sim = runner.simulation(case, keys, device)
    sim.step(3)
    # the neighbours after 3 steps, before the timed ones (how far the state moves in those depends
    # on the speed); the interior: particles whose whole support lies inside, a dp to spare
    inner = keys["radius"] - 2.0 * sim.h - sim.dp if "radius" in keys else None
    neighbours = neighbour_stats(sim, inner)

    def rhs():
        sim.system.evaluate(start=False)  # the predicted-state slots; S and dS for solids

    def step():
        sim.step(1)

    t_rhs = timed(rhs, sim.device, repeat=repeat)
    builds0, steps0 = sim.nlist.builds, sim.step_count
    t_step = timed(step, sim.device, repeat=repeat, min_calls=STEP_BATCH)
    return {
        "case": case,
        "n_requested": n,
        "n": sim.n,
        "dim": sim.dim,
        "device": str(sim.device),
        "integrator": sim.config.integrator,
        "evals_per_step": sim.integrator.evals,
        "threads": sim.threads,
        "ms_per_rhs": 1e3 * t_rhs,
        "ms_per_step": 1e3 * t_step,
        "ns_per_particle_step": 1e9 * t_step / sim.n,
        "list_builds_per_step": (sim.nlist.builds - builds0) / max(sim.step_count - steps0, 1),
        **neighbours,
        "wall_s": time.perf_counter() - wall,
    }


def loaded_modules() -> list[str]:
    """Names of the Warp modules loaded (compiled or read from the kernel cache) in this process.

    Warp 1.19 has no public way to list its modules (``wp.get_module`` only looks one up by name),
    so this reads its registry and each module's executables: the one use of Warp internals here.
    """
    import warp._src.context as ctx

    return sorted(m.name for m in ctx.user_modules.values() if getattr(m, "execs", None))


_STARTUP = (
    "import time; t0 = time.perf_counter()\n"
    "import json, os, warp as wp; wp.config.log_level = wp.LOG_WARNING\n"
    "from sphwarp import Simulation\n"
    "from sphwarp.experiments.bench import loaded_modules\n"
    "s = Simulation.from_scene({case!r}, device={device!r}); s.step(1); wp.synchronize()\n"
    "t = time.perf_counter() - t0\n"
    "d = wp.config.kernel_cache_dir\n"
    "print(json.dumps({{'s': t, 'n': s.n, 'modules': loaded_modules(),\n"
    "    'cached': len([e for e in os.listdir(d) if e.startswith('wp_')])}}))\n"
)


def _child_env(**extra: str) -> dict:
    """The environment of a probe subprocess: this sphwarp first on its path, whatever the cwd."""
    path = os.pathsep.join(p for p in (str(SOURCE_ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return dict(os.environ, PYTHONPATH=path, **extra)


def startup_times(device: str | None = None, case: str = "disk") -> dict:
    """Seconds from interpreter start to the first step of the scene ``case`` done, with an empty
    kernel cache (cold: every module compiled) and then with that cache (warm), and the number of
    Warp modules loaded and of module binaries compiled in each run."""
    code = _STARTUP.format(device=device, case=case)
    out: dict = {"case": case}
    cached = 0
    with tempfile.TemporaryDirectory() as cache:
        for label in ("cold", "warm"):
            r = subprocess.run(
                [sys.executable, "-c", code],
                capture_output=True,
                text=True,
                env=_child_env(WARP_CACHE_PATH=cache),
                check=False,
            )
            lines = r.stdout.strip().splitlines()
            if r.returncode != 0 or not lines:
                raise RuntimeError(f"start-up probe failed: {r.stderr.strip().splitlines()[-1:]}")
            res = json.loads(lines[-1])
            out["n"] = res["n"]
            out[f"{label}_start_s"] = res["s"]
            out[f"{label}_modules_loaded"] = len(res["modules"])
            out[f"{label}_binaries_compiled"] = res["cached"] - cached
            out["modules"] = res["modules"]
            cached = res["cached"]
    return out


def numpy_baseline(n: int, steps: int = 3) -> dict:
    """The NumPy + scipy cKDTree step (:mod:`sphwarp.experiments.numpy_baseline`, the disk case) at
    about ``n`` particles: its seconds and ns per particle-step, or ``{"skipped": reason}`` where
    scipy is missing (sphwarp itself never needs scipy)."""
    try:
        return {"n_requested": n, **baseline.run(lattice_overrides(n), steps)}
    except ImportError as e:
        return {"n_requested": n, "skipped": str(e)}


def baseline_ratio(base: dict, row: dict | None) -> dict:
    """The baseline's time per particle-step over sphwarp's in ``row`` (same case and N)."""
    out = dict(base)
    if row is not None and "ns_per_particle_step" in base:
        out["sphwarp_ns_per_particle_step"] = row["ns_per_particle_step"]
        out["sphwarp_device"] = row["device"]
        out["ratio"] = base["ns_per_particle_step"] / row["ns_per_particle_step"]
    return out


def check_targets(rows: list[dict]) -> list[dict]:
    """Each of the issue's targets that this run measured, against its anchor."""
    out = []
    for case, n, kind, key, scale, limit, unit in TARGETS:
        for r in rows:
            if r["case"] == case and r["n_requested"] == n and r["device"].startswith(kind):
                value = r[key] * scale
                out.append(
                    {
                        "target": f"{case} {n} on {r['device']}: {unit} <= {limit:g}",
                        "n": r["n"],
                        "measured": value,
                        "limit": limit,
                        "unit": unit,
                        "met": value <= limit,
                    }
                )
    return out


def _git_commit() -> str | None:
    """The commit of this source tree (``-dirty`` with uncommitted changes to tracked files), or
    ``SPHWARP_GIT_COMMIT`` where it is set or the tree is no git checkout of its own (a copy)."""
    if os.environ.get("SPHWARP_GIT_COMMIT"):
        return os.environ["SPHWARP_GIT_COMMIT"]
    root = SOURCE_ROOT

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, check=True
        ).stdout.strip()

    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() != root:
            return None  # a copy inside another repository: its HEAD is not this tree's
        dirty = git("status", "--porcelain", "--untracked-files=no")
        return git("rev-parse", "HEAD") + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return None


def run_info(device: str) -> dict:
    """What a speed figure depends on: device name, Warp version, CPU threads, git commit, load."""
    dev = wp.get_device(device)
    return {
        "device": str(dev),
        "device_name": dev.name if dev.is_cuda else cpu_name(),
        "cpu_name": cpu_name(),
        "cpu_threads": os.cpu_count(),
        "warp_version": wp.__version__,
        "python": platform.python_version(),
        "git_commit": _git_commit(),
        "host": platform.node(),
        "loadavg": list(os.getloadavg()),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def plot_scaling(results: list[dict], path: str | Path) -> None:
    """Log-log ns per particle-step against N, one line per (case, device name), from one or more
    ``bench speed --json`` results."""
    plt = pyplot("--plot")
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    markers = {"disk": "o", "rings": "s", "sphere": "^"}
    for res in results:
        info = res["info"]
        name = info["device_name"]
        if info["device"] == "cpu":
            name = f"{name}, {info['cpu_threads']} threads"
        for case in CASES:
            rows = sorted((r for r in res["rows"] if r["case"] == case), key=lambda r: r["n"])
            if rows:
                ax.plot(
                    [r["n"] for r in rows],
                    [r["ns_per_particle_step"] for r in rows],
                    marker=markers.get(case, "x"),
                    label=f"{case}, {name}",
                )
    case, n, _, _, scale, limit, _ = TARGETS[0]
    label = f"target: CPU {case} {limit:g} us at {n // 1000}k"
    ax.plot([n], [limit / scale], "r*", ms=10, ls="none", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("N (particles)")
    ax.set_ylabel("ns per particle-step")
    ax.set_title("sphwarp: full predictor-corrector step (2 evaluations)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
