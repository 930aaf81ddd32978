"""Object transportation by caging (issue 10): the rigid-body world, the boxes
moved only by contact, hold-back, the ``transport`` built-in delivering both
boxes, honest failure with boxes too heavy to push, the scenario keys and their
errors, and scenarios without a world running exactly as before."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corral import runs
from corral.cage import held_sigma, push_forces, push_lags, transport_check
from corral.cli import main
from corral.errors import ScenarioError
from corral.problem import Problem, assemble
from corral.report import check_report, format_report
from corral.scenario import builtin_names, dump_toml, load, loads, resolve
from corral.sim.caging import HeldTargets, WorldProbe, _outside_hull, loop_overrides
from corral.sim.engine import build_loop, simulate, simulate_batch
from corral.sim.gcc import ClosedFormTargets
from corral.sim.plants import HeadPointActuator, Unicycle, plant_for
from corral.sim.result import Result
from corral.sim.stages import Observation
from corral.sim.world import Box, World, mean_radius
from corral.viz.plotting import plot_trajectories

G = 9.81
TRANSPORT_TEXT = resolve("transport").read_text()
#: Where the written target motion ends (s): 1.2 m at 0.05 m/s with 0.02 m/s^2 ramps.
NOMINAL_ARRIVAL = 1.2 / 0.05 + 0.05 / 0.02


def problem(*overrides: str) -> Problem:
    return assemble(load("transport", list(overrides)))


@pytest.fixture(scope="module")
def transport() -> Result:
    """The built-in, as ``corral run transport`` runs it (hold-back on)."""
    return simulate(problem())


@pytest.fixture(scope="module")
def no_hold() -> Result:
    return simulate(problem("transport.hold_back=false", "duration=30"))


def box_gap(res: Result) -> np.ndarray:
    """(T, M, nb) distance from each robot's disc to each box (negative: overlap)."""
    boxes, pose = res.arrays["boxes"], res.pose
    assert pose is not None
    out = np.empty((len(res.t), res.M, boxes.shape[1]))
    for j, b in enumerate(res.scenario.boxes):
        d = pose[:, :, :2] - boxes[:, None, j, :2]
        c, s = np.cos(boxes[:, None, j, 2]), np.sin(boxes[:, None, j, 2])
        qx = np.abs(c * d[..., 0] + s * d[..., 1]) - b.size[0] / 2
        qy = np.abs(-s * d[..., 0] + c * d[..., 1]) - b.size[1] / 2
        inside = np.minimum(np.maximum(qx, qy), 0.0)
        out[:, :, j] = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + inside - res.scenario.robot.radius
    return out


# ----------------------------------------------------------------------------- the built-in delivers


def test_transport_delivers_both_boxes_within_5_cm(transport: Result) -> None:
    s = transport.summary()
    assert transport.status == "complete"
    assert [b["id"] for b in s["boxes"]] == ["B1", "B2"]
    assert all(b["delivered"] and b["final_distance"] <= 0.05 for b in s["boxes"]), s["boxes"]
    assert s["delivery_time"] is not None and s["delivery_time"] < 40.0
    assert s["cage_time"] is not None and s["cage_time"] < 5.0
    assert s["box_escaped"] is False
    assert 0.1 < s["max_contact_force"] < 3.0  # the boxes need 0.147 N each to slide
    # the boxes travelled the 1.2 m by being pushed: they started at rest where they were
    boxes = transport.arrays["boxes"]
    assert boxes.shape == (len(transport.t), 2, 3)
    assert np.allclose(boxes[0, :, :2], [[0.4, 0.45], [0.4, 0.55]])
    assert (boxes[-1, :, 0] - boxes[0, :, 0] > 1.1).all()


def test_bodies_do_not_pass_through_each_other(transport: Result) -> None:
    assert box_gap(transport).min() > -1e-3  # robots and boxes overlap by under a millimetre
    assert transport.min_distance > 2 * 0.04 - 1e-3  # robot discs likewise


