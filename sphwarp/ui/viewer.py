"""Browser viewers (viser): :class:`Viewer`, live, of a running simulation (:mod:`sphwarp.ui.live`),
and :class:`ReplayViewer` of a written run file (:mod:`sphwarp.ui.replay`).

Both draw through :mod:`sphwarp.ui.display`; viser is imported lazily, so ``import sphwarp`` and
headless runs do not need it.
"""

from __future__ import annotations

from sphwarp.ui.live import Viewer
from sphwarp.ui.replay import ReplayViewer

__all__ = ["ReplayViewer", "Viewer"]
