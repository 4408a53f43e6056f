"""A small terminal progress bar (stderr, only on a TTY)."""

from __future__ import annotations

import sys
import time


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
