"""corral check's geometry (issue 20, item 4): every check fires on a crafted case, none on a built-in.

The expected distances are worked out by hand from the scenario's numbers (the
transport built-in: robots of radius 0.04 m and head offset 0.03 m, 0.08 m
boxes B1 at (0.4, 0.45) and B2 at (0.4, 0.55), the cage's head slots around
their midpoint), not read back from the module.
"""

from __future__ import annotations

import json
import math

import pytest

from corral import assemble, load
from corral.geometry_check import CAGE_SLACK
from corral.io import clean
from corral.report import check_report, format_report
from corral.scenario import builtin_names, from_dict, loads, to_dict

CAGE = (
    'subgroups.cage.formation={{shape="offsets", offsets=[[{r1}], [0.03, -0.14], [{f1}, -0.05], [{f1}, 0.05], '
    "[0.03, 0.14], [{r6}]]}}"
)


def cage(r1: str = "-0.06, -0.05", r6: str = "-0.06, 0.05", f1: str = "0.12") -> str:
    """A --set of the transport cage with the rear slots R1, R6 and the front slots' x changed."""
    return CAGE.format(r1=r1, r6=r6, f1=f1)


def kinds(pb, kind: str) -> list[dict]:
    assert pb.geometry is not None
    return [f for f in pb.geometry.findings if f["kind"] == kind]


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_is_quiet(name: str) -> None:
    pb = assemble(load(name))
    g = pb.geometry
    assert g is not None
    assert g.warnings == () and g.refusal is None
    assert [f for f in g.findings if f["severity"] != "note"] == []
    r = check_report(pb)
    assert not any("slot" in w or "cage" in w or "box" in w for w in r["warnings"])
    assert r["geometry"]["refusal"] is None


def test_transport_is_the_reference_tight_cage() -> None:
    g = assemble(load("transport")).geometry
    assert g is not None and len(g.cages) == 1
    c = g.cages[0]
    # the rear bodies sit at x = -0.06 - 0.03 = -0.09 from the midpoint, the boxes' rear faces at -0.04:
    # 0.09 - 0.04 - 0.04 (radius) = 0.01 m behind the boxes; diagonally (45 deg) 0.01 sqrt 2 to the front corner
    assert c["subgroup"] == "cage" and c["boxes"] == ["B1", "B2"]
    assert c["rear_slack"] == pytest.approx(0.01, abs=1e-6)
    assert c["slack"] == pytest.approx(0.01 * math.sqrt(2), abs=1e-6)
    assert c["slack"] < CAGE_SLACK


def test_slots_closer_than_bodies_in_a_world() -> None:
    # the case: rear slots 0.06 m apart for robots of 0.04 m radius (0.08 m together)
    pb = assemble(load("transport", [cage(r6="-0.06, 0.01")]))
    (f,) = kinds(pb, "spacing")
    assert f["severity"] == "warning" and f["followers"] == ["R1", "R6"]
    assert f["distance"] == pytest.approx(0.06) and f["bodies"] == pytest.approx(0.08)
    assert f["time"] is None  # the cage keeps its shape: at every time
    text = format_report(check_report(pb))
    assert "warning: the slots of R1 and R6 are 0.06 m apart" in text and "0.08 m" in text


MOVING = """
name = "cross"
duration = 10.0
dt = 0.05
dynamics = "double-integrator"
[safety]
method = "cbf"
[[targets]]
id = "TA"
position = [0.0, 0.0]
motion = "constant-velocity"
velocity = [0.1, 0.0]
[[targets]]
id = "TB"
position = [1.0, 0.0]
motion = "constant-velocity"
velocity = [-0.1, 0.0]
[[subgroups]]
id = "A"
targets = ["TA"]
[[subgroups]]
id = "B"
targets = ["TB"]
[[followers]]
id = "RA"
subgroup = "A"
pose = [0.0, -0.5, 0.0]
[[followers]]
id = "RB"
subgroup = "B"
pose = [1.0, -0.5, 0.0]
[[edges]]
from = "TA"
to = "RA"
[[edges]]
from = "TB"
to = "RB"
"""


def test_moving_slots_closer_than_bodies_name_the_time() -> None:
    # the two slots meet head on at x = 0.5 at t = 5 s (0.1 m/s each from 1 m apart)
    pb = assemble(loads(MOVING, "cross.toml"))
    (f,) = kinds(pb, "spacing")
    assert f["severity"] == "warning" and f["followers"] == ["RA", "RB"]
    assert f["time"] == pytest.approx(5.0, abs=0.05) and f["distance"] == pytest.approx(0.0, abs=0.02)
    assert "at t = 5 s" in f["text"]
    # without [safety] (and no [world]) the bodies pass through each other: a note, no warning
    quiet = assemble(loads(MOVING.replace('[safety]\nmethod = "cbf"\n', ""), "cross.toml"))
    (n,) = kinds(quiet, "spacing")
    assert n["severity"] == "note" and quiet.geometry.warnings == ()


def test_cage_too_tight_is_a_refusal() -> None:
    # R1's head slot 0.03 m nearer: its body at x = -0.03 - 0.03 = -0.06, 0.02 m from the box's rear face
    # at -0.04: it overlaps the box by 0.04 - 0.02 = 0.02 m
    pb = assemble(load("transport", [cage(r1="-0.03, -0.05")]))
    (f,) = kinds(pb, "cage-tight")
    assert f["follower"] == "R1" and f["box"] == "B1" and f["overlap"] == pytest.approx(0.02)
    assert pb.refusal is not None and pb.refusal.startswith("the cage is too tight: R1's body")
    r = check_report(pb)
    assert r["ok"] is False and "geometry cannot work" in format_report(r)


