"""The sections of a scenario file, each a reader and a writer side by side.

The one registry, :data:`SECTIONS`, is what :func:`from_dict` and :func:`to_dict` walk.

A section is one part of the file: the top-level keys, a table (``[controller]``)
or an array of tables (``[[targets]]``).  Its *reader* takes the raw table (or the
list of entry tables) and a :class:`Context` holding what the earlier sections
produced (ids, tables, values) and returns the :class:`~.spec.Scenario` fields it
produces; its *writer* takes a scenario and returns the plain data of its part of
the file, every default written out.  Reading what a writer wrote gives the same
scenario back (``tests/test_scenario_roundtrip.py`` checks it for every section).

Adding a section (like ``[world]``, ``[[boxes]]`` or ``[randomize]``) is a
spec in :mod:`.spec`, a field of :class:`~.spec.Scenario`, and one
:func:`table_section` or :func:`array_section` entry here.

A reader that needs something a *later* section produces (a subgroup's
formation needs its number of followers) finishes in a callback registered with
:meth:`Context.after`; the callback runs as soon as that section has been read,
so the checks run, and fail, in file order.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Generic, Literal, TypeVar

from . import cages, generate, geometry
from .fields import (
    ID,
    MIN_MAGNITUDE,
    Bad,
    Table,
    boolean,
    bounded,
    bounded_positive,
    c_value,
    choice,
    entries,
    id_list,
    ident,
    integer,
    line,
    nonnegative,
    number,
    points,
    positive,
    positive_integer,
    run_name,
    shown,
    spd_matrix,
    string,
    unique_ids,
    vector,
)
from .spec import (
    DEFAULT_C_SAFETY,
    DYNAMICS,
    FEEDFORWARDS,
    LAW_NAMES,
    MAX_LOG_BYTES,
    MAX_STEPS,
    MAX_SUBSTEPS,
    MOTIONS,
    OBSTACLE_SHAPES,
    ROBOT_KEYS,
    RUNTIME_COMMANDS,
    SAFETY_GAINS,
    SAFETY_METHODS,
    SHAPES,
    SUBGROUP_MAX,
    BoxSpec,
    ControllerSpec,
    DivergenceSpec,
    EdgeSpec,
    FollowerSpec,
    FormationSpec,
    ObstacleSpec,
    RandomizeSpec,
    RobotSpec,
    RuntimeSpec,
    SafetySpec,
    Scenario,
    SubgroupSpec,
    TargetSpec,
    TransportSpec,
    WorldSpec,
)
from .topology import TOPOLOGIES, subgroup_edges

#: Scenario fields produced by a reader, by name.
Fields = dict[str, Any]
In = TypeVar("In")


@dataclass
class Context:
    """What the sections read so far, for the cross-references of later ones."""

    source: str
    #: Scenario fields produced so far (``values["robot"]`` is the RobotSpec).
    values: Fields = field(default_factory=dict)
    #: Ids declared by each array section, in file order (``ids["targets"]``).
    ids: dict[str, list[str]] = field(default_factory=dict)
    #: Entry tables of each array section (to name an entry in a later check).
    tables: dict[str, list[Table]] = field(default_factory=dict)
    #: Edges the subgroups' ``topology`` and ``informed`` keys generate, each with
    #: its subgroup's table (:func:`read_edges` merges them with the ``[[edges]]``).
    generated_edges: list[tuple[EdgeSpec, Table]] = field(default_factory=list)
    _after: dict[str, list[Callable[[], Fields]]] = field(default_factory=dict, init=False, repr=False)

    def after(self, section: str, finish: Callable[[], Fields]) -> None:
        """Run ``finish`` once ``section`` has been read; its fields join the scenario."""
        self._after.setdefault(section, []).append(finish)

    def finished(self, section: str) -> None:
        """``section`` has been read: run what waited for it."""
        for finish in self._after.pop(section, []):
            self.values |= finish()

    def close(self) -> None:
        """Every section has been read; nothing may still be waiting."""
        if self._after:
            raise RuntimeError(f"readers waited for sections that are not registered: {sorted(self._after)}")


@dataclass(frozen=True)
class Section(Generic[In]):
    """One part of a scenario file: where it is, how to read it, how to write it."""

    #: The TOML key (``"controller"``, ``"targets"``); ``""`` for the top-level keys.
    key: str
    kind: Literal["root", "table", "array"]
    #: The Scenario fields the reader produces.
    produces: tuple[str, ...]
    #: Raw input (the top table, a sub-table, the entry tables) from the top table.
    take: Callable[[Table], In]
    read: Callable[[In, Context], Fields]
    #: Plain data of this part of the file, merged into the document.
    write: Callable[[Scenario], dict[str, Any]]
    #: Written only when the scenario has it (``[world]``, ``[[boxes]]``,
    #: ``[transport]``), so that a scenario without it dumps as before.
    optional: bool = False

    def run(self, top: Table, ctx: Context) -> None:
        """Read this section into ``ctx`` and run what waited for it."""
        ctx.values |= self.read(self.take(top), ctx)
        ctx.finished(self.key)


def root_section(
    produces: tuple[str, ...], read: Callable[[Table, Context], Fields], write: Callable[[Scenario], dict[str, Any]]
) -> Section[Table]:
    """The top-level keys (the unknown ones are rejected once every section ran)."""
    return Section("", "root", produces, lambda top: top, read, write)


def table_section(
    key: str,
    produces: tuple[str, ...],
    read: Callable[[Table, Context], Fields],
    write: Callable[[Scenario], dict[str, Any]],
    optional: bool = False,
) -> Section[Table]:
    """A ``[key]`` table (absent is empty); its unknown keys are errors.

    ``optional``: its writer writes nothing when every value is the default.
    """

    def read_all(t: Table, ctx: Context) -> Fields:
        out = read(t, ctx)
        t.done()
        return out

    return Section(key, "table", produces, lambda top: top.table(key), read_all, write, optional)


def optional_table_section(
    key: str,
    produces: tuple[str, ...],
    read: Callable[[Table | None, Context], Fields],
    write: Callable[[Scenario], dict[str, Any]],
) -> Section[Table | None]:
    """A ``[key]`` table whose absence means something.

    The reader gets None for an absent table, and the writer writes nothing for a
    scenario without it.
    """

    def read_all(t: Table | None, ctx: Context) -> Fields:
        out = read(t, ctx)
        if t is not None:
            t.done()
        return out

    def take(top: Table) -> Table | None:
        return top.table(key) if top.has(key) else None

    return Section(key, "table", produces, take, read_all, write, optional=True)


def array_section(
    key: str,
    produces: tuple[str, ...],
    read: Callable[[list[Table], Context], Fields],
    write: Callable[[Scenario], dict[str, Any]],
    required: bool = True,
    optional: bool = False,
) -> Section[list[Table]]:
    """A ``[[key]]`` array of tables (``required``: at least one entry).

    The reader calls :meth:`Table.done` on each entry itself, when that entry is
    complete.
    """

    def read_all(ts: list[Table], ctx: Context) -> Fields:
        ctx.tables[key] = ts
        return read(ts, ctx)

    return Section(key, "array", produces, lambda top: entries(top, key, required), read_all, write, optional)


# ----------------------------------------------------------------------------- top-level keys


def read_root(top: Table, ctx: Context) -> Fields:
    """The top-level keys; ``duration`` is a whole number of steps ``dt``, a control period of steps."""
    name = top.get("name", run_name, required=True)
    description = top.get("description", line, "")
    duration = top.get("duration", positive, required=True)
    dt = top.get("dt", positive, required=True)
    if dt > duration:
        top.fail("dt", f"must not exceed duration ({duration:g} s), got {dt:g}")
    n_steps = duration / dt
    if n_steps > MAX_STEPS:
        top.fail("dt", f"gives {n_steps:.3g} steps over duration {duration:g} s; at most {MAX_STEPS:.0e} are allowed")
    if abs(n_steps - round(n_steps)) > 1e-6 * max(1.0, n_steps):
        top.fail("duration", f"must be a whole number of steps dt = {dt:g} s, got {n_steps:.6g} steps")
    control_rate = top.get("control_rate", positive, 1.0 / dt)
    ratio = 1.0 / (control_rate * dt)
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
        top.fail(
            "control_rate",
            f"1/(control_rate*dt) = {ratio:.6g} must be a whole number >= 1 "
            f"(control_rate {control_rate:g} Hz, dt {dt:g} s)",
        )
    if 1.0 / control_rate > duration * (1 + 1e-9):
        top.fail(
            "control_rate", f"one control period ({1 / control_rate:g} s) must not exceed duration ({duration:g} s)"
        )
    return {
        "name": name,
        "description": description,
        "duration": duration,
        "dt": dt,
        "control_rate": control_rate,
        "dynamics": top.get("dynamics", choice(DYNAMICS), required=True),
        "seed": top.get("seed", integer, 0),
        "log_every": top.get("log_every", positive_integer, 1),
        "tolerance": top.get("tolerance", positive, 0.01),
    }


ROOT_KEYS = ("name", "description", "duration", "dt", "control_rate", "dynamics", "seed", "log_every", "tolerance")


def write_root(sc: Scenario) -> dict[str, Any]:
    """The top-level keys of ``sc``."""
    return {k: getattr(sc, k) for k in ROOT_KEYS}


# ----------------------------------------------------------------------------- [controller]


#: Limits that keep the design well conditioned (README, Decisions): the
#: eigenvalues of Q and R within [GAIN_EIG_MIN, GAIN_EIG_MAX] and, over both
#: together, the largest at most GAIN_SPAN times the smallest; kappa and mu within
#: [KAPPA_MIN, LIMIT_MAX] and [0, LIMIT_MAX]; every |edge weight| within
#: [WEIGHT_MIN, WEIGHT_MAX], the largest at most WEIGHT_RATIO times the smallest.
GAIN_EIG_MIN, GAIN_EIG_MAX, GAIN_SPAN = 1e-6, 1e6, 1e8
KAPPA_MIN, LIMIT_MAX = 1e-9, 1e6
WEIGHT_MIN, WEIGHT_MAX, WEIGHT_RATIO = 1e-6, 1e6, 1e6


def _kappa(law: str) -> Callable[[Any, str], float]:
    def conv(v: Any, k: str = "") -> float:
        x = positive(v) if law == "continuous" else nonnegative(v)
        if (x != 0 or law == "continuous") and not KAPPA_MIN <= x <= LIMIT_MAX:
            zero = "" if law == "continuous" else " (or 0: the discontinuous law does not use it)"
            raise Bad(f"must be between 1e-9 and 1e6{zero}, got {x:g} (mu / kappa is the law's gain in the layer)")
        return x

    return conv


def _mu(v: Any, k: str = "") -> float:
    x = nonnegative(v)
    if x > LIMIT_MAX:
        raise Bad(f"must be between 0 and 1e6, got {x:g}")
    return x


def _check_gains(t: Table, Q: tuple[tuple[float, ...], ...], R: tuple[tuple[float, ...], ...]) -> None:
    """Check that the Riccati equation (eq. 9) of Q and R is one scipy solves accurately.

    Measured on 3000 random pairs within these limits (rotated and diagonal), the largest
    residual was 4.5e-9 of the equation's terms and none failed; at a span of
    1e10 solves fail ("Matrix r is numerically singular", failed reordering).
    """
    import numpy as np  # here, so that reading a scenario file without matrices needs no numpy

    ev = {"Q": np.linalg.eigvalsh(np.array(Q)), "R": np.linalg.eigvalsh(np.array(R))}
    for key, e in ev.items():
        bad = e.min() if e.min() < GAIN_EIG_MIN else e.max()
        if not GAIN_EIG_MIN <= bad <= GAIN_EIG_MAX:
            t.fail(
                key,
                f"has eigenvalue {bad:g}; the eigenvalues of Q and R must be between 1e-6 and 1e6 (scale Q and R "
                "together: the gain K depends only on their ratio)",
            )
    lo, hi = min(float(e.min()) for e in ev.values()), max(float(e.max()) for e in ev.values())
    if hi > GAIN_SPAN * lo:
        cond = {k: float(e.max() / e.min()) for k, e in ev.items()}
        key = "Q" if cond["Q"] > cond["R"] else "R"
        t.fail(
            key,
            f"the eigenvalues of Q ({ev['Q'].min():g} to {ev['Q'].max():g}) and R ({ev['R'].min():g} to "
            f"{ev['R'].max():g}) together span a factor {hi / lo:.3g}; at most 1e8 keeps the Riccati equation "
            "(eq. 9) well conditioned (bring Q and R closer in scale)",
        )


def read_controller(t: Table, ctx: Context) -> Fields:
    """The ``[controller]`` table: law, c (a number or ``"auto"``), gains, Q, R (:func:`_check_gains`), feedforward."""
    law = t.get("law", choice(LAW_NAMES), "continuous")
    spec = ControllerSpec(
        law=law,
        c=t.get("c", c_value, None),
        c_safety=t.get("c_safety", positive, DEFAULT_C_SAFETY),
        mu=t.get("mu", _mu, 0.1),
        kappa=t.get("kappa", _kappa(law), 0.01),
        Q=t.get("Q", spd_matrix(4), ControllerSpec.Q),
        R=t.get("R", spd_matrix(2), ControllerSpec.R),
        feedforward=t.get("feedforward", choice(FEEDFORWARDS), "sampled"),
    )
    _check_gains(t, spec.Q, spec.R)
    return {"controller": spec}


def _matrix(m: tuple[tuple[float, ...], ...]) -> list[Any]:
    """A diagonal matrix as its diagonal (as the built-ins write it), else its rows."""
    diagonal = all(x == 0 for i, row in enumerate(m) for j, x in enumerate(row) if i != j)
    return [m[i][i] for i in range(len(m))] if diagonal else [list(r) for r in m]


def write_controller(sc: Scenario) -> dict[str, Any]:
    """The ``[controller]`` table of ``sc`` (diagonal Q and R as their diagonals)."""
    c = sc.controller
    return {
        "controller": {
            "law": c.law,
            "c": "auto" if c.c is None else c.c,
            "c_safety": c.c_safety,
            "mu": c.mu,
            "kappa": c.kappa,
            "Q": _matrix(c.Q),
            "R": _matrix(c.R),
            "feedforward": c.feedforward,
        }
    }


# ----------------------------------------------------------------------------- [robot]


def read_robot_keys(t: Table, base: RobotSpec, only_present: bool) -> RobotSpec:
    """The :data:`~.spec.ROBOT_KEYS` of ``t`` over ``base``.

    ``only_present``: only the keys ``t`` has, for a follower's overrides.
    """
    vals: dict[str, Any] = {}
    for k in ROBOT_KEYS:
        if only_present and not t.has(k):
            t.used.add(k)
            continue
        vals[k] = t.get(k, bounded_positive, getattr(base, k))
    return replace(base, **vals) if vals else base  # most followers override nothing


def robot_dict(r: RobotSpec) -> dict[str, Any]:
    """The set robot keys (limits that are off are left out)."""
    return {k: getattr(r, k) for k in ROBOT_KEYS if getattr(r, k) is not None}


def read_robot(t: Table, ctx: Context) -> Fields:
    """The ``[robot]`` table: the parameters every follower starts from."""
    return {"robot": read_robot_keys(t, RobotSpec(), only_present=False)}


def write_robot(sc: Scenario) -> dict[str, Any]:
    """The ``[robot]`` table of ``sc``."""
    return {"robot": robot_dict(sc.robot)}


# ----------------------------------------------------------------------------- [divergence]


def read_divergence(t: Table, ctx: Context) -> Fields:
    """The ``[divergence]`` table: when a run counts as diverged (``growth`` above 1)."""
    growth = t.get("growth", positive, DivergenceSpec.growth)
    if growth <= 1:
        t.fail("growth", f"must be above 1 (a factor on each follower's initial error), got {growth:g}")
    return {
        "divergence": DivergenceSpec(growth=growth, min_error=t.get("min_error", positive, DivergenceSpec.min_error))
    }


def write_divergence(sc: Scenario) -> dict[str, Any]:
    """The ``[divergence]`` table of ``sc``."""
    d = sc.divergence
    return {"divergence": {"growth": d.growth, "min_error": d.min_error}}


# ----------------------------------------------------------------------------- [[targets]]


#: The keys each moving motion takes beyond ``id``, ``position``, ``velocity`` and ``motion``.
MOTION_KEYS: dict[str, tuple[str, ...]] = {
    "static": (),
    "constant-velocity": (),
    "waypoints": ("waypoints", "speed", "max_accel"),
    "circle": ("center", "radius", "angular_speed", "phase"),
    "lissajous": ("amplitude", "frequency", "phase"),
    "spline": ("waypoints", "speed", "closed"),
}


def _distinct_points(wps: tuple[tuple[float, float], ...], closed: bool) -> int:
    """How many points a spline through ``wps`` has: repeats in a row count once (closed: a last equal to the first)."""
    pts = [p for n, p in enumerate(wps) if n == 0 or p != wps[n - 1]]
    if closed and len(pts) > 1 and pts[-1] == pts[0]:
        pts.pop()
    return len(pts)


def _derived_position(t: Table, derived: tuple[float, float], why: str) -> tuple[float, float]:
    """``derived``, after checking a ``position`` the table gives agrees with it (to 1e-9 of its size)."""
    if t.has("position"):
        given = t.get("position", vector(2, bounded))
        scale = 1e-9 * max(1.0, abs(derived[0]), abs(derived[1]))
        if abs(given[0] - derived[0]) > scale or abs(given[1] - derived[1]) > scale:
            t.fail(
                "position",
                f"is derived for this motion ({why}: [{derived[0]:g}, {derived[1]:g}]), got "
                f"[{given[0]:g}, {given[1]:g}]: leave it out",
            )
    return derived


def read_targets(ts: list[Table], ctx: Context) -> Fields:
    """The ``[[targets]]``: unique ids, a position and a motion with the keys that motion takes."""
    ctx.ids["targets"] = unique_ids(ts, "target")
    targets = []
    for t in ts:
        motion = t.get("motion", choice(MOTIONS), "static")
        for k in sorted({k for ks in MOTION_KEYS.values() for k in ks} - set(MOTION_KEYS[motion])):
            if t.has(k):
                owners = " or ".join(f'"{m}"' for m, ks in MOTION_KEYS.items() if k in ks)
                t.fail(k, f"is only for motion = {owners}, not {motion!r}")
        vel = t.get("velocity", vector(2, bounded), (0.0, 0.0))
        if motion == "static" and any(vel):
            t.fail("velocity", 'must be [0, 0] for motion = "static" (use "constant-velocity")')
        if motion not in ("static", "constant-velocity") and any(vel):
            what = "moves start at rest" if motion == "waypoints" else "its velocity follows from its motion"
            t.fail("velocity", f"must be [0, 0] for motion = {motion!r} ({what})")
        extra: dict[str, Any] = {}
        if motion == "circle":
            c = t.get("center", vector(2, bounded), required=True)
            r = t.get("radius", bounded_positive, required=True)
            w = t.get("angular_speed", bounded, required=True)
            ph = t.get("phase", bounded, 0.0)
            start = (c[0] + r * math.cos(ph), c[1] + r * math.sin(ph))
            pos = _derived_position(t, start, "center + radius [cos phase, sin phase]")
            extra = {"center": c, "radius": r, "angular_speed": w, "phase": ph}
        elif motion == "spline":
            wps = t.get("waypoints", points, required=True)
            closed = t.get("closed", boolean, False)
            need = 3 if closed else 2
            if _distinct_points(wps, closed) < need:
                t.fail(
                    "waypoints",
                    f"must hold at least {need} distinct [x, y] points for a{' closed' if closed else 'n open'} "
                    f"spline, got {_distinct_points(wps, closed)}",
                )
            for n in range(1, len(wps) + int(closed)):
                (x0, y0), (x1, y1) = wps[n - 1], wps[n % len(wps)]
                if 0.0 < math.hypot(x1 - x0, y1 - y0) < MIN_MAGNITUDE:
                    t.fail(
                        "waypoints",
                        f"points {n} and {n % len(wps) + 1} are {math.hypot(x1 - x0, y1 - y0):.3g} m apart: "
                        f"distinct points of a spline must be at least {MIN_MAGNITUDE:g} m apart",
                    )
            speed = t.get("speed", bounded_positive, required=True)
            pos = _derived_position(t, wps[0], "the first waypoint")
            extra = {"waypoints": wps, "speed": speed, "closed": closed}
        else:
            pos = t.get("position", vector(2, bounded), required=True)
        if motion == "waypoints":
            wps = t.get("waypoints", points, required=True)
            if not wps:
                t.fail("waypoints", "must hold at least one [x, y] point")
            extra = {
                "waypoints": wps,
                "speed": t.get("speed", bounded_positive, required=True),
                "max_accel": t.get("max_accel", bounded_positive, required=True),
            }
        elif motion == "lissajous":
            extra = {
                "amplitude": t.get("amplitude", vector(2, bounded_positive), required=True),
                "frequency": t.get("frequency", vector(2, bounded), required=True),
                "phase": t.get("phase", vector(2, bounded), (0.0, 0.0)),
            }
        t.done()
        targets.append(TargetSpec(t.data["id"], pos, vel, motion, **extra))
    return {"targets": tuple(targets)}


def write_targets(sc: Scenario) -> dict[str, Any]:
    """The ``[[targets]]`` of ``sc`` (a circle's and a spline's ``position`` is derived: left out)."""
    out = []
    for t in sc.targets:
        d: dict[str, Any] = {"id": t.id}
        if t.motion not in ("circle", "spline"):
            d["position"] = list(t.position)
        d |= {"velocity": list(t.velocity), "motion": t.motion}
        for k in MOTION_KEYS[t.motion]:
            v = getattr(t, k)
            if k == "waypoints":
                v = [list(w) for w in v]
            elif isinstance(v, tuple):
                v = list(v)
            d[k] = v
        out.append(d)
    return {"targets": out}


# ----------------------------------------------------------------------------- [[subgroups]]


def read_subgroups(gs: list[Table], ctx: Context) -> Fields:
    """The ``[[subgroups]]``: their targets, the topology helper keys; formations once the followers are known.

    A target may be listed by several subgroups (each of its followers then
    tracks the same motion; README, Scenario files); every target must be
    listed by one.
    """
    group_ids = ctx.ids["subgroups"] = unique_ids(gs, "subgroup")
    target_ids = ctx.ids["targets"]
    known_targets = set(target_ids)
    owned: set[str] = set()
    raw: list[tuple[Table, tuple[str, ...], Table, str | None, tuple[str, ...], float]] = []
    for g in gs:
        tg = g.get("targets", id_list, required=True)
        for n_seen, tid in enumerate(tg):
            if tid not in known_targets:
                g.fail("targets", f"unknown target id {tid!r}")
            if tid in tg[:n_seen]:
                g.fail("targets", f"target {tid!r} listed twice")
            owned.add(tid)
        topology = g.get("topology", choice(TOPOLOGIES), None)
        informed = g.get("informed", id_list, ())
        for n_seen, fid in enumerate(informed):
            if fid in informed[:n_seen]:
                g.fail("informed", f"follower {fid!r} listed twice")
        if g.has("weight") and topology is None and not informed:
            g.fail(
                "weight", "is the weight of the edges topology and informed generate: give one of them, or leave it out"
            )
        weight = g.get("weight", _weight, 1.0)
        if weight <= 0:
            g.fail("weight", f"must be positive (the generated edges lie inside the subgroup), got {weight:g}")
        raw.append((g, tg, g.table("formation", {"shape": "none"}), topology, informed, weight))
    for t, tid in zip(ctx.tables["targets"], target_ids, strict=True):
        if tid not in owned:
            t.fail("id", f"target {tid!r} belongs to no subgroup (list it in one subgroup's targets)")

    def finish() -> Fields:  # the formations and the generated edges need the followers of each subgroup
        followers: tuple[FollowerSpec, ...] = ctx.values["followers"]
        members: dict[str, list[str]] = {gid: [] for gid in group_ids}
        for fo in followers:
            members[fo.subgroup].append(fo.id)
        group_of = {fo.id: fo.subgroup for fo in followers}
        subgroups = []
        for (g, tg, ft, topology, informed, weight), gid in zip(raw, group_ids, strict=True):
            n = len(members[gid])
            if n > SUBGROUP_MAX:  # before the formation, the graph and the design build anything of size n
                g.fail(
                    "id",
                    f"subgroup {gid!r} has {n} followers; at most {SUBGROUP_MAX} per subgroup (the design "
                    "computes each subgroup's block of L1 densely): split it into subgroups",
                )
            if n == 0:
                g.fail("id", f"subgroup {gid!r} has no follower")
            for fid in informed:
                if group_of.get(fid) != gid:
                    where = f"of subgroup {group_of[fid]!r}" if fid in group_of else "an unknown follower id"
                    g.fail("informed", f"{fid!r} is {where}; informed lists followers of subgroup {gid!r}")
            for a, b, w in subgroup_edges(members[gid], tg, topology, informed, weight):
                ctx.generated_edges.append((EdgeSpec(a, b, w), g))
            subgroups.append(SubgroupSpec(gid, tg, read_formation(ft, n)))
            g.done()
        return {"subgroups": tuple(subgroups)}

    ctx.after("followers", finish)
    return {}


def read_formation(t: Table, n: int) -> FormationSpec:
    """A subgroup's ``formation`` for its ``n`` followers."""
    shape = t.get("shape", choice((*SHAPES, cages.CAGE)), required=True)  # a cage was made offsets already
    if shape == "circle":
        spec = FormationSpec(
            shape,
            radius=t.get("radius", bounded_positive, required=True),
            angular_speed=t.get("angular_speed", bounded, required=True),
            rotation=t.get("rotation", bounded, 0.0),
        )
    elif shape == "polygon":
        spec = FormationSpec(
            shape,
            radius=t.get("radius", bounded_positive, required=True),
            angular_speed=t.get("angular_speed", bounded, 0.0),
            rotation=t.get("rotation", bounded, 0.0),
        )
    elif shape == "offsets":
        offs = t.get("offsets", points, required=True)
        if len(offs) != n:
            t.fail("offsets", f"must hold one [dx, dy] per follower of the subgroup ({n}), got {len(offs)}")
        spec = FormationSpec(shape, offsets=offs)
    else:
        spec = FormationSpec("none")
    t.done()
    return spec


