"""The safety filter of :mod:`corral.safety` as compiled row kernels (numba), one robot at a time.

The functions the compiled engine's filter pass calls for every follower at
every control instant, and the ones a single robot's agent can call on its own
row: numba dispatchers are callable from Python on plain NumPy arrays.  They
transcribe :mod:`corral.safety` operation for operation (the barrier rows, the
exact 2-D QP, its relaxation when infeasible, the potential fields and the
right-hand deadlock rule), and a test proves that they equal it to rounding on
random inputs (:func:`filter_row` against :func:`corral.sim.safety_filter.filter_one`).

Conventions: plain float64 arrays, no allocation (callable from the engine's
loop, which has no reference counting); a robot's head state is ``[x, vx, y,
vy]``.  Obstacles are packed by :func:`pack_obstacles` into four arrays
(:class:`ObstacleArrays`), the settings by :func:`pack_settings` into one; the
rows of one robot's constraints are written into work arrays the caller owns
(:func:`work_rows`), of at least as many rows as it may sense.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from ._arrays import Array
from ._kernel_cache import kernel_jit
from .obstacles import Circle, Obstacle, Polygon, Wall
from .safety import QP_TOL, RELAX_FLOOR, RELAX_ITERATIONS, SafetySettings

#: Obstacle kinds of :class:`ObstacleArrays`.
CIRCLE, POLYGON, WALL = 0, 1, 2
#: Method codes (the index of the method in :data:`corral.safety.METHODS`).
M_NONE, M_APF, M_CBF = 0, 1, 2
#: Indices of :func:`pack_settings`' array.
(
    P_METHOD,
    P_MARGIN,
    P_RANGE,
    P_K1,
    P_K0,
    P_BRAKE,
    P_APF_GAIN,
    P_APF_RANGE,
    P_APF_DAMPING,
    P_APF_DISTANCE,
    P_DEADLOCK_SPEED,
    P_DEADLOCK_BIAS,
    P_SPEED_GAIN,
    P_DEADLOCK_DISTANCE,
) = range(14)
N_PARAMS = 14

#: The kernels' options: no reference counting (the engine's loop has none), and NumPy's
#: error model (a division by zero gives inf or nan, as in the reference, instead of a
#: check and an exception at every division).
_jit = kernel_jit(cache=True, nogil=True, _nrt=False, error_model="numpy")
#: The same, inlined into the caller (the per-robot steps, each called at one place).
_jit_inline = kernel_jit(cache=True, nogil=True, _nrt=False, error_model="numpy", inline="always")


@kernel_jit(cache=True, nogil=True, _nrt=False, error_model="numpy", inline="always")
def _hypot(x: float, y: float) -> float:
    """``sqrt(x^2 + y^2)``: libm's hypot to an ulp or two, at a fraction of its cost (no overflow guard)."""
    return math.sqrt(x * x + y * y)


class ObstacleArrays(NamedTuple):
    """Obstacles as arrays: obstacle k's points are ``xy[ptr[k]:ptr[k + 1]]``.

    Attributes
    ----------
    kind : (K,) ndarray of int64
        ``CIRCLE``, ``POLYGON`` or ``WALL``.
    ptr : (K + 1,) ndarray of int64
        Offsets into ``xy``.
    xy : (V, 2) ndarray
        A circle's centre, a polygon's vertices (counter-clockwise), a wall's two points.
    radius : (K,) ndarray
        A circle's radius (0 for the others).
    """

    kind: Any
    ptr: Any
    xy: Array
    radius: Array


