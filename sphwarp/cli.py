"""The `sphwarp` command: run, scenes, check, bench.

Every user error (bad scene, key, value, file, device) prints one line ``sphwarp: error: ...`` and
exits with code 2 before any output file is touched.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .config import ConfigError, builtin_scenes, load_scene, parse_override


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + message by default)
        raise UsageError(message)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _device(text: str) -> str:
    if text == "cpu" or (text.startswith("cuda:") and text[5:].isdigit()) or text == "cuda":
        return "cuda:0" if text == "cuda" else text
    raise argparse.ArgumentTypeError(f"expected cpu or cuda:N, got {text!r}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sphwarp", description="SPH without a tensile instability (Monaghan 2000) on Warp.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(sp):
        sp.add_argument(
            "--set", action="append", default=[], metavar="KEY=VALUE", help="override a scene key"
        )
        sp.add_argument(
            "--device", type=_device, default=None, help="cpu or cuda:0 (default: cuda:0 if present)"
        )

    r = sub.add_parser("run", help="run a scene, optionally writing HDF5")
    r.add_argument("scene", help="built-in scene name or a .toml file")
    common(r)
    g = r.add_mutually_exclusive_group()
    g.add_argument("--t-end", type=_positive_float, help="end time (default: the scene's t_end)")
    g.add_argument("--steps", type=_positive_int, help="number of steps instead of an end time")
    r.add_argument("--out", help="HDF5 output file (an .xdmf file is written beside it)")
    r.add_argument(
        "--every", type=_positive_int, default=None, help="write a frame every K steps (default 50)"
    )
    r.add_argument("--force", action="store_true", help="overwrite an existing output file")

    sub.add_parser("scenes", help="list the built-in scenes")

    c = sub.add_parser("check", help="run a paper test case and print its metrics")
    c.add_argument("case", choices=["expansion_1d", "disk"])
    common(c)
    c.add_argument("--json", action="store_true", help="print one JSON object")

    b = sub.add_parser("bench", help="time the right-hand side and the full step on 2D lattices")
    b.add_argument("--n", type=_positive_int, nargs="+", help="particle counts")
    b.add_argument("--device", type=_device, default=None)
    b.add_argument("--json", action="store_true", help="print a JSON list as the last line")
    b.add_argument("--no-startup", action="store_true", help="skip the cold/warm start-up probe")

    from .analysis import dispersion_cli

    dispersion_cli.add_parser(sub)
    return p


def _overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        k, v = parse_override(item)
        out[k] = v
    return out


def _check_device(device: str | None) -> None:
    if device and device.startswith("cuda"):
        import warp as wp

        wp.init()
        if not wp.is_cuda_available() or int(device[5:]) >= wp.get_cuda_device_count():
            raise UsageError(f"--device {device}: no such CUDA device on this machine (use cpu)")


def cmd_scenes(_args) -> int:
    for name, title in builtin_scenes().items():
        print(f"{name:14s} {title}")
    return 0


def cmd_run(args) -> int:
    from .io import HDF5Writer, OutputExistsError
    from .progress import Progress
    from .simulation import Simulation

    config = load_scene(args.scene, _overrides(args.set))
    if args.out:
        out = Path(args.out)
        if out.exists() and not args.force:
            raise UsageError(f"output file {args.out!r} exists: pass --force to overwrite it")
        if not out.parent.exists():
            raise UsageError(f"output folder {str(out.parent)!r} does not exist")
        if out.suffix not in (".h5", ".hdf5"):
            raise UsageError(f"--out {args.out!r}: expected a .h5 or .hdf5 file name")
    if args.every and not args.out:
        raise UsageError("--every needs --out")
    _check_device(args.device)
    sim = Simulation(config, device=args.device)
    every = args.every or 50
    writer = None
    if args.out:
        try:
            writer = HDF5Writer(args.out, sim, force=args.force)
        except OutputExistsError as e:
            raise UsageError(str(e)) from None
    bar = Progress(f"{config.scene} ({sim.n} particles, {sim.device})")
    print(
        f"sphwarp run {config.scene}: {sim.n} particles, dim {sim.dim}, device {sim.device}, "
        f"integrator {config.integrator}, eps {config.eps:g}",
        file=sys.stderr,
    )
    interrupted = False
    try:
        sim.run(
            t_end=args.t_end,
            steps=args.steps,
            every=every if writer else 0,
            callback=writer.write if writer else None,
            progress=bar,
        )
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        if writer:
            if interrupted and writer.frames:
                writer.write()  # the state reached when interrupted
            path = writer.close(complete=not interrupted, interrupted=interrupted)
            print(f"wrote {path} ({writer.frames} frames) and {path.with_suffix('.xdmf')}", file=sys.stderr)
    print(f"done: t = {sim.t:.6g}, {sim.step_count} steps" + (" (interrupted)" if interrupted else ""))
    return 130 if interrupted else 0


def cmd_check(args) -> int:
    from .checks import CHECKS, format_table
    from .progress import Progress

    run, metrics = CHECKS[args.case]
    overrides = _overrides(args.set)
    load_scene(args.case, overrides)  # validate before running anything
    _check_device(args.device)
    eps_list = [overrides["eps"]] if "eps" in overrides else [0.0, 0.2]
    results = []
    for eps in eps_list:
        bar = Progress(f"check {args.case} eps={eps:g}")
        results.append(run({**overrides, "eps": eps}, device=args.device, progress=bar))
        bar.close()
    if args.json:
        print(json.dumps({"case": args.case, "runs": results}))
    else:
        print(format_table(results, metrics))
    return 0


def cmd_bench(args) -> int:
    from .bench import DEFAULT_CPU_SIZES, DEFAULT_GPU_SIZES, bench_size, startup_times
    from .simulation import default_device

    _check_device(args.device)
    device = args.device or default_device()
    sizes = args.n or (DEFAULT_CPU_SIZES if device == "cpu" else DEFAULT_GPU_SIZES)
    rows = []
    print(f"{'N':>9} {'device':>7} {'ms/rhs':>10} {'ms/step':>10} {'ns/particle-step':>17}")
    for n in sizes:
        r = bench_size(n, device)
        rows.append(r)
        print(
            f"{r['n']:>9} {r['device']:>7} {r['ms_per_rhs']:>10.3f} {r['ms_per_step']:>10.3f} "
            f"{r['ns_per_particle_step']:>17.1f}",
            flush=True,
        )
    if not args.no_startup:
        st = startup_times(device)
        print(
            f"start-up to first step: cold kernel cache {st['cold_start_s']:.2f} s, "
            f"warm cache {st['warm_start_s']:.2f} s"
        )
        for r in rows:
            r.update(st)
    if args.json:
        print(json.dumps(rows))
    return 0


def cmd_dispersion(args) -> int:
    from .analysis import dispersion_cli

    return dispersion_cli.run(args)


COMMANDS = {
    "run": cmd_run,
    "scenes": cmd_scenes,
    "check": cmd_check,
    "bench": cmd_bench,
    "dispersion": cmd_dispersion,
}


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING
        return COMMANDS[args.command](args)
    except (UsageError, ConfigError) as e:
        print(f"sphwarp: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sphwarp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