def write_formation(f: FormationSpec) -> dict[str, Any]:
    """A subgroup's ``formation`` inline table: only the keys its shape takes."""
    d: dict[str, Any] = {"shape": f.shape}
    if f.shape in ("circle", "polygon"):
        d |= {"radius": f.radius, "angular_speed": f.angular_speed, "rotation": f.rotation}
    elif f.shape == "offsets":
        d["offsets"] = [list(o) for o in f.offsets]
    return d


def write_subgroups(sc: Scenario) -> dict[str, Any]:
    """The ``[[subgroups]]`` of ``sc``."""
    return {
        "subgroups": [
            {"id": g.id, "targets": list(g.targets), "formation": write_formation(g.formation)} for g in sc.subgroups
        ]
    }


# ----------------------------------------------------------------------------- [[followers]]


def read_followers(fs: list[Table], ctx: Context) -> Fields:
    """The ``[[followers]]``: unique ids (not a target's), a known subgroup, a pose and robot overrides."""
    follower_ids = ctx.ids["followers"] = unique_ids(fs, "follower")
    target_ids, group_ids = set(ctx.ids["targets"]), set(ctx.ids["subgroups"])
    for fid, f in zip(follower_ids, fs, strict=True):
        if fid in target_ids:
            f.fail("id", f"id {fid!r} is also a target id")
    base: RobotSpec = ctx.values["robot"]
    followers = []
    for f in fs:
        sg = f.get("subgroup", ident, required=True)
        if sg not in group_ids:
            f.fail("subgroup", f"unknown subgroup id {sg!r}")
        pose = f.get("pose", vector(3, bounded), required=True)
        rob = read_robot_keys(f, base, only_present=True)
        f.done()
        followers.append(FollowerSpec(f.data["id"], sg, pose, rob))
    return {"followers": tuple(followers)}


