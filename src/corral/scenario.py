"""Scenario files: TOML in, typed and validated frozen objects out.

Every error is a :class:`~corral.errors.ScenarioError` naming the file, the field
(list entries by id, e.g. ``followers[R2].pose``) and what is wrong.  Unknown keys
are errors.  :func:`apply_overrides` implements ``--set KEY=VALUE`` on the raw
data before validation, and :meth:`Scenario.to_dict` gives the fully explicit form
that :func:`dump_toml` writes (reloading it reproduces the same scenario).
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .design import DEFAULT_C_SAFETY
from .errors import ScenarioError
from .law import LAWS

DYNAMICS = ("unicycle", "double-integrator")
MOTIONS = ("static", "constant-velocity", "waypoints")
SHAPES = ("circle", "polygon", "offsets", "none")
ROBOT_KEYS = (
    "radius",
    "head_offset",
    "mass",
    "inertia",
    "max_speed",
    "max_angular_speed",
    "max_force",
    "max_torque",
)
LIST_TABLES = ("targets", "subgroups", "followers", "edges")
#: Largest number of plant steps a scenario may ask for.
MAX_STEPS = 10**8
#: Largest size of the logged arrays (bytes); ``log_every`` bounds it.
MAX_LOG_BYTES = 4 * 2**30
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")

# ----------------------------------------------------------------------------- typed data


@dataclass(frozen=True)
class ControllerSpec:
    law: str = "continuous"
    c: float | None = None  #: None means "auto"
    c_safety: float = DEFAULT_C_SAFETY
    mu: float = 0.1
    kappa: float = 0.01
    Q: tuple[tuple[float, ...], ...] = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))
    R: tuple[tuple[float, ...], ...] = ((1.0, 0.0), (0.0, 1.0))


@dataclass(frozen=True)
class RobotSpec:
    """Physical parameters of one follower (SI units); ``None`` limits are off."""

    radius: float = 0.04
    head_offset: float = 0.03
    mass: float = 0.2
    inertia: float = 1.6e-4
    max_speed: float | None = None
    max_angular_speed: float | None = None
    max_force: float | None = None
    max_torque: float | None = None


@dataclass(frozen=True)
class TargetSpec:
    id: str
    position: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    motion: str = "static"
    waypoints: tuple[tuple[float, float], ...] = ()
    speed: float | None = None
    max_accel: float | None = None


@dataclass(frozen=True)
class FormationSpec:
    shape: str = "none"
    radius: float = 0.0
    angular_speed: float = 0.0
    rotation: float = 0.0
    offsets: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class SubgroupSpec:
    id: str
    targets: tuple[str, ...]
    formation: FormationSpec


@dataclass(frozen=True)
class FollowerSpec:
    id: str
    subgroup: str
    pose: tuple[float, float, float]
    robot: RobotSpec


@dataclass(frozen=True)
class EdgeSpec:
    source: str
    sink: str
    weight: float


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.  ``source`` is where it came from (for messages)."""

    name: str
    duration: float
    dt: float
    dynamics: str
    controller: ControllerSpec
    robot: RobotSpec
    targets: tuple[TargetSpec, ...]
    subgroups: tuple[SubgroupSpec, ...]
    followers: tuple[FollowerSpec, ...]
    edges: tuple[EdgeSpec, ...]
    control_rate: float
    description: str = ""
    seed: int = 0
    log_every: int = 1
    tolerance: float = 0.01
    source: str = "<scenario>"

    @property
    def steps(self) -> int:
        """Number of plant steps, ``round(duration / dt)``."""
        return max(1, round(self.duration / self.dt))

    @property
    def hold(self) -> int:
        """Plant steps per control update, ``1 / (control_rate dt)``."""
        return round(1.0 / (self.control_rate * self.dt))

    def to_dict(self) -> dict[str, Any]:
        """Fully explicit plain data (every default written out), TOML-ready."""
        c = self.controller
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "duration": self.duration,
            "dt": self.dt,
            "control_rate": self.control_rate,
            "dynamics": self.dynamics,
            "seed": self.seed,
            "log_every": self.log_every,
            "tolerance": self.tolerance,
            "controller": {
                "law": c.law,
                "c": "auto" if c.c is None else c.c,
                "c_safety": c.c_safety,
                "mu": c.mu,
                "kappa": c.kappa,
                "Q": [list(r) for r in c.Q],
                "R": [list(r) for r in c.R],
            },
            "robot": _robot_dict(self.robot),
            "targets": [],
            "subgroups": [],
            "followers": [],
            "edges": [{"from": e.source, "to": e.sink, "weight": e.weight} for e in self.edges],
        }
        for t in self.targets:
            td: dict[str, Any] = {
                "id": t.id,
                "position": list(t.position),
                "velocity": list(t.velocity),
                "motion": t.motion,
            }
            if t.motion == "waypoints":
                td |= {
                    "waypoints": [list(w) for w in t.waypoints],
                    "speed": t.speed,
                    "max_accel": t.max_accel,
                }
            out["targets"].append(td)
        for g in self.subgroups:
            f = g.formation
            fd: dict[str, Any] = {"shape": f.shape}
            if f.shape in ("circle", "polygon"):
                fd |= {"radius": f.radius, "angular_speed": f.angular_speed, "rotation": f.rotation}
            elif f.shape == "offsets":
                fd["offsets"] = [list(o) for o in f.offsets]
            out["subgroups"].append({"id": g.id, "targets": list(g.targets), "formation": fd})
        for fo in self.followers:
            d: dict[str, Any] = {"id": fo.id, "subgroup": fo.subgroup, "pose": list(fo.pose)}
            mine, base = _robot_dict(fo.robot), _robot_dict(self.robot)
            d |= {k: v for k, v in mine.items() if base.get(k) != v}
            out["followers"].append(d)
        return out