def test_robots_stay_nonholonomic_and_within_their_limits(transport: Result) -> None:
    """The lateral no-slip constraint: a robot moves along its heading, up to the one-step
    lag of the semi-implicit integration (v w dt^2); speeds respect max_speed / max_angular_speed."""
    pose, dt = transport.pose, transport.scenario.dt
    assert pose is not None
    step = np.diff(pose[:, :, :2], axis=0)
    th = pose[:-1, :, 2]
    lateral = -step[..., 0] * np.sin(th) + step[..., 1] * np.cos(th)
    forward = step[..., 0] * np.cos(th) + step[..., 1] * np.sin(th)
    assert np.abs(lateral).max() <= 1.1 * 0.2 * 6.0 * dt**2
    assert np.abs(forward).max() / dt <= 0.2 * (1 + 1e-9)
    turn = np.diff(np.unwrap(pose[:, :, 2], axis=0), axis=0) / dt
    assert np.abs(turn).max() <= 6.0 * (1 + 1e-9)


def test_hold_back_holds_the_targets_until_the_cage_forms(transport: Result) -> None:
    s = transport.summary()
    x_E, t = transport.x_E, transport.t
    early = t < s["cage_time"]
    assert np.allclose(x_E[early][:, :, [0, 2]], [[0.4, 0.45], [0.4, 0.55]])  # the targets waited
    assert s["targets_arrival_time"] > NOMINAL_ARRIVAL  # and arrived later than written
    # a held target's velocity is the derivative of its position along the run
    v_num = np.gradient(x_E[:, 0, 0], t)
    assert np.abs(v_num - x_E[:, 0, 1]).max() < 2e-3


def test_hold_back_on_and_off_both_measured(transport: Result, no_hold: Result) -> None:
    on, off = transport.summary(), no_hold.summary()
    assert all(b["delivered"] for b in off["boxes"]), off["boxes"]
    assert off["targets_arrival_time"] == pytest.approx(NOMINAL_ARRIVAL, abs=0.02)  # as written
    assert on["targets_arrival_time"] > off["targets_arrival_time"]
    assert off["delivery_time"] < on["delivery_time"]
    # without hold-back the cage forms while the targets already move, and hits the boxes harder
    assert off["max_contact_force"] > on["max_contact_force"]


def test_a_box_that_leaves_the_cage_is_reported(transport: Result) -> None:
    """box_escaped names the first box whose centre leaves the robots' convex hull after
    the cage formed, and when; it is then not delivered."""
    boxes = transport.arrays["boxes"].copy()
    late = transport.t >= 30.0
    boxes[late, 1, 1] += 0.5  # B2 jumps out of the cage at t = 30 s
    s = dataclasses.replace(transport, arrays={**transport.arrays, "boxes": boxes}).summary()
    assert s["box_escaped"] == {"id": "B2", "time": 30.0}
    assert [b["delivered"] for b in s["boxes"]] == [True, False]
    assert s["delivery_time"] is None


def test_trajectories_draw_the_boxes(transport: Result) -> None:
    fig = plot_trajectories(transport)
    ax = fig.axes[0]
    labels = ax.get_legend_handles_labels()[1]
    assert {"box at start", "box at end"} <= set(labels)
    assert len(ax.patches) >= 1 + transport.M + 2  # arena, robot discs, tolerance circles


# ----------------------------------------------------------------------------- contact only, and no fake success


def test_boxes_move_only_by_contact() -> None:
    """With the boxes out of the cage's way, they stay where they are (to 1 mm)."""
    res = simulate(problem("duration=30", "boxes.B1.position=[1.0,0.9]", "boxes.B2.position=[1.2,0.9]"))
    boxes = res.arrays["boxes"]
    assert np.abs(boxes - boxes[0]).max() < 1e-3
    assert res.arrays["contact_force"].max() == 0.0
    assert not any(b["delivered"] for b in res.summary()["boxes"])


@pytest.mark.parametrize("hold_back", [True, False])
def test_boxes_too_heavy_to_push_are_not_delivered(hold_back: bool) -> None:
    """Boxes 1000 times heavier than the whole cage can push (6 x max_force) barely move
    and are reported as not delivered, whether the targets wait (hold-back) or not."""
    pb = problem()
    cage = float(pb.robots.max_force.sum())
    mass = 1000 * cage / (0.3 * G)
    duration = 10 if hold_back else 30  # long enough for the unheld targets to arrive
    heavy = [f"boxes.B1.mass={mass}", f"boxes.B2.mass={mass}", f"transport.hold_back={str(hold_back).lower()}"]
    res = simulate(problem(*heavy, f"duration={duration}"))
    s = res.summary()
    boxes = res.arrays["boxes"]
    assert np.abs(boxes[:, :, :2] - boxes[0, :, :2]).max() < 1e-3
    assert [b["delivered"] for b in s["boxes"]] == [False, False]
    assert all(b["final_distance"] > 1.1 for b in s["boxes"])
    assert s["delivery_time"] is None
    if hold_back:  # the targets wait for a cage that cannot move: they never arrive
        assert s["targets_arrival_time"] is None
    else:  # the targets arrive, the boxes do not: that is no success
        assert s["targets_arrival_time"] == pytest.approx(NOMINAL_ARRIVAL, abs=0.02)
        assert s["final_error"] > 1.0


