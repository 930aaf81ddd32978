"""Reading and writing cannot drift apart: load -> dump -> load gives the same
scenario, for every built-in and for generated scenarios that use every section
and every optional key; the dump is a fixed point; every registered section is
written, read back and generated; the dump reads like the built-in files."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import corral
from corral.scenario import (
    DYNAMICS,
    FEEDFORWARDS,
    LAW_NAMES,
    LIST_TABLES,
    MOTIONS,
    OBSTACLE_SHAPES,
    ROBOT_KEYS,
    RUNTIME_COMMANDS,
    SAFETY_GAINS,
    SAFETY_METHODS,
    SECTIONS,
    SHAPES,
    Scenario,
    SwarmSpec,
    builtin_names,
    dump_toml,
    from_dict,
    load,
    loads,
    to_dict,
)
from corral.scenario.dump import string
from corral.scenario.generate import GENERATED
from corral.scenario.sections import scenario_fields
from corral.scenario.topology import TOPOLOGIES

LONE_NUMBER = re.compile(r"\s*[-+]?[0-9.eE+-]+,?\s*")
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def assert_round_trip(sc: Scenario, origin: str | None = None) -> str:
    """``loads(dump_toml(sc)) == sc`` (but ``source``), section by section, and the
    dump of the reloaded scenario is the same text.  Returns the dump."""
    text = dump_toml(sc, origin)
    back = loads(text, "<dumped>")
    assert back.source == "<dumped>"
    for section in SECTIONS:
        for name in section.produces:
            assert getattr(back, name) == getattr(sc, name), f"section {section.key or '(top)'}: {name} changed"
    assert dataclasses.replace(back, source=sc.source) == sc
    assert dump_toml(back, origin) == text
    assert tomllib.loads(text) == to_dict(sc)  # the emitter writes exactly the writers' data
    assert not [ln for ln in text.splitlines() if LONE_NUMBER.fullmatch(ln)], "a number on its own line"
    return text


# ----------------------------------------------------------------------------- built-ins


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_round_trip(name: str) -> None:
    assert_round_trip(load(name), name)
    assert_round_trip(load(name))


# ----------------------------------------------------------------------------- generated scenarios

ODD_TEXT = st.sampled_from(
    [
        'say "hi"',
        "back\\slash \\n not a newline",
        "tab\tnew\nline\rcr",
        "\x00\x01\x1f\x7f control",
        "é ü 漢字 🙂 μ = 0.1",
        "zero\u200bwidth\u2028sep",
        "'single' and \"double\"",
        "# not a comment",
        "[not] = a table",
    ]
)
TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
#: A description is one line of printable text (quotes, backslashes and any script welcome).
LINE = st.one_of(TEXT.filter(str.isprintable), ODD_TEXT.filter(str.isprintable))
#: Ids are letters, digits, '_' and '-' (at most 64).
ID = st.one_of(st.from_regex(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,11}", fullmatch=True), st.just("x" * 64))
#: Coordinates, angles, velocities and weights are within +-1e6.
FLOAT = st.floats(-1e6, 1e6, allow_nan=False, width=64)
#: Sizes, masses, speeds and limits are within [1e-9, 1e6].
SIZE = st.one_of(st.floats(1e-9, 1e6), st.sampled_from([0.04, 0.03, 0.2, 1.6e-4, 0.1, 1e-9, 1e6]))
SMALL = st.floats(-10.0, 10.0, allow_nan=False)
POSITIVE = st.one_of(
    st.floats(min_value=0.0, exclude_min=True, allow_infinity=False),
    st.sampled_from([0.04, 0.03, 0.2, 1.6e-4, 0.1, 1e-300, 5e-324, 1e300]),
)
NONNEG = st.one_of(st.just(0.0), POSITIVE)
NONZERO = FLOAT.filter(lambda w: w != 0)
#: Within the design's conditioning limits (README, Decisions): kappa within [1e-9, 1e6]
#: (or 0 for the discontinuous law), mu within [0, 1e6], |weight| within [1e-3, 1e3] (so
#: the largest is at most 1e6 times the smallest), Q and R diagonals within [1e-3, 1e3].
KAPPA = st.one_of(st.floats(1e-9, 1e6), st.sampled_from([0.01, 1e-9, 1e6]))
MU = st.one_of(st.just(0.0), st.floats(0.0, 1e6), st.sampled_from([0.1, 1e6]))
WEIGHT = st.builds(lambda m, s: m * s, st.floats(1e-3, 1e3), st.sampled_from([1.0, -1.0]))


def maybe(draw: st.DrawFn, full: bool, out: dict[str, Any], key: str, strategy: st.SearchStrategy[Any]) -> None:
    """Set ``out[key]`` to a drawn value, or leave the key out (the default applies);
    ``full``: always set it."""
    if full or draw(st.booleans()):
        out[key] = draw(strategy)


def point(n: int, elem: st.SearchStrategy[float] = FLOAT) -> st.SearchStrategy[list[float]]:
    return st.lists(elem, min_size=n, max_size=n)


@st.composite
def spd(draw: st.DrawFn, n: int) -> list[Any]:
    """A symmetric positive definite matrix as its diagonal or as its rows
    (strictly diagonally dominant, exactly symmetric)."""
    if draw(st.booleans()):
        return draw(point(n, st.floats(1e-3, 1e3)))
    m = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i):
            m[i][j] = m[j][i] = draw(SMALL)
    for i in range(n):
        m[i][i] = sum(abs(x) for x in m[i]) + draw(st.floats(0.1, 10.0))
    return m


@st.composite
def controllers(draw: st.DrawFn, full: bool) -> dict[str, Any]:
    c: dict[str, Any] = {}
    maybe(draw, full, c, "law", st.sampled_from(LAW_NAMES))
    maybe(draw, full, c, "c", st.one_of(st.just("auto"), POSITIVE))
    maybe(draw, full, c, "c_safety", POSITIVE)
    maybe(draw, full, c, "mu", MU)
    maybe(draw, full, c, "kappa", st.one_of(st.just(0.0), KAPPA) if c.get("law") == "discontinuous" else KAPPA)
    maybe(draw, full, c, "Q", spd(4))
    maybe(draw, full, c, "R", spd(2))
    maybe(draw, full, c, "feedforward", st.sampled_from(FEEDFORWARDS))
    return c


@st.composite
def robots(draw: st.DrawFn, full: bool) -> dict[str, Any]:
    r: dict[str, Any] = {}
    for k in ROBOT_KEYS:
        maybe(draw, full, r, k, SIZE)
    return r


@st.composite
def divergences(draw: st.DrawFn, full: bool) -> dict[str, Any]:
    d: dict[str, Any] = {}
    maybe(draw, full, d, "growth", st.floats(1.5, 1e6))
    maybe(draw, full, d, "min_error", POSITIVE)
    return d


@st.composite
def randomizes(draw: st.DrawFn, full: bool, targets: bool = True) -> dict[str, Any]:
    """A ``[randomize]`` table (``targets``: with target positions, which a world refuses)."""
    r: dict[str, Any] = {}
    maybe(draw, full, r, "pose", point(3, st.floats(0.0, 10.0)))
    if targets:
        maybe(draw, full, r, "target_position", point(2, st.floats(0.0, 10.0)))
    return r


@st.composite
def targets(draw: st.DrawFn, tid: str, full: bool) -> dict[str, Any]:
    t: dict[str, Any] = {"id": tid, "position": draw(point(2))}
    motion = draw(st.sampled_from((None, *MOTIONS)))
    if motion is not None:
        t["motion"] = motion
    if motion == "constant-velocity":
        maybe(draw, full, t, "velocity", point(2))
    else:
        maybe(draw, full, t, "velocity", st.sampled_from([[0.0, 0.0], [-0.0, 0]]))
    if motion == "waypoints":
        t["waypoints"] = draw(st.lists(point(2), min_size=1, max_size=3))
        t["speed"] = draw(SIZE)
        t["max_accel"] = draw(SIZE)
    if motion == "circle":  # its position is derived: none, or the derived one
        del t["position"]
        half = st.floats(-5e5, 5e5, allow_nan=False)  # the derived position stays within +-1e6
        t |= {"center": draw(point(2, half)), "radius": draw(st.floats(1e-9, 5e5)), "angular_speed": draw(FLOAT)}
        maybe(draw, full, t, "phase", SMALL)
        if draw(st.booleans()):
            ph = t.get("phase", 0.0)
            t["position"] = [t["center"][0] + t["radius"] * np.cos(ph), t["center"][1] + t["radius"] * np.sin(ph)]
    if motion == "lissajous":
        t |= {"amplitude": draw(point(2, SIZE)), "frequency": draw(point(2, FLOAT))}
        maybe(draw, full, t, "phase", point(2, SMALL))
    if motion == "spline":  # its position is the first waypoint: none, or that one
        del t["position"]
        closed = draw(st.booleans())
        grid = st.tuples(st.integers(-1000, 1000), st.integers(-1000, 1000))  # distinct points 1e-9 m apart or more
        scale = draw(st.sampled_from([1e-3, 0.1, 1.0, 37.5]))
        cells = draw(st.lists(grid, min_size=3 if closed else 2, max_size=5, unique=True))
        pts = [[i * scale, j * scale] for i, j in cells]
        t |= {"waypoints": pts, "speed": draw(SIZE)}
        if closed or draw(st.booleans()):
            t["closed"] = closed
        if draw(st.booleans()):
            t["position"] = list(pts[0])
    return t


@st.composite
def formations(draw: st.DrawFn, n: int, full: bool) -> dict[str, Any]:
    shape = draw(st.sampled_from(SHAPES))
    f: dict[str, Any] = {"shape": shape}
    if shape == "circle":
        f |= {"radius": draw(SIZE), "angular_speed": draw(FLOAT)}
        maybe(draw, full, f, "rotation", FLOAT)
    elif shape == "polygon":
        f["radius"] = draw(SIZE)
        maybe(draw, full, f, "angular_speed", FLOAT)
        maybe(draw, full, f, "rotation", FLOAT)
    elif shape == "offsets":
        f["offsets"] = draw(st.lists(point(2), min_size=n, max_size=n))
    return f


@st.composite
def worlds(draw: st.DrawFn, raw: dict[str, Any], full: bool) -> None:
    """Add a ``[world]`` to ``raw`` (and maybe ``[[boxes]]`` and ``[transport]``), laid
    out so that the load-time checks pass: the followers in a row at y = 1 (radius at
    most 0.5 m, 2 m apart), the boxes in a row at y = 3, all inside the arena."""
    followers = raw["followers"]
    width = 2.0 * len(followers) + 2.0
    raw["dynamics"] = "unicycle"
    for i, f in enumerate(followers):
        f["pose"] = [1.0 + 2.0 * i, 1.0, draw(SMALL)]
        f["radius"] = draw(st.floats(0.01, 0.5))
    w: dict[str, Any] = {"size": [width, 4.0]}
    maybe(draw, full, w, "walls", st.booleans())
    maybe(draw, full, w, "substep", st.floats(1e-4, 0.1))
    maybe(draw, full, w, "contact_friction", st.floats(0.0, 2.0))
    raw["world"] = w
    n_boxes = draw(st.integers(1 if full else 0, 2))
    if not n_boxes:
        return
    ids = draw(st.lists(ID, min_size=n_boxes, max_size=n_boxes, unique=True))
    raw["boxes"] = []
    for j, bid in enumerate(ids):
        b: dict[str, Any] = {
            "id": bid,
            "size": draw(point(2, st.floats(0.01, 0.8))),
            "position": [1.0 + 2.0 * j, 3.0],
            "mass": draw(st.floats(1e-3, 100.0)),
            "friction": draw(st.floats(0.0, 2.0)),
            "goal": [draw(st.floats(0.0, width)), draw(st.floats(0.0, 4.0))],
        }
        maybe(draw, full, b, "heading", SMALL)
        raw["boxes"].append(b)
    if full or draw(st.booleans()):
        tr: dict[str, Any] = {}
        maybe(draw, full, tr, "hold_back", st.booleans())
        maybe(draw, full, tr, "hold_threshold", st.floats(1e-3, 1.0))
        maybe(draw, full, tr, "deliver_tolerance", st.floats(1e-3, 1.0))
        maybe(draw, full, tr, "hold_ramp", st.floats(1e-2, 10.0))
        raw["transport"] = tr


@st.composite
def avoidance(draw: st.DrawFn, raw: dict[str, Any], full: bool) -> None:
    """Add ``[[obstacles]]`` and a ``[safety]`` to ``raw``, laid out so that the load-time
    checks pass: the followers in a row at y = 1 (radius at most 0.5 m, 2 m apart, as in a
    world), the obstacles beyond y = 3, clear of them."""
    for i, f in enumerate(raw["followers"]):
        f["pose"] = [1.0 + 2.0 * i, 1.0, draw(SMALL)]
        f["radius"] = draw(st.floats(0.01, 0.5))
    n = draw(st.integers(1 if full else 0, 3))
    ids = draw(st.lists(ID, min_size=n, max_size=n, unique=True).filter(lambda xs: not set(xs) & all_ids(raw)))
    obstacles = []
    for j, oid in enumerate(ids):
        x0 = 2.0 * j
        shape = draw(st.sampled_from(OBSTACLE_SHAPES))
        o: dict[str, Any] = {"id": oid, "shape": shape}
        if shape == "circle":
            o |= {"center": [x0, 4.0], "radius": draw(st.floats(1e-3, 0.9))}
        elif shape == "polygon":  # a regular polygon, either orientation
            k, r, a0 = draw(st.integers(3, 7)), draw(st.floats(0.01, 0.9)), draw(SMALL)
            turn = draw(st.sampled_from([1.0, -1.0]))
            o["vertices"] = [
                [x0 + r * np.cos(a0 + turn * 2 * np.pi * i / k), 4.0 + r * np.sin(a0 + turn * 2 * np.pi * i / k)]
                for i in range(k)
            ]
        else:
            o["points"] = [[x0, 3.5], [x0 + draw(st.floats(-0.9, 0.9)), 3.5 + draw(st.floats(0.01, 1.0))]]
        obstacles.append(o)
    if obstacles:
        raw["obstacles"] = obstacles
    sf: dict[str, Any] = {}
    maybe(draw, full, sf, "method", st.sampled_from(SAFETY_METHODS))
    maybe(draw, full, sf, "margin", st.floats(0.0, 0.1))
    maybe(draw, full, sf, "range", st.floats(0.2, 1e3))
    lengths = {"apf_range": st.floats(0.05, 0.2), "apf_distance": st.floats(1e-3, 0.049)}  # below range, apf_range
    for k in SAFETY_GAINS:
        maybe(draw, full, sf, k, lengths.get(k, st.floats(0.0, 1e3)))
    if sf or draw(st.booleans()):
        raw["safety"] = sf
    rt: dict[str, Any] = {}
    maybe(draw, full, rt, "predict", st.booleans())
    maybe(draw, full, rt, "max_delay", st.floats(0.0, 1.0))
    maybe(draw, full, rt, "stale_timeout", st.floats(1e-3, 5.0))
    maybe(draw, full, rt, "stop_after", st.floats(0.0, 5.0))
    maybe(draw, full, rt, "tracker_rate", st.floats(1.0, 1e3))
    for k in ("tracker_noise", "tracker_heading_noise", "tracker_latency"):
        maybe(draw, full, rt, k, st.floats(0.0, 0.1))
    maybe(draw, full, rt, "command", st.sampled_from(RUNTIME_COMMANDS))
    maybe(draw, full, rt, "key_prefix", st.sampled_from(["corral", "lab/a", "x_1-b"]))
    if rt or draw(st.booleans()):
        raw["runtime"] = rt


def all_ids(raw: dict[str, Any]) -> set[str]:
    return {x["id"] for key in ("targets", "followers") for x in raw[key]}


@st.composite
def raw_scenarios(draw: st.DrawFn, full: bool = False) -> dict[str, Any]:
    """Plain data of a valid scenario (as parsed from TOML), optional keys drawn or
    left out (``full``: every optional key drawn)."""
    n_groups = draw(st.integers(1, 3))
    group_ids = draw(st.lists(ID, min_size=n_groups, max_size=n_groups, unique=True))
    sizes = draw(st.lists(st.integers(1, 3), min_size=n_groups, max_size=n_groups))
    n_targets = draw(st.integers(1, 4))
    n_nodes = n_targets + sum(sizes)
    node_ids = draw(st.lists(ID, min_size=n_nodes, max_size=n_nodes, unique=True))
    target_ids, follower_ids = node_ids[:n_targets], node_ids[n_targets:]

    dt = draw(st.sampled_from([0.001, 0.005, 0.01, 0.02, 0.1, 0.25]))
    steps = draw(st.integers(1, 3000))
    raw: dict[str, Any] = {
        "name": draw(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9._-]{0,12}", fullmatch=True)),
        "duration": steps * dt,
        "dt": dt,
        "dynamics": draw(st.sampled_from(DYNAMICS)),
    }
    maybe(draw, full, raw, "description", LINE)
    maybe(draw, full, raw, "control_rate", st.integers(1, min(steps, 20)).map(lambda k: 1.0 / (k * dt)))
    maybe(draw, full, raw, "seed", st.integers(-(2**63), 2**63 - 1))
    maybe(draw, full, raw, "log_every", st.integers(1, 50))
    maybe(draw, full, raw, "tolerance", POSITIVE)
    maybe(draw, full, raw, "controller", controllers(full))
    maybe(draw, full, raw, "robot", robots(full))
    maybe(draw, full, raw, "divergence", divergences(full))

    raw["targets"] = [draw(targets(t, full)) for t in target_ids]
    owner = [draw(st.integers(0, n_groups - 1)) for _ in target_ids]
    # a target may be shared: listed by a second subgroup too (issue 20)
    shared = [draw(st.one_of(st.none(), st.integers(0, n_groups - 1))) for _ in target_ids]
    it = iter(follower_ids)
    members = [[next(it) for _ in range(n)] for n in sizes]
    raw["subgroups"] = []
    for g, (gid, n) in enumerate(zip(group_ids, sizes, strict=True)):
        listed = [t for t, o, o2 in zip(target_ids, owner, shared, strict=True) if g in (o, o2)]
        entry: dict[str, Any] = {"id": gid, "targets": listed}
        maybe(draw, full, entry, "formation", formations(n, full))
        if full or draw(st.booleans()):  # the topology helpers (issue 20): edges written in a few keys
            maybe(draw, full, entry, "topology", st.sampled_from(TOPOLOGIES))
            maybe(draw, full, entry, "informed", st.lists(st.sampled_from(members[g]), unique=True))
            if "topology" in entry or entry.get("informed"):
                maybe(draw, full, entry, "weight", st.floats(1e-3, 1e3))
        raw["subgroups"].append(entry)

    followers = []
    for gid, ids in zip(group_ids, members, strict=True):
        for fid in ids:
            f: dict[str, Any] = {"id": fid, "subgroup": gid, "pose": draw(point(3))}
            if draw(st.booleans()):
                f |= draw(robots(full))  # per-follower overrides of [robot]
            followers.append(f)
    raw["followers"] = draw(st.permutations(followers))  # file order need not follow the subgroups

    if full or draw(st.booleans()):
        pairs = draw(st.lists(st.tuples(st.sampled_from(node_ids), st.sampled_from(follower_ids)), unique=True))
        raw["edges"] = []
        for a, b in pairs:
            e: dict[str, Any] = {"from": a, "to": b}
            maybe(draw, full, e, "weight", WEIGHT)
            raw["edges"].append(e)
    if draw(st.integers(0, 3)) == 0:  # a world needs the unicycle: not always, or no double integrator is drawn
        draw(worlds(raw, full))
    if full or draw(st.integers(0, 3)) == 0:
        draw(avoidance(raw, full))
    maybe(draw, full, raw, "randomize", randomizes(full, targets="world" not in raw))
    return raw


@SETTINGS
@given(st.one_of(raw_scenarios(), raw_scenarios(full=True)), st.one_of(st.none(), ID))
def test_generated_round_trip(raw: dict[str, Any], origin: str | None) -> None:
    assert_round_trip(from_dict(raw, "<generated>"), origin)


@st.composite
def swarm_raws(draw: st.DrawFn, full: bool = False) -> dict[str, Any]:
    """Plain data of a valid scenario whose lists a ``[swarm]`` generates."""
    dt = draw(st.sampled_from([0.01, 0.02, 0.1]))
    raw: dict[str, Any] = {
        "name": draw(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9._-]{0,12}", fullmatch=True)),
        "duration": draw(st.integers(1, 3000)) * dt,
        "dt": dt,
        "dynamics": draw(st.sampled_from(DYNAMICS)),
    }
    sw: dict[str, Any] = {}
    maybe(draw, full, sw, "subgroups", st.integers(1, 4))
    maybe(draw, full, sw, "size", st.integers(2, 4))
    maybe(draw, full, sw, "radius", st.floats(0.01, 2.0))
    maybe(draw, full, sw, "start_radius", st.floats(0.01, 2.0))
    widest = max(sw.get("radius", SwarmSpec.radius), sw.get("start_radius", SwarmSpec.start_radius))
    if full or draw(st.booleans()) or SwarmSpec.spacing <= 2 * widest:
        sw["spacing"] = 2 * widest * draw(st.floats(1.01, 10.0))
    maybe(draw, full, sw, "angular_speed", st.floats(-10.0, 10.0))
    maybe(draw, full, sw, "link_weight", st.floats(1e-3, 10.0))
    raw["swarm"] = sw
    maybe(draw, full, raw, "controller", controllers(full))
    maybe(draw, full, raw, "robot", robots(full))
    maybe(draw, full, raw, "randomize", randomizes(full))
    return raw


@SETTINGS
@given(st.one_of(swarm_raws(), swarm_raws(full=True)))
def test_generated_swarm_round_trip(raw: dict[str, Any]) -> None:
    """A swarm dumps as its ``[swarm]`` table (not its lists) and reads back the same."""
    sc = from_dict(raw, "<generated>")
    text = assert_round_trip(sc)
    assert "[swarm]" in text and "[[followers]]" not in text and "[[targets]]" not in text


# ----------------------------------------------------------------------------- the registry is covered


def key_paths(data: Any, prefix: str = "") -> Iterator[str]:
    """Dotted key paths of plain data; entries of arrays of tables share their array's path."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield prefix + k
            yield from key_paths(v, f"{prefix}{k}.")
    elif isinstance(data, list):
        for v in data:
            if isinstance(v, dict):
                yield from key_paths(v, prefix)


