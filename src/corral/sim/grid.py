"""The hashed grid of the compiled engine's pair searches (numba kernels).

Points are put into square cells of a side of at least ``h``, the cells into the
buckets of a hash table (:func:`_cell_hash`), so that every pair closer than
``h`` is in the same or neighbouring cells and is found in O(M) on average,
whatever the points' spread.  :func:`bucket` fills the grid; :func:`_grid_pass`
is the closest-pair search's pass over it (:mod:`corral.sim.compiled`), and
callers with a pair loop of their own (the contact tracker, the safety
filter's neighbour search) call :func:`bucket` alone.

The work arrays are the caller's (``cx, cy, bk, order`` (M,) and ``start``
(2^n + 1,) int64, 2^n >= 2 M buckets): nothing is allocated here, and the
kernels run without reference counting.
"""

from __future__ import annotations

import math
from typing import Any

from .._kernel_cache import kernel_jit

_counted = kernel_jit(cache=True, nogil=True, _nrt=False)


@kernel_jit(cache=True)
def _cell_hash(qx: int, qy: int, mask: int) -> int:
    hsh = qx * 73856093 ^ qy * 19349663
    hsh ^= hsh >> 17
    return hsh & mask


@_counted
def bucket(x: Any, y: Any, h: float, cx: Any, cy: Any, bk: Any, order: Any, start: Any) -> int:
    """Put the points (x, y) into a hashed grid of cells of side >= h; returns the hash mask.

    The first half of :func:`_grid_pass`: point i is in cell ``(cx[i], cy[i])``,
    the points of bucket q are ``order[start[q]:start[q + 1]]`` (a bucket may hold
    several cells: compare the cell of each); the pairs closer than h are in the
    same or neighbouring cells.  ``bucket(x, y, h, ...)`` followed by a pass over
    the 3 x 3 cells around each point's finds what :func:`_grid_pass` finds.

    Parameters
    ----------
    x, y : (M,) ndarray
        The points, M >= 1.
    h : float
        The least cell side (> 0; coarser where the points spread over more than
        2^30 cells).
    cx, cy, bk, order : (M,) ndarray of int64
        Filled: each point's cell and bucket, and the points bucket by bucket.
    start : (2^n + 1,) ndarray of int64
        Filled: where each bucket's points start in ``order``.

    Returns
    -------
    int
        The mask of :func:`_cell_hash` (2^n - 1).
    """
    M = x.shape[0]
    xmin, xmax, ymin, ymax = x[0], x[0], y[0], y[0]
    for i in range(1, M):
        xmin, xmax = min(xmin, x[i]), max(xmax, x[i])
        ymin, ymax = min(ymin, y[i]), max(ymax, y[i])
    span = max(xmax - xmin, ymax - ymin)
    if span > h * 2.0**30:  # coarser cells keep every close pair in neighbouring cells
        h = span / 2.0**30
    T = start.shape[0] - 1
    mask = T - 1
    for i in range(M):
        qx = math.floor((x[i] - xmin) / h) + 1  # an int in numba
        qy = math.floor((y[i] - ymin) / h) + 1
        cx[i], cy[i] = qx, qy
        bk[i] = _cell_hash(qx, qy, mask)
    for q in range(T + 1):
        start[q] = 0
    for i in range(M):
        start[bk[i] + 1] += 1
    for q in range(1, T + 1):
        start[q] += start[q - 1]
    for i in range(M):
        order[start[bk[i]]] = i
        start[bk[i]] += 1
    for q in range(T, 0, -1):
        start[q] = start[q - 1]
    start[0] = 0
    return int(mask)


@_counted
def _grid_pass(
    x: Any,
    y: Any,
    h: float,
    r: float,
    store: bool,
    ptr: Any,
    idx: Any,
    cx: Any,
    cy: Any,
    bk: Any,
    order: Any,
    start: Any,
) -> tuple[float, int, bool]:
    """Every pair of the points (x, y) in neighbouring cells of a hashed grid of cell size >= h.

    Returns the smallest distance among the pairs looked at (all pairs closer
    than h are), and, with ``store``, the pairs closer than r (<= h) as a CSR list
    (ptr (M + 1), idx): their number, and whether ``idx`` was too short.
    """
    M = x.shape[0]
    mask = bucket(x, y, h, cx, cy, bk, order, start)
    m2 = math.inf
    n = 0
    cap = idx.shape[0]
    r2 = r * r
    over = False
    for i in range(M):
        if store:
            ptr[i] = n
        xi, yi = x[i], y[i]
        for ddx in range(-1, 2):
            qx = cx[i] + ddx
            for ddy in range(-1, 2):
                qy = cy[i] + ddy
                q = _cell_hash(qx, qy, mask)
                for p in range(start[q], start[q + 1]):
                    j = order[p]
                    if j <= i or cx[j] != qx or cy[j] != qy:
                        continue
                    dx = xi - x[j]
                    dy = yi - y[j]
                    d2 = dx * dx + dy * dy
                    m2 = min(m2, d2)
                    if store and (d2 < r2 or math.sqrt(d2) < r):
                        if n < cap:
                            idx[n] = j
                            n += 1
                        else:
                            over = True
    if store:
        ptr[M] = n
    return math.sqrt(m2), n, over
