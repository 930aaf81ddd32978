"""Cages from boxes: ``formation = { shape = "cage", box = "B1", robots = N }`` made explicit.

A subgroup whose formation is a cage gets, before validation (after ``--set``,
like a ``[swarm]``), what the ``transport`` built-in writes by hand: a target
``"<subgroup>-target"`` at the centre of the boxes' footprint moving on
waypoints to the footprint's goal, a tight ``offsets`` formation around the
footprint, and, unless the file lists them, N followers ``"<subgroup>-R1"`` ..
``"<subgroup>-RN"``; unless the file links its followers itself, a
bidirectional ring with the rear pushers informed.  The ordinary readers then
validate the result like any file's, and a run's ``scenario.toml`` writes it
out (it loads back to the same problem).

The layout (:func:`cage_layout`), in the frame of the boxes whose axis ``a`` is
the box side nearest the travel direction ``goal - position`` (``b`` is ``a``
turned by +90 degrees), with ``A`` and ``B`` the footprint's half sizes along
them, robot radius ``r`` and ``D = clearance + r``:

- a rear row of ``k_r >= 2`` bodies at ``a = -(A + D)``, a front row of
  ``k_f >= 1`` at ``a = A + D``, and ``k_s`` bodies on each side at
  ``b = +-(B + D)``; a row of ``k`` bodies over a half width ``h`` sits at the
  centres of ``k`` equal strips, or, where those would be closer than
  ``2 r + 2 clearance``, that far apart about the middle (so two pushers
  behind a small box stand at its corners);
- of every split ``(k_r, k_f, k_s)`` of N whose bodies are at least
  ``clearance`` apart, the one with the smallest largest gap between
  neighbouring bodies; that gap must be less than the smallest side of the
  boxes, or no box is held (refused, naming how many robots would do);
- slots counter-clockwise from the rear pusher on the right (``-b``) of the
  travel direction; the rear row are the pushers;
- each formation offset (a head point) is its body slot moved forward by the
  head offset ``l`` along the travel direction (the robots head that way while
  pushing); the generated followers start at rest facing it, each at 2.5 times
  its body slot's distance from the footprint centre.

For ``transport``'s two boxes and six robots this is its hexagon exactly.
Pure Python (``math`` only): no numpy, no simulation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from . import geometry
from .fields import Table, boolean, bounded_positive, entries, ident, number, positive, positive_integer, vector
from .spec import RobotSpec

#: The formation shape that asks for a cage.
CAGE = "cage"
#: Fewest and most robots of a cage.
MIN_ROBOTS, MAX_ROBOTS = 4, 64
#: Defaults of the formation table's keys (m; m/s and m/s^2 as ``transport``).
CLEARANCE, SPEED, MAX_ACCEL = 0.01, 0.05, 0.02
#: How much farther out than its slot a generated follower starts.
START_FACTOR = 2.5
#: Decimals the generated coordinates are rounded to (1e-12 m: the written file
#: shows 0.06, not 0.059999999999999984).
DECIMALS = 12
#: Boxes of one cage must move by the same displacement within this (m), and
#: have headings a multiple of pi/2 apart within this (rad).
SAME_SHIFT, SAME_HEADING = 1e-6, 1e-9

Point = tuple[float, float]


class Footprint(NamedTuple):
    """One box as a cage sees it."""

    id: str
    size: Point
    position: Point
    heading: float
    goal: Point


class CageError(ValueError):
    """A cage that cannot be built: ``key`` is the formation key at fault, the message the problem."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(problem)
        self.key = key


