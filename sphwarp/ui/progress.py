"""A small terminal progress bar (stderr, only on a TTY), and SIGINT/SIGTERM as a request to stop."""

from __future__ import annotations

import signal
import sys
import threading
import time
from contextlib import contextmanager


class Progress:
    """Call with (sim, fraction) after each step; prints at most ~10 times a second."""

    def __init__(self, label: str, stream=None, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.label = label
        self.start = time.perf_counter()
        self.last = 0.0
        self.steps0 = None

    def __call__(self, sim, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.steps0 is None:
            self.steps0 = sim.step_count - 1
        if now - self.last < 0.1 and fraction < 1.0:
            return
        self.last = now
        el = now - self.start
        rate = (sim.step_count - self.steps0) / max(el, 1e-9)
        eta = el * (1.0 - fraction) / max(fraction, 1e-9)
        bar = "#" * int(30 * fraction)
        self.stream.write(
            f"\r{self.label} [{bar:<30}] {100 * fraction:5.1f}% t={sim.t:.4g} step {sim.step_count} "
            f"{rate:.0f} steps/s ETA {eta:.0f}s "
        )
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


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
