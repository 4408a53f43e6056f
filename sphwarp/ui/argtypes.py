"""What the command-line modules share: :class:`UsageError` and checked argparse value types."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path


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
        # an int has no inf (and a 400-digit one overflows isfinite)
        low = lo is not None and (v < lo or (strict and v == lo))
        bad = (kind is float and not math.isfinite(v)) or low
        if bad or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    return parse


positive_int = number(int, 0, strict=True)
positive_float = number(float, 0.0, strict=True)
port = number(int, 0, 65535)


def _probe(folder: Path, what: str) -> None:
    """Create and remove an exclusive temporary file in ``folder``: the folder really takes files
    (as root, permission bits say little: /proc, a read-only mount)."""
    from sphwarp.io import OutputError, _discard, exclusive_temp

    try:
        tmp, fd = exclusive_temp(folder / "probe")
    except OutputError as e:
        raise UsageError(f"{what}: {e}") from None
    os.close(fd)
    _discard(tmp)


def utf8_name(path: str, what: str) -> None:
    """Refuse a file name that is not valid UTF-8 (bytes given through os.fsdecode): the file
    names it writes (XDMF, CSV headers, JSON) must be text."""
    try:
        path.encode("utf-8")
    except UnicodeEncodeError:
        raise UsageError(f"{what} {path!r}: the name is not valid UTF-8") from None


def writable_file(path: str, what: str, suffixes: tuple[str, ...] = ()) -> Path:
    """An output file name checked before any work: not empty, of a given suffix, not a folder,
    in an existing folder that takes files.  An existing file is replaced (these are reports)."""
    if not path.strip():
        raise UsageError(f"{what} is empty: expected a file name")
    utf8_name(path, what)
    out = Path(path)
    if suffixes and out.suffix.lower() not in suffixes:
        raise UsageError(f"{what} {path!r}: expected a {' or '.join(suffixes)} file name")
    if out.is_dir():
        raise UsageError(f"{what} {path!r} is a folder: expected a file name")
    if not out.parent.is_dir():
        raise UsageError(f"{what} {path!r}: folder {str(out.parent)!r} does not exist")
    _probe(out.parent, what)
    return out


def writable_folder(path: str, what: str) -> Path:
    """An output folder (created later, with its parents) checked before any work: not a file,
    and its nearest existing ancestor a folder that takes files."""
    if not path.strip():
        raise UsageError(f"{what} is empty: expected a folder name")
    utf8_name(path, what)
    out = Path(path)
    top = out
    while not top.exists() and top != top.parent:
        if top.is_symlink():  # a dangling link: mkdir would fail on it
            raise UsageError(f"{what} {path!r}: {str(top)!r} is a broken symbolic link")
        top = top.parent
    if not top.is_dir():
        raise UsageError(f"{what} {path!r}: {str(top)!r} is not a folder")
    _probe(top, what)
    return out
