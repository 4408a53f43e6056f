"""Animations for the figure tools: a matplotlib drawing, frame by frame, into a GIF (imageio)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np


def save_gif(plt, path: Path, n_frames: int, draw: Callable, figsize: tuple, duration: float) -> None:
    """Call ``draw(ax, j)`` on a cleared axis for j = 0 .. n_frames - 1 and write the frames to
    ``path`` (``duration`` seconds each, looping)."""
    import imageio.v2 as imageio

    frames = []
    fig, ax = plt.subplots(figsize=figsize)
    for j in range(n_frames):
        ax.clear()
        draw(ax, j)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    imageio.mimsave(path, frames, duration=duration, loop=0)
