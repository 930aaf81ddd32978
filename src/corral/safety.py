"""One robot's safety filter: barrier constraints, potential fields and its exact 2-D QP.

A maths module (imports numpy, :mod:`corral.obstacles`).  Everything here is
about ONE robot and what it senses; the simulator's stage
(:mod:`corral.sim.safety_filter`) calls :func:`safe_input` row by row, and a
per-robot agent can call it alone.

The plant seen by the filter is the head point's double integrator
``p'' = u`` (gcc-math.md section 2: exact under the inverse input map).

**The barrier (``cbf``).**  The robot's body is a disc of radius ``r`` about its
centre, which sits ``l`` (``head_offset``) behind the head point (``l = 0`` for
the double-integrator plant, whose centre is the head point).  Since
``|c - p| = l`` and distances are 1-Lipschitz, keeping the HEAD point at least
``r + l + margin`` from an obstacle keeps the whole body disc at least
``margin`` from it: ``h = d(p) - (r + l + margin) >= 0``.  The centre itself is
not used because its acceleration depends on ``u`` only along the heading
``e``: ``c'' = (e.u + l w^2) e + v w e_perp``, so a barrier on the centre loses
its control authority whenever the robot faces sideways (relative degree not
well defined); the head point has full authority always.  For another robot
``j``: ``h = |p - p_j| - (r + l + r_j + l_j + margin)``.

``h`` has relative degree 2; the exponential (high-order) CBF asks
``h'' + k1 h' + k0 h >= 0`` with ``h' = n.v`` and ``h'' = n.u + v' H v`` (``n``
the distance's gradient, ``H`` its Hessian: ``(I - n n') / rho`` about a point
or circle at distance ``rho`` from its centre, 0 off a flat edge), which is
linear in ``u``: ``-n.u <= v'Hv + k1 h' + k0 h``.  With ``s^2 + k1 s + k0``
Hurwitz, ``h(0) >= 0`` and ``h'(0) + (k1/2) h(0) >= 0`` (defaults: a double
pole at -2/s), ``h`` stays non-negative in continuous time.  A robot-robot
constraint involves both accelerations; it is shared half-half (reciprocal, as
in ORCA and Wang, Ames and Egerstedt's barrier certificates): each robot
takes ``-n.u_i <= (v_rel'H v_rel + k1 h' + k0 h) / 2``, and if both do, the
pair's constraint holds.  The held input (zero-order hold over the control
period) and the conservative head-point distance are why ``margin`` is there.

**The QP.**  ``min |u - u_nom|^2`` s.t. ``a_j.u <= b_j`` and ``|u_x|, |u_y| <=
a_max`` (``max_force / mass``), solved exactly by :func:`solve_qp`: the
incremental algorithm of ORCA's linear program (Seidel's argument: if the
optimum over the first ``j`` constraints violates constraint ``j + 1``, the new
optimum is on its line, a 1-D problem over the previous ones).  When the
constraints are infeasible (a robot squeezed between others closing in from
opposite sides), the robot keeps as much of them as it can: every row ``j`` is
loosened to ``a_j.u <= b_j + t w_j`` with weights ``w_j = max(h_j, 0) +
max(margin, 1 mm)`` and the least ``t`` that makes them feasible
(:func:`relaxed_qp`), so the rows of the nearest bodies give way least; the
step is flagged ``infeasible``.  (Braking, ``u = -brake v``, was measured
worse: on issue 16's campaign of 52 random swaps and escorts it let robots
touch on 5, the relaxation on none; the brake is kept only as the answer to
a relaxation that fails, which the box's feasibility rules out.)

**Potential fields (``apf``)**, as the paper suggests: each obstacle or robot
within range pushes along ``n`` with ``apf_gain * clip((1/g - 1/apf_range) /
(1/apf_distance - 1/apf_range), 0, 1)`` (m/s^2) where ``g`` is the gap beyond
``margin``: Khatib's ``1/g`` profile, zero from ``apf_range`` on, saturating at
``apf_gain`` once ``g <= apf_distance`` (bounded near contact and inside),
plus a damping ``apf_damping * max(0, -h')`` along ``n`` while closing in within
``apf_range`` (proportional to the approach speed, so bounded by it); the
sum is added to ``u_nom`` and clipped to the limits.  No guarantee.

**A relaxed neighbour** (``cbf``): a robot whose QP was relaxed cannot keep
its half of a pair constraint; it publishes that with its state (the
``infeasible`` flag of the previous control step), and a neighbour then takes
the whole of that pair's deficit: its bound is ``min(b, b / 2)`` with ``b``
the pair's whole bound (never less conservative than half).

**Deadlock resolution**: in a symmetric situation (robots swapping places
head on, a robot pinned behind an obstacle or in a pocket on the line to its
slot) the filtered input can vanish with the robot at rest short of its goal.
A robot is *stuck* when it is slower than ``deadlock_speed`` and its nominal
input is stronger than the bias (``|u_nom| > deadlock_bias``: it is pushed,
not resting at its slot).  Then, with ``cbf``:

- *the escape round obstacles* (:func:`escape_direction`): when ``u_nom``
  points into an obstacle sensed within ``deadlock_distance`` beyond the
  safe distance, its direction is turned clockwise (to the robot's right)
  until it points into none of them, its magnitude kept: a robot slides round
  an obstacle counter-clockwise (the obstacle on its left), and backs out of a
  pocket along one side and round it;
- *the bias*: when the QP changed the (turned) nominal, a tangential bias of
  ``deadlock_bias`` (m/s^2) is added along ``R(-90 deg) (-n)`` of its nearest
  constraint, i.e. to the robot's RIGHT as it faces the obstacle or neighbour
  (right-hand rule, as road traffic): two robots meeting head on both veer
  right and pass each other; the QP is solved again.

Both only change the nominal the QP filters, so neither breaks a constraint.
With ``apf`` the bias is added to the pushed input (no escape).

**The speed barrier** (``cbf``): for a robot with a finite ``max_speed``, one
more row keeps its head point's speed at most ``max_speed``,
``h_s = max_speed^2 - |v|^2`` with ``h_s' >= -speed_gain h_s``
(:func:`speed_row`).  Without it the GCC input drives robots that the filter
holds back ever faster (1.5 m/s in a 16-robot swap of the tests), and a
barrier approached at such speeds asks for more braking than the input box
allows; with it the campaign of 52 random swaps and escorts had no contact at
40 s runs (2 without).  For the double integrator, which has no speed limit
of its own, this is where ``max_speed`` acts; for the unicycle it keeps the
plant's own speed clip from acting, which the double-integrator model of the
head point does not know.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._arrays import Array
from .obstacles import Circle, Obstacle, Polygon, Wall, closest_point

#: The methods.
METHODS = ("none", "apf", "cbf")
#: Feasibility tolerance of the 2-D QP (relative to the constraint's size).
QP_TOL = 1e-10
#: Bisection steps of :func:`relaxed_qp` (the least relaxation to 2^-60 of its first bracket).
RELAX_ITERATIONS = 60
#: Smallest relaxation weight (m): a row of a body already at the safe distance still gives way a little.
RELAX_FLOOR = 1e-3


@dataclass(frozen=True)
class SafetySettings:
    """The ``[safety]`` section: which filter and its gains.

    Attributes
    ----------
    method : str
        ``"none"`` (no filter), ``"apf"`` (potential fields) or ``"cbf"`` (barrier).
    margin : float
        Extra clearance kept between bodies (m); default 0.01 m, which absorbs the
        sampled (held) input's overshoot of a continuous-time barrier at the usual
        10-100 Hz control rates.
    range : float
        Sensing range (m): what lies within ``range`` of the robot's centre
        (an obstacle's surface, another robot's body) is sensed; default 0.5 m,
        several stopping distances of a lab robot at 0.2 m/s.
    k1 : float
        CBF gain on ``h'`` (1/s); default 4.
    k0 : float
        CBF gain on ``h`` (1/s^2); default 4: with ``k1 = 4`` a double pole at
        -2/s, critically damped, so ``h`` approaches the boundary without
        oscillating, within about 2 s (slow enough for a 10 Hz loop).
    brake : float
        Gain of the safe brake ``u = -brake v``, the last resort of an infeasible QP
        whose relaxation fails too (1/s); default 5.
    apf_gain : float
        Largest repulsion of one obstacle or robot (m/s^2); default 10: of the
        order of the GCC input of the built-ins at the start (``c`` about 20 times
        errors of tenths of a metre), so that the repulsion can stop a robot
        the law drives at something.
    apf_range : float
        Gap from which on the repulsion is zero (m, Khatib's ``rho_0``); default
        0.1, less than a formation's usual spacing, so that a formation at rest
        away from obstacles is not distorted; at most ``range``.
    apf_distance : float
        Gap at and below which the repulsion saturates (m); default 0.02.
    apf_damping : float
        Damping of the approach speed within ``apf_range`` (1/s); default 10,
        which takes out a 0.2 m/s approach within 2 cm (the 12-robot swap of
        the tests stays collision-free with it, not with 5).
    deadlock_speed : float
        Speed under which a robot held by the filter counts as stuck (m/s); default
        0.05, a quarter of a lab robot's top speed.
    deadlock_bias : float
        The tangential (right-hand) bias added then (m/s^2); default 0.5; 0 turns
        deadlock resolution off.
    speed_gain : float
        Gain of the ``cbf`` speed barrier ``max_speed^2 - |v|^2 >= 0`` on the head
        point (1/s); default 4.  It acts for a robot with a finite ``max_speed``.
    deadlock_distance : float
        How near (m, beyond the safe distance) an obstacle blocks a stuck robot's
        way for the ``cbf`` escape round obstacles (:func:`escape_direction`);
        default 0.1.
    """

    method: str = "none"
    margin: float = 0.01
    range: float = 0.5
    k1: float = 4.0
    k0: float = 4.0
    brake: float = 5.0
    apf_gain: float = 10.0
    apf_range: float = 0.1
    apf_damping: float = 10.0
    apf_distance: float = 0.02
    deadlock_speed: float = 0.05
    deadlock_bias: float = 0.5
    speed_gain: float = 4.0
    deadlock_distance: float = 0.1

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"safety.method must be one of {', '.join(METHODS)}, got {self.method!r}")
        for name in (
            "margin",
            "k1",
            "k0",
            "brake",
            "apf_gain",
            "apf_damping",
            "deadlock_speed",
            "deadlock_bias",
            "deadlock_distance",
        ):
            x = float(getattr(self, name))
            if not (np.isfinite(x) and x >= 0.0):
                raise ValueError(f"safety.{name} must be finite and >= 0, got {getattr(self, name)}")
        for name in ("range", "apf_range", "apf_distance", "speed_gain"):
            x = float(getattr(self, name))
            if not (np.isfinite(x) and x > 0.0):
                raise ValueError(f"safety.{name} must be finite and > 0, got {getattr(self, name)}")
        if self.apf_range > self.range:
            raise ValueError(f"safety.apf_range ({self.apf_range}) must be at most safety.range ({self.range})")
        if self.apf_distance >= self.apf_range:
            raise ValueError(
                f"safety.apf_distance ({self.apf_distance}) must be less than safety.apf_range ({self.apf_range})"
            )


@dataclass(frozen=True)
class Constraints:
    """Half-planes ``a_j . u <= b_j`` on one robot's head acceleration, and where they come from.

    Attributes
    ----------
    a : (m, 2) ndarray
        Normals: ``-n_j``.
    b : (m,) ndarray
        Bounds (m/s^2).
    h : (m,) ndarray
        Barrier values (m): the gap beyond the safe distance.
    n : (m, 2) ndarray
        Unit gradients of the distances (pointing away from what is sensed).
    hdot : (m,) ndarray
        The gaps' rates ``h' = n . v`` (m/s; ``v`` relative to a sensed robot).
    obstacles : int
        How many of the rows, first, are obstacles' (the rest are robots').
    """

    a: Array
    b: Array
    h: Array
    n: Array
    hdot: Array
    obstacles: int = 0


def _obstacle_geometry(ob: Obstacle, p: Array) -> tuple[float, Array, float]:
    """Distance, unit gradient and curvature radius of the distance to ``ob`` at head point p."""
    if isinstance(ob, Circle):
        r = p - ob.center
        rho = float(np.hypot(r[0], r[1]))
        n = r / rho if rho > 0.0 else np.array([1.0, 0.0])
        return rho - ob.radius, n, rho
    q = closest_point(ob, p)
    r = p - q
    dist = float(np.hypot(r[0], r[1]))
    verts = ob.vertices if isinstance(ob, Polygon) else ob.points
    at_vertex = bool(np.min(np.hypot(*(verts - q).T)) <= 1e-12 * (1.0 + float(np.max(np.abs(verts)))))
    inside = isinstance(ob, Polygon) and _inside(ob, p)
    if dist > 0.0 and not inside:
        return dist, r / dist, (dist if at_vertex else np.inf)
    # on the surface or inside a polygon: the outward normal of the nearest edge
    e = _nearest_edge(ob, q)
    n = np.array([e[1], -e[0]]) / float(np.hypot(e[0], e[1]))
    if isinstance(ob, Wall) and float(np.dot(n, p - ob.points[0])) < 0.0:
        n = -n
    return (-dist if inside else 0.0), n, np.inf


def _inside(ob: Polygon, p: Array) -> bool:
    v = ob.vertices
    e = np.roll(v, -1, axis=0) - v
    w = p - v
    return bool(np.all(e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0] > 0.0))


def _nearest_edge(ob: Polygon | Wall, q: Array) -> Array:
    if isinstance(ob, Wall):
        return np.asarray(ob.points[1] - ob.points[0])
    v = ob.vertices
    e = np.roll(v, -1, axis=0) - v
    w = q - v
    t = np.clip(np.sum(w * e, axis=1) / np.sum(e * e, axis=1), 0.0, 1.0)
    k = int(np.argmin(np.hypot(*(w - t[:, None] * e).T)))
    return np.asarray(e[k])


def _row(n: Array, rho: float, v: Array, hval: float, k1: float, k0: float, share: float) -> tuple[Array, float]:
    """The half-plane ``-n.u <= share (v'Hv + k1 n.v + k0 h)`` with ``H = (I - n n') / rho``."""
    nv = float(n @ v)
    curv = (float(v @ v) - nv * nv) / rho if np.isfinite(rho) and rho > 0.0 else 0.0
    return -n, share * (curv + k1 * nv + k0 * hval)


def constraints(
    head: Array,
    radius: float,
    offset: float,
    others: Array,
    others_radius: Array,
    others_offset: Array,
    obstacles: Sequence[Obstacle],
    settings: SafetySettings,
    others_relaxed: Array | None = None,
) -> Constraints:
    """The exponential-CBF half-planes of one robot (module docstring).

    Parameters
    ----------
    head : (4,) array_like
        Its head-point state ``[x, vx, y, vy]``.
    radius, offset : float
        Its body radius and the head point's distance ahead of the centre (m;
        0 for a plant whose centre is its head point).
    others : (n, 4) array_like
        The head states of the robots it senses.
    others_radius, others_offset : (n,) array_like
        Their radii and head offsets (m).
    obstacles : sequence of Obstacle
        The obstacles it senses.
    settings : SafetySettings
        Gains and margin.
    others_relaxed : (n,) array_like of bool, optional
        Which of them had their QP relaxed at the previous control step (what
        each publishes with its state; default none): this robot then takes the
        whole of that pair's deficit, not half (module docstring).

    Returns
    -------
    Constraints
        One row per obstacle, then one per robot, in the order given.
    """
    x = np.asarray(head, dtype=float)
    p, v = x[[0, 2]], x[[1, 3]]
    k1, k0, reach = settings.k1, settings.k0, radius + offset + settings.margin
    rows_a, rows_b, hs, ns, hd = [], [], [], [], []
    for ob in obstacles:
        d, n, rho = _obstacle_geometry(ob, p)
        hv = d - reach
        a, b = _row(n, rho, v, hv, k1, k0, 1.0)
        hd.append(float(n @ v))
        rows_a.append(a)
        rows_b.append(b)
        hs.append(hv)
        ns.append(n)
    X = np.asarray(others, dtype=float).reshape(-1, 4)
    m = len(rows_a)
    a_obs, b_obs = np.array(rows_a, dtype=float).reshape(m, 2), np.array(rows_b, dtype=float)
    h_obs, n_obs, hd_obs = np.array(hs, dtype=float), np.array(ns, dtype=float).reshape(m, 2), np.array(hd, dtype=float)
    if len(X) == 0:
        return Constraints(a_obs, b_obs, h_obs, n_obs, hd_obs, m)
    # the robots, all at once: -n.u <= (v_rel'Hv_rel + k1 h' + k0 h) / 2, H = (I - n n') / rho
    r = p - X[:, [0, 2]]
    rho = np.hypot(r[:, 0], r[:, 1])
    pos = rho > 0.0
    n = np.where(pos[:, None], r / np.where(pos, rho, 1.0)[:, None], np.array([1.0, 0.0]))
    vrel = v - X[:, [1, 3]]
    nv = np.sum(n * vrel, axis=1)
    curv = np.where(pos, (np.sum(vrel * vrel, axis=1) - nv * nv) / np.where(pos, rho, 1.0), 0.0)
    hv = rho - reach - (np.asarray(others_radius, dtype=float) + np.asarray(others_offset, dtype=float))
    full = curv + k1 * nv + k0 * hv
    relaxed = np.zeros(len(X), dtype=bool) if others_relaxed is None else np.asarray(others_relaxed, dtype=bool)
    b = np.where(relaxed & (full < 0.0), full, 0.5 * full)
    return Constraints(
        np.concatenate([a_obs, -n]),
        np.concatenate([b_obs, b]),
        np.concatenate([h_obs, hv]),
        np.concatenate([n_obs, n]),
        np.concatenate([hd_obs, nv]),
        m,
    )


def _line_solve(u0: Array, a: Array, b: Array, k: int, lo: Array, hi: Array) -> Array | None:
    """Minimise ``|u - u0|`` on the line ``a_k . u = b_k`` subject to half-planes ``0..k-1`` and the box."""
    ak, bk = a[k], b[k]
    nn = float(ak @ ak)
    p0 = ak * (bk / nn)  # the line's point nearest the origin
    d = np.array([-ak[1], ak[0]]) / np.sqrt(nn)
    t_lo, t_hi = -np.inf, np.inf
    rows = [(a[j], b[j]) for j in range(k)]
    for i in range(2):  # the box as four half-planes
        e = np.zeros(2)
        e[i] = 1.0
        if np.isfinite(hi[i]):
            rows.append((e, float(hi[i])))
        if np.isfinite(lo[i]):
            rows.append((-e, float(-lo[i])))
    for aj, bj in rows:
        den = float(aj @ d)
        num = float(bj - aj @ p0)
        scale = float(np.hypot(aj[0], aj[1]))
        if abs(den) <= 1e-14 * scale:  # parallel: all or nothing
            if num < -QP_TOL * (scale + abs(bj)):
                return None
            continue
        t = num / den
        if den > 0.0:
            t_hi = min(t_hi, t)
        else:
            t_lo = max(t_lo, t)
    if t_lo > t_hi:
        if t_lo - t_hi > QP_TOL * (1.0 + abs(t_lo) + abs(t_hi)):
            return None
        t_hi = t_lo = 0.5 * (t_lo + t_hi)
    t = min(max(float(d @ (u0 - p0)), t_lo), t_hi)
    return np.asarray(p0 + t * d)


def solve_qp(u_nom: Array, a: Array, b: Array, a_max: float = np.inf) -> tuple[Array, bool]:
    """Exactly ``argmin |u - u_nom|^2`` s.t. ``a_j . u <= b_j`` and ``|u_x|, |u_y| <= a_max``.

    The incremental 2-D algorithm of ORCA's linear program: start from
    ``u_nom`` clipped to the box (the box's own optimum); take the constraints
    in turn, and when the current optimum violates one, the new optimum lies on
    its line: a 1-D problem over the constraints before it and the box (closed
    form for a single constraint).  ``O(m^2)`` worst case, ``O(m)`` when few
    bind.

    Parameters
    ----------
    u_nom : (2,) array_like
        The nominal input (m/s^2).
    a : (m, 2) array_like
        Half-plane normals (zero rows are skipped if their ``b >= 0``).
    b : (m,) array_like
        Bounds.
    a_max : float
        Box limit on each component (m/s^2); inf for none.

    Returns
    -------
    u : (2,) ndarray
        The optimum; when infeasible, ``u_nom`` clipped to the box (the caller brakes).
    feasible : bool
        Whether the constraints and the box have a common point.
    """
    u0 = np.asarray(u_nom, dtype=float)
    A = np.asarray(a, dtype=float).reshape(-1, 2)
    bb = np.asarray(b, dtype=float).reshape(-1)
    lo, hi = np.full(2, -float(a_max)), np.full(2, float(a_max))
    u = np.clip(u0, lo, hi)
    for k in range(len(A)):
        scale = float(np.hypot(A[k, 0], A[k, 1]))
        if scale == 0.0:
            if bb[k] < 0.0:
                return np.clip(u0, lo, hi), False
            continue
        if float(A[k] @ u) - bb[k] <= QP_TOL * (scale * (1.0 + float(np.abs(u).max())) + abs(bb[k])):
            continue
        w = _line_solve(u0, A, bb, k, lo, hi)
        if w is None:
            return np.clip(u0, lo, hi), False
        u = w
    return u, True


def relax_weights(cons: Constraints, settings: SafetySettings) -> Array:
    """The relaxation weights of the rows: ``max(h_j, 0) + max(margin, RELAX_FLOOR)`` (m).

    A row with more gap to spare gives way more, so an infeasible robot keeps the
    constraints of its nearest neighbours and obstacles nearly intact.
    """
    return np.asarray(np.maximum(cons.h, 0.0) + max(settings.margin, RELAX_FLOOR))


def relaxed_qp(u_nom: Array, a: Array, b: Array, w: Array, a_max: float = np.inf) -> tuple[Array, float, bool]:
    """The QP of :func:`solve_qp` on rows loosened to ``a_j.u <= b_j + t w_j``, with the least such ``t >= 0``.

    For an infeasible set of rows: ``t`` is found by bisection
    (:data:`RELAX_ITERATIONS` halvings of ``[0, t_0]``, where ``t_0`` makes
    ``u_nom`` clipped to the box feasible, so the bracket always holds a feasible
    end), then the input nearest ``u_nom`` on the loosened rows.

    Parameters
    ----------
    u_nom : (2,) array_like
        The nominal input (m/s^2).
    a : (m, 2) array_like
        Half-plane normals.
    b : (m,) array_like
        Bounds.
    w : (m,) array_like
        Positive weights: how much each row gives way per unit of ``t``.
    a_max : float
        Box limit on each component (m/s^2).

    Returns
    -------
    u : (2,) ndarray
        The input.
    t : float
        The relaxation (0 for rows that were feasible).
    feasible : bool
        Whether the loosened rows are feasible (always, up to the QP's tolerance).

    Examples
    --------
    >>> u, t, ok = relaxed_qp([0.0, 0.0], [[1.0, 0.0], [-1.0, 0.0]], [-1.0, -1.0], [1.0, 1.0])
    >>> np.round(u, 9).tolist(), round(t, 9), ok
    ([0.0, 0.0], 1.0, True)
    """
    u0 = np.asarray(u_nom, dtype=float)
    A = np.asarray(a, dtype=float).reshape(-1, 2)
    bb = np.asarray(b, dtype=float).reshape(-1)
    ww = np.asarray(w, dtype=float).reshape(-1)
    uc = np.clip(u0, -a_max, a_max)
    hi = 0.0
    for j in range(len(bb)):  # row by row, as the compiled kernel
        hi = max(hi, float((A[j, 0] * uc[0] + A[j, 1] * uc[1] - bb[j]) / ww[j]))
    lo = 0.0
    for _ in range(RELAX_ITERATIONS):
        mid = 0.5 * (lo + hi)
        if solve_qp(u0, A, bb + mid * ww, a_max)[1]:
            hi = mid
        else:
            lo = mid
    u, ok = solve_qp(u0, A, bb + hi * ww, a_max)
    return u, hi, ok


def safe_brake(velocity: Array, brake: float, a_max: float) -> Array:
    """The input of an infeasible QP: ``-brake v`` clipped to the box (m/s^2)."""
    return np.asarray(np.clip(-brake * np.asarray(velocity, dtype=float), -a_max, a_max))


def apf_push(cons: Constraints, settings: SafetySettings) -> Array:
    """The potential-field repulsion (m/s^2) of everything sensed, from the barrier rows' gaps and normals.

    Each row pushes along its ``n`` by ``apf_gain * clip((1/g - 1/apf_range) /
    (1/apf_distance - 1/apf_range), 0, 1)`` with ``g`` its gap ``h``, plus
    ``apf_damping * max(0, -h')`` within ``apf_range`` (module docstring).

    Parameters
    ----------
    cons : Constraints
        The rows (:func:`constraints`): their ``h`` and ``n``.
    settings : SafetySettings
        ``apf_gain``, ``apf_distance``, ``apf_range``.

    Returns
    -------
    (2,) ndarray
    """
    g = np.maximum(cons.h, 1e-12)
    inv_r = 1.0 / settings.apf_range
    mag = settings.apf_gain * np.clip((1.0 / g - inv_r) / (1.0 / settings.apf_distance - inv_r), 0.0, 1.0)
    mag = mag + settings.apf_damping * np.where(g < settings.apf_range, np.maximum(0.0, -cons.hdot), 0.0)
    return np.asarray(mag @ cons.n) if len(g) else np.zeros(2)


@dataclass(frozen=True)
class Outcome:
    """One robot's filtered input and its flags.

    Attributes
    ----------
    u : (2,) ndarray
        The input to apply (m/s^2).
    active : bool
        Whether the filter changed ``u_nom``.
    infeasible : bool
        Whether the QP was infeasible (the robot brakes).
    """

    u: Array
    active: bool
    infeasible: bool


def speed_row(velocity: Array, v_max: float, settings: SafetySettings) -> tuple[Array, float] | None:
    """The speed barrier's half-plane ``(v/|v|).u <= speed_gain (v_max^2 - |v|^2) / (2 |v|)``, or None.

    The first-order barrier ``h_s = v_max^2 - |v|^2`` with ``h_s' = -2 v.u >=
    -speed_gain h_s`` keeps the head point's speed at most ``v_max``; None when
    ``v_max`` is inf or the robot is at rest (the row then holds for every ``u``).

    Parameters
    ----------
    velocity : (2,) array_like
        The head point's velocity (m/s).
    v_max : float
        The robot's ``max_speed`` (m/s).
    settings : SafetySettings
        ``speed_gain``.

    Returns
    -------
    (a, b) or None
    """
    v = np.asarray(velocity, dtype=float)
    speed = float(np.hypot(v[0], v[1]))
    if not (np.isfinite(v_max) and speed > 0.0):
        return None
    return v / speed, settings.speed_gain * (v_max * v_max - speed * speed) / (2.0 * speed)


def safe_input(
    cons: Constraints,
    velocity: Array,
    u_nom: Array,
    a_max: float,
    settings: SafetySettings,
    v_max: float = np.inf,
) -> Outcome:
    """The filtered input of one robot from its constraint rows (module docstring).

    Parameters
    ----------
    cons : Constraints
        Its rows (:func:`constraints`).
    velocity : (2,) array_like
        Its head-point velocity (m/s).
    u_nom : (2,) array_like
        Its nominal (GCC) input (m/s^2).
    a_max : float
        Its box limit (m/s^2; inf for none).
    settings : SafetySettings
        The method and gains.
    v_max : float
        Its speed limit (m/s; inf for none): ``cbf`` adds the speed barrier
        (:func:`speed_row`) as a last row.

    Returns
    -------
    Outcome
    """
    u0 = np.asarray(u_nom, dtype=float)
    v = np.asarray(velocity, dtype=float)
    if settings.method == "none" or len(cons.b) == 0:
        return Outcome(np.clip(u0, -a_max, a_max) if settings.method != "none" else u0, False, False)
    if settings.method == "apf":
        push = apf_push(cons, settings)
        u = np.clip(u0 + push, -a_max, a_max)
        active = bool(np.any(push != 0.0))
        if active and settings.deadlock_bias > 0.0 and _stuck(v, u0, settings):
            u = np.clip(u + settings.deadlock_bias * _right(cons.n[int(np.argmin(cons.h))]), -a_max, a_max)
        return Outcome(u, active, False)
    A, B, W = cons.a, cons.b, relax_weights(cons, settings)
    row = speed_row(v, v_max, settings)
    if row is not None:
        A, B, W = np.vstack([A, row[0]]), np.append(B, row[1]), np.append(W, max(settings.margin, RELAX_FLOOR))
    given = u0  # the filter's change is measured from the nominal as given
    if settings.deadlock_bias > 0.0 and _stuck(v, u0, settings):  # pinned by obstacles: turn right until free
        d = escape_direction(u0, cons, settings.deadlock_distance)
        if d is not None:
            u0 = np.hypot(u0[0], u0[1]) * d
    u, ok = solve_qp(u0, A, B, a_max)
    if not ok:  # relaxed: the rows of the farthest bodies give way most
        u, _, ok = relaxed_qp(u0, A, B, W, a_max)
        if not ok:  # not even relaxed (never seen: the box alone is feasible): the safe brake
            return Outcome(safe_brake(v, settings.brake, a_max), True, True)
        return Outcome(u, True, True)
    active = bool(np.any(np.abs(u - given) > 1e-12 * (1.0 + np.abs(given).max())))
    held = bool(np.any(np.abs(u - u0) > 1e-12 * (1.0 + np.abs(u0).max())))  # the QP changed it
    if held and settings.deadlock_bias > 0.0 and _stuck(v, u0, settings):
        k = int(np.argmin(cons.h))
        u2, ok2 = solve_qp(u0 + settings.deadlock_bias * _right(cons.n[k]), A, B, a_max)
        if ok2:
            u = u2
    return Outcome(u, active, False)


def escape_direction(u_nom: Array, cons: Constraints, distance: float) -> Array | None:
    """The right-hand rule round obstacles: the nominal's direction turned right until free.

    The blocking rows are the obstacle rows with ``h <= distance``; a direction
    ``d`` is free when ``n_j . d >= 0`` for each.  When the nominal's direction is
    not free, the free direction least far clockwise from it is returned (it is
    the tangent ``+-n_j^perp`` of one blocking row); None when the nominal is free
    (or zero) or no direction is (a robot enclosed).

    Parameters
    ----------
    u_nom : (2,) array_like
        The nominal input.
    cons : Constraints
        The robot's rows; the first ``cons.obstacles`` are obstacles'.
    distance : float
        How near an obstacle blocks (m, beyond the safe distance).

    Returns
    -------
    (2,) ndarray or None
        A unit direction.
    """
    u = np.asarray(u_nom, dtype=float)
    g = float(np.hypot(u[0], u[1]))
    k = int(cons.obstacles)
    near = np.flatnonzero(cons.h[:k] <= distance)
    if g == 0.0 or len(near) == 0:
        return None
    e, n = u / g, cons.n[near]
    if not np.any(n @ e < 0.0):
        return None
    best, out = np.inf, None
    for j in range(len(near)):
        for sgn in (-1.0, 1.0):
            d = np.array([-sgn * n[j, 1], sgn * n[j, 0]])
            if np.any(n @ d < -1e-12):
                continue
            ang = float(np.arctan2(-(e[0] * d[1] - e[1] * d[0]), e[0] * d[0] + e[1] * d[1]))  # clockwise from e
            ang = ang + 2.0 * np.pi if ang < 0.0 else ang
            if ang < best:
                best, out = ang, d
    return out


def _stuck(v: Array, u0: Array, settings: SafetySettings) -> bool:
    slow = np.hypot(v[0], v[1]) < settings.deadlock_speed
    return bool(slow and np.hypot(u0[0], u0[1]) > settings.deadlock_bias)


def _right(n: Array) -> Array:
    """The robot's right as it faces along ``-n`` (towards what it senses)."""
    f = -n
    return np.array([f[1], -f[0]])
