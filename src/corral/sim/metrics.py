"""Run metrics, all on head points, computed from logged arrays (pure functions).

These are the definitions; ``summary.json``'s numbers come from the compiled pass
of :mod:`corral.sim.series`, which tests/test_metrics.py checks against them.
The array functions take leading axes (``(B, T, ...)`` as well as ``(T, ...)``).
"""

from __future__ import annotations

import numpy as np

from .._arrays import Array


def formation_error(x_F: Array, ref: Array) -> Array:
    """Distance of each follower's head point from its reference position.

    Parameters
    ----------
    x_F, ref : (..., T, M, 4) ndarray
        Logged head-point states and references (:meth:`corral.problem.Problem.reference`).

    Returns
    -------
    (..., T, M) ndarray
        The formation errors ``|e_i|`` (m), positions only.

    Examples
    --------
    >>> x = np.array([[[3.0, 9.0, 4.0, 9.0]]])  # T = 1 sample, M = 1 follower
    >>> formation_error(x, np.zeros((1, 1, 4)))
    array([[5.]])
    """
    dx = x_F[..., 0] - ref[..., 0]
    dy = x_F[..., 2] - ref[..., 2]
    return np.asarray(np.sqrt(dx * dx + dy * dy))


def convergence_index(max_err: Array, tolerance: float) -> Array:
    """Index of the first logged sample from which ``max_err`` stays below ``tolerance``.

    Parameters
    ----------
    max_err : (..., T) ndarray
        The largest formation error at each sample.
    tolerance : float
        The convergence tolerance (m).

    Returns
    -------
    (...,) ndarray of int
        The index; T where it never does (it is not below at the last sample).

    Examples
    --------
    >>> convergence_index(np.array([0.5, 0.005, 0.02, 0.004, 0.001]), 0.01)
    array(3)
    """
    above = np.asarray(max_err) >= tolerance
    T = above.shape[-1]
    last = T - 1 - np.argmax(above[..., ::-1], axis=-1)
    return np.asarray(np.where(above.any(axis=-1), last + 1, 0))


def convergence_time(t: Array, max_err: Array, tolerance: float) -> float | None:
    """First logged time after which ``max_err`` stays below ``tolerance``; None if never.

    Parameters
    ----------
    t : (T,) ndarray
        Logged times (s).
    max_err : (T,) ndarray
        The largest formation error at each sample.
    tolerance : float
        The convergence tolerance (m).

    Returns
    -------
    float or None
    """
    k = int(convergence_index(max_err, tolerance))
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


def inside_hull(points: Array, q: Array) -> Array:
    """Whether q lies in the convex hull of ``points`` (closed), per sample.

    In the plane a point is in the hull exactly when it is in some triangle of
    three of the points (Carathéodory), which is tested for every triple at once
    (n up to about 12); beyond that, scipy's Delaunay triangulation per sample.

    Parameters
    ----------
    points : (..., n, 2) ndarray
        The hull's points at each sample.
    q : (..., 2) ndarray
        The point tested at each sample.

    Returns
    -------
    (...) ndarray of bool
        False with fewer than three points or when they are all on a line.

    Examples
    --------
    >>> square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    >>> inside_hull(np.stack([square, square]), np.array([[0.5, 0.5], [1.5, 0.5]]))
    array([ True, False])
    """
    lead, n = points.shape[:-2], points.shape[-2]
    if n < 3:
        return np.zeros(lead, dtype=bool)
    if n > 12:
        from scipy.spatial import Delaunay, QhullError

        flat_p, flat_q = points.reshape(-1, n, 2), q.reshape(-1, 2)
        out = np.zeros(len(flat_p), dtype=bool)
        for k in range(len(flat_p)):
            try:
                out[k] = Delaunay(flat_p[k]).find_simplex(flat_q[k]) >= 0
            except QhullError:  # all on a line: no area to be inside
                out[k] = False
        return out.reshape(lead)
    from itertools import combinations

    idx = np.array(list(combinations(range(n), 3)))  # (K, 3)
    a, b, c = points[..., idx[:, 0], :], points[..., idx[:, 1], :], points[..., idx[:, 2], :]  # (..., K, 2)
    p = q[..., None, :]

    def cross(o: Array, u: Array, v: Array) -> Array:
        return np.asarray(
            (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0])
        )

    d1, d2, d3 = cross(a, b, p), cross(b, c, p), cross(c, a, p)
    area = cross(a, b, c)
    scale = 1e-12 * np.maximum(np.abs(area), 1e-300)
    inside = ((d1 >= -scale) & (d2 >= -scale) & (d3 >= -scale)) | ((d1 <= scale) & (d2 <= scale) & (d3 <= scale))
    return np.asarray((inside & (np.abs(area) > 0)).any(axis=-1))


def enclosed_fraction(t: Array, robots: Array, target: Array, since: float | None) -> float | None:
    """Share of the logged samples from ``since`` on at which the target is inside the robots' hull.

    Parameters
    ----------
    t : (T,) ndarray
        Logged times (s).
    robots : (T, n, 2) ndarray
        The robots' positions.
    target : (T, 2) ndarray
        The target's position.
    since : float or None
        The convergence time (s).

    Returns
    -------
    float or None
        None if ``since`` is None (never converged), if no sample is left, or
        with fewer than three robots.
    """
    if since is None or robots.shape[1] < 3:
        return None
    keep = t >= since
    if not keep.any():
        return None
    return float(inside_hull(robots[keep], target[keep]).mean())
