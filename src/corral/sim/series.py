"""The logged-series metrics of a batch of runs as one compiled pass (numba).

:func:`corral.sim.result.series_metrics` (what ``summary.json`` reports of a
run's logs: final error, convergence time, error after convergence, the final
|xi_F| and the enclosed fractions) calls :func:`series_pass` for a run and for a
batch of runs alike, so ``corral run`` and ``corral sweep`` report the same
numbers.  The pass reads each copy's log once; NumPy over the same arrays costs
about 1 ms a run of ``enclosing``, as much as a sixth of the run itself.

The arithmetic is that of the NumPy definitions in :mod:`corral.sim.metrics`
(:func:`~corral.sim.metrics.formation_error`,
:func:`~corral.sim.metrics.convergence_index`,
:func:`~corral.sim.metrics.inside_hull` for up to :data:`HULL_TRIPLES` robots),
operation for operation; tests/test_metrics.py checks the two agree.  Subgroups
of more robots are tested by :func:`~corral.sim.metrics.inside_hull` itself
(scipy's Delaunay triangulation).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._kernel_cache import kernel_jit

#: Subgroups of up to this many robots get the hull test in the compiled pass
#: (every triple of robots, as :func:`corral.sim.metrics.inside_hull` tests them).
HULL_TRIPLES = 12


@kernel_jit(cache=True, nogil=True)
def _nanmax(a: float, b: float) -> float:
    """Max that propagates nan, as ``ndarray.max``."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    return a if a >= b else b


@kernel_jit(cache=True, nogil=True)
def _cross(ox: float, oy: float, ux: float, uy: float, vx: float, vy: float) -> float:
    return (ux - ox) * (vy - oy) - (uy - oy) * (vx - ox)


@kernel_jit(cache=True, nogil=True)
def _inside(pos: Any, b: int, s: int, members: Any, px: int, py: int, qx: float, qy: float) -> bool:
    """Whether (qx, qy) is in some triangle of three members' positions (closed)."""
    n = members.shape[0]
    for i in range(n):
        a = members[i]
        ax, ay = pos[b, s, a, px], pos[b, s, a, py]
        for j in range(i + 1, n):
            c1 = members[j]
            bx, by = pos[b, s, c1, px], pos[b, s, c1, py]
            for k in range(j + 1, n):
                c2 = members[k]
                cx, cy = pos[b, s, c2, px], pos[b, s, c2, py]
                d1 = _cross(ax, ay, bx, by, qx, qy)
                d2 = _cross(bx, by, cx, cy, qx, qy)
                d3 = _cross(cx, cy, ax, ay, qx, qy)
                area = _cross(ax, ay, bx, by, cx, cy)
                scale = 1e-12 * max(abs(area), 1e-300)
                hit = (d1 >= -scale and d2 >= -scale and d3 >= -scale) or (d1 <= scale and d2 <= scale and d3 <= scale)
                if hit and abs(area) > 0:
                    return True
    return False


@kernel_jit(cache=True, nogil=True)
def _spans(
    pos: Any,
    b: int,
    s: int,
    members: Any,
    px: int,
    py: int,
    floor: float,
    span: float,
    xs: Any,
    ys: Any,
    hx: Any,
    hy: Any,
) -> bool:
    """Whether the members' positions span an area (:func:`corral.sim.metrics.spans_area`).

    Their convex hull's area (Andrew's monotone chain, then the shoelace formula)
    is at least ``floor`` and ``span`` (:data:`~corral.sim.metrics.SPAN_FRACTION`)
    times their largest squared distance.  xs, ys, hx, hy are work arrays of at least
    2 n entries.
    """
    n = members.shape[0]
    d2 = 0.0
    for i in range(n):
        xs[i] = pos[b, s, members[i], px]
        ys[i] = pos[b, s, members[i], py]
        for j in range(i):
            dx, dy = xs[i] - xs[j], ys[i] - ys[j]
            d2 = _nanmax(d2, dx * dx + dy * dy)
    for i in range(1, n):  # insertion sort by (x, y)
        qx, qy = xs[i], ys[i]
        j = i - 1
        while j >= 0 and (xs[j] > qx or (xs[j] == qx and ys[j] > qy)):
            xs[j + 1], ys[j + 1] = xs[j], ys[j]
            j -= 1
        xs[j + 1], ys[j + 1] = qx, qy
    k = 0
    for i in range(n):  # the lower hull
        while k >= 2 and _cross(hx[k - 2], hy[k - 2], hx[k - 1], hy[k - 1], xs[i], ys[i]) <= 0:
            k -= 1
        hx[k], hy[k] = xs[i], ys[i]
        k += 1
    low = k + 1
    for i in range(n - 2, -1, -1):  # the upper hull
        while k >= low and _cross(hx[k - 2], hy[k - 2], hx[k - 1], hy[k - 1], xs[i], ys[i]) <= 0:
            k -= 1
        hx[k], hy[k] = xs[i], ys[i]
        k += 1
    area2 = 0.0
    for j in range(k - 1):
        area2 += hx[j] * hy[j + 1] - hx[j + 1] * hy[j]
    area = 0.5 * abs(area2)
    return area >= floor and area >= span * d2