@dataclass(frozen=True)
class CageLayout:
    """A cage around a footprint (see the module docstring).

    Attributes
    ----------
    centre, goal : (float, float)
        The footprint's centre and where it is to go (m).
    direction : (float, float)
        The unit travel direction.
    bodies : tuple of (float, float)
        Each robot's body slot, relative to the centre (m), counter-clockwise
        from the right rear pusher.
    heads : tuple of (float, float)
        The formation offsets: the body slots moved forward by the head offset.
    pushers : tuple of int
        The rear row (indices into ``bodies``).
    largest_gap, smallest_gap : float
        The largest gap between neighbouring bodies and the smallest between
        any two (m, surface to surface).
    smallest_side : float
        The smallest side of the boxes (m).
    """

    centre: Point
    goal: Point
    direction: Point
    bodies: tuple[Point, ...]
    heads: tuple[Point, ...]
    pushers: tuple[int, ...]
    largest_gap: float
    smallest_gap: float
    smallest_side: float

    def starts(self) -> list[tuple[float, float, float]]:
        """The generated followers' start poses ``[x, y, heading]``: at rest, facing the travel direction."""
        heading = math.atan2(self.direction[1], self.direction[0])
        cx, cy = self.centre
        return [_round((cx + START_FACTOR * x, cy + START_FACTOR * y, heading)) for x, y in self.bodies]


def _round(p: tuple[float, ...]) -> Any:
    return tuple(round(v, DECIMALS) + 0.0 for v in p)  # + 0.0: no -0.0


def _row(k: int, half: float, sep: float) -> list[float]:
    """``k`` positions across ``[-half, half]``: the centres of equal strips, or ``sep`` apart about 0."""
    if k > 1 and 2 * half / k < sep:
        return [(i - (k - 1) / 2) * sep for i in range(k)]
    return [-half + (2 * i + 1) * half / k for i in range(k)]


def _ring(k_r: int, k_f: int, k_s: int, A: float, B: float, D: float, sep: float) -> list[Point]:
    """The slots (a, b) of one split, counter-clockwise from the right rear pusher."""
    rear = [(-(A + D), b) for b in _row(k_r, B, sep)]
    right = [(a, -(B + D)) for a in _row(k_s, A, sep)] if k_s else []
    front = [(A + D, b) for b in _row(k_f, B, sep)]
    left = [(a, B + D) for a in reversed(_row(k_s, A, sep))] if k_s else []
    return [rear[0], *right, *front, *left, *reversed(rear[1:])]


def _gaps(slots: list[Point], radius: float) -> tuple[float, float]:
    """(largest gap between neighbours, smallest between bodies one or two apart around the ring)."""
    n = len(slots)

    def gap(i: int, j: int) -> float:
        return math.dist(slots[i % n], slots[j % n]) - 2 * radius

    return max(gap(i, i + 1) for i in range(n)), min(min(gap(i, i + 1), gap(i, i + 2)) for i in range(n))