# ----------------------------------------------------------------------------- the world itself


def free_box(mass: float = 0.05, friction: float = 0.3) -> tuple[World, object]:
    robots = problem().robots
    one = dataclasses.replace(robots, **{k: v[:1] for k, v in vars(robots).items()})
    world = World(one, (Box("B", (0.08, 0.08), (1.0, 0.5), 0.0, mass, friction),), size=(2.0, 1.0), substep=0.001)
    state = world.initial_state(np.array([[[0.2, 0.5, 0.0]]]))
    return world, state


def test_ground_friction_is_coulomb() -> None:
    """A box sliding at v0 stops after v0^2 / (2 mu g); spinning at w0, after
    w0^2 I / (2 mu m g r_mean) radians."""
    world, st = free_box()
    box = st.boxes[0]  # type: ignore[attr-defined]
    box.velocity = (0.3, 0.0)
    act = HeadPointActuator(world.robots)
    for _ in range(100):
        world.step(st, np.zeros((1, 1, 2)), 0.01, act)  # type: ignore[arg-type]
    assert box.position.x - 1.0 == pytest.approx(0.3**2 / (2 * 0.3 * G), rel=0.02)
    assert abs(box.velocity.x) < 1e-9
    world, st = free_box()
    box = st.boxes[0]  # type: ignore[attr-defined]
    box.angular_velocity = 5.0
    for _ in range(100):
        world.step(st, np.zeros((1, 1, 2)), 0.01, act)  # type: ignore[arg-type]
    inertia = 0.05 * (0.08**2 + 0.08**2) / 12
    assert box.angle == pytest.approx(5.0**2 * inertia / (2 * 0.3 * 0.05 * G * mean_radius((0.08, 0.08))), rel=0.02)


def _limit_surface_slide(v0: float, w0: float, r: float, mass: float, inertia: float, mu: float) -> tuple[float, float]:
    """Distance and angle a box sliding at v0 and spinning at w0 covers before it stops
    under the ellipsoidal limit surface with maximal dissipation: the friction wrench
    (F, tau) = (F_max v, tau_max w r) / |(v, w r)|, integrated by explicit Euler."""
    f_max, t_max = mu * mass * G, mu * mass * G * r
    x = th = 0.0
    v, w, h = v0, w0, 1e-6
    while v > 0 or w > 0:
        n = math.hypot(v, w * r)
        x, th = x + v * h, th + w * h
        v, w = max(0.0, v - f_max * v / n / mass * h), max(0.0, w - t_max * w * r / n / inertia * h)
    return x, th


def test_sliding_while_turning_meets_the_ellipsoidal_limit_surface() -> None:
    """A box that slides and spins at once (v0 = w0 r) is resisted by a friction wrench
    on the ellipse (F / F_max)^2 + (tau / tau_max)^2 = 1, not by both full caps: it
    goes as far and turns as much as the limit surface says (to 2 %), about 1.4 times
    what independent caps would allow."""
    world, st = free_box()
    box = st.boxes[0]  # type: ignore[attr-defined]
    r = mean_radius((0.08, 0.08))
    box.velocity, box.angular_velocity = (0.3, 0.0), 0.3 / r
    act = HeadPointActuator(world.robots)
    for _ in range(100):
        world.step(st, np.zeros((1, 1, 2)), 0.01, act)  # type: ignore[arg-type]
    assert abs(box.velocity.x) < 1e-9 and abs(box.angular_velocity) < 1e-9
    inertia = 0.05 * (0.08**2 + 0.08**2) / 12
    x, th = _limit_surface_slide(0.3, 0.3 / r, r, 0.05, inertia, 0.3)
    assert box.position.x - 1.0 == pytest.approx(x, rel=0.02)
    assert box.angle == pytest.approx(th, rel=0.02)
    independent = 0.3**2 / (2 * 0.3 * G)  # the slide under a full force cap, whatever the spin
    assert box.position.x - 1.0 > 1.3 * independent