def test_sections_produce_every_scenario_field_once() -> None:
    produced = [name for s in SECTIONS for name in s.produces]
    assert sorted(produced) == sorted(scenario_fields())
    keys = [s.key for s in SECTIONS if s.kind != "root"]
    assert len(set(keys)) == len(keys)
    assert LIST_TABLES == ("targets", "subgroups", "followers", "edges", "boxes", "obstacles")


def test_every_section_is_written_read_back_and_generated() -> None:
    """Each registered section writes something, what it writes is in the dumps
    (built-ins or generated), and the generator produces every key path the writers
    write and every motion, shape, law and dynamics: a new section, or a new key of
    one, without a writer or a generator fails here."""
    generated: list[dict[str, Any]] = []

    @settings(SETTINGS, derandomize=True, database=None)  # the same examples every time
    @given(raw_scenarios(full=True))
    def collect(raw: dict[str, Any]) -> None:
        generated.append(raw)

    swarms: list[dict[str, Any]] = []

    @settings(SETTINGS, derandomize=True, database=None, max_examples=10)
    @given(swarm_raws(full=True))
    def collect_swarms(raw: dict[str, Any]) -> None:
        swarms.append(raw)

    collect()
    collect_swarms()
    scenarios = [load(n) for n in builtin_names()] + [from_dict(r, "<generated>") for r in generated + swarms]

    written: set[str] = set()
    for section in SECTIONS:
        outputs = [section.write(sc) for sc in scenarios]
        assert any(outputs), f"section {section.key or '(top)'} never writes anything"
        expected_keys = set(section.produces) if section.kind == "root" else {section.key}
        for sc, out in zip(scenarios, outputs, strict=True):
            absent = section.optional and not out  # an optional section a scenario does not have writes nothing
            absent = absent or (sc.swarm is not None and section.key in GENERATED and not out)  # a swarm's lists
            assert absent or set(out) == expected_keys, f"section {section.key or '(top)'} writes {sorted(out)}"
            dumped = tomllib.loads(dump_toml(sc))
            assert all(dumped[k] == v for k, v in out.items())
            written |= set(key_paths(out))

    inputs = {p for raw in generated + swarms for p in key_paths(raw)}
    assert written <= inputs, f"the generator never writes {sorted(written - inputs)}"

    def values(path: str) -> set[Any]:
        out = set()
        for raw in generated:
            node: list[Any] = [raw]
            for part in path.split("."):
                node = [x for n in node for x in (n if isinstance(n, list) else [n]) if isinstance(x, dict)]
                node = [x[part] for x in node if part in x]
            out |= {repr(v) if not isinstance(v, str) else v for v in node}
        return out

    assert set(MOTIONS) <= values("targets.motion")
    assert set(SHAPES) <= values("subgroups.formation.shape")
    assert set(LAW_NAMES) <= values("controller.law")
    assert set(FEEDFORWARDS) <= values("controller.feedforward")
    assert set(DYNAMICS) <= values("dynamics")
    assert set(OBSTACLE_SHAPES) <= values("obstacles.shape")
    assert set(SAFETY_METHODS) <= values("safety.method")
    assert set(RUNTIME_COMMANDS) <= values("runtime.command")
    assert "auto" in values("controller.c") and len(values("controller.c")) > 1
    for m in ("controller.Q", "controller.R"):
        forms = {v.startswith("[[") for v in values(m)}
        assert forms == {True, False}, f"{m}: diagonal and full matrices"
    assert any(set(ROBOT_KEYS) & set(f) for raw in generated for f in raw["followers"])
    assert any(raw["edges"] for raw in generated)


