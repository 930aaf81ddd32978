"""Randomised starts are held to the rules of written ones, per seed (issue 18, class 6).

The oracle of every verdict is the loader's own pure-Python geometry
(:mod:`corral.scenario.geometry`, the rules of written starts), applied to the
draws remade here from ``numpy.random.default_rng(seed)``, not the numpy checks
of :mod:`corral.sim.starts`.
"""

from __future__ import annotations

import numpy as np
import pytest

import corral
from corral.cli import main
from corral.scenario import geometry
from corral.scenario.sections import obstacle_distance
from corral.sim.engine import simulate, simulate_seeds
from corral.sim.starts import check_starts, draw, start_conflict, validate


def problem(name: str, *overrides: str) -> corral.Problem:
    return corral.assemble(corral.load(name, list(overrides)))


def drawn(pb: corral.Problem, seed: int) -> np.ndarray:
    """The seed's drawn centre poses, remade from the documented draw."""
    g = np.random.default_rng(seed)
    return np.asarray(pb.pose0) + (2.0 * g.random((pb.network.M, 3)) - 1.0) * np.asarray(pb.scenario.randomize.pose)


def breaks_a_rule(pb: corral.Problem, pose: np.ndarray) -> bool:
    """The loader's rules for written starts, in its own pure-Python geometry."""
    sc = pb.scenario
    r = [f.robot.radius for f in sc.followers]
    c = [(float(p[0]), float(p[1])) for p in pose]
    if sc.world is not None:
        for p, ri in zip(c, r, strict=True):
            if not geometry.inside_arena(p, sc.world.size) or geometry.outside_arena([p], sc.world.size, ri):
                return True
    for b in sc.boxes:
        if any(geometry.disc_overlaps_box(p, ri, b.position, b.size, b.heading) for p, ri in zip(c, r, strict=True)):
            return True
    for ob in sc.obstacles:
        if any(obstacle_distance(ob, p) - ri < -geometry.TOUCH for p, ri in zip(c, r, strict=True)):
            return True
    if sc.world is not None or sc.obstacles or sc.safety.method != "none":
        for i in range(len(c)):
            for j in range(i):
                if geometry.discs_overlap(c[i], r[i], c[j], r[j]):
                    return True
    return False


def test_the_issues_spread_beyond_the_walls_is_refused_by_check_run_and_the_api(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """transport with pose = [1, 1, 0.1]: check and run exit 2, simulate raises, naming seed 0 and a robot."""
    over = "randomize.pose=[1.0, 1.0, 0.1]"
    pb = problem("transport", over)
    assert breaks_a_rule(pb, drawn(pb, 0))
    with pytest.raises(corral.ScenarioError, match=r"randomize\.pose: seed 0: robot R\d's randomised start .* world"):
        simulate(pb)
    assert main(["check", "transport", "--set", over]) == 2
    err = capsys.readouterr().err
    assert "seed 0: robot R" in err and "lower [randomize] pose" in err and len(err.strip().splitlines()) == 1


def test_one_robot_past_a_wall_is_named_with_the_wall() -> None:
    pb = problem("transport")
    pose = np.array(pb.pose0)
    pose[2, :2] = [1.98, 0.5]  # R3's body (radius 0.04) crosses x = 2
    assert start_conflict(pb, pose) == (2, "overlaps the world's wall x = 2")
    with pytest.raises(corral.ScenarioError, match=r"seed 7: robot R3's randomised start \[1\.98, 0\.5\]"):
        check_starts(pb, pose, seed=7)


def test_a_robot_drawn_into_a_box_is_refused() -> None:
    pb = problem("transport")
    pose = np.array(pb.pose0)
    box = pb.scenario.boxes[1]
    pose[4, :2] = box.position
    assert breaks_a_rule(pb, pose)
    assert start_conflict(pb, pose) == (4, f"overlaps box {box.id}")


def test_a_robot_drawn_onto_an_obstacle_is_refused() -> None:
    pb = problem("obstacles")
    pose = np.array(pb.pose0)
    ob = pb.scenario.obstacles[0]
    pose[3, :2] = ob.center
    assert breaks_a_rule(pb, pose)
    assert start_conflict(pb, pose) == (3, f"overlaps obstacle {ob.id}")


def test_robots_drawn_onto_each_other_are_refused_naming_both() -> None:
    pb = problem("obstacles")
    pose = np.array(pb.pose0)
    pose[4, :2] = pose[1, :2] + [0.05, 0.0]  # radii 0.04: 0.03 m deep
    assert breaks_a_rule(pb, pose)
    names = pb.network.followers
    assert start_conflict(pb, pose) == (4, f"overlaps robot {names[1]}'s start")


def test_robots_may_overlap_without_a_world_or_avoidance() -> None:
    """Point robots (no world, no avoidance) may start anywhere, as written starts may."""
    pb = problem("rendezvous", "randomize.pose=[5.0, 5.0, 0.0]")
    pose = np.zeros((pb.network.M, 3))
    assert not breaks_a_rule(pb, pose) and start_conflict(pb, pose) is None
    validate(pb, range(20))


def test_a_heading_only_randomisation_is_never_refused() -> None:
    """Turning a robot moves no body: a wide heading spread runs on transport."""
    pb = problem("transport", "randomize.pose=[0.0, 0.0, 3.1]", "duration=0.05")
    validate(pb, range(50))
    s = draw(pb, [0, 1])
    assert (s.pose0[:, :, :2] == np.asarray(pb.pose0)[None, :, :2]).all()
    assert (s.pose0[0, :, 2] != s.pose0[1, :, 2]).any()
    assert simulate(pb).status == "complete"


def test_a_spread_fine_for_seed_0_but_not_for_a_later_seed_names_that_seed() -> None:
    """The first seed whose draw breaks a rule (the oracle's) is the one named, by
    validate (check, sweep) and by a batch over seeds, before anything runs."""
    over = "randomize.pose=[0.25, 0.25, 0.0]"
    pb = problem("obstacles", over)
    verdicts = [breaks_a_rule(pb, drawn(pb, s)) for s in range(40)]
    assert not verdicts[0] and any(verdicts)  # the spread is fine for seed 0
    bad = verdicts.index(True)
    for s in range(bad):
        validate(pb, [s])
        assert start_conflict(pb, draw(pb, [s]).pose0[0]) is None
    with pytest.raises(corral.ScenarioError, match=rf"randomize\.pose: seed {bad}: robot R\d's randomised start"):
        validate(pb, range(40))
    ran: list[int] = []
    control = corral.sim.control.RunControl(progress=lambda k, n: ran.append(k))
    with pytest.raises(corral.ScenarioError, match=rf"seed {bad}:"):
        simulate_seeds(pb, list(range(bad + 1)), engine="reference", control=control)
    assert ran == []  # refused before any step


def test_a_sweep_validates_every_seed_before_running(capsys: pytest.CaptureFixture[str], tmp_path: object) -> None:
    over = "randomize.pose=[0.25, 0.25, 0.0]"
    pb = problem("obstacles", over)
    bad = [breaks_a_rule(pb, drawn(pb, s)) for s in range(40)].index(True)
    out = f"{tmp_path}/sweep"
    assert main(["sweep", "obstacles", "--seeds", "40", "--set", over, "--set", "duration=0.1", "--out", out]) == 2
    assert f"seed {bad}: robot R" in capsys.readouterr().err
