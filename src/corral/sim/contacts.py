"""Gaps and contact events from the plant's states at every plant step, in both engines.

A run that gets the avoidance metrics (:func:`corral.sim.avoidance.applies`:
obstacles or a safety method) tracks, per copy, from the robot centres of the
initial state and after every plant step (not only the logged ones):

- ``min_gap``: the smallest surface-to-surface gap between two robot bodies,
  discs of their ``radius`` about their centres (the unicycle's ``pose[:2]``, the
  double integrator's head point), ``|c_i - c_j| - r_i - r_j`` (m; inf with
  fewer than two robots);
- ``min_obstacle_gap``: the smallest gap between a robot body and an obstacle,
  :func:`corral.obstacles.distance` minus the radius (signed: negative inside a
  circle or polygon; walls unsigned) (m; inf without obstacles);
- ``collisions``: contact events, a robot pair or a robot and an obstacle
  entering contact (gap below 0) from one plant step to the next; a contact at
  the initial state counts once.

:class:`ContactSpec` is what a loop tracks (:func:`corral.sim.loop.build_loop`
sets ``Loop.contacts``); :class:`ContactTracker` is the reference engine's
tracker (NumPy, every pair at once up to :data:`~corral.sim.avoidance.DENSE_MAX`
robots, else a k-d tree per copy), and :func:`track` the compiled engine's
kernel, with :func:`compiled_state` / :func:`start_compiled` for its per-copy
state.  Both are exact: they equal the pairwise minimum and the event count of
every step to rounding (tests/test_contacts.py).

The kernel costs O(M) per step on average: the robot pairs come from a
neighbour (Verlet) list of the pairs within ``(1 + SKIN) (2 r_max + max(g, 0))``
of each other (g the smallest gap so far: a pair further apart can neither touch
nor come closer than g), rebuilt on the hashed grid of :mod:`corral.sim.grid`
only when some robot has moved by half the list's margin; a robot's obstacles
are looked at only when its last obstacle gap, less the distance it has moved
since (distances to obstacles are 1-Lipschitz), is not above max(g_obstacle, 0).
Whether a pair touched at the step before is recomputed from the state before
the step (the compiled engine keeps it): no memory of contacts, however many.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._arrays import Array, Mask
from .._kernel_cache import kernel_jit
from ..obstacles import Obstacle, distance
from ..safety_kernels import ObstacleArrays, obstacle_distance, pack_obstacles
from .avoidance import DENSE_MAX, applies, robot_gaps
from .grid import _cell_hash, bucket
from .layout import NO_CONTACTS, ContactRecord

if TYPE_CHECKING:
    from ..problem import Problem

#: The neighbour list's radius over the radius it needs, minus one (its margin).
SKIN = 0.5
#: Obstacle gaps within this of the threshold are recomputed (m): rounding never skips one.
SLACK = 1e-9

_counted = kernel_jit(cache=True, nogil=True, _nrt=False)


@dataclass(frozen=True)
class ContactSpec:
    """What a run's contact tracker needs: the robots' bodies and the obstacles.

    Attributes
    ----------
    radii : (M,) ndarray
        The followers' body radii (m), file order.
    obstacles : tuple of Circle, Polygon or Wall
        The static obstacles.
    packed : ObstacleArrays
        ``obstacles`` as :func:`corral.safety_kernels.pack_obstacles` packs them.

    Examples
    --------
    >>> from corral import assemble, load
    >>> spec = ContactSpec.for_problem(assemble(load("obstacles")))
    >>> spec.radii.shape, [type(ob).__name__ for ob in spec.obstacles]
    ((5,), ['Circle', 'Circle', 'Polygon', 'Wall'])
    >>> ContactSpec.for_problem(assemble(load("rendezvous"))) is None  # no avoidance metrics
    True
    """

    radii: Array
    obstacles: tuple[Obstacle, ...]
    packed: ObstacleArrays

    @classmethod
    def for_problem(cls, pb: Problem) -> ContactSpec | None:
        """The spec of ``pb``, or None unless its runs get the avoidance metrics.

        Parameters
        ----------
        pb : Problem
            The assembled problem (its followers' radii and its obstacles).

        Returns
        -------
        ContactSpec or None
            None for a scenario without obstacles and without a safety method.
        """
        if not applies(pb.scenario):
            return None
        radii = np.array([f.robot.radius for f in pb.scenario.followers], dtype=float)
        obstacles = tuple(pb.obstacles)
        return cls(radii, obstacles, pack_obstacles(obstacles))

    def record(self) -> ContactRecord:
        """The compiled engine's :class:`~corral.sim.layout.ContactRecord` of this spec (on)."""
        p = self.packed
        return ContactRecord(1, np.ascontiguousarray(self.radii, dtype=float), p.kind, p.ptr, p.xy, p.radius)


def record_of(spec: ContactSpec | None) -> ContactRecord:
    """The contact slot of a run: ``spec.record()``, or :data:`~corral.sim.layout.NO_CONTACTS` (off)."""
    return NO_CONTACTS if spec is None else spec.record()


# ----------------------------------------------------------------------------- the reference tracker


class ContactTracker:
    """The reference engine's tracker of B copies: gaps and contact events at every update.

    Parameters
    ----------
    spec : ContactSpec
        The bodies and obstacles.
    batch : int
        Copies B.

    Attributes
    ----------
    min_gap, min_obstacle_gap : (B,) ndarray
        The smallest robot-robot and robot-obstacle gaps so far (m; inf: none).
    collisions : (B,) ndarray of int
        Contact events so far.
    pairs : list of ndarray
        Per copy, the robot pairs in contact at the last update, as sorted codes
        ``i M + j`` (i < j).
    touching : (B, M, K) ndarray of bool
        Which robot touches which obstacle at the last update.

    Examples
    --------
    >>> from corral.obstacles import Circle
    >>> obs = (Circle("c", [0.0, 1.0], 0.2),)
    >>> spec = ContactSpec(np.array([0.1, 0.1]), obs, pack_obstacles(obs))
    >>> tr = ContactTracker(spec, 1)
    >>> tr.update(np.array([[[0.0, 0.0], [0.15, 0.0]]]), np.array([True]))  # a pair in contact
    >>> tr.update(np.array([[[0.0, 0.0], [0.0, 0.75]]]), np.array([True]))  # apart; R2 on the circle
    >>> tr.min_gap.round(3).tolist(), tr.min_obstacle_gap.round(3).tolist(), tr.collisions.tolist()
    ([-0.05], [-0.05], [2])
    """

    def __init__(self, spec: ContactSpec, batch: int) -> None:
        self.spec = spec
        M, K = len(spec.radii), len(spec.obstacles)
        self.min_gap = np.full(batch, np.inf)
        self.min_obstacle_gap = np.full(batch, np.inf)
        self.collisions = np.zeros(batch, dtype=np.int64)
        self.pairs: list[Array] = [np.zeros(0, dtype=np.int64) for _ in range(batch)]
        self.touching: Mask = np.zeros((batch, M, K), dtype=bool)
        iu = np.triu_indices(M, 1)
        self._iu = iu
        self._codes = iu[0] * M + iu[1]
        self._rmax = float(spec.radii.max()) if M else 0.0

    def update(self, centres: Array, alive: Mask) -> None:
        """Add the state of the copies still running: their robot centres now.

        Parameters
        ----------
        centres : (B, M, 2) ndarray
            Robot centres (m).
        alive : (B,) ndarray of bool
            The copies to update (the others keep what they have).
        """
        c = np.asarray(centres, dtype=float)
        run = np.flatnonzero(alive)
        if run.size:
            self._robots(c, run)
            self._obstacles(c, run)

    def _count(self, b: int, now: Array) -> None:
        """Copy b's robot pairs in contact now (sorted codes): new ones are events."""
        self.collisions[b] += int(np.isin(now, self.pairs[b], assume_unique=True, invert=True).sum())
        self.pairs[b] = now

    def _robots(self, c: Array, run: Any) -> None:
        radii = self.spec.radii
        M = len(radii)
        if M < 2:
            return
        if M <= DENSE_MAX:  # every pair of every copy at once
            g = robot_gaps(c[run], radii)[:, self._iu[0], self._iu[1]]  # (n, P)
            self.min_gap[run] = np.minimum(self.min_gap[run], g.min(axis=1))
            for n, b in enumerate(run):
                self._count(int(b), self._codes[g[n] < 0.0])
            return
        from scipy.spatial import cKDTree

        for b in map(int, run):
            cb = c[b]
            tree = cKDTree(cb)
            d, j = tree.query(cb, k=2)
            upper = float((d[:, 1] - radii - radii[j[:, 1]]).min())  # a pair's gap: the least is no larger
            # every pair with a gap below max(upper, 0) is within 2 r_max + max(upper, 0)
            reach = (2.0 * self._rmax + max(upper, 0.0)) * (1.0 + 1e-9) + 1e-12
            pairs = tree.query_pairs(reach, output_type="ndarray")
            i, k = pairs[:, 0], pairs[:, 1]
            gap = np.linalg.norm(cb[i] - cb[k], axis=-1) - radii[i] - radii[k]
            self.min_gap[b] = min(self.min_gap[b], float(gap.min()) if gap.size else upper)
            hit = gap < 0.0
            self._count(b, np.sort(i[hit] * M + k[hit]))

    def _obstacles(self, c: Array, run: Any) -> None:
        obs = self.spec.obstacles
        if not obs:
            return
        og = np.stack([distance(ob, c[run]) - self.spec.radii for ob in obs], axis=-1)  # (n, M, K)
        self.min_obstacle_gap[run] = np.minimum(self.min_obstacle_gap[run], og.min(axis=(1, 2)))
        now = og < 0.0
        self.collisions[run] += (now & ~self.touching[run]).sum(axis=(1, 2))
        self.touching[run] = now

    def results(self) -> dict[str, Array]:
        """The per-copy values (live arrays): ``min_gap``, ``min_obstacle_gap``, ``collisions``."""
        return {"min_gap": self.min_gap, "min_obstacle_gap": self.min_obstacle_gap, "collisions": self.collisions}


# ----------------------------------------------------------------------------- the compiled engine's kernel


@kernel_jit(cache=True, inline="always")
def _gap(xi: float, yi: float, xj: float, yj: float, ri: float, rj: float) -> float:
    """The surface gap of two discs, ``|c_i - c_j| - r_i - r_j`` (as :func:`~corral.sim.avoidance.robot_gaps`)."""
    dx = xi - xj
    dy = yi - yj
    return math.sqrt(dx * dx + dy * dy) - ri - rj


@_counted
def _pair_pass(
    x: Any,
    y: Any,
    r: float,
    radius: Any,
    store: bool,
    count: bool,
    px: Any,
    py: Any,
    first: bool,
    ptr: Any,
    idx: Any,
    cx: Any,
    cy: Any,
    bk: Any,
    order: Any,
    start: Any,
) -> tuple[float, int, bool, int]:
    """Every pair of the points in neighbouring cells of a hashed grid of cell size >= r.

    Returns the smallest gap among the pairs looked at (every pair closer than r
    is), with ``store`` the number of pairs closer than r kept as a CSR list (ptr,
    idx) and whether ``idx`` was too short, and with ``count`` the contact events
    among them (touching now, not at (px, py); every one if ``first``).
    """
    M = x.shape[0]
    mask = bucket(x, y, r, cx, cy, bk, order, start)
    g = math.inf
    n = 0
    ev = 0
    cap = idx.shape[0]
    r2 = r * r
    over = False
    for i in range(M):
        if store:
            ptr[i] = n
        xi, yi, ri = x[i], y[i], radius[i]
        for ddx in range(-1, 2):
            qx = cx[i] + ddx
            for ddy in range(-1, 2):
                qy = cy[i] + ddy
                q = _cell_hash(qx, qy, mask)
                for p in range(start[q], start[q + 1]):
                    j = order[p]
                    if j <= i or cx[j] != qx or cy[j] != qy:
                        continue
                    gij = _gap(xi, yi, x[j], y[j], ri, radius[j])
                    g = min(g, gij)
                    if count and gij < 0.0 and (first or not _gap(px[i], py[i], px[j], py[j], ri, radius[j]) < 0.0):
                        ev += 1
                    if store:
                        dx = xi - x[j]
                        dy = yi - y[j]
                        d2 = dx * dx + dy * dy
                        if d2 < r2 or math.sqrt(d2) < r:
                            if n < cap:
                                idx[n] = j
                                n += 1
                            else:
                                over = True
    if store:
        ptr[M] = n
    return g, n, over, ev


@_counted
def _listed_pairs(
    b: int,
    x: Any,
    y: Any,
    px: Any,
    py: Any,
    first: bool,
    radius: Any,
    gap: Any,
    rpref: Any,
    ref: Any,
    ptr: Any,
    idx: Any,
    margin: Any,
    valid: Any,
    age: Any,
    cx: Any,
    cy: Any,
    bk: Any,
    order: Any,
    start: Any,
) -> int:
    """The robot pairs of copy b from its neighbour list (rebuilt when needed): events; ``gap[b, 0]`` updated."""
    M = x.shape[0]
    G = gap[b, 0]
    pb, qb = ptr[b], idx[b]
    ok = bool(valid[b])
    if ok:
        half = 0.5 * margin[b] * (1.0 - 1e-9)
        lim2 = half * half
        for i in range(M):
            dx = x[i] - ref[b, 0, i]
            dy = y[i] - ref[b, 1, i]
            if dx * dx + dy * dy >= lim2:
                ok = False
                break
    ev = 0
    if ok:  # no unlisted pair can touch or come closer than G
        g = math.inf
        thr = max(G, 0.0)
        for i in range(M):
            xi, yi, ri = x[i], y[i], radius[i]
            for e in range(pb[i], pb[i + 1]):
                j = qb[e]
                rj = radius[j]
                dx = xi - x[j]
                dy = yi - y[j]
                d2 = dx * dx + dy * dy
                s = thr + ri + rj
                if d2 >= s * s * (1.0 + 1e-9):
                    continue  # its gap is above max(G, 0): it neither touches nor comes closer
                gij = math.sqrt(d2) - ri - rj  # (as _gap)
                g = min(g, gij)
                if gij < 0.0 and (first or not _gap(px[i], py[i], px[j], py[j], ri, rj) < 0.0):
                    ev += 1
        gap[b, 0] = min(G, g)
        age[b] += 1
        return ev
    # rebuild: every pair within need = 2 r_max + max(G, 0) must be listed
    rmax = 0.0
    for i in range(M):
        rmax = max(rmax, radius[i])
    need = 2.0 * rmax + max(G, 0.0)
    if not need > 0.0:
        return 0  # point robots at gap <= 0: nothing can touch or come closer
    if math.isinf(need):  # no gap yet: start from the points' spacing
        x0, x1, y0, y1 = x[0], x[0], y[0], y[0]
        for i in range(1, M):
            x0, x1 = min(x0, x[i]), max(x1, x[i])
            y0, y1 = min(y0, y[i]), max(y1, y[i])
        wx, wy = x1 - x0, y1 - y0
        h = math.sqrt(wx * wy / M) if wx * wy > 0.0 else max(wx, wy) / M
        r = max(rpref[b], 2.0 * rmax + h)
        if not r > 0.0:
            r = 1.0
    else:
        r = max((1.0 + SKIN) * need, rpref[b])
    while True:
        g, n, over, _ = _pair_pass(x, y, r, radius, True, False, px, py, first, pb, qb, cx, cy, bk, order, start)
        Gn = min(G, g)
        need = 2.0 * rmax + max(Gn, 0.0)
        if not r >= need:  # a pair closer than Gn may be unlisted: widen
            r = 2.0 * r if math.isinf(need) else (1.0 + SKIN) * need
            continue
        if not over or r <= (1.0 + SKIN) * need:
            break
        r = max((1.0 + SKIN) * need, 0.5 * r)
    if over:  # the list is short of pairs: count in a pass of its own
        _, _, _, ev = _pair_pass(x, y, r, radius, False, True, px, py, first, pb, qb, cx, cy, bk, order, start)
    else:
        for i in range(M):
            xi, yi, ri = x[i], y[i], radius[i]
            for e in range(pb[i], pb[i + 1]):
                j = qb[e]
                if _gap(xi, yi, x[j], y[j], ri, radius[j]) < 0.0 and (
                    first or not _gap(px[i], py[i], px[j], py[j], ri, radius[j]) < 0.0
                ):
                    ev += 1
    gap[b, 0] = Gn
    valid[b] = not over
    margin[b] = r - need
    for i in range(M):
        ref[b, 0, i] = x[i]
        ref[b, 1, i] = y[i]
    # the next radius: larger if the list lived briefly and is short, smaller if long
    if first:
        rpref[b] = 0.0  # (the first list has not lived: its radius was a guess)
    elif age[b] < 8 and n < 3 * M:
        rpref[b] = 1.5 * r
    elif n > 6 * M:
        rpref[b] = r / 1.5
    else:
        rpref[b] = r
    age[b] = 0
    return ev


@_counted
def track(
    b: int,
    x: Any,
    y: Any,
    px: Any,
    py: Any,
    first: bool,
    brute_max: int,
    spec: Any,
    gap: Any,
    events: Any,
    rpref: Any,
    ref: Any,
    ptr: Any,
    idx: Any,
    margin: Any,
    valid: Any,
    age: Any,
    obd: Any,
    obref: Any,
    cx: Any,
    cy: Any,
    bk: Any,
    order: Any,
    start: Any,
) -> None:
    """Copy b's gaps and contact events with its robots' centres (x, y) now.

    (px, py) are the centres at the step before (not read if ``first``: the
    initial state, whose contacts all count).  Up to ``brute_max`` robots every
    pair is checked; above, the neighbour list (rpref, ref, ptr, idx, margin,
    valid, age) keeps them.  A robot's obstacles are looked at when obd (its
    smallest obstacle gap when they last were) less the distance it has moved
    from obref is not above max(gap[b, 1], 0) + :data:`SLACK`.  Updates gap[b]
    (robot, obstacle) and events[b].  spec: a
    :class:`~corral.sim.layout.ContactRecord`; cx ... start: the hashed grid's
    work arrays (:func:`corral.sim.compiled.grid_scratch`).
    """
    radius = spec.radius
    M = x.shape[0]
    ev = 0
    if M >= 2:
        if brute_max >= M:
            g = math.inf
            for i in range(M):
                xi, yi, ri = x[i], y[i], radius[i]
                for j in range(i + 1, M):
                    gij = _gap(xi, yi, x[j], y[j], ri, radius[j])
                    g = min(g, gij)
                    if gij < 0.0 and (first or not _gap(px[i], py[i], px[j], py[j], ri, radius[j]) < 0.0):
                        ev += 1
            gap[b, 0] = min(gap[b, 0], g)
        else:
            ev += _listed_pairs(
                b, x, y, px, py, first, radius, gap, rpref, ref, ptr, idx, margin, valid, age, cx, cy, bk, order, start
            )
    kind, optr, oxy, orad = spec.kind, spec.ptr, spec.xy, spec.orad
    K = kind.shape[0]
    if K > 0:
        G = gap[b, 1]
        thr = max(G, 0.0) + SLACK
        for i in range(M):
            if not first:
                lim = obd[b, i] - thr
                if lim > 0.0:
                    dx = x[i] - obref[b, 0, i]
                    dy = y[i] - obref[b, 1, i]
                    if dx * dx + dy * dy < lim * lim:
                        continue  # it cannot be within thr of an obstacle
            ri = radius[i]
            dmin = math.inf
            for k in range(K):
                gk = obstacle_distance(kind, optr, oxy, orad, k, x[i], y[i]) - ri
                dmin = min(dmin, gk)
                if gk < 0.0 and (first or not obstacle_distance(kind, optr, oxy, orad, k, px[i], py[i]) - ri < 0.0):
                    ev += 1
            obd[b, i] = dmin
            obref[b, 0, i] = x[i]
            obref[b, 1, i] = y[i]
            G = min(G, dmin)
        gap[b, 1] = G
    events[b] += ev


def compiled_state(B: int, M: int, record: ContactRecord, listed: bool) -> tuple[Any, ...]:
    """The compiled tracker's per-copy state for B copies of M robots (the ``ct_*`` of a StateRecord).

    Parameters
    ----------
    B, M : int
        Copies and robots.
    record : ContactRecord
        The contact slot (off: one-element placeholders of the same types).
    listed : bool
        Whether the robot pairs are kept by a neighbour list (more than
        ``brute_max`` robots); if not, its arrays are placeholders.

    Returns
    -------
    tuple of ndarray
        gap (B, 2) at inf, events (B,), the neighbour list (radius preference,
        positions at the rebuild (B, 2, M), CSR pairs (B, M + 1) and (B, 8 M + 64),
        margin, valid, age), obstacle gaps (B, M) and positions (B, 2, M).
    """
    on = bool(record.on)
    b = B if on else 1
    ml = M if on and listed else 1
    mo = M if on and len(record.kind) else 1
    return (
        np.full((b, 2), math.inf),
        np.zeros(b, dtype=np.int64),
        np.zeros(b),
        np.zeros((b, 2, ml)),
        np.zeros((b, ml + 1), dtype=np.int64),
        np.zeros((b, 8 * ml + 64 if on and listed else 1), dtype=np.int32),
        np.zeros(b),
        np.zeros(b, dtype=np.bool_),
        np.zeros(b, dtype=np.int64),
        np.zeros((b, mo)),
        np.zeros((b, 2, mo)),
    )


def start_compiled(
    record: ContactRecord, x: Array, y: Array, brute_max: int, state: tuple[Any, ...], grid: tuple[Any, ...]
) -> dict[str, Array] | None:
    """The initial state's gaps and contacts of every copy; the per-copy values (live), or None when off.

    Parameters
    ----------
    record : ContactRecord
        The contact slot.
    x, y : (B, M) ndarray
        The initial robot centres.
    brute_max : int
        Every pair is checked up to this many robots.
    state : tuple of ndarray
        :func:`compiled_state`, updated in place.
    grid : tuple of ndarray
        The hashed grid's work arrays.

    Returns
    -------
    dict or None
        ``min_gap``, ``min_obstacle_gap`` and ``collisions``: views of ``state``
        that the engine's steps keep updating (:attr:`corral.sim.loop.Copies.contacts`).
    """
    if not record.on:
        return None
    for b in range(x.shape[0]):
        track(b, x[b], y[b], x[b], y[b], True, brute_max, record, *state, *grid)
    return {"min_gap": state[0][:, 0], "min_obstacle_gap": state[0][:, 1], "collisions": state[1]}


def per_copy(values: Mapping[str, Array] | None, b: int) -> dict[str, Any] | None:
    """Copy b's tracked values as :attr:`corral.sim.result.Result.contacts` (None where there is none).

    Examples
    --------
    >>> per_copy({"min_gap": np.array([0.5]), "min_obstacle_gap": np.array([np.inf]),
    ...           "collisions": np.array([0])}, 0)
    {'min_gap': 0.5, 'min_obstacle_gap': None, 'collisions': 0}
    """
    if values is None:
        return None
    gap, ob = float(values["min_gap"][b]), float(values["min_obstacle_gap"][b])
    return {
        "min_gap": gap if math.isfinite(gap) else None,
        "min_obstacle_gap": ob if math.isfinite(ob) else None,
        "collisions": int(values["collisions"][b]),
    }