# ----------------------------------------------------------------------------- the dump reads like the built-ins


def test_dump_of_enclosing_reads_like_the_builtin() -> None:
    text = dump_toml(load("enclosing"), "enclosing")
    lines = text.splitlines()
    assert not [ln for ln in lines if LONE_NUMBER.fullmatch(ln)], "a number on its own line"
    assert "pose = [0.8, 0.95, -1.57]" in lines
    assert "position = [0.55, 0.5]" in lines
    assert "Q = [1.0, 1.0, 1.0, 1.0]" in lines and "R = [1.0, 1.0]" in lines
    assert 'formation = { shape = "circle", radius = 0.4, angular_speed = 0.15, rotation = 0.0 }' in lines
    assert lines[0] == f'# Generated by corral {corral.__version__} from "enclosing".'
    assert lines[1].startswith("# Every value is written out, defaults included")
    assert lines[2] == 'name = "enclosing"'
    for header in ("[controller]", "[robot]", "[[targets]]", "[[subgroups]]", "[[followers]]", "[[edges]]"):
        assert header in lines
        assert lines[lines.index(header) - 1] == ""  # a blank line before every section
    assert all(len(ln) <= 100 for ln in lines)


def test_header_without_origin_names_the_scenario_and_is_a_fixed_point() -> None:
    sc = load("enclosing")
    text = dump_toml(sc)
    assert text.splitlines()[0] == f'# Generated by corral {corral.__version__} for the scenario "enclosing".'
    assert dump_toml(loads(text, "elsewhere/scenario.toml")) == text  # corral run's resolved file


