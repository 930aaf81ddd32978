"""Issue 20, item 3: ``formation = { shape = "cage", box = ..., robots = N }`` builds a
transport from ``[[boxes]]`` and one subgroup.  The cage of ``transport``'s boxes is
its hand-derived hexagon; every layout keeps its bodies off the boxes and closer to
each other than a box side; the resolved file is explicit and loads back to the same
problem; what cannot be caged is refused in one line; and (slow) cages around boxes
of several aspect ratios and headings deliver them."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from corral.errors import CorralError, ScenarioError
from corral.problem import assemble
from corral.scenario import dump_toml, from_dict, load, loads
from corral.scenario.cages import CageError, Footprint, cage_layout
from corral.scenario.geometry import point_box_distance
from corral.sim.engine import simulate

EXAMPLE = Path(__file__).parent / "data" / "cage.toml"
RAW = tomllib.loads(EXAMPLE.read_text())


def cage_raw(**formation: Any) -> dict[str, Any]:
    """The example's plain data with its cage formation's keys replaced or added."""
    raw = copy.deepcopy(RAW)
    raw["subgroups"][0]["formation"] |= formation
    return raw


def transport_as_cage() -> dict[str, Any]:
    """``transport`` with its targets, subgroup, followers and edges replaced by one cage of both boxes."""
    raw = tomllib.loads(dump_toml(load("transport")))
    for k in ("targets", "followers", "edges"):
        del raw[k]
    raw["subgroups"] = [{"id": "cage", "formation": {"shape": "cage", "box": ["B1", "B2"], "robots": 6}}]
    return raw


# ----------------------------------------------------------------------------- transport's cage, derived


def test_the_cage_of_transports_boxes_is_its_hand_derived_hexagon() -> None:
    """transport.toml's comments derive its hexagon by hand; the generator gives the same
    offsets, starts, ring and informed pushers, and the same references over the run
    (one target at the boxes' midpoint for transport's two, whose S rows are 0.5, 0.5)."""
    hand, gen = load("transport"), from_dict(transport_as_cage(), "<cage>")
    assert gen.subgroups[0].formation == hand.subgroups[0].formation
    assert [f.pose for f in gen.followers] == [f.pose for f in hand.followers]
    rename = {f"cage-R{k}": f"R{k}" for k in range(1, 7)}
    ring = {(rename[e.source], rename[e.sink]) for e in gen.edges if e.source != "cage-target"}
    assert ring == {(e.source, e.sink) for e in hand.edges if not e.source.startswith("T")}
    assert sorted(rename[e.sink] for e in gen.edges if e.source == "cage-target") == ["R1", "R6"]
    (t,) = gen.targets
    assert (t.id, t.position, t.waypoints, t.speed, t.max_accel) == (
        "cage-target",
        (0.4, 0.5),
        ((1.6, 0.5),),
        0.05,
        0.02,
    )
    a, b = assemble(hand), assemble(gen)
    for time in (0.0, 5.0, 13.2, 30.0):
        np.testing.assert_allclose(
            a.reference(time, a.targets.states(time)), b.reference(time, b.targets.states(time)), rtol=0, atol=1e-12
        )


def test_the_example_round_trips_and_its_resolved_file_is_explicit() -> None:
    sc = load(EXAMPLE)
    text = dump_toml(sc)
    assert "cage" not in tomllib.loads(text)["subgroups"][0]["formation"].values()
    assert 'shape = "offsets"' in text and "topology" not in text and "informed" not in text
    back = loads(text, "<dumped>")
    assert dataclasses.replace(back, source=sc.source) == sc
    np.testing.assert_array_equal(assemble(back).network.L, assemble(sc).network.L)
    assert [f.id for f in sc.followers] == [f"cage-R{k}" for k in range(1, 7)]
    assert assemble(sc).assumptions_hold


def test_set_reaches_the_cage_keys() -> None:
    sc = load(EXAMPLE, ["subgroups.cage.formation.robots=8", "subgroups.cage.formation.clearance=0.02"])
    assert len(sc.followers) == 8 and len(sc.subgroups[0].formation.offsets) == 8


# ----------------------------------------------------------------------------- the layout


CASES = [
    ([((0.08, 0.08), (0.5, 0.5), 0.0)], (1.0, 0.0), 5),
    ([((0.08, 0.08), (0.5, 0.5), 0.0)], (0.0, -1.0), 6),
    ([((0.2, 0.06), (0.5, 0.5), 0.0)], (1.0, 0.0), 8),
    ([((0.06, 0.2), (0.5, 0.5), 1.8)], (1.0, 0.3), 8),
    ([((0.12, 0.08), (0.5, 0.5), 0.3)], (-1.0, 1.0), 6),
    ([((0.3, 0.1), (0.5, 0.5), 0.5)], (1.0, 0.0), 8),
    ([((0.08, 0.08), (0.4, 0.45), 0.0), ((0.08, 0.08), (0.4, 0.55), 0.0)], (1.0, 0.0), 6),
    (
        [
            ((0.1, 0.05), (0.4, 0.45), 0.2),
            ((0.05, 0.1), (0.4 + 0.12 * math.cos(0.2), 0.45 + 0.12 * math.sin(0.2)), 0.2 + math.pi / 2),
        ],
        (0.5, 0.5),
        10,
    ),
]


@pytest.mark.parametrize(("boxes", "shift", "n"), CASES)
def test_every_layout_holds_its_boxes(boxes: list[Any], shift: tuple[float, float], n: int) -> None:
    """Against the boxes themselves (the distance from each body centre to each box):
    every body clears every box by the clearance and touches none, the cage hugs the
    footprint (the nearest box is clearance + r away from some bodies), neighbouring
    bodies are closer than the smallest box side, the pushers are the rear row (behind
    the box side nearest the travel direction), and each head is its body moved l
    forward."""
    r, l, c = 0.04, 0.03, 0.01
    prints = [Footprint(f"B{k}", s, p, h, (p[0] + shift[0], p[1] + shift[1])) for k, (s, p, h) in enumerate(boxes)]
    lay = cage_layout(prints, n, r, l, c)
    centre = np.array(lay.centre)
    bodies = centre + np.array(lay.bodies)
    near = [min(point_box_distance(q, b.position, b.size, b.heading) for b in prints) for q in bodies]
    assert min(near) >= r + c - 1e-9
    assert sum(abs(d - (r + c)) < 1e-9 for d in near) >= 2
    ring = np.vstack([bodies, bodies[:1]])
    gaps = np.linalg.norm(np.diff(ring, axis=0), axis=1) - 2 * r
    assert gaps.max() < min(min(b.size) for b in prints) and gaps.min() >= c - 1e-9
    assert math.isclose(gaps.max(), lay.largest_gap, abs_tol=1e-9)
    d = np.array(shift) / np.hypot(*shift)
    np.testing.assert_allclose(lay.direction, d)
    axes = [
        (math.cos(prints[0].heading + k * math.pi / 2), math.sin(prints[0].heading + k * math.pi / 2)) for k in range(4)
    ]
    forward = max(axes, key=lambda e: float(np.dot(e, d)))  # the box side nearest the travel direction
    proj = np.array(lay.bodies) @ np.array(forward)
    assert len(lay.pushers) >= 2
    assert {int(i) for i in np.flatnonzero(proj < proj.min() + 1e-9)} == set(lay.pushers)  # the rear row
    np.testing.assert_allclose(np.array(lay.heads), np.array(lay.bodies) + l * d, atol=1e-11)
    starts = np.array(lay.starts())
    np.testing.assert_allclose(starts[:, :2], centre + 2.5 * np.array(lay.bodies), atol=1e-11)
    np.testing.assert_allclose(starts[:, 2], math.atan2(d[1], d[0]))
    np.testing.assert_allclose(lay.goal, centre + np.array(shift), atol=1e-11)


def test_too_few_robots_for_a_long_box_names_how_many_can() -> None:
    box = [Footprint("B1", (0.3, 0.08), (0.5, 0.5), 0.0, (1.5, 0.5))]
    with pytest.raises(
        CageError, match=r"6 robots cannot hold box\(es\) B1: .* smallest box side 0.08 m .* 7 robots can"
    ):
        cage_layout(box, 6, 0.04, 0.03, 0.01)
    assert cage_layout(box, 7, 0.04, 0.03, 0.01).largest_gap < 0.08
    with pytest.raises(CageError, match="no number up to 24 can"):
        cage_layout([Footprint("B1", (0.2, 0.001), (0.5, 0.5), 0.0, (1.5, 0.5))], 6, 0.04, 0.03, 0.01)


# ----------------------------------------------------------------------------- the file's keys

BAD: list[tuple[str, Any, str, str]] = [
    ("robots 3", {"robots": 3}, "subgroups[cage].formation.robots", "must be at least 4, got 3"),
    ("robots 65", {"robots": 65}, "subgroups[cage].formation.robots", "must be at most 64"),
    ("robots missing", {"robots": None}, "subgroups[cage].formation.robots", "missing required key"),
    ("unknown box", {"box": "B7"}, "subgroups[cage].formation.box", "unknown box id 'B7' (the [[boxes]] are B1)"),
    ("no box", {"box": []}, "subgroups[cage].formation.box", "must name at least one box"),
    ("box twice", {"box": ["B1", "B1"]}, "subgroups[cage].formation.box", "must name each box once"),
    ("clearance", {"clearance": -0.01}, "subgroups[cage].formation.clearance", "must be positive"),
    ("speed", {"speed": 0.0}, "subgroups[cage].formation.speed", "must be positive"),
    ("unknown key", {"radius": 0.3}, "subgroups[cage].formation.radius", "unknown key"),
    ("too few", {"robots": 4}, "subgroups[cage].formation.robots", "4 robots cannot hold box(es) B1"),
]


@pytest.mark.parametrize(("case", "keys", "field", "words"), BAD, ids=[b[0] for b in BAD])
def test_bad_cage_keys_are_refused_in_one_line(case: str, keys: dict[str, Any], field: str, words: str) -> None:
    raw = cage_raw(**{k: v for k, v in keys.items() if v is not None})
    for k in [k for k, v in keys.items() if v is None]:
        del raw["subgroups"][0]["formation"][k]
    with pytest.raises(ScenarioError) as e:
        from_dict(raw, "c.toml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"c.toml: {field}: ") and words in msg, msg


def _second_box(raw: dict[str, Any], **box: Any) -> dict[str, Any]:
    b2 = {"id": "B2", "size": [0.08, 0.08], "position": [0.45, 0.7], "heading": 0.3, "mass": 0.05, "friction": 0.3}
    raw["boxes"].append(b2 | {"goal": [1.45, 0.7]} | box)
    raw["subgroups"][0]["formation"]["box"] = ["B1", "B2"]
    return raw


def _edit(raw: dict[str, Any], what: str) -> dict[str, Any]:
    if what == "double-integrator":
        raw["dynamics"] = "double-integrator"
    elif what == "no world":
        del raw["world"], raw["boxes"]
    elif what == "targets":
        raw["subgroups"][0]["targets"] = ["T1"]
    elif what == "followers":
        raw["followers"] = [{"id": f"F{k}", "subgroup": "cage", "pose": [0.1 + 0.1 * k, 0.1, 0.0]} for k in range(5)]
    elif what == "follower radius":
        raw["followers"] = [{"id": f"F{k}", "subgroup": "cage", "pose": [0.1 + 0.1 * k, 0.1, 0.0]} for k in range(6)]
        raw["followers"][2]["radius"] = 0.05
    elif what == "apart":
        _second_box(raw, goal=[1.45, 0.8])
    elif what == "turned":
        _second_box(raw, heading=0.5)
    elif what == "at its goal":
        raw["boxes"][0]["goal"] = raw["boxes"][0]["position"]
    elif what == "wall":
        raw["boxes"][0]["position"] = [0.2, 0.5]
    elif what == "id taken":
        raw["subgroups"].append({"id": "G", "targets": ["cage-target"]})
        raw["targets"] = [{"id": "cage-target", "position": [1.0, 0.5]}]
    elif what == "caged twice":
        raw["subgroups"].append({"id": "G", "formation": {"shape": "cage", "box": "B1", "robots": 6}})
    return raw


WHOLE = [
    ("double-integrator", "subgroups[cage].formation.shape", 'a cage needs dynamics = "unicycle"'),
    ("no world", "subgroups[cage].formation.box", "a cage needs a [world] with its box in [[boxes]]"),
    ("targets", "subgroups[cage].targets", 'is derived from the box for shape = "cage" (leave it out)'),
    ("followers", "subgroups[cage].formation.robots", "is 6 but subgroup 'cage' lists 5 [[followers]]"),
    ("follower radius", "followers[F2].radius", "sized from [robot]'s radius and head_offset"),
    ("apart", "subgroups[cage].formation.box", "box B2 moves by [1, 0.1] (goal - position) but box B1 by [1, 0]"),
    ("turned", "subgroups[cage].formation.box", "is not box B1's (0.3 rad) plus a multiple of pi/2"),
    ("at its goal", "subgroups[cage].formation.box", "box B1's goal is its position"),
    ("wall", "subgroups[cage].formation.box", "across the wall x = 0: move the box away from it or list"),
    ("id taken", "subgroups[cage].formation.shape", "generates the id 'cage-target', which the file already uses"),
    ("caged twice", "subgroups[G].formation.box", "box B1 is already caged by subgroup 'cage'"),
]


@pytest.mark.parametrize(("what", "field", "words"), WHOLE, ids=[w[0] for w in WHOLE])
def test_cages_that_cannot_be_built_are_refused_in_one_line(what: str, field: str, words: str) -> None:
    with pytest.raises(ScenarioError) as e:
        from_dict(_edit(copy.deepcopy(RAW), what), "c.toml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"c.toml: {field}: ") and words in msg, msg


def test_huge_numbers_in_the_cage_keys_are_one_line_errors() -> None:
    for key in ("robots", "clearance", "speed", "max_accel"):
        for big in (10**400, -(2**64)):
            with pytest.raises(CorralError) as e:
                from_dict(cage_raw(**{key: big}), "c.toml")
            assert "\n" not in str(e.value) and f"formation.{key}:" in str(e.value)


def test_listed_followers_take_the_slots_in_file_order() -> None:
    raw = copy.deepcopy(RAW)
    poses = [[0.15 + 0.25 * k, 0.12 if k < 3 else 0.88, 0.0] for k in range(6)]
    raw["followers"] = [{"id": f"F{k}", "subgroup": "cage", "pose": p} for k, p in enumerate(poses)]
    sc = from_dict(raw, "<listed>")
    gen = load(EXAMPLE)
    assert [list(f.pose) for f in sc.followers] == poses
    assert sc.subgroups[0].formation == gen.subgroups[0].formation
    assert [(e.source, e.sink) for e in sc.edges][:2] == [("cage-target", "F0"), ("cage-target", "F5")]


def test_edges_of_its_own_replace_the_default_ring() -> None:
    raw = copy.deepcopy(RAW)
    raw["edges"] = [{"from": "cage-target", "to": f"cage-R{k}"} for k in range(1, 7)]
    sc = from_dict(raw, "<own>")
    assert [(e.source, e.sink) for e in sc.edges] == [("cage-target", f"cage-R{k}") for k in range(1, 7)]
    raw = cage_raw()
    raw["subgroups"][0] |= {"topology": "complete", "informed": ["cage-R3"], "weight": 2.0}
    sc = from_dict(raw, "<topology>")
    assert len(sc.edges) == 30 + 1 and {e.weight for e in sc.edges} == {2.0}


# ----------------------------------------------------------------------------- they deliver

#: (case, box overrides, robots): aspect ratios 1, 1.5, 3.3 across and 3.3 along the travel,
#: headings 0, 0.3 and 1.8 rad, and transport's two boxes (run in their own arena below).
DELIVER = [
    ("square", ["boxes.B1.size=[0.08,0.08]", "boxes.B1.heading=0"], 6),
    ("turned 0.3 rad", [], 6),
    ("wide across", ["boxes.B1.size=[0.2,0.06]", "boxes.B1.heading=0"], 8),
    ("long, turned 1.8 rad", ["boxes.B1.size=[0.06,0.2]", "boxes.B1.heading=1.8"], 8),
]


@pytest.mark.slow
@pytest.mark.parametrize(("case", "sets", "robots"), DELIVER, ids=[d[0] for d in DELIVER])
def test_a_cage_from_each_box_shape_delivers_its_box(case: str, sets: list[str], robots: int) -> None:
    sc = load(EXAMPLE, [*sets, f"subgroups.cage.formation.robots={robots}"])
    s = simulate(assemble(sc)).summary()
    (box,) = s["boxes"]
    assert box["delivered"] and box["final_distance"] <= 0.03, s["boxes"]
    assert s["box_escaped"] is False and s["delivery_time"] is not None


@pytest.mark.slow
def test_a_cage_of_transports_two_boxes_delivers_both() -> None:
    raw = transport_as_cage()
    raw["duration"] = 40.0
    s = simulate(assemble(from_dict(raw, "<cage>"))).summary()
    assert all(b["delivered"] and b["final_distance"] <= 0.03 for b in s["boxes"]), s["boxes"]
    assert s["box_escaped"] is False


@pytest.mark.slow  # a whole corral run (3 s): the resolved file itself is checked quickly above
def test_corral_run_writes_the_generated_cage_out(tmp_path: Path) -> None:
    """The run folder's scenario.toml holds the cage as offsets, its target, followers and
    edges, and loads back to the scenario that ran (but the c that "auto" chose)."""
    from corral.cli import main

    out = tmp_path / "run"
    assert main(["run", str(EXAMPLE), "--set", "duration=0.05", "--out", str(out), "--quiet", "--no-mcap"]) == 0
    text = (out / "scenario.toml").read_text()
    assert (
        'shape = "cage"' not in text
        and 'shape = "offsets"' in text
        and 'id = "cage-target"' in text
        and 'id = "cage-R6"' in text
    )
    ran = load(EXAMPLE, ["duration=0.05"])
    back = load(out / "scenario.toml")  # the run writes c = "auto" as the c it used
    assert dataclasses.replace(back, source=ran.source, controller=ran.controller) == ran