@kernel_jit(cache=True, nogil=True)
def series_pass(
    x: Any,
    ref: Any,
    xi: Any,
    pos: Any,
    px: int,
    py: int,
    tol: float,
    hull_ptr: Any,
    hull_idx: Any,
    hull_target: Any,
    hull_floor: Any,
    span: float,
    since: Any,
    final: Any,
    vfinal: Any,
    start: Any,
    after: Any,
    xi_final: Any,
    hits: Any,
    spans: Any,
) -> None:
    """One pass over B copies' logs (T samples each, T >= 1).

    Parameters
    ----------
    x : (B, T, N, 4) ndarray
        Linear states (followers, then targets).
    ref, xi : (B, T, M, 4) ndarray
        The followers' references and local errors.
    pos : (B, T, M, >= 2) ndarray
        The robots' positions for the hull test, in columns ``px``, ``py``.
    px, py : int
        The position columns of ``pos``.
    tol : float
        The convergence tolerance (m).
    hull_ptr, hull_idx, hull_target : int ndarray
        The hull tests in CSR form: test h checks whether target
        ``hull_target[h]`` is in the hull of the followers
        ``hull_idx[hull_ptr[h]:hull_ptr[h+1]]``.
    hull_floor : (H,) ndarray
        The smallest hull area (m^2) test h counts as spanning one.
    span : float
        ... and the smallest share of the members' largest squared distance.
    since : (B,) int ndarray
        The first sample of the converged part of each copy (T: never converged).
    final : (B,) ndarray
        Written: the max over followers of |e_i| at the last sample.
    vfinal : (B,) ndarray
        Written: the max over followers of the velocity error |e'_i| at the last sample.
    start : (B,) int ndarray
        Written: the first sample from which the position error max_i |e_i|
        stays below ``tol`` (T if it is not below at the last sample).
    after : (B,) ndarray
        Written: the max of that error from ``since[b]`` on (-inf if none).
    xi_final : (B,) ndarray
        Written: |xi_F| at the last sample.
    hits : (B, H) int ndarray
        Written: how many samples from ``since[b]`` on pass test h: the members
        span an area (:func:`_spans`) and the target is inside their hull.
    spans : (B, H) int ndarray
        Written: at how many samples from ``since[b]`` on the members of test h
        span an area.
    """
    B, T, M = ref.shape[0], ref.shape[1], ref.shape[2]
    me = np.empty(T)
    n = 2 * max(1, hull_idx.shape[0])
    xs, ys, hx, hy = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for b in range(B):
        for s in range(T):
            m = -math.inf
            for i in range(M):
                dx = x[b, s, i, 0] - ref[b, s, i, 0]
                dy = x[b, s, i, 2] - ref[b, s, i, 2]
                m = _nanmax(m, math.sqrt(dx * dx + dy * dy))
            me[s] = m
        k = 0
        for s in range(T - 1, -1, -1):
            if me[s] >= tol:
                k = s + 1
                break
        start[b] = k
        final[b] = me[T - 1]
        m = -math.inf
        for i in range(M):
            dx = x[b, T - 1, i, 1] - ref[b, T - 1, i, 1]
            dy = x[b, T - 1, i, 3] - ref[b, T - 1, i, 3]
            m = _nanmax(m, math.sqrt(dx * dx + dy * dy))
        vfinal[b] = m
        k = since[b]
        a = -math.inf
        for s in range(k, T):
            a = _nanmax(a, me[s])
        after[b] = a
        acc = 0.0
        for i in range(M):
            for c in range(4):
                v = xi[b, T - 1, i, c]
                acc += v * v
        xi_final[b] = math.sqrt(acc)
        for h in range(hull_target.shape[0]):
            members = hull_idx[hull_ptr[h] : hull_ptr[h + 1]]
            j = M + hull_target[h]
            count, area = 0, 0
            for s in range(k, T):
                if _spans(pos, b, s, members, px, py, hull_floor[h], span, xs, ys, hx, hy):
                    area += 1
                    if _inside(pos, b, s, members, px, py, x[b, s, j, 0], x[b, s, j, 2]):
                        count += 1
            hits[b, h], spans[b, h] = count, area