def write_followers(sc: Scenario) -> dict[str, Any]:
    """The ``[[followers]]`` of ``sc``; robot keys only where they differ from ``[robot]``."""
    base = robot_dict(sc.robot)
    out = []
    for fo in sc.followers:
        d: dict[str, Any] = {"id": fo.id, "subgroup": fo.subgroup, "pose": list(fo.pose)}
        d |= {k: v for k, v in robot_dict(fo.robot).items() if base.get(k) != v}
        out.append(d)
    return {"followers": out}


# ----------------------------------------------------------------------------- [[edges]]


def read_edges(es: list[Table], ctx: Context) -> Fields:
    """The ``[[edges]]``, merged with the subgroups' generated ones.

    Known ends, non-zero weights within :data:`WEIGHT_RATIO` of each other, no
    duplicates.  The generated edges come first; an ``[[edges]]`` entry with the
    same ends as a generated edge sets its weight, any other is added after them.
    """
    nodes = set(ctx.ids["followers"]) | set(ctx.ids["targets"])
    edges: list[EdgeSpec] = [e for e, _ in ctx.generated_edges]
    where: list[tuple[Table, str]] = [(g, "weight") for _, g in ctx.generated_edges]
    at = {(e.source, e.sink): k for k, e in enumerate(edges)}
    seen: set[tuple[str, str]] = set()
    for e in es:
        a = e.get("from", ident, required=True)
        b = e.get("to", ident, required=True)
        w = e.get("weight", _weight, 1.0)
        for k, v in (("from", a), ("to", b)):
            if v not in nodes:
                e.fail(k, f"unknown node id {v!r}")
        if w == 0:
            e.fail("weight", "must be non-zero (leave the edge out instead)")
        if (a, b) in seen:
            e.fail("from", f"duplicate edge {a} -> {b}")
        seen.add((a, b))
        e.done()
        if (a, b) in at:  # overrides a generated edge's weight
            edges[at[(a, b)]], where[at[(a, b)]] = EdgeSpec(a, b, w), (e, "weight")
        else:
            edges.append(EdgeSpec(a, b, w))
            where.append((e, "weight"))
    if edges:
        mags = [abs(x.weight) for x in edges]
        lo, hi = min(mags), max(mags)
        if hi > WEIGHT_RATIO * lo:
            (t_lo, k_lo), (t_hi, k_hi) = where[mags.index(lo)], where[mags.index(hi)]
            t_lo.fail(
                k_lo,
                f"|weight| {lo:g} is {hi / lo:.3g} times smaller than {t_hi.field(k_hi)} = "
                f"{hi:g}; the largest |weight| must be at most 1e6 times the smallest (L1 and the design stay "
                "well conditioned)",
            )
    return {"edges": tuple(edges)}


