"""Per-particle scalar fields that the viewer and the renderer colour by: arrays in, numbers out.

The stress field is the equivalent (von Mises) stress of the deviatoric stress S of the paper's
section 4 (the elastic solid, (4.7)-(4.8)).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # NumPy is imported where used: `sphwarp --help` lists the fields without it
    import numpy as np

FIELDS = ("pressure", "density", "speed")
SOLID_FIELDS = (*FIELDS, "stress")  # stress: solids only (the file or scene has S)


def equivalent_stress(S: np.ndarray) -> np.ndarray:
    """sqrt(3/2 S:S) of the deviatoric stress S (N, D, D); in 2D plane strain S^zz = -(S^xx + S^yy)."""
    import numpy as np

    ss = np.sum(S * S, axis=(1, 2))
    if S.shape[1] == 2:
        ss = ss + (S[:, 0, 0] + S[:, 1, 1]) ** 2
    return np.sqrt(1.5 * ss)


def field_values(
    field: str, rho: np.ndarray, p: np.ndarray, v: np.ndarray, S: np.ndarray | None = None
) -> np.ndarray:
    """The per-particle values a colour map shows for ``field`` (stress needs S, solids only)."""
    import numpy as np

    if field == "stress":
        if S is None:
            raise ValueError("colour by stress needs a solid scene (it has a stress S)")
        return equivalent_stress(np.asarray(S))
    if field == "pressure":
        return p
    if field == "density":
        return rho
    if field == "speed":
        return np.linalg.norm(v, axis=1)
    raise ValueError(f"unknown field {field!r} (expected one of {', '.join(SOLID_FIELDS)})")