def test_mean_radius_closed_form() -> None:
    xs = (np.arange(400) + 0.5) / 400 - 0.5
    X, Y = np.meshgrid(0.3 * xs, 0.1 * xs)
    assert mean_radius((0.3, 0.1)) == pytest.approx(float(np.hypot(X, Y).mean()), rel=1e-4)
    assert mean_radius((1.0, 1.0)) == pytest.approx(0.38260, abs=1e-5)


def test_world_without_boxes_is_the_unicycle_model() -> None:
    """In free space the world's robots follow eq. (4): the head points agree with the
    RK4 unicycle to first order in the physics sub-step."""
    sc = dataclasses.replace(load("transport", ["duration=5"]), boxes=())
    ref = simulate(assemble(sc), plant=Unicycle(assemble(sc).robots))

    def gap(substep: float) -> float:
        world = dataclasses.replace(sc.world, substep=substep)  # type: ignore[type-var]
        res = simulate(assemble(dataclasses.replace(sc, world=world)))
        assert res.dynamics == "rigid-body unicycle"
        return float(np.abs(res.x_F[:, :, [0, 2]] - ref.x_F[:, :, [0, 2]]).max())

    coarse, fine = gap(0.01), gap(0.0025)
    assert coarse < 6e-3
    assert fine < coarse / 2.5


def test_world_runs_one_copy() -> None:
    """The world plant takes one copy; a batch of a world runs its copies one after another."""
    pb = problem("duration=0.1")
    with pytest.raises(ValueError, match="batch size 1"):
        build_loop(pb).plant.initial_state(np.stack([pb.pose0, pb.pose0]))
    a, b = simulate_batch(pb, np.stack([pb.pose0, pb.pose0]))
    assert a.status == b.status == "complete" and np.array_equal(a.x, b.x)


def test_outside_hull() -> None:
    square = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]] * 4)
    p = np.array([[0.5, 0.5], [1.5, 0.5], [1.0, 0.5], [-0.01, 0.99]])
    assert _outside_hull(square, p).tolist() == [False, True, False, True]


# ----------------------------------------------------------------------------- hold-back as a target source


def test_held_targets_ramp_pause_and_resume() -> None:
    pb = problem()
    held = HeldTargets.for_problem(pb)
    ts = held.initial(1)
    sensed = pb  # unused by states
    x0 = held.states(ts, 0.0, sensed)  # type: ignore[arg-type]
    assert np.allclose(x0, pb.targets.states(0.0)[None])

    def obs(err: float, x_E: np.ndarray) -> Observation:
        h = pb.formation.h(0.0)
        ref = h + pb.steady.S @ x_E[0]  # type: ignore[union-attr]
        heads = ref.copy()
        heads[:, 0] += err
        return Observation(
            t=0.0,
            heads=heads[None],
            targets=x_E,
            centres=heads[None][..., [0, 2]],
            radii=pb.robots.radius,
            pose=None,
            h=h,
            gamma=np.zeros((len(h), 2)),
            xi=np.zeros((1, *h.shape)),
        )

    dt = 0.01
    for _ in range(100):  # formed: the clock speeds up to full rate over hold_ramp = 1 s
        ts = held.advance(ts, obs(0.0, held.states(ts, 0.0, None)), dt)  # type: ignore[arg-type]
    assert ts[1][0] == pytest.approx(1.0)
    assert ts[0][0] == pytest.approx(0.5, abs=1e-9)  # the integral of a linear ramp
    for _ in range(150):  # the cage falls behind: the clock slows to a stop
        ts = held.advance(ts, obs(0.05, held.states(ts, 0.0, None)), dt)  # type: ignore[arg-type]
    assert ts[1][0] == 0.0
    tau = ts[0][0]
    x = held.states(ts, 0.0, None)  # type: ignore[arg-type]
    assert np.all(x[..., [1, 3]] == 0.0)  # paused targets do not claim to move
    ts = held.advance(ts, obs(0.05, x), dt)  # type: ignore[arg-type]
    assert ts[0][0] == tau