def _weight(v: Any, k: str = "") -> float:
    x = number(v)
    if x != 0 and not WEIGHT_MIN <= abs(x) <= WEIGHT_MAX:
        raise Bad(f"must be between 1e-6 and 1e6 in magnitude (negative: between -1e6 and -1e-6), got {x:g}")
    return x


def write_edges(sc: Scenario) -> dict[str, Any]:
    """The ``[[edges]]`` of ``sc``."""
    return {"edges": [{"from": e.source, "to": e.sink, "weight": e.weight} for e in sc.edges]}


# ----------------------------------------------------------------------------- [world]


def read_world(t: Table | None, ctx: Context) -> Fields:
    """The ``[world]`` table: the arena.

    The followers must lie inside it and apart from each other (in a world they
    are bodies).
    """
    if t is None:
        return {"world": None}
    spec = WorldSpec(
        size=t.get("size", vector(2, positive), required=True),
        walls=t.get("walls", boolean, True),
        substep=t.get("substep", positive, WorldSpec.substep),
        contact_friction=t.get("contact_friction", nonnegative, WorldSpec.contact_friction),
    )
    if ctx.values["dynamics"] != "unicycle":
        t.fail("", f'drives unicycle robots: needs dynamics = "unicycle", got {ctx.values["dynamics"]!r}')
    followers: tuple[FollowerSpec, ...] = ctx.values["followers"]
    tables = ctx.tables["followers"]
    for f, ft in zip(followers, tables, strict=True):
        _inside(ft, "pose", f"robot {f.id}", f.pose[:2], [f.pose[:2]], spec, margin=f.robot.radius)
    reach = 2 * max((f.robot.radius for f in followers), default=0.0)
    discs = [(f.pose[:2], f.robot.radius) for f in followers]
    close = geometry.close_pairs([p for p, _ in discs], reach)  # a grid: O(n + pairs), not O(n^2)
    overlaps = [(i, j) for i, j in close if geometry.discs_overlap(*discs[i], *discs[j])]
    if overlaps:
        i, j = min(overlaps)
        tables[i].fail("pose", f"robot {followers[i].id} overlaps robot {followers[j].id}")
    dt, steps = ctx.values["dt"], round(ctx.values["duration"] / ctx.values["dt"])
    sub = max(1, math.ceil(dt / spec.substep - 1e-9))  # as the world splits a plant step
    if sub > MAX_SUBSTEPS or sub * steps > MAX_STEPS:
        t.fail(
            "substep",
            f"{spec.substep:g} s splits each plant step (dt = {dt:g} s) into {sub:.3g} rigid-body sub-steps, "
            f"{sub * steps:.3g} over the run; at most {MAX_SUBSTEPS:.0e} a step and {MAX_STEPS:.0e} a run: "
            "raise substep",
        )
    return {"world": spec}