def _robot_dict(r: RobotSpec) -> dict[str, Any]:
    return {k: getattr(r, k) for k in ROBOT_KEYS if getattr(r, k) is not None}


# ----------------------------------------------------------------------------- reading


class _Table:
    """A mapping being validated: typed getters that name the field on error,
    and :meth:`done` that rejects whatever key nobody asked for."""

    def __init__(self, data: Any, source: str, path: str) -> None:
        self.source, self.path = source, path
        if not isinstance(data, Mapping):
            self.fail("", f"must be a table, got {_kind(data)}")
        self.data: Mapping[str, Any] = data
        self.used: set[str] = set()

    def field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, problem: str) -> None:
        raise ScenarioError(self.source, self.field(key) if key else self.path, problem)

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, conv: Callable[[Any, str], Any], default: Any = ..., required: bool = False) -> Any:
        self.used.add(key)
        if key not in self.data:
            if required or default is ...:
                self.fail(key, "missing required key")
            return default
        try:
            return conv(self.data[key], key)
        except _Bad as e:
            self.fail(key, str(e))

    def table(self, key: str, default: Any = None) -> _Table:
        self.used.add(key)
        return _Table(self.data.get(key, {} if default is None else default), self.source, self.field(key))

    def done(self) -> None:
        extra = [k for k in self.data if k not in self.used]
        if extra:
            self.fail(extra[0], "unknown key")


class _Bad(Exception):
    pass


def _kind(v: Any) -> str:
    return {bool: "a boolean", str: "a string", list: "an array", dict: "a table"}.get(
        type(v), "a number" if isinstance(v, int | float) else type(v).__name__
    )


def _num(v: Any, _: str = "") -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _Bad(f"must be a number, got {_kind(v)}")
    if not math.isfinite(v):
        raise _Bad(f"must be finite, got {v}")
    return float(v)


def _pos(v: Any, k: str = "") -> float:
    x = _num(v)
    if x <= 0:
        raise _Bad(f"must be positive, got {x:g}")
    return x


def _nonneg(v: Any, k: str = "") -> float:
    x = _num(v)
    if x < 0:
        raise _Bad(f"must be non-negative, got {x:g}")
    return x