def test_check_states_the_force_budget_and_what_hold_back_does_to_sigma() -> None:
    pb = problem()
    notes, warnings = transport_check(pb)
    text = "\n".join(notes)
    assert "force budget" in text and "0.147 N each" in text
    assert held_sigma(pb) == pytest.approx(0.02 + 0.05 / 1.0)
    assert "sigma' = sigma + v_max / hold_ramp" in text and "mu = 0.1 exceeds it" in text
    assert "the Theorem 2 bound becomes" in text
    assert warnings == []
    assert push_forces(pb, 0.03).tolist() == [0.5] * 6  # stiff enough to saturate at the threshold
    assert push_lags(pb, 0.3 * 0.05 * G).max() < 0.005
    _, heavy = transport_check(problem("boxes.B1.mass=0.3", "transport.hold_ramp=0.2"))
    assert len(heavy) == 2 and "heaviest box" in heavy[0] and "does not exceed the held targets' sigma'" in heavy[1]
    off, _ = transport_check(problem("transport.hold_back=false"))
    assert "hold-back: off" in "\n".join(off)
    report = check_report(pb)
    assert report["ok"] and report["transport"] == notes
    assert "transport\n  world: a 2 x 1 m arena" in format_report(report)
    assert "transport" not in check_report(assemble(load("enclosing")))


# ----------------------------------------------------------------------------- scenarios without a world are unchanged


@pytest.mark.parametrize("name", [n for n in builtin_names() if n != "transport"])
def test_scenarios_without_a_world_are_unchanged(name: str) -> None:
    sc = load(name)
    assert sc.world is None and sc.boxes == ()
    pb = assemble(sc)
    assert loop_overrides(pb) == {}
    if pb.design is not None:
        loop = build_loop(pb)
        assert type(loop.plant) is type(plant_for(sc.dynamics, pb.robots))
        assert isinstance(loop.targets, ClosedFormTargets)
        assert not any(isinstance(p, WorldProbe) for p in loop.probes)
    text = dump_toml(sc)
    assert "[world]" not in text and "[[boxes]]" not in text and "[transport]" not in text


def test_a_run_without_a_world_is_the_one_it_was() -> None:
    """The same arrays and summary as the loop wired by hand with the pre-world stages."""
    pb = assemble(load("enclosing", ["duration=3"]))
    now = simulate(pb, engine="reference")
    before = simulate(pb, plant=Unicycle(pb.robots), targets=ClosedFormTargets(pb.targets), engine="reference")
    assert now.arrays.keys() == before.arrays.keys()
    for k in now.arrays:
        assert np.array_equal(now.arrays[k], before.arrays[k]), k
    keys = set(now.summary())
    assert not keys & {"boxes", "delivery_time", "box_escaped", "max_contact_force"}


# ----------------------------------------------------------------------------- the scenario keys


def test_transport_scenario_round_trips() -> None:
    sc = load("transport")
    assert sc.world is not None and sc.world.size == (2.0, 1.0) and sc.world.walls
    assert [b.id for b in sc.boxes] == ["B1", "B2"]
    assert sc.boxes[0].goal == (1.6, 0.45) and sc.boxes[0].mass == 0.05
    assert sc.transport.hold_back and sc.transport.hold_threshold == 0.03
    assert loads(dump_toml(sc), "<dump>") == dataclasses.replace(sc, source="<dump>")


def test_transport_defaults() -> None:
    text = TRANSPORT_TEXT.replace("[transport]\nhold_back = true\nhold_threshold = 0.03\n", "[transport]\n")
    text = text.replace("heading = 0.0\n", "").replace("substep = 0.01\ncontact_friction = 0.3\n", "")
    sc = loads(text)
    assert sc.transport.hold_back is True and sc.transport.hold_threshold == 0.03
    assert sc.transport.deliver_tolerance == 0.05
    assert sc.boxes[0].heading == 0.0
    assert sc.world is not None and sc.world.substep == 0.01 and sc.world.contact_friction == 0.3


def _without(text: str, header: str) -> str:
    """``text`` without the ``header`` sections (each up to the next blank line)."""
    out, skip = [], False
    for line in text.splitlines(keepends=True):
        if line.strip() == header:
            skip = True
        elif skip and not line.strip():
            skip = False
            continue
        if not skip:
            out.append(line)
    return "".join(out)


