"""Scenario files: every bad input gets one line naming the file, the field and
what is wrong; --set overrides; the TOML round trip."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from conftest import ENCLOSING_TEXT, MINIMAL_TEXT, minimal_scenario, mutate, write_scenario
from corral.errors import ScenarioError
from corral.scenario import (
    Scenario,
    apply_overrides,
    builtin_names,
    dump_toml,
    from_dict,
    load,
    loads,
    resolve,
)

CIRCLE = 'formation = { shape = "circle", radius = 0.2, angular_speed = 0.1 }'
EDGE_R1_R2 = 'from = "R1"\nto = "R2"\nweight = 1.0'

# (case id, text replacements, field named in the message, words in the problem)
BAD_INPUT: list[tuple[str, list[tuple[str, str]], str, str]] = [
    # unknown keys, top-level and nested
    ("unknown-top", [('name = "minimal"', 'name = "minimal"\nfoo = 1')], "foo", "unknown key"),
    ("unknown-controller", [("mu = 0.1", "muu = 0.1")], "controller.muu", "unknown key"),
    ("unknown-robot", [("mass = 0.2", "mas = 0.2")], "robot.mas", "unknown key"),
    (
        "unknown-follower",
        [("pose = [0.5, 0.0, 0.0]", "pose = [0.5, 0.0, 0.0]\nfoo = 1")],
        "followers[R1].foo",
        "unknown key",
    ),
    (
        "unknown-target",
        [("position = [0.0, 0.0]", "position = [0.0, 0.0]\ncolour = 1")],
        "targets[T1].colour",
        "unknown",
    ),
    (
        "unknown-formation",
        [("angular_speed = 0.1 }", "angular_speed = 0.1, spin = 1 }")],
        "subgroups[G1].formation.spin",
        "unknown key",
    ),
    ("unknown-edge", [(EDGE_R1_R2, EDGE_R1_R2 + "\ncolour = 2")], "edges[1].colour", "unknown key"),
    # sigma is computed, never asked for
    ("sigma-asked", [("position = [0.0, 0.0]", "position = [0.0, 0.0]\nsigma = 0.1")], "targets[T1].sigma", "unknown"),
    # wrong types
    ("type-duration", [("duration = 2.0", 'duration = "2"')], "duration", "must be a number"),
    ("type-bool", [("dt = 0.01", "dt = true")], "dt", "must be a number"),
    ("type-pose", [("pose = [0.5, 0.0, 0.0]", 'pose = [0.5, "a", 0.0]')], "followers[R1].pose", "number"),
    ("type-pose-len", [("pose = [0.5, 0.0, 0.0]", "pose = [0.5, 0.0]")], "followers[R1].pose", "3"),
    (
        "type-seed",
        [('dynamics = "double-integrator"', 'dynamics = "double-integrator"\nseed = 1.5')],
        "seed",
        "whole number, got 1.5",
    ),
    ("type-dynamics", [('dynamics = "double-integrator"', 'dynamics = "tank"')], "dynamics", "unicycle"),
    ("type-law", [('law = "continuous"', 'law = "fuzzy"')], "controller.law", "discontinuous"),
    ("type-c", [('c = "auto"', 'c = "fast"')], "controller.c", "auto"),
    ("type-controller", [("[controller]", "controller = 3\n[not_controller]")], "controller", "table"),
    ("type-Q", [("Q = [1.0, 1.0, 1.0, 1.0]", 'Q = "I"')], "controller.Q", "diagonal"),
    ("type-weight", [("weight = 1.0", 'weight = "one"')], "edges[0].weight", "must be a number"),
    # unknown ids
    ("id-follower-subgroup", [('subgroup = "G1"', 'subgroup = "G9"')], "followers[R1].subgroup", "G9"),
    ("id-edge-from", [('from = "R1"', 'from = "R9"')], "edges[1].from", "R9"),
    ("id-edge-to", [('to = "R2"', 'to = "R7"')], "edges[1].to", "R7"),
    ("id-subgroup-target", [('targets = ["T1"]', 'targets = ["T9"]')], "subgroups[G1].targets", "T9"),
    # duplicate ids
    ("dup-follower", [('id = "R2"', 'id = "R1"')], "followers[R1].id", "duplicate"),
    (
        "dup-target",
        [("[[subgroups]]", '[[targets]]\nid = "T1"\nposition = [1.0, 1.0]\n\n[[subgroups]]')],
        "targets[T1].id",
        "duplicate",
    ),
    (
        "dup-subgroup",
        [("[[followers]]", '[[subgroups]]\nid = "G1"\ntargets = []\n\n[[followers]]')],
        "subgroups[G1].id",
        "duplicate",
    ),
    # NaN and inf
    ("nan-duration", [("duration = 2.0", "duration = nan")], "duration", "finite"),
    ("nan-position", [("position = [0.0, 0.0]", "position = [nan, 0.0]")], "targets[T1].position", "finite"),
    ("inf-position", [("position = [0.0, 0.0]", "position = [inf, 0.0]")], "targets[T1].position", "finite"),
    ("inf-mu", [("mu = 0.1", "mu = inf")], "controller.mu", "finite"),
    ("ninf-pose", [("pose = [0.0, 0.5, 1.0]", "pose = [0.0, 0.5, -inf]")], "followers[R2].pose", "finite"),
    ("nan-weight", [("weight = 1.0", "weight = nan")], "edges[0].weight", "finite"),
    # non-positive duration, dt, radius, head offset
    ("zero-duration", [("duration = 2.0", "duration = 0.0")], "duration", "positive"),
    ("negative-duration", [("duration = 2.0", "duration = -1.0")], "duration", "positive"),
    ("zero-dt", [("dt = 0.01", "dt = 0.0")], "dt", "positive"),
    ("negative-dt", [("dt = 0.01", "dt = -0.01")], "dt", "positive"),
    ("zero-radius", [("radius = 0.04", "radius = 0")], "robot.radius", "positive"),
    ("zero-formation-radius", [("radius = 0.2,", "radius = 0.0,")], "subgroups[G1].formation.radius", "positive"),
    ("zero-head-offset", [("head_offset = 0.03", "head_offset = 0.0")], "robot.head_offset", "positive"),
    (
        "negative-head-offset-follower",
        [("pose = [0.0, 0.5, 1.0]", "pose = [0.0, 0.5, 1.0]\nhead_offset = -0.01")],
        "followers[R2].head_offset",
        "positive",
    ),
    # Q and R symmetric positive definite
    (
        "Q-not-symmetric",
        [("Q = [1.0, 1.0, 1.0, 1.0]", "Q = [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]")],
        "controller.Q",
        "symmetric",
    ),
    ("Q-not-pd", [("Q = [1.0, 1.0, 1.0, 1.0]", "Q = [1.0, 1.0, 0.0, 1.0]")], "controller.Q", "positive definite"),
    ("Q-negative", [("Q = [1.0, 1.0, 1.0, 1.0]", "Q = [1.0, -1.0, 1.0, 1.0]")], "controller.Q", "positive definite"),
    ("R-not-symmetric", [("R = [1.0, 1.0]", "R = [[1.0, 0.2], [0.0, 1.0]]")], "controller.R", "symmetric"),
    ("R-not-pd", [("R = [1.0, 1.0]", "R = [[1, 2], [2, 1]]")], "controller.R", "positive definite"),
    ("R-wrong-size", [("R = [1.0, 1.0]", "R = [1.0, 1.0, 1.0]")], "controller.R", "2"),
    # a control rate that does not divide
    ("rate-not-whole", [("dynamics =", "control_rate = 30.0\ndynamics =")], "control_rate", "whole number"),
    ("rate-too-fast", [("dynamics =", "control_rate = 200.0\ndynamics =")], "control_rate", "whole number"),
    # targets
    (
        "static-with-velocity",
        [("position = [0.0, 0.0]", "position = [0.0, 0.0]\nvelocity = [0.1, 0.0]")],
        "targets[T1].velocity",
        "static",
    ),
    (
        "waypoints-without-speed",
        [("position = [0.0, 0.0]", 'position = [0.0, 0.0]\nmotion = "waypoints"\nwaypoints = [[1, 0]]\nmax_accel = 1')],
        "targets[T1].speed",
        "missing",
    ),
    # formations
    (
        "offsets-count",
        [(CIRCLE, 'formation = { shape = "offsets", offsets = [[0.1, 0.0]] }')],
        "subgroups[G1].formation.offsets",
        "one [dx, dy] per follower",
    ),
    ("unknown-shape", [(CIRCLE, 'formation = { shape = "blob" }')], "subgroups[G1].formation.shape", "circle"),
    # edges
    ("duplicate-edge", [(EDGE_R1_R2, 'from = "T1"\nto = "R1"\nweight = 2.0')], "edges[1].from", "duplicate edge"),
    ("zero-weight", [("weight = 1.0", "weight = 0.0")], "edges[0].weight", "non-zero"),
    # sizes and names that cannot be run
    ("dt-too-small", [("dt = 0.01", "dt = 1e-300")], "dt", "steps"),
    ("duration-not-whole-steps", [("duration = 2.0", "duration = 2.005")], "duration", "whole number of steps"),
    (
        "control-period-over-duration",
        [('dynamics = "double-integrator"', 'dynamics = "double-integrator"\ncontrol_rate = 0.25')],
        "control_rate",
        "must not exceed duration",
    ),
    ("name-path", [('name = "minimal"', 'name = "../escape"')], "name", "output folder"),
    ("name-absolute", [('name = "minimal"', 'name = "/tmp/x"')], "name", "output folder"),
    (
        "log-too-big",
        [
            ("duration = 2.0", "duration = 900000.0"),
            ('dynamics = "double-integrator"', 'dynamics = "double-integrator"'),
        ],
        "log_every",
        "GiB",
    ),
]


@pytest.mark.parametrize(("pairs", "field", "words"), [c[1:] for c in BAD_INPUT], ids=[c[0] for c in BAD_INPUT])
def test_bad_input_names_file_and_field(tmp_path: Path, pairs, field: str, words: str) -> None:
    path = write_scenario(tmp_path, minimal_scenario(*pairs))
    with pytest.raises(ScenarioError) as ei:
        load(path)
    err = ei.value
    msg = str(err)
    assert err.source == str(path)
    assert err.field == field
    assert msg.startswith(f"{path}: {field}: "), msg
    assert words in err.problem, msg
    assert "\n" not in msg


def test_minimal_is_valid(tmp_path: Path) -> None:
    sc = load(write_scenario(tmp_path, MINIMAL_TEXT))
    assert [f.id for f in sc.followers] == ["R1", "R2"]
    assert sc.dynamics == "double-integrator"
    assert sc.control_rate == pytest.approx(100.0)  # default 1/dt
    assert sc.hold == 1


def test_not_toml_names_file(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, mutate(MINIMAL_TEXT, ('name = "minimal"', "name = minimal")))
    with pytest.raises(ScenarioError) as ei:
        load(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: ")
    assert "TOML" in msg and "line 1" in msg
    assert "\n" not in msg


def test_not_utf8_names_file(tmp_path: Path) -> None:
    path = tmp_path / "bin.toml"
    path.write_bytes(b"name = \xff\xfe")
    with pytest.raises(ScenarioError) as ei:
        load(path)
    assert str(ei.value).startswith(f"{path}: ")


def test_missing_file_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as ei:
        load(missing)
    assert str(missing) in str(ei.value)
    assert "enclosing" in str(ei.value)  # lists the built-ins


def test_missing_required_key(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, mutate(MINIMAL_TEXT, ("duration = 2.0\n", "")))
    with pytest.raises(ScenarioError) as ei:
        load(path)
    assert ei.value.field == "duration"
    assert "missing" in ei.value.problem


def test_control_rate_that_divides(tmp_path: Path) -> None:
    sc = load(write_scenario(tmp_path, mutate(MINIMAL_TEXT, ("dynamics =", "control_rate = 25.0\ndynamics ="))))
    assert sc.hold == 4


def test_dt_exceeding_duration(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, mutate(MINIMAL_TEXT, ("dt = 0.01", "dt = 3.0")))
    with pytest.raises(ScenarioError) as ei:
        load(path)
    assert ei.value.field == "dt"


def test_continuous_law_needs_positive_kappa(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, mutate(MINIMAL_TEXT, ("kappa = 0.01", "kappa = 0.0")))
    with pytest.raises(ScenarioError) as ei:
        load(path)
    assert ei.value.field == "controller.kappa"
    # kappa = 0 is fine for the discontinuous law
    text = mutate(MINIMAL_TEXT, ("kappa = 0.01", "kappa = 0.0"), ('law = "continuous"', 'law = "discontinuous"'))
    assert load(write_scenario(tmp_path, text, "d.toml")).controller.kappa == 0.0


def test_per_follower_robot_override(tmp_path: Path) -> None:
    text = mutate(
        MINIMAL_TEXT, ("pose = [0.0, 0.5, 1.0]", "pose = [0.0, 0.5, 1.0]\nhead_offset = 0.05\nmax_speed = 0.2")
    )
    sc = load(write_scenario(tmp_path, text))
    r1, r2 = sc.followers
    assert r1.robot.head_offset == 0.03 and r1.robot.max_speed is None
    assert r2.robot.head_offset == 0.05 and r2.robot.max_speed == 0.2
    assert r2.robot.mass == 0.2  # inherited


# --------------------------------------------------------------------------- overrides


def test_set_overrides(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, ENCLOSING_TEXT)
    sc = load(
        path,
        ["controller.mu=0.2", "followers.R1.pose=[0,0,0]", "duration=5", "dynamics=double-integrator"],
    )
    assert sc.controller.mu == 0.2
    assert sc.followers[0].pose == (0.0, 0.0, 0.0)
    assert sc.duration == 5.0
    assert sc.dynamics == "double-integrator"
    base = load(path)
    # everything else untouched
    assert sc.followers[1:] == base.followers[1:]
    assert sc.edges == base.edges
    assert sc.controller.kappa == base.controller.kappa


def test_set_override_by_index_and_builtin() -> None:
    sc = load("enclosing", ["edges.0.weight=2", "targets.T3.position=[1.4, 0.6]", "controller.c=7"])
    assert sc.edges[0].weight == 2.0
    assert sc.targets[2].position == (1.4, 0.6)
    assert sc.controller.c == 7.0


def test_set_override_missing_id_errors(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, ENCLOSING_TEXT)
    with pytest.raises(ScenarioError) as ei:
        load(path, ["followers.R9.pose=[0,0,0]"])
    msg = str(ei.value)
    assert "R9" in msg and "followers.R9.pose" in msg
    assert msg.startswith("--set followers.R9.pose=[0,0,0]: ")  # the argument at fault, and the file
    assert str(path) in msg and "\n" not in msg


def test_set_override_unknown_key_errors(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, ENCLOSING_TEXT)
    with pytest.raises(ScenarioError) as ei:
        load(path, ["controller.muu=0.2"])
    assert ei.value.field == "controller.muu"
    with pytest.raises(ScenarioError) as ei:
        load(path, ["controller.mu=nan"])
    assert ei.value.field == "controller.mu"


def test_set_override_malformed() -> None:
    raw = tomllib.loads(MINIMAL_TEXT)
    with pytest.raises(ScenarioError) as ei:
        apply_overrides(raw, ["duration"], "src.toml")
    assert str(ei.value).startswith("--set duration: ") and "KEY=VALUE" in str(ei.value)
    with pytest.raises(ScenarioError):
        apply_overrides(raw, ["followers.pose=[0,0,0]"], "src.toml")  # list table needs an entry


# --------------------------------------------------------------------------- round trip


def _roundtrip(sc: Scenario) -> Scenario:
    return from_dict(tomllib.loads(dump_toml(sc)), "<dumped>")


def test_round_trip_enclosing() -> None:
    sc = load("enclosing")
    back = _roundtrip(sc)
    assert back.source == "<dumped>"
    assert dataclasses.replace(back, source=sc.source) == sc


def test_round_trip_rich_scenario(tmp_path: Path) -> None:
    text = mutate(
        MINIMAL_TEXT,
        (CIRCLE, 'formation = { shape = "offsets", offsets = [[0.1, 0.0], [-0.1, 0.2]] }'),
        (
            "position = [0.0, 0.0]",
            'position = [0.0, 0.0]\nmotion = "waypoints"\nwaypoints = [[1, 0]]\nspeed = 0.1\nmax_accel = 0.2',
        ),
        ("pose = [0.0, 0.5, 1.0]", "pose = [0.0, 0.5, 1.0]\nmax_speed = 0.3"),
        ('c = "auto"', "c = 4.0"),
        ("Q = [1.0, 1.0, 1.0, 1.0]", "Q = [[2, 0.5, 0, 0], [0.5, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"),
    )
    sc = load(write_scenario(tmp_path, text))
    assert dataclasses.replace(_roundtrip(sc), source=sc.source) == sc


def test_loads_and_builtins() -> None:
    assert "enclosing" in builtin_names()
    assert resolve("enclosing").is_file()
    sc = loads(ENCLOSING_TEXT, "x.toml")
    assert sc.source == "x.toml"
    assert dataclasses.replace(sc, source="enclosing") == load("enclosing")
    assert len(sc.followers) == 6 and len(sc.targets) == 3 and len(sc.subgroups) == 2


def test_override_with_an_empty_key_part_is_named() -> None:
    with pytest.raises(ScenarioError, match="empty part"):
        apply_overrides({"name": "x"}, [".=1"], "f.toml")


def test_override_into_an_array_says_to_set_it_whole() -> None:
    raw = tomllib.loads(MINIMAL_TEXT)
    with pytest.raises(ScenarioError, match="set it whole"):
        apply_overrides(raw, ["targets.T1.position.0=5"], "f.toml")


# --------------------------------------------------------------------------- the package stands alone


def test_constants_equal_the_maths_they_mirror() -> None:
    """The scenario package keeps its own copies so that reading a file needs no maths."""
    from corral import scenario
    from corral.design import DEFAULT_C_SAFETY
    from corral.law import LAWS

    assert tuple(LAWS) == scenario.LAW_NAMES
    assert scenario.DEFAULT_C_SAFETY == DEFAULT_C_SAFETY
    assert scenario.ControllerSpec().c_safety == DEFAULT_C_SAFETY


def test_reading_and_dumping_import_no_maths() -> None:
    """corral.scenario imports nothing of corral but errors (and _arrays), and neither
    scipy nor matplotlib."""
    code = (
        "import sys, corral.scenario as s\n"
        "s.dump_toml(s.load('enclosing', ['controller.mu=0.2']), 'enclosing')\n"
        "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in ('corral', 'scipy', 'matplotlib'))))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = set(r.stdout.split())
    allowed = {"corral", "corral.errors", "corral._arrays"}
    assert {m for m in loaded if not m.startswith("corral.scenario")} <= allowed, loaded
    assert "corral.scenario.spec" in loaded