def _inside(
    t: Table, key: str, what: str, centre: Any, outline: list[Any], world: WorldSpec, margin: float = 0.0
) -> None:
    """Fail on ``t.key`` when ``what`` is not inside the arena.

    ``what`` is its ``centre`` and its ``outline`` points grown by ``margin``; it
    fails outside the arena, or across a wall or an edge.
    """
    w, h = world.size
    if not geometry.inside_arena(centre, world.size):
        t.fail(key, f"{what} lies outside the arena [0, {w:g}] x [0, {h:g}]")
    edge = geometry.outside_arena(outline, world.size, margin)
    if edge is not None:
        if world.walls:
            t.fail(key, f"{what} overlaps the wall {edge}")
        t.fail(key, f"{what} lies partly outside the arena [0, {w:g}] x [0, {h:g}] (across {edge})")


def write_world(sc: Scenario) -> dict[str, Any]:
    """The ``[world]`` table of ``sc`` (nothing without a world)."""
    w = sc.world
    if w is None:
        return {}
    return {
        "world": {"size": list(w.size), "walls": w.walls, "substep": w.substep, "contact_friction": w.contact_friction}
    }


# ----------------------------------------------------------------------------- [[boxes]]


def read_boxes(ts: list[Table], ctx: Context) -> Fields:
    """The ``[[boxes]]``: they lie in the world's arena, apart from the robots and from each other."""
    ids = unique_ids(ts, "box")
    boxes = []
    for t in ts:
        boxes.append(
            BoxSpec(
                id=t.data["id"],
                size=t.get("size", vector(2, positive), required=True),
                position=t.get("position", vector(2), required=True),
                heading=t.get("heading", number, 0.0),
                mass=t.get("mass", positive, required=True),
                friction=t.get("friction", nonnegative, required=True),
                goal=t.get("goal", vector(2), required=True),
            )
        )
        t.done()
    world: WorldSpec | None = ctx.values["world"]
    if boxes and world is None:
        ts[0].fail("", f"box {ids[0]} needs a world to lie in: add [world] with its size = [w, h]")
    assert world is not None or not boxes
    followers: tuple[FollowerSpec, ...] = ctx.values["followers"]
    corners = [geometry.box_corners(b.position, b.size, b.heading) for b in boxes]
    # only bodies closer than the largest reach can touch: the pairs of a grid (O(n + pairs), not O(n^2))
    half = max((math.hypot(*b.size) / 2 for b in boxes), default=0.0)
    radius = max((f.robot.radius for f in followers), default=0.0)
    nb = len(boxes)
    centres = [b.position for b in boxes] + [f.pose[:2] for f in followers]
    robot_hit: dict[int, int] = {}
    box_hit: dict[int, int] = {}
    for i, j in geometry.close_pairs(centres, 2 * half + 2 * radius):
        a, k = (i, j) if i < nb else (j, i)  # a box a, and k another body (j < i)
        if a >= nb:
            continue  # two robots: read_world's business
        if k >= nb:
            f, b = followers[k - nb], boxes[a]
            if geometry.disc_overlaps_box(f.pose[:2], f.robot.radius, b.position, b.size, b.heading):
                robot_hit[a] = min(robot_hit.get(a, k - nb), k - nb)
        elif geometry.boxes_overlap(corners[max(a, k)], corners[min(a, k)]):
            box_hit[max(a, k)] = min(box_hit.get(max(a, k), min(a, k)), min(a, k))
    for i, (b, t) in enumerate(zip(boxes, ts, strict=True)):
        assert world is not None
        _inside(t, "position", f"box {b.id}", b.position, corners[i], world)
        if not geometry.inside_arena(b.goal, world.size):
            w, h = world.size
            t.fail("goal", f"the goal of box {b.id} lies outside the arena [0, {w:g}] x [0, {h:g}]")
        if i in robot_hit:
            t.fail("position", f"box {b.id} overlaps robot {followers[robot_hit[i]].id}")
        if i in box_hit:
            t.fail("position", f"box {b.id} overlaps box {boxes[box_hit[i]].id}")
    return {"boxes": tuple(boxes)}