# (case id, overrides of the built-in, field named, words in the problem)
BAD: list[tuple[str, list[str], str, str]] = [
    ("world-size", ["world.size=[2.0,-1.0]"], "world.size", "must be positive"),
    ("world-size-shape", ["world.size=[2.0]"], "world.size", "array of 2 numbers"),
    ("world-walls", ["world.walls=1"], "world.walls", "must be true or false"),
    ("world-unknown", ["world.colour=1"], "world.colour", "unknown key"),
    ("world-substep", ["world.substep=0"], "world.substep", "must be positive"),
    ("world-friction", ["world.contact_friction=-0.1"], "world.contact_friction", "non-negative"),
    ("world-dynamics", ["dynamics=double-integrator"], "world", 'needs dynamics = "unicycle"'),
    ("robot-outside", ["followers.R1.pose=[-0.5,0.4,0.0]"], "followers[R1].pose", "robot R1 lies outside the arena"),
    ("robot-wall", ["followers.R1.pose=[0.02,0.4,0.0]"], "followers[R1].pose", "robot R1 overlaps the wall x = 0"),
    (
        "robot-edge",
        ["followers.R2.pose=[0.4,0.02,0.0]", "world.walls=false"],
        "followers[R2].pose",
        "robot R2 lies partly outside the arena",
    ),
    ("robot-robot", ["followers.R2.pose=[0.2,0.38,0.0]"], "followers[R2].pose", "robot R2 overlaps robot R1"),
    ("box-robot", ["boxes.B1.position=[0.19,0.38]"], "boxes[B1].position", "box B1 overlaps robot R1"),
    ("box-box", ["boxes.B2.position=[0.43,0.48]"], "boxes[B2].position", "box B2 overlaps box B1"),
    ("box-wall", ["boxes.B1.position=[1.0,0.97]"], "boxes[B1].position", "box B1 overlaps the wall y = 1"),
    ("box-turned-wall", ["boxes.B1.position=[1.0,0.95]", "boxes.B1.heading=0.785"], "boxes[B1].position", "wall"),
    ("box-outside", ["boxes.B1.position=[2.5,0.45]"], "boxes[B1].position", "box B1 lies outside the arena"),
    ("box-goal", ["boxes.B1.goal=[2.5,0.45]"], "boxes[B1].goal", "the goal of box B1 lies outside"),
    ("box-mass", ["boxes.B1.mass=0"], "boxes[B1].mass", "must be positive"),
    ("box-friction", ["boxes.B2.friction=-0.3"], "boxes[B2].friction", "non-negative"),
    ("box-size", ["boxes.B1.size=[0.08]"], "boxes[B1].size", "array of 2 numbers"),
    ("box-size-sign", ["boxes.B1.size=[0.08,0.0]"], "boxes[B1].size", "positive"),
    ("box-heading", ['boxes.B1.heading="north"'], "boxes[B1].heading", "must be a number"),
    ("box-unknown", ["boxes.B1.colour=1"], "boxes[B1].colour", "unknown key"),
    ("box-id", ["boxes.B2.id=B1"], "boxes[B1].id", "duplicate box id"),
    ("hold-back", ["transport.hold_back=1"], "transport.hold_back", "must be true or false"),
    ("hold-threshold", ["transport.hold_threshold=0"], "transport.hold_threshold", "must be positive"),
    ("tolerance", ["transport.deliver_tolerance=-1"], "transport.deliver_tolerance", "must be positive"),
    ("hold-ramp", ["transport.hold_ramp=0"], "transport.hold_ramp", "must be positive"),
    ("transport-unknown", ["transport.speed=1"], "transport.speed", "unknown key"),
]