def _int(v: Any, _: str = "") -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _Bad(f"must be an integer, got {_kind(v)}")
    return int(v)


def _posint(v: Any, k: str = "") -> int:
    x = _int(v)
    if x < 1:
        raise _Bad(f"must be a positive integer, got {x}")
    return x


def _str(v: Any, _: str = "") -> str:
    if not isinstance(v, str):
        raise _Bad(f"must be a string, got {_kind(v)}")
    return v


def _ident(v: Any, k: str = "") -> str:
    s = _str(v)
    if not s.strip():
        raise _Bad("must not be empty")
    return s


def _name(v: Any, k: str = "") -> str:
    s = _str(v)
    if not _NAME.fullmatch(s):
        raise _Bad(f"must be letters, digits, '.', '_' or '-' (it names the output folder), got {s!r}")
    return s


def _choice(options: Sequence[str]) -> Callable[[Any, str], str]:
    def conv(v: Any, k: str = "") -> str:
        s = _str(v)
        if s not in options:
            raise _Bad(f"must be one of {', '.join(repr(o) for o in options)}, got {s!r}")
        return s

    return conv


def _vec(n: int, elem: Callable[[Any, str], float] = _num) -> Callable[[Any, str], tuple[float, ...]]:
    def conv(v: Any, k: str = "") -> tuple[float, ...]:
        if not isinstance(v, list) or len(v) != n:
            raise _Bad(
                f"must be an array of {n} numbers, got {_kind(v) if not isinstance(v, list) else f'{len(v)} entries'}"
            )
        try:
            return tuple(elem(x, k) for x in v)
        except _Bad as e:
            raise _Bad(f"every entry {e}") from None

    return conv


def _points(v: Any, k: str = "") -> tuple[tuple[float, float], ...]:
    if not isinstance(v, list):
        raise _Bad(f"must be an array of [x, y] points, got {_kind(v)}")
    try:
        return tuple(_vec(2)(p, k) for p in v)  # type: ignore[misc]
    except _Bad as e:
        raise _Bad(f"every point {e}") from None


def _str_list(v: Any, k: str = "") -> tuple[str, ...]:
    if not isinstance(v, list):
        raise _Bad(f"must be an array of ids, got {_kind(v)}")
    try:
        return tuple(_ident(x) for x in v)
    except _Bad as e:
        raise _Bad(f"every entry {e}") from None


def _spd(n: int) -> Callable[[Any, str], tuple[tuple[float, ...], ...]]:
    def conv(v: Any, k: str = "") -> tuple[tuple[float, ...], ...]:
        if isinstance(v, list) and len(v) == n and all(not isinstance(x, list) for x in v):
            d = _vec(n)(v, k)
            m = np.diag(d)
        elif isinstance(v, list) and len(v) == n:
            m = np.array([_vec(n)(r, k) for r in v])
        else:
            raise _Bad(f"must be {n} diagonal entries or an {n}x{n} array")
        if not np.allclose(m, m.T, rtol=0, atol=1e-12 * max(1.0, np.abs(m).max())):
            raise _Bad("must be symmetric")
        if np.linalg.eigvalsh(m).min() <= 0:
            raise _Bad("must be positive definite")
        return tuple(tuple(float(x) for x in r) for r in m)

    return conv


def _c(v: Any, k: str = "") -> float | None:
    if v == "auto":
        return None
    if isinstance(v, str):
        raise _Bad(f'must be a positive number or "auto", got {v!r}')
    return _pos(v)


def _entries(top: _Table, key: str, required: bool = True) -> list[_Table]:
    top.used.add(key)
    raw = top.data.get(key)
    if raw is None:
        if required:
            top.fail(key, "missing: at least one entry is needed")
        return []
    if not isinstance(raw, list):
        top.fail(key, f"must be an array of tables ([[{key}]]), got {_kind(raw)}")
    out = []
    for i, item in enumerate(raw):
        ident = item.get("id") if isinstance(item, Mapping) else None
        label = f"{key}[{ident}]" if isinstance(ident, str) and ident else f"{key}[{i}]"
        out.append(_Table(item, top.source, label))
    return out


