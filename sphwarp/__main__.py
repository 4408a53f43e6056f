"""`python -m sphwarp` and the `sphwarp` command (:func:`entry`).

A signal must stop the command at any moment, also while Python is still importing Warp and
NumPy (a third of a second), before the command's own handling
(:class:`sphwarp.ui.progress.StopSignals`) is in place.  So the first thing done is to make
SIGINT and SIGTERM exit at once with 130: nothing is written before the command starts, so there
is nothing to clean up.  Warp is imported only by the commands that use it (``run``, ``check``,
...: :func:`sphwarp.ui.cli.main`, still covered), so ``--help``, ``--version``, ``scenes`` and
``keys`` start at once.  Once the imports are done, both raise KeyboardInterrupt (exit 130 with
the command's cleanup) until the command installs its own handling.
"""

from __future__ import annotations

import os
import signal
import sys

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _exit_now(signum, frame) -> None:
    os._exit(130)


def _handle(handler) -> None:
    for s in _SIGNALS:
        if signal.getsignal(s) is not signal.SIG_IGN:  # an ignored signal stays ignored (nohup)
            signal.signal(s, handler)


def entry() -> int:
    """Run the command line (:func:`sphwarp.ui.cli.main`) with the signal handling above."""
    _handle(_exit_now)
    from sphwarp.ui.cli import main  # Warp is imported in main, for the commands that need it

    return main(ready=lambda: _handle(signal.default_int_handler))


if __name__ == "__main__":
    sys.exit(entry())
