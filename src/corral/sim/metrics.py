"""Run metrics, all on head points, computed from logged arrays (pure functions)."""

from __future__ import annotations

import numpy as np

from .._arrays import Array


def formation_error(x_F: Array, ref: Array) -> Array:
    """(T, M) distance of each follower's head point from its reference position.

    x_F, ref : (T, M, 4)."""
    d = x_F[..., [0, 2]] - ref[..., [0, 2]]
    return np.asarray(np.sqrt((d * d).sum(axis=-1)))


def convergence_time(t: Array, max_err: Array, tolerance: float) -> float | None:
    """First logged time after which ``max_err`` stays below ``tolerance``; None if never."""
    above = np.flatnonzero(max_err >= tolerance)
    if above.size == 0:
        return float(t[0])
    k = int(above[-1]) + 1
    return float(t[k]) if k < len(t) else None


def min_pairwise_distance(p: Array) -> float:
    """Smallest distance between any two of the points p (M, 2); inf for M < 2."""
    if len(p) < 2:
        return float("inf")
    if len(p) > 32:
        from scipy.spatial import cKDTree

        dist_k, _ = cKDTree(p).query(p, k=2)
        return float(dist_k[:, 1].min())
    d = p[:, None, :] - p[None, :, :]
    dist = np.sqrt((d * d).sum(-1))
    dist[np.diag_indices(len(p))] = np.inf
    return float(dist.min())