def write_boxes(sc: Scenario) -> dict[str, Any]:
    """The ``[[boxes]]`` of ``sc`` (nothing without boxes)."""
    if not sc.boxes:
        return {}
    return {
        "boxes": [
            {
                "id": b.id,
                "size": list(b.size),
                "position": list(b.position),
                "heading": b.heading,
                "mass": b.mass,
                "friction": b.friction,
                "goal": list(b.goal),
            }
            for b in sc.boxes
        ]
    }


# ----------------------------------------------------------------------------- [transport]


def read_transport(t: Table | None, ctx: Context) -> Fields:
    """The ``[transport]`` table: how boxes are transported (only with ``[[boxes]]``)."""
    if t is None:
        return {"transport": TransportSpec()}
    if not ctx.values["boxes"]:
        t.fail("", "is only for scenarios with [[boxes]] (it sets how they are transported)")
    d = TransportSpec()
    return {
        "transport": TransportSpec(
            hold_back=t.get("hold_back", boolean, d.hold_back),
            hold_threshold=t.get("hold_threshold", positive, d.hold_threshold),
            deliver_tolerance=t.get("deliver_tolerance", positive, d.deliver_tolerance),
            hold_ramp=t.get("hold_ramp", positive, d.hold_ramp),
        )
    }


def write_transport(sc: Scenario) -> dict[str, Any]:
    """The ``[transport]`` table of ``sc`` (nothing without boxes)."""
    if not sc.boxes:
        return {}
    tr = sc.transport
    return {
        "transport": {
            "hold_back": tr.hold_back,
            "hold_threshold": tr.hold_threshold,
            "deliver_tolerance": tr.deliver_tolerance,
            "hold_ramp": tr.hold_ramp,
        }
    }


# ----------------------------------------------------------------------------- [swarm]


def read_swarm(t: Table | None, ctx: Context) -> Fields:
    """The ``[swarm]`` table (its lists were generated by :func:`.generate.expand`)."""
    return {"swarm": None if t is None else generate.read_swarm(t)}


def write_swarm(sc: Scenario) -> dict[str, Any]:
    """The ``[swarm]`` table of ``sc`` (nothing when it is not a swarm)."""
    return {} if sc.swarm is None else {"swarm": generate.swarm_dict(sc.swarm)}


def unless_generated(write: Callable[[Scenario], dict[str, Any]]) -> Callable[[Scenario], dict[str, Any]]:
    """A list writer that writes nothing for a swarm: its ``[swarm]`` generates the list."""

    def write_listed(sc: Scenario) -> dict[str, Any]:
        return {} if sc.swarm is not None else write(sc)

    return write_listed


# ----------------------------------------------------------------------------- [randomize]


def half_width(v: Any, k: str = "") -> float:
    """A half-width of a uniform perturbation, between 0 and 1e6 (SI units)."""
    x = number(v, k)
    if not 0 <= x <= 1e6:
        raise Bad(f"must be a half-width between 0 and 1e6 (SI units), got {x:g}")
    return x


def read_randomize(t: Table | None, ctx: Context) -> Fields:
    """The ``[randomize]`` table: half-widths of the random perturbations of the start."""
    if t is None:
        return {"randomize": RandomizeSpec()}
    spec = RandomizeSpec(
        pose=t.get("pose", vector(3, half_width), RandomizeSpec.pose),
        target_position=t.get("target_position", vector(2, half_width), RandomizeSpec.target_position),
    )
    if any(spec.target_position) and ctx.values["world"] is not None:
        t.fail("target_position", "is not available with a [world] (its targets move on a clock of their own)")
    return {"randomize": spec}


def write_randomize(sc: Scenario) -> dict[str, Any]:
    """The ``[randomize]`` table of ``sc`` (nothing when it perturbs nothing)."""
    r = sc.randomize
    return {"randomize": {"pose": list(r.pose), "target_position": list(r.target_position)}} if r.active else {}


# ----------------------------------------------------------------------------- [[obstacles]]