@pytest.mark.parametrize(("overrides", "field", "words"), [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_world_and_boxes_get_one_line_errors(overrides: list[str], field: str, words: str) -> None:
    with pytest.raises(ScenarioError) as ei:
        load("transport", overrides)
    err = ei.value
    assert err.field == field, str(err)
    assert words in err.problem, str(err)
    assert str(err).endswith(f"{field}: {err.problem}")
    assert getattr(err, "scenario", err.source) == "transport"  # an override's error names the override too
    assert "\n" not in str(err)


@pytest.mark.parametrize(
    ("header", "field", "words"),
    [
        ("[world]", "boxes[B1]", "needs a world to lie in: add [world]"),
        ("[[boxes]]", "transport", "only for scenarios with [[boxes]]"),
    ],
)
def test_sections_that_need_another(header: str, field: str, words: str) -> None:
    text = _without(TRANSPORT_TEXT, header)
    with pytest.raises(ScenarioError) as ei:
        loads(text, "t.toml")
    assert ei.value.field == field and words in ei.value.problem, str(ei.value)


# ----------------------------------------------------------------------------- the command line


#: The entries the caging code adds to a summary (corral.sim.caging.delivery_summary).
DELIVERY = ("boxes", "delivery_time", "cage_time", "box_escaped", "max_contact_force", "targets_arrival_time")


def test_corral_run_writes_boxes_and_delivery_metrics(tmp_path: Path) -> None:
    out = tmp_path / "tr"
    assert main(["run", "transport", "--out", str(out), "--quiet", "--set", "duration=3"]) == 0
    with np.load(out / "run.npz") as z:
        assert z["boxes"].shape == (301, 2, 3) and z["contact_force"].shape == (301, 6)
    s = json.loads((out / "summary.json").read_text())
    assert {"boxes", "delivery_time", "box_escaped", "max_contact_force", "cage_time"} <= set(s)
    assert [b["delivered"] for b in s["boxes"]] == [False, False] and s["delivery_time"] is None
    assert math.isfinite(s["max_contact_force"])
    assert (out / "trajectories.png").stat().st_size > 0
    assert "[[boxes]]" in (out / "scenario.toml").read_text()
    back = runs.load(out)  # a run folder stands alone: the metrics come back from its arrays
    assert back.summary()["boxes"] == s["boxes"] and back.summary()["max_contact_force"] == s["max_contact_force"]
    # ... also in a fresh process, where nothing but runs.load has imported the caging code
    code = (
        "import json, sys; from corral import io, runs; "
        "s = io.clean(runs.load(sys.argv[1]).summary()); "
        "print(json.dumps([list(s), {k: s[k] for k in DELIVERY}, 'corral.sim.engine' in sys.modules]))"
    ).replace("DELIVERY", repr(sorted(DELIVERY)))
    r = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True, check=True)
    keys, delivery, engine_loaded = json.loads(r.stdout)
    assert keys == list(s) and not engine_loaded  # the same entries, in the same order
    assert delivery == {k: s[k] for k in DELIVERY}


def test_run_says_what_happened_to_the_boxes() -> None:
    """The run paragraph names each box's delivery and the delivery time."""
    from corral.cli import _paragraph

    s = {
        "convergence_time": 1.0, "tolerance": 0.01, "status": "complete", "min_distance": 0.1,
        "scenario": "transport", "dynamics": "rigid-body unicycle", "law": "continuous", "c": 2.8,
        "steps": 10, "simulated_time": 0.1, "wall_time_s": 0.1, "final_error": 0.01, "xi_norm_final": 0.1,
        "saturated_steps": 0, "delivery_time": None, "box_escaped": {"id": "B2", "time": 12.5},
        "boxes": [{"id": "B1", "final_distance": 0.012, "delivered": True},
                  {"id": "B2", "final_distance": 0.4, "delivered": False}],
    }  # fmt: skip
    text = _paragraph(s, Path("out"))
    assert "B1 delivered (0.012 m from its goal)" in text and "B2 NOT delivered (0.400 m" in text
    assert "not all delivered" in text and "box B2 left the cage at t = 12.50 s" in text
    assert "Boxes" not in _paragraph({k: v for k, v in s.items() if k != "boxes"}, Path("out"))


def test_max_contact_force_is_over_every_plant_step_not_only_the_logged_ones() -> None:
    """Logging changes nothing physical: logged every 7th step, the run reports the
    largest contact force of the run logged at every step (where the logs hold every
    step), and more than its own logs show."""
    every = simulate(assemble(load("transport", ["duration=12", "log_every=1"])))
    sparse = simulate(assemble(load("transport", ["duration=12", "log_every=7"])))
    want = float(every.arrays["contact_force"].max())
    assert want > 0.05  # the cage pushed
    assert every.summary()["max_contact_force"] == want
    assert sparse.summary()["max_contact_force"] == want
    assert float(sparse.arrays["contact_force"].max()) < want
