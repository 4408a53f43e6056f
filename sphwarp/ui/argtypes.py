"""What the command-line modules share: :class:`UsageError` and checked argparse value types."""

from __future__ import annotations

import argparse
import math


class UsageError(Exception):
    """A user error: ``sphwarp`` prints it as one line ``sphwarp: error: ...`` and exits with 2."""


def number(kind: type = float, lo: float | None = None, hi: float | None = None, strict: bool = False):
    """A parser of finite ``kind`` (int or float) values in [lo, hi] ((lo, hi] when ``strict``)."""
    what = "an integer" if kind is int else "a finite number"
    if lo is not None and hi is not None:
        what += f" in {'(' if strict else '['}{lo:g}, {hi:g}]"
    elif lo is not None:
        what += f" {'>' if strict else '>='} {lo:g}"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        bad = not math.isfinite(v) or (lo is not None and (v < lo or (strict and v == lo)))
        if bad or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    return parse


positive_int = number(int, 0, strict=True)
positive_float = number(float, 0.0, strict=True)
port = number(int, 0, 65535)
