"""Geometry ``corral check`` looks at: slots, bodies, boxes, cages and walls.

Every follower's slot is its reference ``r_i(t) = h_i(t) + (S x_E(t))_i``
(:func:`corral.references.reference_path`, at the instants
:func:`corral.references.instants` gives), a head point.  What this module finds:

- **slots closer than the bodies**: two followers whose reference points come
  closer than ``r_i + r_j`` at some instant (every instant: a rotating ring or
  moving targets change the spacing; a team of more than
  :data:`SPACING_BUDGET` / 20000 followers at fewer, evenly spaced instants).  The head points are compared, not the
  body centres: robots heading the same way (a formation holding its shape) have
  their bodies at the spacing of their heads, and a body can lie anywhere within
  ``head_offset`` of its head otherwise, so the head spacing is the one the
  formation decides.  A warning where bodies meet in the run (a ``[world]``,
  whose rigid bodies wedge against each other, or a ``[safety]`` method, which
  keeps them apart and so off their slots); else a note (the simulated bodies
  pass through each other);
- **slots inside a box**: a follower's body at its slot overlapping a box, at
  ``t = 0`` against the box at its start and at the end against the box at its
  goal.  The body sits ``head_offset`` behind its head point along its heading,
  and the heading is taken as the direction the reference moves in, else the
  direction its subgroup's boxes travel (start to goal), else the robot's start
  heading;
- **a slot inside an obstacle at the end of the run** (a reference that only
  passes through an obstacle is the ``avoidance`` section's, which the filter
  steers round);
- **cages**: a subgroup whose targets start at boxes' centres cages those boxes.
  A body slot overlapping its own box is a refusal (the robots cannot reach
  their slots); the slack (how far the caged boxes can slide, together, before
  touching a body, in any of :data:`DIRECTIONS` directions) above
  :data:`CAGE_SLACK` is a warning (the boxes settle at the rear of the cage and
  are delivered that much short: /work/shared/reference/transport-notes.md
  measured that about 1 cm of clearance holds two boxes and delivers them within
  4-6 cm), and a direction with no body within :data:`ESCAPE` box sizes is one
  the boxes can leave the cage by;
- **box goals in a walled world**: a box whose footprint at its goal does not lie
  inside the walls is a refusal naming the nearest wall and the goal that would
  fit; one with less room behind it (against its travel, at its start or its
  goal) than a robot diameter plus :data:`CLEARANCE` is a warning (the robots
  pushing it cannot get behind it), and so is a body at its slot (at ``t = 0``
  and at the end) going through a wall.

Layer: just above :mod:`corral.references`, below :mod:`corral.problem`, which
computes it once (:attr:`corral.problem.Problem.geometry`); it reads a problem
without importing it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._arrays import Array
from .obstacles import distance
from .references import instants, reference_path

#: An assembled :class:`corral.problem.Problem` (read, not imported).
Problem = Any

#: Overlaps and clearances below this (m) are rounding.
TOUCH = 1e-9
#: Cage slack (m) above which check warns: twice the 1 cm clearance the transport
#: notes measured holding the boxes (a regular hexagon's several centimetres do not).
CAGE_SLACK = 0.02
#: Directions the caged boxes are slid in to measure the slack.
DIRECTIONS = 16
#: A caged box that slides this many of its own sizes without touching a body leaves the cage.
ESCAPE = 3.0
#: Room a pushing robot needs behind a box beyond its diameter (m).
CLEARANCE = 0.01
#: Most findings of one kind listed one a line.
LISTED = 10
#: Most follower-instants the spacing is checked at: a large team is checked at
#: fewer instants of the run (at least :data:`MIN_SPACING_INSTANTS`), so that check stays quick.
SPACING_BUDGET = 1_000_000
#: Fewest instants the spacing is checked at, whatever the team's size.
MIN_SPACING_INSTANTS = 20
#: Most pairs of slots closer than the bodies that are kept (the rest are counted).
PAIRS_KEPT = 1000
#: Most follower-instants whose references are evaluated at once (bounds the memory).
CHUNK = 2_000_000


@dataclass(frozen=True)
class GeometryCheck:
    """What :func:`check_geometry` found.

    Attributes
    ----------
    findings : tuple of dict
        One per finding: ``kind`` (``"spacing"``, ``"box"``, ``"obstacle"``,
        ``"cage-tight"``, ``"cage-loose"``, ``"cage-open"``, ``"goal-wall"``,
        ``"goal-room"``, ``"wall"``), ``severity`` (``"refusal"``, ``"warning"`` or
        ``"note"``), ``text``, ``field`` (the scenario field at fault: ``subgroups[G].formation``
        or ``boxes[B].goal``) and the ids, distances and time it names.
    cages : tuple of dict
        Per caging subgroup: ``subgroup``, ``boxes``, ``slack`` (m), ``direction``
        (rad, where the slack is largest), ``rear_slack`` (m, against the travel).
    """

    findings: tuple[dict[str, Any], ...] = ()
    cages: tuple[dict[str, Any], ...] = field(default=())

    def _of(self, severity: str) -> list[str]:
        return [f["text"] for f in self.findings if f["severity"] == severity]

    @property
    def warnings(self) -> tuple[str, ...]:
        """The findings that are warnings, each one line starting with its field (``subgroups[G].formation: ...``)."""
        return tuple(f"{f['field']}: {f['text']}" for f in self.findings if f["severity"] == "warning")

    @property
    def refusal(self) -> str | None:
        """The first refusal (with how many more), or None."""
        r = self._of("refusal")
        if not r:
            return None
        more = f" (and {len(r) - 1} more geometry refusal{'s' if len(r) > 2 else ''})" if len(r) > 1 else ""
        return r[0] + more

    @property
    def lines(self) -> list[str]:
        """What ``corral check`` prints under ``geometry``."""
        out = [
            f"  subgroup {c['subgroup']} cages {', '.join(c['boxes'])}: slack {c['slack']:.3g} m at "
            f"{math.degrees(c['direction']):.0f} deg, {c['rear_slack']:.3g} m behind the boxes (against the travel)"
            + ("" if math.isfinite(c["slack"]) else " (open)")
            for c in self.cages
        ]
        for sev in ("refusal", "warning", "note"):
            mine = self._of(sev)
            out += [f"  {sev.upper() if sev == 'refusal' else sev}: {t}" for t in mine[:LISTED]]
            if len(mine) > LISTED:
                out.append(f"  ... and {len(mine) - LISTED} more {sev}s")
        if not self.findings:
            out.append("  slots, bodies, boxes and walls: nothing found")
        return out


def _box_distance(p: Array, centre: Any, size: Any, heading: float) -> Array:
    """Signed distance from points ``p`` (..., 2) to a box (negative inside); vectorised."""
    c, s = math.cos(heading), math.sin(heading)
    dx, dy = p[..., 0] - centre[0], p[..., 1] - centre[1]
    qx = np.abs(c * dx + s * dy) - 0.5 * size[0]
    qy = np.abs(-s * dx + c * dy) - 0.5 * size[1]
    return np.asarray(np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0))


def _unit(v: Array) -> Array | None:
    n = float(np.hypot(v[0], v[1]))
    return None if n < 1e-12 else np.asarray(v, dtype=float) / n


def _cages(pb: Problem) -> dict[str, list[int]]:
    """Subgroup id to the indices of the boxes its targets start on (a target at a box's centre)."""
    sc = pb.scenario
    start = {t.id: t.position for t in sc.targets}
    out: dict[str, list[int]] = {}
    for g in sc.subgroups:  # every subgroup listing the target: a target may be shared
        for tid in g.targets:
            x, y = start[tid]
            for k, b in enumerate(sc.boxes):
                on = math.hypot(x - b.position[0], y - b.position[1]) <= 1e-9 * max(
                    1.0, abs(b.position[0]) + abs(b.position[1])
                )
                if on and k not in out.setdefault(g.id, []):
                    out[g.id].append(k)
    return out


def _travel(pb: Problem, cages: dict[str, list[int]]) -> dict[int, Array]:
    """Follower index to the direction its subgroup's boxes travel (unit), for caging subgroups."""
    sc, net = pb.scenario, pb.network
    out: dict[int, Array] = {}
    for gid, ks in cages.items():
        d = sum((np.subtract(sc.boxes[k].goal, sc.boxes[k].position) for k in ks), np.zeros(2))
        u = _unit(np.asarray(d, dtype=float))
        if u is not None:
            for i in net.members(gid):
                out[int(i)] = u
    return out


def _bodies(pb: Problem, pos: Array, vel: Array, travel: dict[int, Array]) -> Array:
    """The body centres (M, 2) of followers at their slots ``pos`` (M, 2), reference velocity ``vel``."""
    th0 = np.asarray(pb.pose0)[:, 2]
    head = np.stack([np.cos(th0), np.sin(th0)], axis=1)
    for i, u in travel.items():
        head[i] = u
    sp = np.hypot(vel[:, 0], vel[:, 1])
    moving = sp > 1e-9
    head[moving] = vel[moving] / sp[moving, None]
    return np.asarray(pos - np.asarray(pb.robots.head_offset, dtype=float)[:, None] * head)


def _spacing_instants(pb: Problem, ts: Array) -> Array:
    """The instants the spacing is checked at: all of ``ts`` up to :data:`SPACING_BUDGET` follower-instants."""
    n = min(len(ts), max(MIN_SPACING_INSTANTS, SPACING_BUDGET // max(pb.network.M, 1)))
    return ts if n >= len(ts) else np.linspace(float(ts[0]), float(ts[-1]), n)


def _spacing(pb: Problem, ts: Array, findings: list[dict[str, Any]]) -> None:
    """Pairs of slots closer than the bodies' radii, at the first instant each pair is closest."""
    M = pb.network.M
    if M < 2:
        return
    names = pb.network.followers
    r = np.asarray(pb.robots.radius, dtype=float)
    reach = 2.0 * float(r.max())
    keys = np.zeros(0, dtype=np.int64)  # the pairs kept (i M + j, i < j), sorted; at most PAIRS_KEPT
    gaps, times = np.zeros(0), np.zeros(0)  # each one's smallest distance and its first instant
    more = 0  # pair-instants closer than the bodies beyond the pairs kept
    rigid, first = True, None  # whether the slots only translate together, against the first instant's shape
    step = max(1, CHUNK // M)
    every = np.nonzero(np.triu(np.ones((M, M), dtype=bool), 1)) if M <= 64 else None  # a small team: every pair

    def keep(kk: Array, gg: Array, tk: Array) -> None:
        """Fold pairs ``kk`` closer than their bodies, at ``gg`` and first seen at ``tk``, into the kept ones."""
        nonlocal keys, gaps, times, more
        at = np.searchsorted(keys, kk)
        known = (at < len(keys)) & (keys[np.minimum(at, len(keys) - 1)] == kk) if len(keys) else at < 0
        better = np.zeros(len(kk), dtype=bool)
        better[known] = gg[known] < gaps[at[known]] - TOUCH
        gaps[at[better]], times[at[better]] = gg[better], tk[better]
        new = np.flatnonzero(~known)
        room = PAIRS_KEPT - len(keys)
        more += max(0, len(new) - room)
        new = new[: max(room, 0)]
        if len(new):
            keys = np.concatenate([keys, kk[new]])
            gaps = np.concatenate([gaps, gg[new]])
            times = np.concatenate([times, tk[new]])
            o = np.argsort(keys, kind="stable")
            keys, gaps, times = keys[o], gaps[o], times[o]

    for lo in range(0, len(ts), step):
        tc = ts[lo : lo + step]
        pos = reference_path(pb, tc)[0]  # (M, n, 2)
        rel = pos - pos.mean(axis=0, keepdims=True)
        first = rel[:, 0] if first is None else first
        scale = max(1.0, float(np.abs(pos).max(initial=0.0)))
        rigid = rigid and bool(np.abs(rel - first[:, None]).max(initial=0.0) <= 1e-12 * scale)
        if every is not None:  # every pair at every instant of the chunk at once
            ii, jj = every
            dist = np.hypot(pos[ii, :, 0] - pos[jj, :, 0], pos[ii, :, 1] - pos[jj, :, 1])  # (P, n)
            close = np.flatnonzero((dist < (r[ii] + r[jj] - TOUCH)[:, None]).any(axis=1))
            if len(close):
                g = dist[close]
                k = np.argmax(g <= g.min(axis=1, keepdims=True) + TOUCH, axis=1)  # first instant at its closest
                keep(ii[close] * M + jj[close], g[np.arange(len(close)), k], tc[k])
            continue
        from scipy.spatial import cKDTree  # a large team: the pairs within reach, an instant at a time

        for k in range(len(tc)):
            p = pos[:, k]
            pr = cKDTree(p).query_pairs(reach, output_type="ndarray").astype(np.int64).reshape(-1, 2)
            ii, jj = np.minimum(pr[:, 0], pr[:, 1]), np.maximum(pr[:, 0], pr[:, 1])
            gap = np.hypot(p[ii, 0] - p[jj, 0], p[ii, 1] - p[jj, 1])
            bad = gap < r[ii] + r[jj] - TOUCH
            if bad.any():
                keep(ii[bad] * M + jj[bad], gap[bad], np.full(int(bad.sum()), tc[k]))
    worst = {(int(q // M), int(q % M)): (float(g), float(t)) for q, g, t in zip(keys, gaps, times, strict=True)}
    if not worst:
        return
    sc = pb.scenario
    meet = sc.world is not None or sc.safety.method != "none"
    why = (
        "the robots cannot all reach their slots: they wedge against each other"
        + (" (a [world]'s rigid bodies)" if sc.world is not None else " (the safety filter keeps them apart)")
        if meet
        else "ignored in this run: with no [world] and no [safety] method the simulated bodies pass through each other"
    )
    found: list[dict[str, Any]] = []
    for (i, j), (gap, t) in sorted(worst.items(), key=lambda kv: (kv[1][1], kv[0])):
        when = "at every time (the formation keeps its shape)" if rigid else f"at t = {t:.4g} s (closest)"
        found.append(
            {
                "kind": "spacing",
                "severity": "warning" if meet else "note",
                "followers": [names[i], names[j]],
                "distance": gap,
                "bodies": float(r[i] + r[j]),
                "time": None if rigid else t,
                "text": f"the slots of {names[i]} and {names[j]} are {gap:.3g} m apart {when}, closer than their "
                f"bodies' radii {r[i] + r[j]:.3g} m (r_{names[i]} + r_{names[j]}): {why}",
            }
        )
    count = f"{len(found)} pairs in all" if not more else f"more than {len(found)} pairs"
    if not meet:  # one note for them all
        head = found[0]["text"].split(": ignored")[0]
        extra = f" ({count})" if len(found) > 1 else ""
        found = [found[0] | {"text": f"{head}{extra}: {why}", "pairs": [f["followers"] for f in found]}]
    elif len(found) > LISTED:  # the first LISTED pairs, and one line for the rest
        rest = found[LISTED:]
        summary = rest[0] | {
            "text": f"and the slots of {len(rest)}{'+' if more else ''} more pairs ({count}) are closer than their "
            f"bodies' radii (first: {rest[0]['followers'][0]} and {rest[0]['followers'][1]}): {why}",
            "pairs": [f["followers"] for f in rest],
        }
        found = [*found[:LISTED], summary]
    findings += found


def _slots_in_boxes(
    pb: Problem,
    bodies: Array,
    t: float,
    at_goal: bool,
    cages: dict[str, list[int]],
    findings: list[dict[str, Any]],
) -> None:
    sc, net = pb.scenario, pb.network
    r = np.asarray(pb.robots.radius, dtype=float)
    own: dict[int, set[int]] = {}
    for g, ks in cages.items():
        for i in net.members(g):
            own[int(i)] = set(ks)
    for k, b in enumerate(sc.boxes):
        centre = b.goal if at_goal else b.position
        depth = r - _box_distance(bodies, centre, b.size, b.heading)
        for i in np.flatnonzero(depth > TOUCH):
            name = net.followers[int(i)]
            where = f"at its goal ({b.goal[0]:g}, {b.goal[1]:g})" if at_goal else "at its start"
            caged = k in own.get(int(i), set())
            if caged and not at_goal:
                findings.append(
                    {
                        "kind": "cage-tight",
                        "severity": "refusal",
                        "follower": name,
                        "box": b.id,
                        "overlap": float(depth[i]),
                        "time": t,
                        "text": f"the cage is too tight: {name}'s body at its slot overlaps box {b.id} by "
                        f"{depth[i]:.3g} m at t = {t:g} s (the body sits head_offset "
                        f"{pb.robots.head_offset[i]:g} m behind its slot, heading the way the boxes travel): the "
                        f"robots cannot reach their slots; move {name}'s formation offset {depth[i]:.3g} m or more "
                        "away from the box",
                    }
                )
            elif not caged:
                findings.append(
                    {
                        "kind": "box",
                        "severity": "warning",
                        "follower": name,
                        "box": b.id,
                        "overlap": float(depth[i]),
                        "time": t,
                        "text": f"{name}'s slot at t = {t:g} s puts its body {depth[i]:.3g} m into box {b.id} {where}:"
                        " the robot cannot reach it and pushes the box instead",
                    }
                )


def _slots_in_obstacles(pb: Problem, ts: Array, end: Array, findings: list[dict[str, Any]]) -> None:
    """Slots inside an obstacle at the end of the run, and since when (``end``: the (M, 2) final slots)."""
    if not pb.obstacles:
        return
    r = np.asarray(pb.robots.radius, dtype=float)
    inside_end = [(ob, r - distance(ob, end)) for ob in pb.obstacles]
    if not any((d > TOUCH).any() for _, d in inside_end):
        return
    pos = reference_path(pb, ts)[0] if pb.network.M * len(ts) <= CHUNK else None
    for ob, depth in inside_end:
        for i in np.flatnonzero(depth > TOUCH):
            path = pos[i] if pos is not None else reference_path(pb, ts)[0][i]
            inside = r[i] - distance(ob, path) > TOUCH
            k = len(inside) - 1
            while k > 0 and inside[k - 1]:
                k -= 1
            name = pb.network.followers[int(i)]
            findings.append(
                {
                    "kind": "obstacle",
                    "severity": "warning",
                    "follower": name,
                    "obstacle": ob.id,
                    "overlap": float(depth[i]),
                    "time": float(ts[k]),
                    "text": f"{name}'s slot lies inside obstacle {ob.id} from t = {ts[k]:.4g} s to the end of the run "
                    f"({ts[-1]:g} s; its body {depth[i]:.3g} m into it): the robot can never reach it",
                }
            )


def _free_slide(bodies: Array, r: Array, boxes: list[Any], d: Array, cap: float) -> float:
    """How far the boxes slide together along ``d`` before one touches a body (``inf`` beyond ``cap``)."""
    n = 400
    s = np.linspace(0.0, cap, n + 1)
    best = math.inf
    for b in boxes:
        pts = bodies[:, None, :] - s[None, :, None] * d[None, None, :]  # bodies moving against the box
        gap = _box_distance(pts, b.position, b.size, b.heading) - r[:, None]  # (M, n+1)
        for i in range(len(bodies)):
            hit = np.flatnonzero(gap[i] < TOUCH)
            if not hit.size:
                continue
            k = int(hit[0])
            if k == 0:
                return 0.0
            lo, hi = float(s[k - 1]), float(s[k])
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                g = float(_box_distance(bodies[i] - mid * d, b.position, b.size, b.heading)) - r[i]
                lo, hi = (mid, hi) if g >= TOUCH else (lo, mid)
            best = min(best, lo)
    return best


def _cage_slack(
    pb: Problem, bodies: Array, cages: dict[str, list[int]], travel: dict[int, Array], findings: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    sc, net = pb.scenario, pb.network
    out = []
    for gid, ks in cages.items():
        idx = np.asarray(net.members(gid), dtype=np.int64)
        boxes = [sc.boxes[k] for k in ks]
        size = max(max(b.size) for b in boxes)
        cap = ESCAPE * size
        r = np.asarray(pb.robots.radius, dtype=float)[idx]
        body = bodies[idx]
        angles = 2.0 * np.pi * np.arange(DIRECTIONS) / DIRECTIONS
        slides = [_free_slide(body, r, boxes, np.array([math.cos(a), math.sin(a)]), cap) for a in angles]
        j = int(np.argmax(slides))
        u = travel.get(int(idx[0]))
        rear = _free_slide(body, r, boxes, -u, cap) if u is not None else math.nan
        ids = [b.id for b in boxes]
        out.append(
            {"subgroup": gid, "boxes": ids, "slack": slides[j], "direction": float(angles[j]), "rear_slack": rear}
        )
        if not math.isfinite(slides[j]):
            findings.append(
                {
                    "kind": "cage-open",
                    "severity": "warning",
                    "subgroup": gid,
                    "boxes": ids,
                    "direction": float(angles[j]),
                    "text": f"the cage of subgroup {gid} is open: its box(es) {', '.join(ids)} slide {cap:.3g} m "
                    f"(more than {ESCAPE:g} box sizes) towards {math.degrees(angles[j]):.0f} deg without "
                    "touching a robot's body at its slot: they can leave the cage there (close the gap between "
                    "the neighbouring slots)",
                }
            )
        elif slides[j] > CAGE_SLACK + TOUCH:
            findings.append(
                {
                    "kind": "cage-loose",
                    "severity": "warning",
                    "subgroup": gid,
                    "boxes": ids,
                    "slack": slides[j],
                    "direction": float(angles[j]),
                    "text": f"the cage of subgroup {gid} is loose: its box(es) {', '.join(ids)} slide "
                    f"{slides[j]:.3g} m towards {math.degrees(angles[j]):.0f} deg before touching a robot's body "
                    f"at its slot (at most {CAGE_SLACK:g} m holds them: the transport notes measured about 0.01 m "
                    "delivering within 4-6 cm; pushed boxes settle at the rear of the cage and arrive that much "
                    "short)",
                }
            )
    return out


def _goals(pb: Problem, cages: dict[str, list[int]], findings: list[dict[str, Any]]) -> None:
    sc = pb.scenario
    if sc.world is None or not sc.world.walls:
        return
    W, H = sc.world.size
    rmax = float(np.asarray(pb.robots.radius, dtype=float).max(initial=0.0))
    for b in sc.boxes:
        c, s = abs(math.cos(b.heading)), abs(math.sin(b.heading))
        hx, hy = 0.5 * (c * b.size[0] + s * b.size[1]), 0.5 * (s * b.size[0] + c * b.size[1])
        gx, gy = b.goal
        gaps = {"x = 0": gx - hx, f"x = {W:g}": W - gx - hx, "y = 0": gy - hy, f"y = {H:g}": H - gy - hy}
        wall, gap = min(gaps.items(), key=lambda kv: kv[1])
        if gap < -TOUCH:
            if 2 * hx > W or 2 * hy > H:
                fix = f"the box ({2 * hx:.3g} x {2 * hy:.3g} m across) does not fit in the {W:g} x {H:g} m arena"
            else:
                fx, fy = min(max(gx, hx), W - hx), min(max(gy, hy), H - hy)
                fix = f"a goal at least {hx if wall.startswith('x') else hy:.3g} m from each wall fits, e.g. goal = "
                fix += f"[{fx:.4g}, {fy:.4g}]"
            findings.append(
                {
                    "kind": "goal-wall",
                    "severity": "refusal",
                    "box": b.id,
                    "wall": wall,
                    "overlap": -gap,
                    "text": f"box {b.id} does not fit at its goal ({gx:g}, {gy:g}): its footprint goes {-gap:.3g} m "
                    f"through the wall {wall}; {fix}",
                }
            )
            continue
        u = _unit(np.subtract(b.goal, b.position))
        if u is None:
            continue
        back = -u  # the pushing robots are behind the box, against its travel
        ca, sa = math.cos(b.heading), math.sin(b.heading)
        support = 0.5 * (abs(back[0] * ca + back[1] * sa) * b.size[0] + abs(-back[0] * sa + back[1] * ca) * b.size[1])
        need = 2 * rmax + CLEARANCE
        for what, (px, py) in (("at its start", b.position), ("at its goal", b.goal)):
            exits = [
                (0.0 - px) / back[0] if back[0] < 0 else (W - px) / back[0] if back[0] > 0 else math.inf,
                (0.0 - py) / back[1] if back[1] < 0 else (H - py) / back[1] if back[1] > 0 else math.inf,
            ]
            room = min(exits) - support
            if room < need - TOUCH:
                findings.append(
                    {
                        "kind": "goal-room",
                        "severity": "warning",
                        "box": b.id,
                        "room": room,
                        "needed": need,
                        "text": f"behind box {b.id} {what} ({px:g}, {py:g}) there are {room:.3g} m to the wall "
                        f"(against its travel to the goal), less than a robot's diameter plus {CLEARANCE:g} m "
                        f"({need:.3g} m): the robots pushing it cannot get behind it there",
                    }
                )


def _bodies_in_walls(pb: Problem, bodies: Array, t: float, findings: list[dict[str, Any]]) -> None:
    """Bodies at their slots that go through the ``[world]`` walls at time t."""
    sc = pb.scenario
    if sc.world is None or not sc.world.walls:
        return
    W, H = sc.world.size
    r = np.asarray(pb.robots.radius, dtype=float)
    gaps = np.stack([bodies[:, 0] - r, W - bodies[:, 0] - r, bodies[:, 1] - r, H - bodies[:, 1] - r], axis=1)
    walls = ("x = 0", f"x = {W:g}", "y = 0", f"y = {H:g}")
    for i in np.flatnonzero(gaps.min(axis=1) < -TOUCH):
        k = int(np.argmin(gaps[i]))
        name = pb.network.followers[int(i)]
        findings.append(
            {
                "kind": "wall",
                "severity": "warning",
                "follower": name,
                "wall": walls[k],
                "overlap": float(-gaps[i, k]),
                "time": t,
                "text": f"{name}'s body at its slot at t = {t:g} s goes {-gaps[i, k]:.3g} m through the wall "
                f"{walls[k]} (the body sits head_offset {pb.robots.head_offset[i]:g} m behind its slot): the robot "
                "cannot get there",
            }
        )


def check_geometry(pb: Problem) -> GeometryCheck | None:
    """The geometry findings of a problem (see the module's text); None without a steady state.

    Parameters
    ----------
    pb : Problem
        An assembled problem.

    Returns
    -------
    GeometryCheck or None

    Examples
    --------
    >>> from corral import assemble, load
    >>> g = check_geometry(assemble(load("transport")))
    >>> g.refusal, g.warnings, round(g.cages[0]["rear_slack"], 4)
    (None, (), 0.01)
    >>> g = check_geometry(assemble(load("transport", ["boxes.B1.goal=[1.6, 0.01]"])))
    >>> print(g.refusal)  # doctest: +ELLIPSIS
    box B1 does not fit at its goal (1.6, 0.01): its footprint goes 0.03 m through the wall y = 0; ...
    """
    if pb.steady is None:
        return None
    ts = instants(pb)
    findings: list[dict[str, Any]] = []
    _spacing(pb, _spacing_instants(pb, ts), findings)
    pos, vel, _ = reference_path(pb, ts[[0, -1]])  # (M, 2, 2): at the start and at the end
    sc = pb.scenario
    cages = _cages(pb) if sc.boxes else {}
    travel = _travel(pb, cages)
    cage_info: list[dict[str, Any]] = []
    if sc.boxes:
        start = _bodies(pb, pos[:, 0], vel[:, 0], travel)
        end = _bodies(pb, pos[:, -1], vel[:, -1], travel)
        _slots_in_boxes(pb, start, float(ts[0]), False, cages, findings)
        _slots_in_boxes(pb, end, float(ts[-1]), True, cages, findings)
        _bodies_in_walls(pb, start, float(ts[0]), findings)
        _bodies_in_walls(pb, end, float(ts[-1]), findings)
        if not any(f["kind"] == "cage-tight" for f in findings):
            cage_info = _cage_slack(pb, start, cages, travel, findings)
    _slots_in_obstacles(pb, ts, pos[:, -1], findings)
    _goals(pb, cages, findings)
    group = dict(zip(pb.network.followers, pb.network.follower_group, strict=True))
    for f in findings:  # the scenario field each finding is about
        if "box" in f and f["kind"].startswith("goal"):
            f["field"] = f"boxes[{f['box']}].goal"
        else:
            g = f.get("subgroup") or group[f.get("follower") or f["followers"][0]]
            f["field"] = f"subgroups[{g}].formation"
    return GeometryCheck(tuple(findings), tuple(cage_info))


def geometry_section(pb: Problem) -> dict[str, Any] | None:
    """The ``geometry`` section of ``corral check`` (JSON), with its text in ``lines``; None without S.

    Keys: ``findings`` (:attr:`GeometryCheck.findings`), ``cages``
    (:attr:`GeometryCheck.cages`, the slack None where it is unbounded),
    ``warnings``, ``refusal`` and ``lines``.
    """
    g = pb.geometry
    if g is None:
        return None

    def fin(x: Any) -> Any:
        return None if isinstance(x, float) and not math.isfinite(x) else x

    return {
        "findings": [dict(f) for f in g.findings],
        "cages": [{k: fin(v) for k, v in c.items()} for c in g.cages],
        "warnings": list(g.warnings),
        "refusal": g.refusal,
        "lines": g.lines,
    }
