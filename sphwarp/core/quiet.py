"""Warp started without its noise: the greeting, the module-load lines and, on a machine without
a GPU, the native library's "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver".

Warp prints the first two at ``wp.config.log_level`` INFO (its default); sphwarp lowers the level
to WARNING only where it is still Warp's default, so a tool that sets its own keeps it.  The CUDA
warning comes from the native library's ``wp_init`` on file descriptor 2, past any Python setting:
:func:`init` sends descriptor 2 to a temporary file while Warp initialises and passes on
everything else written there.
"""

from __future__ import annotations

import os
import sys
import tempfile

import warp as wp

CUDA_WARNING = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"

if wp.config.log_level == wp.LOG_INFO:  # Warp's default: no greeting, no module-load lines
    wp.config.log_level = wp.LOG_WARNING


def init(verbose: bool = False) -> None:
    """``wp.init()``; unless ``verbose``, without the missing-CUDA-driver warning."""
    import warp._src.context as ctx

    if ctx.runtime is not None:
        return
    if verbose:
        wp.init()
        return
    sys.stderr.flush()
    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(2)
        try:
            os.dup2(tmp.fileno(), 2)
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode("utf-8", "replace")
    rest = "".join(line for line in text.splitlines(keepends=True) if not line.startswith(CUDA_WARNING))
    if rest:
        sys.stderr.write(rest)
        sys.stderr.flush()
