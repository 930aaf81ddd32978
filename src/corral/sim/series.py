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
    final: Any,
    start: Any,
    after: Any,
    xi_final: Any,
    hits: Any,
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
    final : (B,) ndarray
        Written: the max over followers of |e_i| at the last sample.
    start : (B,) int ndarray
        Written: the convergence index (T if never).
    after : (B,) ndarray
        Written: the max of that error from ``start[b]`` on (-inf if none).
    xi_final : (B,) ndarray
        Written: |xi_F| at the last sample.
    hits : (B, H) int ndarray
        Written: how many samples from ``start[b]`` on pass test h.
    """
    B, T, M = ref.shape[0], ref.shape[1], ref.shape[2]
    me = np.empty(T)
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
            count = 0
            for s in range(k, T):
                if _inside(pos, b, s, members, px, py, x[b, s, j, 0], x[b, s, j, 2]):
                    count += 1
            hits[b, h] = count
