"""The colour map shared by the browser viewer and the movie renderer (NumPy only)."""

from __future__ import annotations

import numpy as np

# Viridis at 9 stops (enough for a smooth linear interpolation).
_VIRIDIS = np.array(
    [
        [68, 1, 84],
        [71, 44, 122],
        [59, 81, 139],
        [44, 113, 142],
        [33, 144, 141],
        [39, 173, 129],
        [92, 200, 99],
        [170, 220, 50],
        [253, 231, 37],
    ],
    dtype=np.float64,
)


def colormap(u: np.ndarray) -> np.ndarray:
    """Viridis colours (uint8 RGB, shape (..., 3)) of values u in [0, 1] (clipped; NaN -> grey)."""
    u = np.asarray(u, dtype=np.float64)
    nan = ~np.isfinite(u)
    s = np.clip(np.nan_to_num(u), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    i = np.minimum(s.astype(int), len(_VIRIDIS) - 2)
    f = (s - i)[..., None]
    out = (_VIRIDIS[i] * (1.0 - f) + _VIRIDIS[i + 1] * f).round().astype(np.uint8)
    out[nan] = 128
    return out