def pack_obstacles(obstacles: Sequence[Obstacle]) -> ObstacleArrays:
    """The obstacles as :class:`ObstacleArrays`, in their order.

    Parameters
    ----------
    obstacles : sequence of Circle, Polygon or Wall
        The obstacles.

    Returns
    -------
    ObstacleArrays

    Examples
    --------
    >>> from corral.obstacles import Circle, Wall
    >>> pk = pack_obstacles([Circle("c", [1.0, 0.0], 0.5), Wall("w", [[0.0, 1.0], [1.0, 1.0]])])
    >>> pk.kind.tolist(), pk.ptr.tolist(), pk.radius.tolist()
    ([0, 2], [0, 1, 3], [0.5, 0.0])
    """
    kinds, ptr, pts, rad = [], [0], [], []
    for ob in obstacles:
        if isinstance(ob, Circle):
            kinds.append(CIRCLE)
            pts.append(np.asarray(ob.center, dtype=float).reshape(1, 2))
            rad.append(float(ob.radius))
        elif isinstance(ob, Polygon):
            kinds.append(POLYGON)
            pts.append(np.asarray(ob.vertices, dtype=float))
            rad.append(0.0)
        elif isinstance(ob, Wall):
            kinds.append(WALL)
            pts.append(np.asarray(ob.points, dtype=float))
            rad.append(0.0)
        else:
            raise TypeError(f"not an obstacle: {type(ob).__name__}")
        ptr.append(ptr[-1] + len(pts[-1]))
    xy = np.ascontiguousarray(np.concatenate(pts)) if pts else np.zeros((0, 2))
    return ObstacleArrays(
        np.array(kinds, dtype=np.int64), np.array(ptr, dtype=np.int64), xy, np.array(rad, dtype=float)
    )


def pack_settings(settings: SafetySettings) -> Array:
    """The settings as one float array, by the ``P_*`` indices (the method as its code).

    Parameters
    ----------
    settings : SafetySettings
        The ``[safety]`` section.

    Returns
    -------
    (N_PARAMS,) ndarray
    """
    out = np.zeros(N_PARAMS)
    out[P_METHOD] = ("none", "apf", "cbf").index(settings.method)
    out[P_MARGIN], out[P_RANGE], out[P_K1], out[P_K0] = settings.margin, settings.range, settings.k1, settings.k0
    out[P_BRAKE], out[P_APF_GAIN], out[P_APF_RANGE] = settings.brake, settings.apf_gain, settings.apf_range
    out[P_APF_DAMPING], out[P_APF_DISTANCE] = settings.apf_damping, settings.apf_distance
    out[P_DEADLOCK_SPEED], out[P_DEADLOCK_BIAS] = settings.deadlock_speed, settings.deadlock_bias
    out[P_SPEED_GAIN] = settings.speed_gain
    out[P_DEADLOCK_DISTANCE] = settings.deadlock_distance
    return out


class WorkRows(NamedTuple):
    """One robot's constraint rows (the first ``m`` of each array are in use).

    Attributes
    ----------
    a : (n, 2) ndarray
        Normals ``-n_j``.
    b, h, hdot, w : (n,) ndarray
        Bounds, barrier values, their rates and the relaxation weights.
    nrm : (n, 2) ndarray
        Unit gradients ``n_j``.
    cand : (n,) ndarray of int64
        Candidate neighbours (indices), sorted.
    """

    a: Array
    b: Array
    h: Array
    hdot: Array
    w: Array
    nrm: Array
    cand: Any


def work_rows(n: int) -> WorkRows:
    """Work arrays for the rows of up to ``n`` robots and obstacles a robot may sense (and its speed row)."""
    n = int(n) + 1
    return WorkRows(
        np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, 2)), np.zeros(n, np.int64)
    )


# ----------------------------------------------------------------------------- obstacle geometry