def _best(n: int, A: float, B: float, radius: float, clearance: float) -> tuple[float, float, int, list[Point]]:
    """The split of ``n`` robots with the smallest largest neighbour gap: (gap, smallest gap, k_r, slots)."""
    D, sep = clearance + radius, 2 * (radius + clearance)
    best: tuple[float, float, int, list[Point]] | None = None
    for k_s in range((n - 3) // 2 + 1):
        for k_r in range(2, n - 2 * k_s):
            k_f = n - 2 * k_s - k_r
            slots = _ring(k_r, k_f, k_s, A, B, D, sep)
            largest, smallest = _gaps(slots, radius)
            if smallest < clearance * (1 - 1e-9):
                continue
            if best is None or largest < best[0] - 1e-12:
                best = (largest, smallest, k_r, slots)
    if best is None:  # never: the rows keep 2 clearance apart and the corners farther
        raise CageError("robots", f"no layout of {n} robots keeps them {clearance:g} m apart")
    return best


def cage_layout(
    boxes: Sequence[Footprint], robots: int, radius: float, head_offset: float, clearance: float
) -> CageLayout:
    """The cage of ``robots`` robots around ``boxes`` (see the module docstring).

    Parameters
    ----------
    boxes : sequence of Footprint
        The boxes caged together (at least one), all moving by the same
        displacement, their sides parallel.
    robots : int
        The number of robots, :data:`MIN_ROBOTS` to :data:`MAX_ROBOTS`.
    radius, head_offset : float
        The robots' body radius and head offset (m).
    clearance : float
        Between a body slot and the box face (m).

    Returns
    -------
    CageLayout

    Raises
    ------
    CageError
        Too few or too many robots, boxes that do not move together or are not
        parallel, a box already at its goal, or no layout of ``robots`` that
        holds the boxes.

    Examples
    --------
    One 0.08 m box moving along +x, five robots of radius 0.04 m:

    >>> lay = cage_layout([Footprint("B", (0.08, 0.08), (0.5, 0.5), 0.0, (1.5, 0.5))], 5, 0.04, 0.03, 0.01)
    >>> [tuple(round(v, 3) for v in p) for p in lay.bodies]
    [(-0.09, -0.05), (0.0, -0.09), (0.09, 0.0), (0.0, 0.09), (-0.09, 0.05)]
    >>> lay.pushers, round(lay.largest_gap, 4)
    ((0, 4), 0.0473)
    """
    if robots < MIN_ROBOTS:
        raise CageError(
            "robots",
            f"must be at least {MIN_ROBOTS}, got {robots} (two rear pushers, a front and the sides: fewer cannot "
            "close a cage)",
        )
    if robots > MAX_ROBOTS:
        raise CageError("robots", f"must be at most {MAX_ROBOTS}, got {robots}")
    first = boxes[0]
    shift = (first.goal[0] - first.position[0], first.goal[1] - first.position[1])
    length = math.hypot(*shift)
    if length < SAME_SHIFT:
        raise CageError("box", f"box {first.id}'s goal is its position: a cage needs a way to go")
    for b in boxes[1:]:
        s = (b.goal[0] - b.position[0], b.goal[1] - b.position[1])
        if math.dist(s, shift) > SAME_SHIFT:
            raise CageError(
                "box",
                f"box {b.id} moves by [{s[0]:g}, {s[1]:g}] (goal - position) but box {first.id} by "
                f"[{shift[0]:g}, {shift[1]:g}]: the boxes of one cage move together",
            )
        turn = (b.heading - first.heading) / (math.pi / 2)
        if abs(turn - round(turn)) * math.pi / 2 > SAME_HEADING:
            raise CageError(
                "box",
                f"box {b.id}'s heading ({b.heading:g} rad) is not box {first.id}'s ({first.heading:g} rad) plus a "
                "multiple of pi/2: a cage wraps boxes whose sides are parallel",
            )
    d = (shift[0] / length, shift[1] / length)
    # the box axis nearest the travel direction is the cage's forward axis a
    travel = math.atan2(d[1], d[0])
    k = round((travel - first.heading) / (math.pi / 2))
    phi = first.heading + k * math.pi / 2
    ah, bh = (math.cos(phi), math.sin(phi)), (-math.sin(phi), math.cos(phi))
    ox, oy = first.position
    along, across = [], []
    for b in boxes:
        for cx, cy in geometry.box_corners(b.position, b.size, b.heading):
            along.append((cx - ox) * ah[0] + (cy - oy) * ah[1])
            across.append((cx - ox) * bh[0] + (cy - oy) * bh[1])
    a_mid, b_mid = (max(along) + min(along)) / 2, (max(across) + min(across)) / 2
    A, B = (max(along) - min(along)) / 2, (max(across) - min(across)) / 2
    centre = (ox + a_mid * ah[0] + b_mid * bh[0], oy + a_mid * ah[1] + b_mid * bh[1])
    side = min(min(b.size) for b in boxes)
    largest, smallest, k_r, slots = _best(robots, A, B, radius, clearance)
    if largest >= side:
        most = min(MAX_ROBOTS, 4 * robots)  # the search is O(m^3) a count: a few tenths of a second at most
        fits = next((m for m in range(robots + 1, most + 1) if _best(m, A, B, radius, clearance)[0] < side), None)
        can = f"; {fits} robots can" if fits else f"; no number up to {most} can (lower the clearance)"
        names = ", ".join(b.id for b in boxes)
        raise CageError(
            "robots",
            f"{robots} robots cannot hold box(es) {names}: the best layout leaves {largest:.3g} m between "
            f"neighbouring robots, not less than the smallest box side {side:g} m (a box would slip out){can}",
        )
    bodies = tuple(_round((a * ah[0] + b * bh[0], a * ah[1] + b * bh[1])) for a, b in slots)
    heads = tuple(_round((x + head_offset * d[0], y + head_offset * d[1])) for x, y in bodies)
    pushers = (0, *range(robots - k_r + 1, robots))
    return CageLayout(
        centre=_round(centre),
        goal=_round((centre[0] + shift[0], centre[1] + shift[1])),
        direction=d,
        bodies=bodies,
        heads=heads,
        pushers=pushers,
        largest_gap=largest,
        smallest_gap=smallest,
        smallest_side=side,
    )


# ----------------------------------------------------------------------------- the file's keys


def _box_ids(v: Any, k: str = "") -> tuple[str, ...]:
    """One box id or a non-empty array of them."""
    from .fields import Bad, id_list

    ids = (ident(v),) if isinstance(v, str) else id_list(v)
    if not ids:
        raise Bad("must name at least one box")
    if len(set(ids)) != len(ids):
        raise Bad("must name each box once")
    return ids


def _is_cage(g: Any) -> bool:
    return isinstance(g, Mapping) and isinstance(g.get("formation"), Mapping) and g["formation"].get("shape") == CAGE


def expand(data: Mapping[str, Any], source: str) -> Mapping[str, Any]:
    """``data`` with every cage formation made explicit (``data`` itself when it has none).

    Parameters
    ----------
    data : Mapping
        The raw scenario data (after overrides and a ``[swarm]``'s expansion).
    source : str
        The file, for messages.

    Returns
    -------
    Mapping
        A new mapping whose cage subgroups have their target, an ``offsets``
        formation and (unless listed) their followers, and, unless the file
        links their followers, the default topology keys.

    Raises
    ------
    ScenarioError
        A cage key is invalid, or the cage cannot be built, naming the field.
    """
    if not isinstance(data, Mapping) or not isinstance(data.get("subgroups"), list):
        return data
    if not any(_is_cage(g) for g in data["subgroups"]):
        return data
    top = Table(data, source, "")
    out: dict[str, Any] = dict(data)
    # lists that are not arrays are left as they are, for their readers to refuse
    targets: list[Any] = list(data.get("targets") or []) if isinstance(data.get("targets"), list | None) else []
    followers: list[Any] = list(data.get("followers") or []) if isinstance(data.get("followers"), list | None) else []
    subgroups = []
    caged: dict[str, str] = {}
    taken = {x.get("id") for x in [*targets, *followers] if isinstance(x, Mapping)}
    for g in entries(top, "subgroups"):
        if not _is_cage(g.data):
            subgroups.append(g.data)
            continue
        gid = g.get("id", ident, required=True)
        f = Table(g.data["formation"], source, g.field("formation"))
        f.get("shape", ident)
        ids = f.get("box", _box_ids, required=True)
        robots = f.get("robots", positive_integer, required=True)
        clearance = f.get("clearance", bounded_positive, CLEARANCE)
        speed = f.get("speed", bounded_positive, SPEED)
        max_accel = f.get("max_accel", bounded_positive, MAX_ACCEL)
        f.done()
        if g.has("targets"):
            g.fail("targets", f'is derived from the box for shape = "{CAGE}" (leave it out)')
        if data.get("dynamics") != "unicycle":
            f.fail(
                "shape",
                'a cage needs dynamics = "unicycle" (its robots push boxes in a [world]), '
                f"got {data.get('dynamics')!r}",
            )
        if "world" not in data:
            f.fail("box", "a cage needs a [world] with its box in [[boxes]]")
        world = Table(data["world"], source, "world")
        size = world.get("size", vector(2, positive), required=True)
        walls = world.get("walls", boolean, True)
        boxes = {b.data.get("id"): b for b in entries(top, "boxes", required=False)}
        prints = []
        for bid in ids:
            if bid not in boxes:
                known = ", ".join(str(k) for k in boxes) or "none"
                f.fail("box", f"unknown box id {bid!r} (the [[boxes]] are {known})")
            if bid in caged:
                f.fail("box", f"box {bid} is already caged by subgroup {caged[bid]!r}")
            caged[bid] = gid
            b = boxes[bid]
            prints.append(
                Footprint(
                    bid,
                    b.get("size", vector(2, positive), required=True),
                    b.get("position", vector(2), required=True),
                    b.get("heading", number, 0.0),
                    b.get("goal", vector(2), required=True),
                )
            )
        robot = Table(data.get("robot", {}), source, "robot")
        radius = robot.get("radius", bounded_positive, RobotSpec.radius)
        head = robot.get("head_offset", bounded_positive, RobotSpec.head_offset)
        try:
            lay = cage_layout(prints, robots, radius, head, clearance)
        except CageError as e:
            f.fail(e.key, str(e))
        listed = [
            Table(x, source, f"followers[{x.get('id')}]")
            for x in followers
            if isinstance(x, Mapping) and x.get("subgroup") == gid
        ]
        if listed and len(listed) != robots:
            f.fail(
                "robots",
                f"is {robots} but subgroup {gid!r} lists {len(listed)} [[followers]] (list {robots}, or none to "
                "have them generated)",
            )
        for ft in listed:
            for k in ("radius", "head_offset"):
                if ft.has(k):
                    ft.fail(
                        k, f"the cage of subgroup {gid!r} is sized from [robot]'s radius and head_offset: set it there"
                    )
        tid = f"{gid}-target"
        new_ids = [f"{gid}-R{i + 1}" for i in range(robots)] if not listed else []
        for nid in [tid, *new_ids]:
            if nid in taken:
                f.fail("shape", f"generates the id {nid!r}, which the file already uses")
        member_ids = [ft.data.get("id") for ft in listed] or new_ids
        if not listed:
            for nid, pose in zip(new_ids, lay.starts(), strict=True):
                edge = geometry.outside_arena([pose[:2]], size, radius)
                if edge is not None or not geometry.inside_arena(pose[:2], size):
                    where = f"the wall {edge}" if walls and edge else "the arena's edge"
                    f.fail(
                        "box",
                        f"robot {nid} would start at [{pose[0]:.3g}, {pose[1]:.3g}] ({START_FACTOR:g} times its slot's "
                        f"distance from the boxes' centre), across {where}: move the box away from it or list "
                        f"the subgroup's [[followers]]",
                    )
                followers.append({"id": nid, "subgroup": gid, "pose": list(pose)})
        targets.append(
            {
                "id": tid,
                "position": list(lay.centre),
                "motion": "waypoints",
                "waypoints": [list(lay.goal)],
                "speed": speed,
                "max_accel": max_accel,
            }
        )
        entry = {k: v for k, v in g.data.items() if k != "formation"}
        entry["targets"] = [tid]
        entry["formation"] = {"shape": "offsets", "offsets": [list(h) for h in lay.heads]}
        edges: list[Any] = data["edges"] if isinstance(data.get("edges"), list) else []
        linked = any(isinstance(e, Mapping) and e.get("to") in member_ids for e in edges)
        if not linked and "topology" not in entry and "informed" not in entry:
            entry["topology"] = "bidirectional-ring"
            entry["informed"] = [member_ids[i] for i in lay.pushers]
        subgroups.append(entry)
    out["subgroups"] = subgroups
    for key, made in (("targets", targets), ("followers", followers)):
        if isinstance(data.get(key), list | None) and made:
            out[key] = made
    return out
