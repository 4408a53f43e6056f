"""A terminal progress bar (stderr, only on a TTY), and SIGINT/SIGTERM as a request to stop."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from contextlib import contextmanager


def _columns(stream) -> int:
    """The terminal's width: $COLUMNS, else the stream's terminal, else 80."""
    try:
        return max(20, int(os.environ["COLUMNS"]))
    except (KeyError, ValueError):
        pass
    try:
        return max(20, os.get_terminal_size(stream.fileno()).columns)
    except (AttributeError, OSError, ValueError):
        return 80


class Progress:
    """Call with (sim, fraction) after each step; redraws at most ~10 times a second, on one line
    of the terminal's width.  The rate and the ETA come from the last ``window`` seconds only,
    and only from the second call on (the first step carries the kernels' compilation); until
    then the ETA reads ``--``.  Off when the stream is not a TTY (or ``enabled=False``: ``-q``)."""

    def __init__(
        self, label: str, stream=None, enabled: bool | None = None, window: float = 10.0, clock=None
    ):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.label = label
        self.window = window
        self.clock = clock or time.perf_counter
        self.last = -1.0
        self.samples: deque = deque()  # (time, fraction, step) from the first call on

    def rate(self) -> tuple[float | None, float | None]:
        """(steps/s, fraction/s) over the recent samples; None before two of them."""
        if len(self.samples) < 2:
            return None, None
        (t0, f0, s0), (t1, f1, s1) = self.samples[0], self.samples[-1]
        dt = t1 - t0
        if dt <= 0:
            return None, None
        return (s1 - s0) / dt, (f1 - f0) / dt

    def eta(self, fraction: float) -> float | None:
        _, speed = self.rate()
        return (1.0 - fraction) / speed if speed and speed > 0 else None

    def line(self, sim, fraction: float, columns: int) -> str:
        steps, _ = self.rate()
        eta = self.eta(fraction)
        tail = (
            f" {100 * fraction:5.1f}% t={sim.t:.4g} step {sim.step_count}"
            + (f" {steps:.0f} steps/s" if steps is not None else "")
            + (f" ETA {_duration(eta)}" if eta is not None else " ETA --")
        )
        room = columns - 1 - len(self.label) - len(tail) - 3
        if room >= 10:
            width = min(30, room)
            bar = "#" * int(width * min(max(fraction, 0.0), 1.0))
            text = f"{self.label} [{bar:<{width}}]{tail}"
        else:  # narrow: no bar, and the label shortened before the numbers
            room = columns - 1 - len(tail)
            label = self.label if len(self.label) <= room else self.label[: max(room - 3, 0)] + "..."
            text = f"{label}{tail}"
        return text[: columns - 1]

    def __call__(self, sim, fraction: float) -> None:
        if not self.enabled:
            return
        now = self.clock()
        self.samples.append((now, fraction, sim.step_count))
        while len(self.samples) > 2 and now - self.samples[1][0] >= self.window:
            self.samples.popleft()
        if now - self.last < 0.1 and fraction < 1.0:
            return
        self.last = now
        columns = _columns(self.stream)
        self.stream.write("\r" + self.line(sim, fraction, columns).ljust(columns - 1))
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.last >= 0:
            self.stream.write("\n")
            self.stream.flush()


def _duration(s: float) -> str:
    s = round(s)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class StopSignals:
    """While entered: SIGINT and SIGTERM ask the run to stop between two steps.

    The first signal only sets a flag, which :meth:`check` (called between steps) turns into
    KeyboardInterrupt, so a frame or checkpoint is never cut short and the state is a whole step.
    A second signal raises at once (``torn``: the state may be mid-step), except inside
    :meth:`deferred` (a write), where it waits for the block's end.  With ``immediate`` (set up,
    before anything is written) the first signal raises at once.  Once a signal came, leaving
    ignores SIGINT and SIGTERM (the process is exiting with 130).  Outside the main thread the
    handlers are left alone.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, immediate: bool = False):
        self.count = 0
        self.torn = False
        self.immediate = immediate
        self._depth = 0
        self._previous: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._on_signal) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        if self.count and self._previous:
            # the process is on its way out (exit 130): ignore further signals, also through the
            # interpreter's shutdown (which puts SIG_DFL back in place of Python handlers, not of
            # SIG_IGN), so that one more cannot kill it and turn its status into "killed"
            for s in self._previous:
                signal.signal(s, signal.SIG_IGN)
            return False
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}
        return False

    def _on_signal(self, signum, frame) -> None:
        self.count += 1
        if self._depth:
            return
        if self.immediate:
            raise KeyboardInterrupt
        if self.count > 1:
            self.torn = True
            raise KeyboardInterrupt

    @property
    def requested(self) -> bool:
        return self.count > 0

    def check(self) -> None:
        """Between steps: KeyboardInterrupt if a signal came."""
        if self.count:
            raise KeyboardInterrupt

    @contextmanager
    def deferred(self):
        """A block (a write) that no signal cuts short."""
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
