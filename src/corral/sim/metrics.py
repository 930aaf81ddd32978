"""Run metrics, all on head points, computed from logged arrays (pure functions).

These are the definitions; ``summary.json``'s numbers come from the compiled pass
of :mod:`corral.sim.series`, which tests/test_metrics.py checks against them.
The array functions take leading axes (``(B, T, ...)`` as well as ``(T, ...)``).
"""

from __future__ import annotations

import numpy as np

from .._arrays import Array

#: A subgroup's robots span an area when their convex hull's area is at least this
#: fraction of their largest squared distance (and a robot's footprint,
#: :func:`spans_area`): a hull thinner than about 2 % of its extent is a line.
SPAN_FRACTION = 0.01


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


def velocity_error(x_F: Array, ref: Array) -> Array:
    """Speed of each follower's head point relative to its reference's velocity.

    Parameters
    ----------
    x_F, ref : (..., T, M, 4) ndarray
        Logged head-point states and references.

    Returns
    -------
    (..., T, M) ndarray
        ``|e'_i|`` (m/s), the velocity part of ``head - ref``.

    Examples
    --------
    >>> x = np.array([[[0.0, 3.0, 0.0, 4.0]]])
    >>> velocity_error(x, np.zeros((1, 1, 4)))
    array([[5.]])
    """
    dx = x_F[..., 1] - ref[..., 1]
    dy = x_F[..., 3] - ref[..., 3]
    return np.asarray(np.sqrt(dx * dx + dy * dy))


def local_error_max(xi: Array) -> Array:
    """The largest whole local error ``max_i |xi_i|`` (positions and velocities) at each sample.

    Parameters
    ----------
    xi : (..., T, M, 4) ndarray
        Local errors.

    Returns
    -------
    (..., T) ndarray
        What convergence is judged on (:func:`convergence_index` of it against the
        tolerance); the engines track it at every control step as well.

    Examples
    --------
    >>> local_error_max(np.array([[[0.0, 3.0, 0.0, 4.0], [1.0, 0.0, 0.0, 0.0]]]))
    array([5.])
    """
    return np.asarray(np.sqrt((xi * xi).sum(axis=-1)).max(axis=-1))


def convergence_index(max_err: Array, tolerance: float) -> Array:
    """Index of the first logged sample from which ``max_err`` stays below ``tolerance``.

    Parameters
    ----------
    max_err : (..., T) ndarray
        The largest error at each sample (:func:`local_error_max`, what
        convergence is judged on, or the largest formation error).
    tolerance : float
        The convergence tolerance.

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
        The largest error at each sample (as :func:`convergence_index`).
    tolerance : float
        The convergence tolerance.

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


def hull_area(points: Array) -> Array:
    """Area of the convex hull of ``points`` (..., n, 2) per sample (scipy's Qhull).

    0 for fewer than three points or points on a line, NaN where a point is not finite.

    Examples
    --------
    >>> hull_area(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 0.5], [0.0, 1.0]]))
    array(2.)
    """
    from scipy.spatial import ConvexHull, QhullError

    lead, n = points.shape[:-2], points.shape[-2]
    flat = np.asarray(points, dtype=float).reshape(-1, n, 2)
    out = np.zeros(len(flat))
    for k, p in enumerate(flat):
        if not np.isfinite(p).all():
            out[k] = np.nan
        elif n >= 3:
            try:
                out[k] = ConvexHull(p).volume  # in the plane, "volume" is the area
            except QhullError:  # on a line or a point
                out[k] = 0.0
    return out.reshape(lead)


def spans_area(points: Array, radius: float) -> Array:
    """Whether ``points`` (..., n, 2), robots of radius ``radius``, span an area, per sample.

    They do when their convex hull's area is at least a robot's footprint (pi
    radius^2) and at least :data:`SPAN_FRACTION` times their largest squared
    distance; robots collapsed onto one point (a rendezvous) or on a line do not,
    and no target is "inside" them (:func:`enclosed_fraction`).

    Examples
    --------
    >>> ring = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    >>> spans_area(np.stack([ring, 0.01 * ring, ring * [1.0, 0.0]]), 0.04).tolist()
    [True, False, False]
    """
    p = np.asarray(points, dtype=float)
    area = hull_area(p)
    d = p[..., :, None, :] - p[..., None, :, :]
    d2 = (d * d).sum(axis=-1).max(axis=(-2, -1)) if p.shape[-2] else np.zeros(p.shape[:-2])
    with np.errstate(invalid="ignore"):
        return np.asarray((area >= np.pi * radius * radius) & (area >= SPAN_FRACTION * d2))


def inside_hull(points: Array, q: Array) -> Array:
    """Whether q lies in the convex hull of ``points`` (closed), per sample.

    In the plane a point is in the hull exactly when it is in some triangle of
    three of the points (Carathéodory), which is tested for every triple at once
    (n up to about 12); beyond that, by the angles of the points about q
    (:func:`_inside_by_angles`), vectorised over the samples.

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
        return _inside_by_angles(points, q)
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


def _inside_by_angles(points: Array, q: Array) -> Array:
    """Whether q lies in the closed convex hull of ``points``, by the gaps between their angles about q.

    q is outside the hull exactly when every point lies in an open half-plane
    through q, i.e. when the points' directions from q leave a gap wider than pi;
    a point at q, or a gap of exactly pi (q on an edge), is inside.  Points all on
    one line have no inside (False), as in :func:`inside_hull`.  O(n log n) a
    sample; scipy's Delaunay triangulation per sample measured 100 ms for 15
    points here.
    """
    lead, n = points.shape[:-2], points.shape[-2]
    p = np.asarray(points, dtype=float).reshape(-1, n, 2)
    d = p - np.asarray(q, dtype=float).reshape(-1, 1, 2)
    r = np.hypot(d[..., 0], d[..., 1])
    scale = np.maximum(np.abs(p).max(axis=(1, 2)), 1.0)
    at = (r <= 1e-12 * scale[:, None]).any(axis=1)
    ang = np.sort(np.arctan2(d[..., 1], d[..., 0]), axis=1)
    gaps = np.diff(ang, axis=1, append=ang[:, :1] + 2.0 * np.pi)
    inside = at | (gaps.max(axis=1) <= np.pi * (1.0 + 1e-12))
    e = p[:, 1:] - p[:, :1]  # collinear: every cross product with the first edge vanishes
    far = e[np.arange(len(p)), np.argmax(np.hypot(e[..., 0], e[..., 1]), axis=1)]
    cross = far[:, None, 0] * e[..., 1] - far[:, None, 1] * e[..., 0]
    flat = np.abs(cross).max(axis=1) <= 1e-12 * scale * scale
    return np.asarray((inside & ~flat).reshape(lead))


def enclosed_fraction(t: Array, robots: Array, target: Array, since: float | None, radius: float = 0.0) -> float | None:
    """Share of the logged samples from ``since`` on at which the target is inside the robots' hull.

    Counted among the samples at which the robots span an area (:func:`spans_area`).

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
    radius : float
        The robots' radius (m), for :func:`spans_area`.

    Returns
    -------
    float or None
        None if ``since`` is None (never converged), if no sample is left, with
        fewer than three robots, or if at no sample left the robots span an area
        (collapsed onto a point or on a line: a degenerate hull encloses nothing,
        and nothing can be said to be outside it either).
    """
    if since is None or robots.shape[1] < 3:
        return None
    keep = t >= since
    spans = spans_area(robots[keep], radius)
    if not spans.any():
        return None
    return float(inside_hull(robots[keep][spans], target[keep][spans]).mean())