def test_cage_too_loose_and_open() -> None:
    # a ring of radius 0.2 round the midpoint: bodies on x = -0.2 - 0.03 behind the boxes' rear at -0.04,
    # 0.23 - 0.04 - 0.04 = 0.15 m of slack behind them
    loose = assemble(load("transport", ['subgroups.cage.formation={shape="circle", radius=0.2, angular_speed=0}']))
    (f,) = kinds(loose, "cage-loose")
    assert f["subgroup"] == "cage" and f["slack"] == pytest.approx(0.15, abs=2e-3)
    assert loose.geometry.cages[0]["rear_slack"] == pytest.approx(0.15, abs=2e-3)
    assert loose.refusal is None and any(
        "the cage of subgroup cage is loose" in w for w in check_report(loose)["warnings"]
    )
    # the front robots 0.38 m ahead: bodies at 0.35, 0.35 - 0.04 - 0.04 = 0.27 m clear of the boxes' front,
    # beyond 3 box sizes (0.24 m)
    gap = assemble(load("transport", [cage(f1="0.38")]))
    (o,) = kinds(gap, "cage-open")
    assert o["boxes"] == ["B1", "B2"] and abs(math.cos(o["direction"]) - 1.0) < 0.1


def test_slot_inside_another_box() -> None:
    # a third box, caged by no one, under R2's body slot at t = 0 (head (0.43, 0.36), body (0.40, 0.36))
    d = to_dict(load("transport"))
    d["boxes"].append(
        {"id": "B3", "size": [0.04, 0.04], "position": [0.40, 0.33], "heading": 0.0, "mass": 0.05,
         "friction": 0.3, "goal": [0.40, 0.33]}
    )  # fmt: skip
    pb = assemble(from_dict(d, "b3.toml"))
    (f,) = [f for f in kinds(pb, "box") if f["time"] == 0.0]
    assert f["follower"] == "R2" and f["box"] == "B3"
    # body at y 0.36 with radius 0.04 reaches 0.32; the box's top is at 0.35: 0.03 m in
    assert f["overlap"] == pytest.approx(0.03)
    assert pb.refusal is None


def test_box_goal_through_a_wall_is_refused_with_a_goal_that_fits() -> None:
    # the case: a goal 0.01 m from a wall for a 0.08 m box (half of it, 0.04 m, goes 0.03 m through)
    pb = assemble(load("transport", ["boxes.B2.goal=[1.6, 0.99]"]))
    (f,) = kinds(pb, "goal-wall")
    assert f["box"] == "B2" and f["wall"] == "y = 1" and f["overlap"] == pytest.approx(0.03)
    assert pb.refusal is not None and "goal = [1.6, 0.96]" in pb.refusal
    assert check_report(pb)["ok"] is False


def test_no_room_behind_a_box_and_bodies_through_walls() -> None:
    # B1 starts 0.06 m from the wall x = 0 and travels +x: 0.06 - 0.04 = 0.02 m behind it, a robot needs 0.09
    pb = assemble(
        load(
            "transport",
            ["boxes.B1.position=[0.06, 0.45]", "targets.T1.position=[0.06, 0.45]", "followers.R1.pose=[0.05, 0.2, 0]"],
        )
    )
    (f,) = kinds(pb, "goal-room")
    assert f["box"] == "B1" and f["room"] == pytest.approx(0.02) and f["needed"] == pytest.approx(0.09)
    # the goals 0.35 m higher: the cage's midpoint ends at y = 0.85, R5's head slot at 0.85 + 0.14 = 0.99
    # (inside: the references do not leave the world), its body 0.03 m behind it along the travel (1.2, 0.35)
    # / 1.25 at 0.99 - 0.03 x 0.28 = 0.9816: with radius 0.04 it goes 0.0216 m through the wall y = 1
    goals = ["boxes.B1.goal=[1.6, 0.8]", "boxes.B2.goal=[1.6, 0.9]"]
    up = assemble(load("transport", [*goals, "targets.T1.waypoints=[[1.6, 0.8]]", "targets.T2.waypoints=[[1.6, 0.9]]"]))
    walls = kinds(up, "wall")
    assert [(w["follower"], w["wall"]) for w in walls] == [("R5", "y = 1")]
    assert walls[0]["overlap"] == pytest.approx(0.0216)


def test_slot_inside_an_obstacle_at_the_end() -> None:
    # every rendezvous slot is the target (1.2, 0.5) on: an obstacle round it holds every final slot
    d = to_dict(load("rendezvous"))
    d["obstacles"] = [{"id": "O1", "shape": "circle", "center": [1.2, 0.5], "radius": 0.05}]
    d["safety"] = d.get("safety", {}) | {"method": "cbf"}
    pb = assemble(from_dict(d, "rv.toml"))
    found = kinds(pb, "obstacle")
    assert sorted(f["follower"] for f in found) == ["R1", "R2", "R3", "R4"]
    assert all(f["obstacle"] == "O1" and f["time"] == 0.0 for f in found)
    assert found[0]["overlap"] == pytest.approx(0.04 + 0.05)  # radius 0.04 plus the 0.05 m the centre is inside


def test_geometry_json_has_no_nan() -> None:
    r = check_report(assemble(load("transport", [cage(f1="0.38")])))
    text = json.dumps(clean(r), allow_nan=False)
    back = json.loads(text)["geometry"]
    assert back["cages"][0]["slack"] is None  # unbounded: null, and the finding says why
    assert any(f["kind"] == "cage-open" for f in back["findings"])