def _robot(t: _Table, base: RobotSpec, only_present: bool) -> RobotSpec:
    vals: dict[str, Any] = {}
    for k in ROBOT_KEYS:
        if only_present and not t.has(k):
            t.used.add(k)
            continue
        vals[k] = t.get(k, _pos, getattr(base, k))
    return replace(base, **vals)


def _unique(tables: Iterable[_Table], what: str) -> list[str]:
    seen: list[str] = []
    for t in tables:
        i = t.get("id", _ident, required=True)
        if i in seen:
            t.fail("id", f"duplicate {what} id {i!r}")
        seen.append(i)
    return seen


def from_dict(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate plain data (as parsed from TOML) into a :class:`Scenario`."""
    top = _Table(data, source, "")
    name = top.get("name", _name, required=True)
    description = top.get("description", _str, "")
    duration = top.get("duration", _pos, required=True)
    dt = top.get("dt", _pos, required=True)
    if dt > duration:
        top.fail("dt", f"must not exceed duration ({duration:g} s), got {dt:g}")
    n_steps = duration / dt
    if n_steps > MAX_STEPS:
        top.fail("dt", f"gives {n_steps:.3g} steps over duration {duration:g} s; at most {MAX_STEPS:.0e} are allowed")
    if abs(n_steps - round(n_steps)) > 1e-6 * max(1.0, n_steps):
        top.fail("duration", f"must be a whole number of steps dt = {dt:g} s, got {n_steps:.6g} steps")
    control_rate = top.get("control_rate", _pos, 1.0 / dt)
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
    dynamics = top.get("dynamics", _choice(DYNAMICS), required=True)
    seed = top.get("seed", _int, 0)
    log_every = top.get("log_every", _posint, 1)
    tolerance = top.get("tolerance", _pos, 0.01)

    ct = top.table("controller")
    law = ct.get("law", _choice(LAWS), "continuous")
    controller = ControllerSpec(
        law=law,
        c=ct.get("c", _c, None),
        c_safety=ct.get("c_safety", _pos, DEFAULT_C_SAFETY),
        mu=ct.get("mu", _nonneg, 0.1),
        kappa=ct.get("kappa", _pos if law == "continuous" else _nonneg, 0.01),
        Q=ct.get("Q", _spd(4), ControllerSpec.Q),
        R=ct.get("R", _spd(2), ControllerSpec.R),
    )
    ct.done()

    rt = top.table("robot")
    robot = _robot(rt, RobotSpec(), only_present=False)
    rt.done()

    # targets
    ttabs = _entries(top, "targets")
    target_ids = _unique(ttabs, "target")
    targets = []
    for t in ttabs:
        motion = t.get("motion", _choice(MOTIONS), "static")
        pos = t.get("position", _vec(2), required=True)
        vel = t.get("velocity", _vec(2), (0.0, 0.0))
        if motion == "static" and any(vel):
            t.fail("velocity", 'must be [0, 0] for motion = "static" (use "constant-velocity")')
        wps: tuple[tuple[float, float], ...] = ()
        speed = max_accel = None
        if motion == "waypoints":
            wps = t.get("waypoints", _points, required=True)
            if not wps:
                t.fail("waypoints", "must hold at least one [x, y] point")
            speed = t.get("speed", _pos, required=True)
            max_accel = t.get("max_accel", _pos, required=True)
            if any(vel):
                t.fail("velocity", 'must be [0, 0] for motion = "waypoints" (moves start at rest)')
        else:
            for k in ("waypoints", "speed", "max_accel"):
                if t.has(k):
                    t.fail(k, f'is only for motion = "waypoints", not {motion!r}')
        t.done()
        targets.append(TargetSpec(t.data["id"], pos, vel, motion, wps, speed, max_accel))

    # subgroups
    gtabs = _entries(top, "subgroups")
    group_ids = _unique(gtabs, "subgroup")
    owner: dict[str, str] = {}
    raw_groups = []
    for g in gtabs:
        tg = g.get("targets", _str_list, required=True)
        for n_seen, tid in enumerate(tg):
            if tid not in target_ids:
                g.fail("targets", f"unknown target id {tid!r}")
            if tid in owner:
                g.fail("targets", f"target {tid!r} already belongs to subgroup {owner[tid]!r}")
            if tid in tg[:n_seen]:
                g.fail("targets", f"target {tid!r} listed twice")
            owner[tid] = g.data["id"]
        ft = g.table("formation", {"shape": "none"})
        raw_groups.append((g, tg, ft))
    for t, tid in zip(ttabs, target_ids, strict=True):
        if tid not in owner:
            t.fail("id", f"target {tid!r} belongs to no subgroup (list it in one subgroup's targets)")

    # followers
    ftabs = _entries(top, "followers")
    follower_ids = _unique(ftabs, "follower")
    for fid in follower_ids:
        if fid in target_ids:
            ftabs[follower_ids.index(fid)].fail("id", f"id {fid!r} is also a target id")
    followers = []
    for f in ftabs:
        sg = f.get("subgroup", _ident, required=True)
        if sg not in group_ids:
            f.fail("subgroup", f"unknown subgroup id {sg!r}")
        pose = f.get("pose", _vec(3), required=True)
        rob = _robot(f, robot, only_present=True)
        f.get("id", _ident)
        f.done()
        followers.append(FollowerSpec(f.data["id"], sg, pose, rob))

    subgroups = []
    for g, tg, ft in raw_groups:
        n = sum(1 for fo in followers if fo.subgroup == g.data["id"])
        if n == 0:
            g.fail("id", f"subgroup {g.data['id']!r} has no follower")
        subgroups.append(SubgroupSpec(g.data["id"], tg, _formation(ft, n)))
        g.done()

    # edges
    etabs = _entries(top, "edges", required=False)
    nodes = set(follower_ids) | set(target_ids)
    edges: list[EdgeSpec] = []
    seen: set[tuple[str, str]] = set()
    for e in etabs:
        a = e.get("from", _ident, required=True)
        b = e.get("to", _ident, required=True)
        w = e.get("weight", _num, 1.0)
        for k, v in (("from", a), ("to", b)):
            if v not in nodes:
                e.fail(k, f"unknown node id {v!r}")
        if w == 0:
            e.fail("weight", "must be non-zero (leave the edge out instead)")
        if (a, b) in seen:
            e.fail("from", f"duplicate edge {a} -> {b}")
        seen.add((a, b))
        e.done()
        edges.append(EdgeSpec(a, b, w))
    top.done()
    n_logged = round(n_steps) // log_every + 2
    log_bytes = 8 * n_logged * (4 * (len(followers) + len(targets)) + 13 * len(followers))
    if log_bytes > MAX_LOG_BYTES:
        top.fail(
            "log_every",
            f"{log_every} keeps {n_logged} samples, about {log_bytes / 2**30:.1f} GiB of logs "
            f"(at most {MAX_LOG_BYTES / 2**30:.0f} GiB): raise log_every",
        )

    return Scenario(
        name=name,
        description=description,
        duration=duration,
        dt=dt,
        control_rate=control_rate,
        dynamics=dynamics,
        seed=seed,
        log_every=log_every,
        tolerance=tolerance,
        controller=controller,
        robot=robot,
        targets=tuple(targets),
        subgroups=tuple(subgroups),
        followers=tuple(followers),
        edges=tuple(edges),
        source=source,
    )


def _formation(t: _Table, n: int) -> FormationSpec:
    shape = t.get("shape", _choice(SHAPES), required=True)
    if shape == "circle":
        spec = FormationSpec(
            shape,
            radius=t.get("radius", _pos, required=True),
            angular_speed=t.get("angular_speed", _num, required=True),
            rotation=t.get("rotation", _num, 0.0),
        )
    elif shape == "polygon":
        spec = FormationSpec(
            shape,
            radius=t.get("radius", _pos, required=True),
            angular_speed=t.get("angular_speed", _num, 0.0),
            rotation=t.get("rotation", _num, 0.0),
        )
    elif shape == "offsets":
        offs = t.get("offsets", _points, required=True)
        if len(offs) != n:
            t.fail("offsets", f"must hold one [dx, dy] per follower of the subgroup ({n}), got {len(offs)}")
        spec = FormationSpec(shape, offsets=offs)
    else:
        spec = FormationSpec("none")
    t.done()
    return spec


# ----------------------------------------------------------------------------- files


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in :mod:`corral.scenarios`."""
    root = resources.files("corral.scenarios")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str | Path) -> Path:
    """A path to an existing file, or the path of a built-in scenario by name."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    name = str(name_or_path)
    if name in builtin_names():
        return Path(str(resources.files("corral.scenarios").joinpath(f"{name}.toml")))
    raise ScenarioError(name, "", f"no such file or built-in scenario (built-ins: {', '.join(builtin_names())})")


def read_raw(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; errors name the file."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as e:
        raise ScenarioError(str(p), "", f"cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ScenarioError(str(p), "", "not UTF-8 text") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(str(p), "", f"not valid TOML: {e}") from None


def load(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a scenario file (or built-in name), apply ``--set`` overrides, validate."""
    path = resolve(name_or_path)
    raw = read_raw(path)
    src = str(name_or_path) if not Path(name_or_path).is_file() else str(path)
    apply_overrides(raw, overrides, src)
    return from_dict(raw, src)