def read_obstacles(ts: list[Table], ctx: Context) -> Fields:
    """The ``[[obstacles]]``: circles, convex polygons and wall segments, clear of every robot's start.

    A robot's start is its body, the disc of its ``radius`` around its start
    pose's centre; touching is allowed (:data:`.geometry.TOUCH`).
    """
    unique_ids(ts, "obstacle")
    taken = set(ctx.ids["followers"]) | set(ctx.ids["targets"])
    out = []
    for t in ts:
        oid = t.data["id"]
        if oid in taken:
            t.fail("id", f"id {oid!r} is also a follower or target id")
        shape = t.get("shape", choice(OBSTACLE_SHAPES), required=True)
        keys = {"circle": ("center", "radius"), "polygon": ("vertices",), "wall": ("points",)}
        for other, ks in keys.items():
            for k in ks:
                if other != shape and k not in keys[shape] and t.has(k):
                    t.fail(k, f'is only for shape = "{other}", not {shape!r}')
        if shape == "circle":
            spec = ObstacleSpec(
                oid,
                shape,
                center=t.get("center", vector(2, bounded), required=True),
                radius=t.get("radius", bounded_positive, required=True),
            )
        elif shape == "polygon":
            vs = t.get("vertices", points, required=True)
            problem = geometry.convexity_problem(vs)
            if problem is not None:
                t.fail("vertices", f"polygon {oid} {problem}")
            spec = ObstacleSpec(oid, shape, vertices=vs)
        else:
            ps = t.get("points", points, required=True)
            if len(ps) != 2:
                t.fail("points", f"must hold the 2 ends [[x0, y0], [x1, y1]] of the wall, got {len(ps)} points")
            if ps[0] == ps[1]:
                t.fail("points", f"wall {oid} has both ends at [{ps[0][0]:g}, {ps[0][1]:g}] (degenerate)")
            spec = ObstacleSpec(oid, shape, points=ps)
        t.done()
        key = {"circle": "center", "polygon": "vertices", "wall": "points"}[shape]
        for f in ctx.values["followers"]:
            gap = obstacle_distance(spec, f.pose[:2]) - f.robot.radius
            if gap < -geometry.TOUCH:
                t.fail(
                    key,
                    f"obstacle {oid} overlaps robot {f.id} (its start body, radius {f.robot.radius:g} at "
                    f"[{f.pose[0]:g}, {f.pose[1]:g}], reaches {-gap:.3g} m into it)",
                )
        out.append(spec)
    return {"obstacles": tuple(out)}


def obstacle_distance(ob: ObstacleSpec, p: Any) -> float:
    """Signed distance from point ``p`` to the surface of ``ob`` (negative inside; a wall has no inside)."""
    if ob.shape == "circle":
        return float(((p[0] - ob.center[0]) ** 2 + (p[1] - ob.center[1]) ** 2) ** 0.5 - ob.radius)
    if ob.shape == "polygon":
        return geometry.point_polygon_distance(p, ob.vertices)
    return geometry.point_segment_distance(p, ob.points[0], ob.points[1])


def write_obstacles(sc: Scenario) -> dict[str, Any]:
    """The ``[[obstacles]]`` of ``sc`` (nothing without obstacles)."""
    out = []
    for o in sc.obstacles:
        d: dict[str, Any] = {"id": o.id, "shape": o.shape}
        if o.shape == "circle":
            d |= {"center": list(o.center), "radius": o.radius}
        elif o.shape == "polygon":
            d["vertices"] = [list(v) for v in o.vertices]
        else:
            d["points"] = [list(v) for v in o.points]
        out.append(d)
    return {"obstacles": out} if out else {}


# ----------------------------------------------------------------------------- [safety]

#: Largest ``margin`` and ``range`` (m).
SAFETY_MAX = 1e3


def _distance(v: Any, k: str = "") -> float:
    x = nonnegative(v) if k == "margin" else positive(v)
    if x > SAFETY_MAX:
        raise Bad(f"must be at most {SAFETY_MAX:g} m, got {x:g}")
    return x


def _gain(v: Any, k: str = "") -> float:
    x = nonnegative(v)
    if x > LIMIT_MAX:
        raise Bad(f"must be between 0 and 1e6, got {x:g}")
    return x


def read_safety(t: Table, ctx: Context) -> Fields:
    """The ``[safety]`` table: the avoidance method, its clearance, range and gains.

    With avoidance asked for (a method, or obstacles), robots whose start bodies
    overlap are refused: no filter can separate them.
    """
    method = t.get("method", choice(SAFETY_METHODS), "none")
    margin = t.get("margin", _distance, SafetySpec.margin)
    rng = t.get("range", _distance, SafetySpec.range)
    if rng <= margin:
        t.fail("range", f"must exceed margin ({margin:g} m), got {rng:g}")
    lengths = ("apf_range", "apf_distance")
    gains = tuple((k, t.get(k, _distance if k in lengths else _gain, d)) for k, d in SAFETY_GAINS.items())
    apf = dict(gains)
    if apf["apf_range"] > rng:
        t.fail("apf_range", f"must be at most range ({rng:g} m), got {apf['apf_range']:g}")
    if apf["apf_distance"] >= apf["apf_range"]:
        t.fail("apf_distance", f"must be less than apf_range ({apf['apf_range']:g} m), got {apf['apf_distance']:g}")
    if method != "none" or ctx.values["obstacles"]:
        followers: tuple[FollowerSpec, ...] = ctx.values["followers"]
        reach = 2 * max((f.robot.radius for f in followers), default=0.0)
        for i, j in geometry.close_pairs([f.pose[:2] for f in followers], reach):
            f, g = followers[i], followers[j]
            if geometry.discs_overlap(f.pose[:2], f.robot.radius, g.pose[:2], g.robot.radius):
                ctx.tables["followers"][i].fail(
                    "pose", f"robot {f.id} starts overlapping robot {g.id} (their bodies must start apart)"
                )
    return {"safety": SafetySpec(method, margin, rng, gains)}


def write_safety(sc: Scenario) -> dict[str, Any]:
    """The ``[safety]`` table of ``sc`` (nothing without avoidance: method ``"none"``, defaults)."""
    s = sc.safety
    if s == SafetySpec():
        return {}
    return {"safety": {"method": s.method, "margin": s.margin, "range": s.range} | dict(s.gains)}


# ----------------------------------------------------------------------------- [runtime]

#: Largest time (s) a ``[runtime]`` delay, timeout or latency may be.
RUNTIME_MAX_S = 3600.0
#: Largest tracker rate (Hz).
RUNTIME_MAX_RATE = 1e4


def _seconds(v: Any, k: str = "") -> float:
    x = nonnegative(v)
    if x > RUNTIME_MAX_S:
        raise Bad(f"must be at most {RUNTIME_MAX_S:g} s, got {x:g}")
    return x


def _prefix(v: Any, k: str = "") -> str:
    s = string(v)
    if not s or not all(part and ID.fullmatch(part) for part in s.split("/")):
        raise Bad(f"must be '/'-separated names of letters, digits, '_' or '-', got {shown(s)}")
    return s


