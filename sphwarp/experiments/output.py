"""Rows out of the experiments: aligned text and Markdown tables, CSV, JSON, and the optional
matplotlib (the ``figures`` extra) every plot goes through."""

from __future__ import annotations

import csv
import json
import platform
from pathlib import Path


def cpu_name() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo; else what the platform says)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_name(device) -> str:
    """A Warp device as an output file names it: the GPU's name (``NVIDIA H100 80GB HBM3``) or
    ``cpu (<its model>)``."""
    return device.name if device.is_cuda else f"cpu ({cpu_name()})"


def cell(v, spec: str = ".4g", int_spec: str | None = None) -> str:
    """One table cell: ``-`` for a missing value, floats with ``spec`` (``inf`` stays ``inf``),
    integers with ``int_spec`` (default ``spec``; ``""``: as they are), anything else as text."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    if isinstance(v, int):
        return format(v, spec if int_spec is None else int_spec)
    return str(v)


def text_table(rows: list[list[str]]) -> str:
    """Left-aligned columns two spaces apart, a rule of dashes under the first (header) row."""
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=False)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown_table(lines: list[dict], spec: str = ".3g") -> str:
    """A Markdown table of dicts with the keys of the first as the header; floats with ``spec``."""
    if not lines:
        return ""
    head = list(lines[0])
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows += ["| " + " | ".join(cell(line[k], spec, int_spec="") for k in head) + " |" for line in lines]
    return "\n".join(rows)


def write_csv(rows: list[dict], path: Path | str) -> None:
    """The rows as CSV, the columns every key of any row in order of first appearance."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def write_json(rows, path: Path | str) -> None:
    Path(path).write_text(json.dumps(rows, indent=1))


def pyplot(what: str = "plotting", optional: bool = False):
    """matplotlib.pyplot on the Agg backend (files only, no display); without matplotlib an
    ImportError naming the ``figures`` extra, or None where the plot is ``optional``."""
    try:
        import matplotlib
    except ImportError:
        if optional:
            return None
        raise ImportError(f"{what} needs matplotlib: pip install 'sphwarp[figures]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
