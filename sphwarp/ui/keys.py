"""`sphwarp keys`, `run --print-config` and `run --dry-run`: the schema and a resolved config in
words, without Warp (the key table is generated from :mod:`sphwarp.schema` and the builders'
declarations, never a copy of them)."""

from __future__ import annotations

import json
import math
import re
import sys

from sphwarp.config import BUILDER_KEYS, Config, builtin_scenes, load_scene
from sphwarp.schema import COMMON_KEYS, Key


def kind_of(spec: Key, dim: int | None) -> str:
    kind = f"vector[{dim}]" if spec.kind == "vector" and dim else spec.kind
    return kind + " or none" if spec.optional else kind


def range_of(spec: Key) -> str:
    """The accepted values in short: ``> 0``, ``>= 0``, ``tait|linear``, or empty."""
    if spec.choices:
        return "|".join(str(c) for c in spec.choices)
    if spec.lo is not None:
        return f"{'>' if spec.strict else '>='} {spec.lo:g}"
    return ""


def rows(config: Config | None = None) -> list[dict]:
    """One row per key: the common keys, then each builder's own (``config``: its scene's keys
    only, with the scene's values as ``value``)."""
    groups = {"common": COMMON_KEYS}
    if config is None:
        groups.update({f"builder {name}": keys for name, keys in BUILDER_KEYS.items()})
    else:
        groups[f"builder {config.builder}"] = BUILDER_KEYS[config.builder]
    out = []
    for group, keys in groups.items():
        for name, spec in keys.items():
            row = {"key": name, "group": group, "default": spec.default}
            if config is not None:
                row["value"] = config.params[name]
            row.update(
                type=kind_of(spec, config.dim if config else None),
                range=range_of(spec),
                unit=spec.unit,
                doc=spec.doc,
            )
            out.append(row)
    return out


def _text(v, most: int = 24) -> str:
    t = "-" if v is None else json.dumps(v) if isinstance(v, (bool, list, str)) else f"{v:g}"
    return t if len(t) <= most else t[: most - 3] + "..."


def cmd_keys(args) -> int:
    config = load_scene(args.scene) if args.scene else None
    table = rows(config)
    if args.json:
        head = {"scene": config.scene, "builder": config.builder, "units": config.units} if config else {}
        print(json.dumps({**head, "keys": table}))
        return 0
    if config:
        print(f"# scene {config.scene} (builder {config.builder}, dim {config.dim}; units: {config.units})")
    else:
        scenes = builtin_scenes()
        print(f"# keys of every scene, then each builder's own (sphwarp keys SCENE: {', '.join(scenes)})")
    cols = ["key", "value" if config else "default", "type", "range", "unit", "doc"]
    cells = [[r["key"], _text(r.get("value", r["default"])), r["type"], r["range"], r["unit"], r["doc"]]
             for r in table]  # fmt: skip
    width = [max(len(c[i]) for c in [cols, *cells]) for i in range(len(cols) - 1)]
    group = None
    for r, c in zip(table, cells, strict=True):
        if r["group"] != group:
            group = r["group"]
            print(f"\n[{group}]")
            print("  ".join(h.ljust(w) for h, w in zip(cols, width, strict=False)) + "  doc")
        print("  ".join(x.ljust(w) for x, w in zip(c, width, strict=False)) + "  " + c[-1])
    return 0


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a JSON string is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (inside a region, say)
        return "{" + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, float):
        assert math.isfinite(v)
        return repr(v)  # shortest round trip: the same float back
    return str(v)


def to_toml(config: Config) -> str:
    """The resolved config as a scene file: every key, so that running it gives the same config."""
    lines = [
        f"# scene {config.scene}, every key resolved (sphwarp run --print-config): sphwarp run FILE.toml",
        f"builder = {toml_value(config.builder)}",
        f"units = {toml_value(config.units)}",
    ]
    tables = {k: v for k, v in config.params.items() if isinstance(v, list) and v and isinstance(v[0], dict)}
    lines += [f"{k} = {toml_value(v)}" for k, v in config.params.items() if v is not None and k not in tables]
    for k, v in tables.items():  # arrays of tables ([[region]] blocks) after the plain keys
        for table in v:
            lines += ["", f"[[{k}]]", *(f"{_key(a)} = {toml_value(x)}" for a, x in table.items())]
    return "\n".join(lines) + "\n"


def dry_run(args, config: Config, device: str, n: int, out, ckpt) -> str:
    """What `run` would do, with the memory estimate (already checked against what is free)."""
    from sphwarp.resources import available_memory, estimate

    e = estimate(config)
    free, what = available_memory()
    until = f"{args.steps} steps" if args.steps else f"t = {args.t_end or config.t_end:g}"
    step = f"dt = {config.dt:g}" if config.dt is not None else f"cfl = {config.cfl:g}"
    lines = [
        f"would run {config.scene} (builder {config.builder}, dim {config.dim}): {n} particles, "
        f"device {device}, integrator {config.integrator}, eps {config.eps:g}, {step}, until {until}",
        f"memory: about {e['host'] / 2**20:.0f} MiB on the host"
        + (f" + {e['device'] / 2**20:.0f} MiB on {device}" if device != "cpu" else "")
        + f" (device arrays {e['device'] / 2**20:.0f} MiB; {free / 2**20:.0f} MiB {what})",
        f"output: {out} (a frame every {args.every or 50} steps)" if out else "output: none (no --out)",
    ]
    if ckpt:
        lines.append(f"checkpoint: {ckpt} every {args.checkpoint_every} steps")
    lines.append("dry run: nothing was stepped or written")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use: sphwarp keys")