def read_runtime(t: Table, ctx: Context) -> Fields:
    """The ``[runtime]`` table: prediction, the delay to tolerate, timeouts, the tracker, commands."""
    d = RuntimeSpec()
    predict = t.get("predict", boolean, d.predict)
    max_delay = t.get("max_delay", _seconds, None)
    stale = t.get("stale_timeout", _seconds, d.stale_timeout)
    if stale <= 0:
        t.fail("stale_timeout", f"must be positive, got {stale:g}")
    stop_after = t.get("stop_after", _seconds, d.stop_after)
    rate = t.get("tracker_rate", positive, d.tracker_rate)
    if rate > RUNTIME_MAX_RATE:
        t.fail("tracker_rate", f"must be at most {RUNTIME_MAX_RATE:g} Hz, got {rate:g}")
    noise = t.get("tracker_noise", _seconds, d.tracker_noise)  # m: bounded as the seconds are
    heading = t.get("tracker_heading_noise", _seconds, d.tracker_heading_noise)
    latency = t.get("tracker_latency", _seconds, d.tracker_latency)
    command = t.get("command", choice(RUNTIME_COMMANDS), d.command)
    prefix = t.get("key_prefix", _prefix, d.key_prefix)
    spec = RuntimeSpec(predict, max_delay, stale, stop_after, rate, noise, heading, latency, command, prefix)
    return {"runtime": spec}


def write_runtime(sc: Scenario) -> dict[str, Any]:
    """The ``[runtime]`` table of ``sc`` (nothing when every value is the default)."""
    r = sc.runtime
    if r == RuntimeSpec():
        return {}
    out = {k: getattr(r, k) for k in RuntimeSpec.__dataclass_fields__}
    if out["max_delay"] is None:
        del out["max_delay"]
    return {"runtime": out}


# ----------------------------------------------------------------------------- the registry

#: Every section, in the order they are read (a reader sees what the earlier ones
#: produced) and written.
SECTIONS: tuple[Section[Any], ...] = (
    root_section(ROOT_KEYS, read_root, write_root),
    table_section("controller", ("controller",), read_controller, write_controller),
    table_section("robot", ("robot",), read_robot, write_robot),
    table_section("divergence", ("divergence",), read_divergence, write_divergence),
    optional_table_section("swarm", ("swarm",), read_swarm, write_swarm),
    array_section("targets", ("targets",), read_targets, unless_generated(write_targets)),
    array_section("subgroups", ("subgroups",), read_subgroups, unless_generated(write_subgroups)),
    array_section("followers", ("followers",), read_followers, unless_generated(write_followers)),
    array_section("edges", ("edges",), read_edges, unless_generated(write_edges), required=False),
    optional_table_section("world", ("world",), read_world, write_world),
    array_section("boxes", ("boxes",), read_boxes, write_boxes, required=False, optional=True),
    optional_table_section("transport", ("transport",), read_transport, write_transport),
    optional_table_section("randomize", ("randomize",), read_randomize, write_randomize),
    array_section("obstacles", ("obstacles",), read_obstacles, write_obstacles, required=False, optional=True),
    table_section("safety", ("safety",), read_safety, write_safety, optional=True),
    table_section("runtime", ("runtime",), read_runtime, write_runtime, optional=True),
)
#: The arrays of tables, whose entries ``--set`` addresses by id or index.
LIST_TABLES = tuple(s.key for s in SECTIONS if s.kind == "array")


def from_dict(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate plain data (as parsed from TOML) into a :class:`~.spec.Scenario`.

    A ``[swarm]`` first generates its lists (:func:`.generate.expand`), and a
    cage formation its target, formation and followers (:func:`.cages.expand`).

    Parameters
    ----------
    data : Mapping
        The raw document.
    source : str, optional
        The file, for messages.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming the field at fault (unknown keys included).
    """
    data = cages.expand(generate.expand(data, source), source)
    top = Table(data, source, "")
    ctx = Context(source)
    for section in SECTIONS:
        section.run(top, ctx)
    ctx.close()
    top.done()
    sc = Scenario(**ctx.values, source=source)
    _check_log_size(top, sc)
    return sc


def log_samples(sc: Scenario) -> int:
    """Samples a run of ``sc`` logs: every ``log_every``-th step, step 0 and the last.

    Parameters
    ----------
    sc : Scenario
        The scenario.

    Returns
    -------
    int
        The length of every logged channel (as :class:`corral.sim.record.Recorder` sizes it).
    """
    steps, every = sc.steps, sc.log_every
    return steps // every + 1 + (steps % every != 0)


def log_bytes(sc: Scenario) -> int:
    """Bytes of the logs a run of ``sc`` keeps: every channel either engine logs, float64.

    ``t``; ``x`` (followers and targets, 4 each); ``u`` (2), ``xi`` (4) and ``ref``
    (4) per follower; ``pose`` (3) per follower of a unicycle; the safety filter's
    ``u_nominal`` (2), ``filter_active`` and ``infeasible`` (1 each) per follower
    when ``[safety]`` has a method; a ``[world]``'s ``boxes`` (3 per box) and
    ``contact_force`` and ``contact_force_peak`` (1 each per follower).  What the
    4 GiB guard of :func:`from_dict` checks, before anything is allocated.

    Parameters
    ----------
    sc : Scenario
        The scenario.

    Returns
    -------
    int
        The total ``nbytes`` of the logged arrays of one run (one copy).

    Examples
    --------
    >>> from corral.scenario import load
    >>> sc = load("rendezvous")
    >>> log_bytes(sc) == 8 * log_samples(sc) * (1 + 4 * (4 + 1) + 4 * (2 + 4 + 4 + 3))
    True
    """
    M, T = len(sc.followers), len(sc.targets)
    per_sample = 1 + 4 * (M + T) + (2 + 4 + 4) * M
    if sc.dynamics == "unicycle":
        per_sample += 3 * M
    if sc.safety.method != "none":
        per_sample += (2 + 1 + 1) * M
    if sc.world is not None:
        per_sample += 3 * len(sc.boxes) + 2 * M
    return 8 * log_samples(sc) * per_sample


def _check_log_size(top: Table, sc: Scenario) -> None:
    size = log_bytes(sc)
    if size > MAX_LOG_BYTES:
        top.fail(
            "log_every",
            f"{sc.log_every} keeps {log_samples(sc)} samples of every channel, about {size / 2**30:.1f} GiB of "
            f"logs (at most {MAX_LOG_BYTES / 2**30:.0f} GiB): raise log_every",
        )


def to_dict(sc: Scenario) -> dict[str, Any]:
    """Fully explicit plain data of a scenario (every default written out), in section order.

    What :func:`from_dict` reads back into the same scenario.

    Parameters
    ----------
    sc : Scenario
        The scenario.

    Returns
    -------
    dict
        Plain data (str, float, int, bool, lists and dicts), TOML-ready.
    """
    out: dict[str, Any] = {}
    for section in SECTIONS:
        out |= section.write(sc)
    return out


def scenario_fields() -> set[str]:
    """The Scenario fields the sections must produce between them (all but ``source``)."""
    return {f.name for f in fields(Scenario)} - {"source"}
