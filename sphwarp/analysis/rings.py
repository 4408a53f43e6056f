"""Metrics of the colliding rubber rings (paper section 4, Figs 12-13; SPEC section 8).

Fragments: connected components of the graph joining particles of one ring closer than
``link`` (default 1.5 dp; the count is reported for 1.3, 1.5 and 1.7 dp to show the rule is
robust); "pieces" count only fragments of >= MIN_PIECE particles, so that a lone particle
knocked off the surface is not called a fracture.  Diameters: the ring's extent along x
(horizontal) and y (vertical).  Energy per unit mass: kinetic v^2/2, the linear EOS's internal
energy e(rho) with de = P/rho^2 d rho, e = c0^2 (ln(rho/rho0) + rho0/rho - 1),
and the shear energy S:S / (4 mu rho).
"""

from __future__ import annotations

import numpy as np

LINKS = (1.3, 1.5, 1.7)  # fragment link distances in units of dp
MIN_PIECE = 10  # a "piece" is a fragment of at least this many particles (single strays excluded)
US_PER_UNIT = 1e4 / 852.0  # the paper's time unit, 1 cm / 852 m/s, in microseconds (11.74 us)


def fragments(x: np.ndarray, link: float) -> np.ndarray:
    """Sizes of the connected components (largest first) of particles closer than ``link``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(x).query_pairs(link, output_type="ndarray")
    n = len(x)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return np.sort(np.bincount(labels))[::-1]


def min_gap(xa: np.ndarray, xb: np.ndarray) -> float:
    """Smallest distance between a particle of set a and one of set b."""
    from scipy.spatial import cKDTree

    return float(cKDTree(xa).query(xb)[0].min())


def energy(v: np.ndarray, rho: np.ndarray, m: np.ndarray, S: np.ndarray, rho0: float, c0: float, mu: float):
    """(kinetic, internal (EOS), shear) energies of the particles."""
    kin = 0.5 * float(np.sum(m * np.sum(v * v, axis=1)))
    internal = float(np.sum(m * c0 * c0 * (np.log(rho / rho0) + rho0 / rho - 1.0)))
    # S^zz = -(S^xx + S^yy) in plane strain is not stored in the (N, 2, 2) block: add it
    ss = np.sum(S * S, axis=(1, 2))
    if S.shape[1] == 2:
        ss = ss + (S[:, 0, 0] + S[:, 1, 1]) ** 2
    shear = float(np.sum(m * ss / (4.0 * mu * rho))) if mu > 0 else 0.0
    return kin, internal, shear


def frame_metrics(x, v, rho, m, S, body, dp: float, rho0: float, c0: float, mu: float) -> dict:
    """Per-frame numbers of both rings."""
    out: dict = {}
    for k in (0, 1):
        sel = body == k
        xk = x[sel]
        out[f"frag{k}"] = {f"{lk:g}": int(len(fragments(xk, lk * dp))) for lk in LINKS}
        sizes = fragments(xk, 1.5 * dp)
        out[f"largest{k}"] = int(sizes[0])
        out[f"pieces{k}"] = int(np.sum(sizes >= MIN_PIECE))
        out[f"dx{k}"] = float(xk[:, 0].max() - xk[:, 0].min())
        out[f"dy{k}"] = float(xk[:, 1].max() - xk[:, 1].min())
        out[f"com{k}"] = float(np.average(xk[:, 0], weights=m[sel]))
        out[f"vcom{k}"] = float(np.average(v[sel, 0], weights=m[sel]))
    out["gap"] = min_gap(x[body == 0], x[body == 1])
    out["momentum"] = [float(p) for p in np.sum(m[:, None] * v, axis=0)]
    out["energy"] = energy(v, rho, m, S, rho0, c0, mu)
    return out