def test_full_matrix_is_written_one_row_per_line() -> None:
    q = "Q = [[2.5, 0.5, 0.0, 0.0], [0.5, 2.5, 0.0, 0.0], [0.0, 0.0, 1.0, 0.25], [0.0, 0.0, 0.25, 1.0]]"
    sc = load("enclosing", ["controller." + q.replace(" ", "")])
    lines = dump_toml(sc).splitlines()
    start = lines.index("Q = [")
    assert lines[start + 1 : start + 6] == [
        "    [2.5, 0.5, 0.0, 0.0],",
        "    [0.5, 2.5, 0.0, 0.0],",
        "    [0.0, 0.0, 1.0, 0.25],",
        "    [0.0, 0.0, 0.25, 1.0],",
        "]",
    ]
    assert_round_trip(sc)


def test_numpy_floats_and_resolved_c_are_written_as_plain_numbers() -> None:
    """``corral run`` writes c as the designed number, which may be a numpy float."""
    sc = load("enclosing")
    resolved = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, c=np.float64(5.695)))
    text = dump_toml(resolved)
    assert "c = 5.695" in text.splitlines()
    assert loads(text).controller.c == 5.695


def test_strings_are_escaped() -> None:
    desc = 'a "quote", a \\ backslash, a \\n that is no newline, and é 漢 🙂'
    sc = dataclasses.replace(load("enclosing"), description=desc)
    text = assert_round_trip(sc, 'odd "origin"\nwith a newline')
    (line,) = [ln for ln in text.splitlines() if ln.startswith("description = ")]
    assert line == 'description = "a \\"quote\\", a \\\\ backslash, a \\\\n that is no newline, and é 漢 🙂"'
    # control characters (which a description may not hold) are escaped all the same
    assert string("a\ttab, a\nnewline, \x00 \x7f \u2028") == '"a\\ttab, a\\nnewline, \\u0000 \\u007F \\u2028"'
    assert text.splitlines()[0].endswith('from "odd \\"origin\\"\\nwith a newline".')
    assert len(text.splitlines()[0:2]) == 2 and text.splitlines()[1].startswith("#")


def test_to_dict_is_the_writers_output() -> None:
    sc = load("moving-targets")
    assert sc.to_dict() == to_dict(sc)
    assert list(sc.to_dict())[:3] == ["name", "description", "duration"]