@_jit
def _segment(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> tuple[float, float, float]:
    """The point of segment a-b nearest p, and its squared distance (as obstacles._segments_closest)."""
    dx, dy = bx - ax, by - ay
    wx, wy = px - ax, py - ay
    t = (wx * dx + wy * dy) / (dx * dx + dy * dy)
    t = min(max(t, 0.0), 1.0)
    qx, qy = ax + t * dx, ay + t * dy
    rx, ry = px - qx, py - qy
    return qx, qy, rx * rx + ry * ry


@_jit
def _polygon_closest(xy: Any, s: int, e: int, px: float, py: float) -> tuple[float, float, float, bool]:
    """The polygon's boundary point nearest p, its squared distance, and whether p is inside."""
    best, qx, qy = math.inf, 0.0, 0.0
    inside = True
    n = e - s
    for i in range(n):
        ax, ay = xy[s + i, 0], xy[s + i, 1]
        j = s + (i + 1) % n
        bx, by = xy[j, 0], xy[j, 1]
        x, y, d2 = _segment(ax, ay, bx, by, px, py)
        if d2 < best:
            best, qx, qy = d2, x, y
        if not ((bx - ax) * (py - ay) - (by - ay) * (px - ax) > 0.0):
            inside = False
    return qx, qy, best, inside


@_jit
def obstacle_distance(kind: Any, ptr: Any, xy: Any, radius: Any, k: int, px: float, py: float) -> float:
    """Signed distance from (px, py) to obstacle k's surface (:func:`corral.obstacles.distance`)."""
    s, e = ptr[k], ptr[k + 1]
    if kind[k] == CIRCLE:
        return _hypot(px - xy[s, 0], py - xy[s, 1]) - float(radius[k])
    if kind[k] == POLYGON:
        _, _, d2, inside = _polygon_closest(xy, s, e, px, py)
        d = math.sqrt(d2)
        return -d if inside else d
    _, _, d2 = _segment(xy[s, 0], xy[s, 1], xy[s + 1, 0], xy[s + 1, 1], px, py)
    return math.sqrt(d2)


@_jit
def obstacle_geometry(
    kind: Any, ptr: Any, xy: Any, radius: Any, k: int, px: float, py: float
) -> tuple[float, float, float, float]:
    """Distance, unit gradient and curvature radius of the distance to obstacle k at p.

    As :func:`corral.safety._obstacle_geometry`: ``rho`` is the distance to a circle's
    centre, the distance to a vertex nearest p, and inf off a flat edge.
    """
    s, e = ptr[k], ptr[k + 1]
    if kind[k] == CIRCLE:
        rx, ry = px - xy[s, 0], py - xy[s, 1]
        rho = _hypot(rx, ry)
        if rho > 0.0:
            return rho - radius[k], rx / rho, ry / rho, rho
        return rho - radius[k], 1.0, 0.0, rho
    inside = False
    if kind[k] == POLYGON:
        qx, qy, _, inside = _polygon_closest(xy, s, e, px, py)
    else:
        qx, qy, _ = _segment(xy[s, 0], xy[s, 1], xy[s + 1, 0], xy[s + 1, 1], px, py)
    rx, ry = px - qx, py - qy
    dist = _hypot(rx, ry)
    vmin, vmax = math.inf, 0.0
    for i in range(s, e):
        vmin = min(vmin, _hypot(xy[i, 0] - qx, xy[i, 1] - qy))
        vmax = max(vmax, abs(xy[i, 0]), abs(xy[i, 1]))
    at_vertex = vmin <= 1e-12 * (1.0 + vmax)
    if dist > 0.0 and not inside:
        return dist, rx / dist, ry / dist, (dist if at_vertex else math.inf)
    # on the surface or inside a polygon: the outward normal of the edge nearest q
    if kind[k] == WALL:
        ex, ey = xy[s + 1, 0] - xy[s, 0], xy[s + 1, 1] - xy[s, 1]
    else:
        n = e - s
        best, ex, ey = math.inf, 0.0, 0.0
        for i in range(n):
            j = s + (i + 1) % n
            dx, dy = xy[j, 0] - xy[s + i, 0], xy[j, 1] - xy[s + i, 1]
            wx, wy = qx - xy[s + i, 0], qy - xy[s + i, 1]
            t = min(max((wx * dx + wy * dy) / (dx * dx + dy * dy), 0.0), 1.0)
            d = _hypot(wx - t * dx, wy - t * dy)
            if d < best:
                best, ex, ey = d, dx, dy
    le = _hypot(ex, ey)
    nx, ny = ey / le, -ex / le
    if kind[k] == WALL and nx * (px - xy[s, 0]) + ny * (py - xy[s, 1]) < 0.0:
        nx, ny = -nx, -ny
    return (-dist if inside else 0.0), nx, ny, math.inf


# ----------------------------------------------------------------------------- the 2-D QP


@_jit
def _line_solve(
    u0x: float, u0y: float, a: Any, b: Any, k: int, amax: float, w: Any, t_relax: float
) -> tuple[float, float, bool]:
    """As :func:`corral.safety._line_solve`, on rows ``a.u <= b + t_relax w`` (w unused at t_relax 0)."""
    akx, aky = a[k, 0], a[k, 1]
    bk = b[k] + t_relax * w[k]
    nn = akx * akx + aky * aky
    p0x, p0y = akx * (bk / nn), aky * (bk / nn)
    sq = math.sqrt(nn)
    dx, dy = -aky / sq, akx / sq
    t_lo, t_hi = -math.inf, math.inf
    box = math.isfinite(amax)
    for j in range(k + (4 if box else 0)):
        if j < k:
            ajx, ajy, bj = a[j, 0], a[j, 1], b[j] + t_relax * w[j]
        else:  # the box: x <= amax, x >= -amax, y <= amax, y >= -amax (as the reference orders them)
            q = j - k
            ajx = (1.0 if q == 0 else -1.0) if q < 2 else 0.0
            ajy = 0.0 if q < 2 else (1.0 if q == 2 else -1.0)
            bj = amax
        den = ajx * dx + ajy * dy
        num = bj - (ajx * p0x + ajy * p0y)
        scale = _hypot(ajx, ajy)
        if abs(den) <= 1e-14 * scale:
            if num < -QP_TOL * (scale + abs(bj)):
                return 0.0, 0.0, False
            continue
        t = num / den
        if den > 0.0:
            t_hi = min(t_hi, t)
        else:
            t_lo = max(t_lo, t)
    if t_lo > t_hi:
        if t_lo - t_hi > QP_TOL * (1.0 + abs(t_lo) + abs(t_hi)):
            return 0.0, 0.0, False
        t_lo = t_hi = 0.5 * (t_lo + t_hi)
    t = min(max(dx * (u0x - p0x) + dy * (u0y - p0y), t_lo), t_hi)
    return p0x + t * dx, p0y + t * dy, True


@_jit
def solve_qp(
    u0x: float, u0y: float, a: Any, b: Any, m: int, amax: float, w: Any, t_relax: float
) -> tuple[float, float, bool]:
    """:func:`corral.safety.solve_qp` on the first m rows ``a.u <= b + t_relax w`` and the box ``amax``."""
    ux, uy = min(max(u0x, -amax), amax), min(max(u0y, -amax), amax)
    for k in range(m):
        scale = _hypot(a[k, 0], a[k, 1])
        bk = b[k] + t_relax * w[k]
        if scale == 0.0:
            if bk < 0.0:
                return min(max(u0x, -amax), amax), min(max(u0y, -amax), amax), False
            continue
        if a[k, 0] * ux + a[k, 1] * uy - bk <= QP_TOL * (scale * (1.0 + max(abs(ux), abs(uy))) + abs(bk)):
            continue
        x, y, ok = _line_solve(u0x, u0y, a, b, k, amax, w, t_relax)
        if not ok:
            return min(max(u0x, -amax), amax), min(max(u0y, -amax), amax), False
        ux, uy = x, y
    return ux, uy, True


@_jit
def relaxed_qp(u0x: float, u0y: float, a: Any, b: Any, w: Any, m: int, amax: float) -> tuple[float, float, float, bool]:
    """:func:`corral.safety.relaxed_qp`: the QP on rows loosened by the least ``t w`` that makes it feasible."""
    cx, cy = min(max(u0x, -amax), amax), min(max(u0y, -amax), amax)
    hi = 0.0
    for j in range(m):
        hi = max(hi, (a[j, 0] * cx + a[j, 1] * cy - b[j]) / w[j])
    lo = 0.0
    for _ in range(RELAX_ITERATIONS):
        mid = 0.5 * (lo + hi)
        _, _, ok = solve_qp(u0x, u0y, a, b, m, amax, w, mid)
        if ok:
            hi = mid
        else:
            lo = mid
    x, y, ok = solve_qp(u0x, u0y, a, b, m, amax, w, hi)
    return x, y, hi, ok


# ----------------------------------------------------------------------------- one robot


@_jit_inline
def build_rows(
    head: Any,
    radius: float,
    offset: float,
    params: Any,
    heads: Any,
    radii: Any,
    offsets: Any,
    sensed: Any,
    n_sensed: int,
    ob_kind: Any,
    ob_ptr: Any,
    ob_xy: Any,
    ob_r: Any,
    ob_sensed: Any,
    n_ob: int,
    rows: Any,
    relaxed: Any,
) -> int:
    """One robot's barrier rows (:func:`corral.safety.constraints`), obstacles first; their number.

    ``sensed[:n_sensed]`` index the robots it senses in ``heads`` (their head
    states), ``radii`` and ``offsets``; ``ob_sensed[:n_ob]`` the obstacles it
    senses; ``relaxed[j] > 0`` where robot j's QP was relaxed at the previous
    control step (this robot then takes the whole of the pair's deficit).  The
    rows go into ``rows`` (:class:`WorkRows`).
    """
    px, vx, py, vy = head[0], head[1], head[2], head[3]
    k1, k0, margin = params[P_K1], params[P_K0], params[P_MARGIN]
    reach = radius + offset + margin
    A, Bv, H, Hd, W, N = rows.a, rows.b, rows.h, rows.hdot, rows.w, rows.nrm
    floor = max(margin, RELAX_FLOOR)
    m = 0
    for q in range(n_ob):
        d, nx, ny, rho = obstacle_geometry(ob_kind, ob_ptr, ob_xy, ob_r, ob_sensed[q], px, py)
        hv = d - reach
        nv = nx * vx + ny * vy
        curv = (vx * vx + vy * vy - nv * nv) / rho if math.isfinite(rho) and rho > 0.0 else 0.0
        A[m, 0], A[m, 1] = -nx, -ny
        Bv[m] = curv + k1 * nv + k0 * hv
        H[m], Hd[m], N[m, 0], N[m, 1] = hv, nv, nx, ny
        W[m] = max(hv, 0.0) + floor
        m += 1
    for q in range(n_sensed):
        j = sensed[q]
        rx, ry = px - heads[j, 0], py - heads[j, 2]
        rho = _hypot(rx, ry)
        if rho > 0.0:
            nx, ny = rx / rho, ry / rho
        else:
            nx, ny = 1.0, 0.0
        wx, wy = vx - heads[j, 1], vy - heads[j, 3]
        nv = nx * wx + ny * wy
        curv = (wx * wx + wy * wy - nv * nv) / rho if rho > 0.0 else 0.0
        hv = rho - reach - (radii[j] + offsets[j])
        A[m, 0], A[m, 1] = -nx, -ny
        bb = curv + k1 * nv + k0 * hv  # the pair's bound: half each, the whole deficit if j's QP was relaxed
        Bv[m] = bb if relaxed[j] > 0.0 and bb < 0.0 else 0.5 * bb
        H[m], Hd[m], N[m, 0], N[m, 1] = hv, nv, nx, ny
        W[m] = max(hv, 0.0) + floor
        m += 1
    return m


@_jit
def _argmin_h(h: Any, m: int) -> int:
    best, k = math.inf, 0
    for j in range(m):
        if h[j] < best:
            best, k = h[j], j
    return k


@_jit
def escape_direction(u0x: float, u0y: float, rows: Any, n_ob: int, dist: float) -> tuple[float, float, bool]:
    """The right-hand rule round obstacles: from the nominal's direction, turn right until free.

    The blocking rows are the obstacle rows (``0..n_ob-1``) with ``h <= dist``; a
    direction ``d`` is free when ``n_j . d >= 0`` for every one.  When the nominal
    itself is not free, the free direction least far clockwise from it (the
    nominal, or one of the blocking rows' tangents) is returned with ``True``;
    otherwise (free, or no direction free) ``(0, 0, False)``.
    """
    g = _hypot(u0x, u0y)
    if g == 0.0:
        return 0.0, 0.0, False
    ex, ey = u0x / g, u0y / g
    blocked = False
    for j in range(n_ob):
        if rows.h[j] <= dist and rows.nrm[j, 0] * ex + rows.nrm[j, 1] * ey < 0.0:
            blocked = True
    if not blocked:
        return 0.0, 0.0, False
    best, bx, by, found = math.inf, 0.0, 0.0, False
    for j in range(n_ob):
        if rows.h[j] > dist:
            continue
        for sgn in (-1.0, 1.0):
            dx, dy = -sgn * rows.nrm[j, 1], sgn * rows.nrm[j, 0]
            ok = True
            for k in range(n_ob):
                if rows.h[k] <= dist and rows.nrm[k, 0] * dx + rows.nrm[k, 1] * dy < -1e-12:
                    ok = False
            if not ok:
                continue
            # clockwise angle from e to d in [0, 2 pi)
            ang = math.atan2(-(ex * dy - ey * dx), ex * dx + ey * dy)
            if ang < 0.0:
                ang += 2.0 * math.pi
            if ang < best:
                best, bx, by, found = ang, dx, dy, True
    return bx, by, found


@_jit_inline
def safe_row(
    vx: float,
    vy: float,
    u0x: float,
    u0y: float,
    amax: float,
    vmax: float,
    params: Any,
    rows: Any,
    m: int,
    n_ob: int,
) -> tuple[float, float, bool, bool]:
    """One robot's filtered input and flags from its m rows (:func:`corral.safety.safe_input`).

    The first ``n_ob`` rows are obstacles' (the escape round them looks at those only).

    With ``cbf`` and a finite ``vmax`` the speed row (:func:`corral.safety.speed_row`)
    is written after them, at row m.  Returns ``(ux, uy, active, infeasible)``.
    """
    method = int(params[P_METHOD])
    if method == M_NONE:
        return u0x, u0y, False, False
    if m == 0:
        return min(max(u0x, -amax), amax), min(max(u0y, -amax), amax), False, False
    bias, slow = params[P_DEADLOCK_BIAS], params[P_DEADLOCK_SPEED]
    stuck = _hypot(vx, vy) < slow and _hypot(u0x, u0y) > bias
    if method == M_APF:
        gain, ar, ad, damp = params[P_APF_GAIN], params[P_APF_RANGE], params[P_APF_DISTANCE], params[P_APF_DAMPING]
        inv_r = 1.0 / ar
        px, py = 0.0, 0.0
        for j in range(m):
            g = max(rows.h[j], 1e-12)
            mag = gain * min(max((1.0 / g - inv_r) / (1.0 / ad - inv_r), 0.0), 1.0)
            mag = mag + damp * (max(0.0, -rows.hdot[j]) if g < ar else 0.0)
            px += mag * rows.nrm[j, 0]
            py += mag * rows.nrm[j, 1]
        active = px != 0.0 or py != 0.0
        ux, uy = min(max(u0x + px, -amax), amax), min(max(u0y + py, -amax), amax)
        if active and bias > 0.0 and stuck:
            k = _argmin_h(rows.h, m)
            rx, ry = -rows.nrm[k, 1], rows.nrm[k, 0]  # right of -n: (f_y, -f_x) with f = -n
            ux, uy = min(max(ux + bias * rx, -amax), amax), min(max(uy + bias * ry, -amax), amax)
        return ux, uy, active, False
    n = m  # the rows with the speed row
    speed = _hypot(vx, vy)
    if math.isfinite(vmax) and speed > 0.0:
        rows.a[m, 0], rows.a[m, 1] = vx / speed, vy / speed
        rows.b[m] = params[P_SPEED_GAIN] * (vmax * vmax - speed * speed) / (2.0 * speed)
        rows.w[m] = max(params[P_MARGIN], RELAX_FLOOR)
        n = m + 1
    ox, oy = u0x, u0y  # the nominal as given (the filter's change is measured from it)
    if bias > 0.0 and stuck:  # pinned against obstacles: the nominal turned right until free
        dx, dy, turn = escape_direction(u0x, u0y, rows, n_ob, params[P_DEADLOCK_DISTANCE])
        if turn:
            g = _hypot(u0x, u0y)
            u0x, u0y = g * dx, g * dy
    ux, uy, ok = solve_qp(u0x, u0y, rows.a, rows.b, n, amax, rows.w, 0.0)
    if not ok:
        ux, uy, _, ok = relaxed_qp(u0x, u0y, rows.a, rows.b, rows.w, n, amax)
        if not ok:  # not even relaxed (never seen): the safe brake
            brake = params[P_BRAKE]
            return min(max(-brake * vx, -amax), amax), min(max(-brake * vy, -amax), amax), True, True
        return ux, uy, True, True
    active = max(abs(ux - ox), abs(uy - oy)) > 1e-12 * (1.0 + max(abs(ox), abs(oy)))
    held = max(abs(ux - u0x), abs(uy - u0y)) > 1e-12 * (1.0 + max(abs(u0x), abs(u0y)))  # the QP changed it
    if held and bias > 0.0 and stuck:
        k = _argmin_h(rows.h, m)
        rx, ry = -rows.nrm[k, 1], rows.nrm[k, 0]
        x2, y2, ok2 = solve_qp(u0x + bias * rx, u0y + bias * ry, rows.a, rows.b, n, amax, rows.w, 0.0)
        if ok2:
            ux, uy = x2, y2
    return ux, uy, active, False


@_jit_inline
def filter_row(
    head: Any,
    cx: float,
    cy: float,
    radius: float,
    offset: float,
    amax: float,
    vmax: float,
    u0x: float,
    u0y: float,
    params: Any,
    heads: Any,
    centres_x: Any,
    centres_y: Any,
    radii: Any,
    offsets: Any,
    cand: Any,
    n_cand: int,
    ob_kind: Any,
    ob_ptr: Any,
    ob_xy: Any,
    ob_r: Any,
    ob_sensed: Any,
    rows: Any,
    relaxed: Any,
) -> tuple[float, float, bool, bool]:
    """One robot's filter (:func:`corral.sim.safety_filter.filter_one`), from its candidates.

    ``cand[:n_cand]`` (ascending) index the robots it may sense in ``heads``,
    ``centres_x/y``, ``radii`` and ``offsets``; those whose body lies farther
    than the range from its centre ``(cx, cy)`` are dropped (``cand`` is
    compacted in place), as are the obstacles farther than the range
    (``ob_sensed``, an int64 work array of at least K entries); ``amax`` and
    ``vmax`` are its acceleration box and speed limit (inf for none);
    ``relaxed`` (M,) flags the robots whose QP was relaxed at the previous
    control step.  Returns ``(ux, uy, active, infeasible)``.
    """
    rng = params[P_RANGE]
    n = 0
    for q in range(n_cand):
        j = cand[q]
        if _hypot(centres_x[j] - cx, centres_y[j] - cy) - radii[j] <= rng:
            cand[n] = j
            n += 1
    n_ob = 0
    for k in range(ob_kind.shape[0]):
        if obstacle_distance(ob_kind, ob_ptr, ob_xy, ob_r, k, cx, cy) <= rng:
            ob_sensed[n_ob] = k
            n_ob += 1
    m = build_rows(
        head,
        radius,
        offset,
        params,
        heads,
        radii,
        offsets,
        cand,
        n,
        ob_kind,
        ob_ptr,
        ob_xy,
        ob_r,
        ob_sensed,
        n_ob,
        rows,
        relaxed,
    )
    return safe_row(head[1], head[3], u0x, u0y, amax, vmax, params, rows, m, n_ob)
