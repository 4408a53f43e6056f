"""`sphwarp bench scenes`: the wall time per step of each built-in scene at its own N and defaults.

Each scene is built with no overrides, run some steps untimed (its kernels compiled or loaded
from the cache, its neighbour list built, its blocks of steps captured), then timed in batches,
each synchronised at its end: one step, then half of what the rest of the scene's time budget
holds at the mean so far (at most twice the steps done; none past the scene's ``t_end``), until
the budget is spent. The time per step is the mean over all the timed steps (cell sorts and list
rebuilds included as they come), so a budget of a few seconds bounds the whole command by the
scenes' build, compile and budget times. A blow-up ends the scene's timing (the steps before it
still count) and is named in its row.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import warp as wp

from sphwarp.config import builtin_scenes
from sphwarp.experiments import runner
from sphwarp.experiments.output import cell, text_table

WARMUP_STEPS = 3
COLUMNS = (  # (header, row key, format)
    ("scene", "scene", ""),
    ("N", "n", ""),
    ("dim", "dim", ""),
    ("ms/step", "ms_per_step", ".3f"),
    ("ns/particle-step", "ns_per_particle_step", ".1f"),
    ("steps timed", "steps_timed", ""),
)


def scene_names() -> list[str]:
    """The built-in scenes, in the order `sphwarp scenes` lists them."""
    return list(builtin_scenes())


def _timed_run(sim, steps: int) -> tuple[int, float, runner.Outcome]:
    """Steps done, synchronised wall seconds and outcome of ``steps`` more steps of ``sim``."""
    first = sim.step_count
    t0 = time.perf_counter()
    out = runner.run(sim, steps=steps, catch=True, started=t0)
    wp.synchronize_device(sim.device)
    return sim.step_count - first, time.perf_counter() - t0, out


def bench_scene(scene: str, device: str | None = None, seconds: float = 3.0) -> dict:
    """ms and ns per particle-step of one built-in scene at its defaults, warm, within about
    ``seconds`` of timed stepping (at least one step)."""
    t0 = time.perf_counter()
    sim = runner.simulation(scene, None, device)
    # untimed: compile (or load) the kernels, build the list and, where steps run in captured
    # blocks, capture every block the run will replay (two cell-sort periods)
    warmup = WARMUP_STEPS + (2 * sim.sort_every if sim.graphs is not None else 0)
    _, _, out = _timed_run(sim, warmup)
    warmup_s = time.perf_counter() - t0
    steps, wall, batch = 0, 0.0, 1
    while batch > 0 and not out.blowup:
        done, w, out = _timed_run(sim, batch)
        steps, wall = steps + done, wall + w
        # half the steps the rest of the budget holds at the mean so far (so a batch overshoots
        # little where its steps cost more than the earlier ones), at most double those done,
        # and none past the scene's own end (past it a scene may leave its domain)
        left = int((seconds - wall) * steps / max(wall, 1e-9))
        to_end = int((float(sim.config.t_end) - sim.t) / max(sim.last_dt, 1e-300))
        batch = min(left // 2 if left > 1 else left, 2 * steps, to_end)
    per_step = wall / steps if steps else None
    return {
        "scene": scene,
        "n": sim.n,
        "dim": sim.dim,
        "device": str(sim.device),
        "threads": sim.threads,
        "half_lists": sim.half_lists,
        "integrator": sim.config.integrator,
        "ms_per_step": None if per_step is None else 1e3 * per_step,
        "ns_per_particle_step": None if per_step is None else 1e9 * per_step / sim.n,
        "steps_timed": steps,
        "timed_s": wall,
        "warmup_s": warmup_s,  # build, compile or cache load, and the untimed steps
        "t": sim.t,
        "error": out.error,
    }


def run_all(
    scenes: list[str],
    device: str | None = None,
    seconds: float = 3.0,
    log: Callable[[str], None] | None = None,
) -> list[dict]:
    """:func:`bench_scene` of each scene in turn, each row logged as it is done."""
    rows = []
    for scene in scenes:
        r = bench_scene(scene, device, seconds)
        rows.append(r)
        if log is not None:
            tail = f" ({r['error']})" if r["error"] else ""
            ms = cell(r["ms_per_step"], ".3f")
            log(f"{scene}: N = {r['n']}, {ms} ms/step over {r['steps_timed']} steps{tail}")
    return rows


def table(rows: list[dict]) -> str:
    """The rows as an aligned text table."""
    head = [h for h, _, _ in COLUMNS]
    body = [[cell(r[k], spec or ".4g", int_spec="") for _, k, spec in COLUMNS] for r in rows]
    return text_table([head, *body])