def loads(text: str, source: str = "<string>") -> Scenario:
    """Validate a scenario given as TOML text; ``source`` names it in messages."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "", f"not valid TOML: {e}") from None
    return from_dict(raw, source)


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict[str, Any], overrides: Sequence[str], source: str) -> None:
    """Apply ``KEY=VALUE`` strings in place.  Keys are dotted; entries of the list
    tables (targets, subgroups, followers, edges) are addressed by id or by index
    (``followers.R1.pose=[0,0,0]``, ``edges.0.weight=2``).  Values are TOML values;
    anything that does not parse as one is taken as a string (``dynamics=unicycle``)."""
    for item in overrides:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(source, key or item, "override must look like KEY=VALUE")
        parts = key.split(".")
        if not all(parts):
            raise ScenarioError(source, key, "override key has an empty part")
        node: Any = raw
        where: list[str] = []
        for i, part in enumerate(parts[:-1]):
            where.append(part)
            if isinstance(node, list):
                node = _entry(node, part, ".".join(where[:-1]), source, key)
                continue
            if not isinstance(node, dict):
                raise ScenarioError(source, key, f"{'.'.join(where[:-1])} is not a table")
            if part not in node:
                if part in LIST_TABLES and i == 0:
                    raise ScenarioError(source, key, f"the scenario has no {part}")
                node[part] = {}
            node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            if node and not isinstance(node[0], dict):
                raise ScenarioError(source, key, f"{'.'.join(parts[:-1])} is an array: set it whole, e.g. [x, y]")
            raise ScenarioError(source, key, "address a field of one entry, e.g. followers.R1.pose")
        if not isinstance(node, dict):
            raise ScenarioError(source, key, f"{'.'.join(parts[:-1])} is not a table")
        node[last] = _parse_value(value.strip())


def _entry(items: list[Any], label: str, table: str, source: str, key: str) -> Any:
    for it in items:
        if isinstance(it, dict) and it.get("id") == label:
            return it
    if label.isdigit() and int(label) < len(items):
        return items[int(label)]
    raise ScenarioError(source, key, f"{table} has no entry with id {label!r}")


def dump_toml(scenario: Scenario) -> str:
    """The fully explicit TOML text of a scenario."""
    return tomli_w.dumps(scenario.to_dict())
