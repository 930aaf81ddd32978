"""The [[obstacles]] and [safety] keys: their one-line errors, round trip, the start
refusals, the check lines, the avoidance metrics on crafted logs (closed forms), and
the built-ins obstacles and swap."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from corral import assemble, load
from corral.errors import ScenarioError
from corral.obstacles import Circle, Polygon, Wall
from corral.report import check_report, format_report
from corral.safety import SafetySettings
from corral.scenario import SAFETY_GAINS, dump_toml, loads
from corral.sim import avoidance
from corral.sim.result import Result
from corral.sim.starts import draw


def rendezvous_text() -> str:
    from corral.scenario.files import resolve

    return resolve("rendezvous").read_text()


def scenario(extra: str, overrides: list[str] | None = None):  # type: ignore[no-untyped-def]
    """Rendezvous (target T at (1.2, 0.5), robots R1..R4 of radius 0.04 on the left) plus ``extra``."""
    import tomllib

    from corral.scenario import apply_overrides, from_dict

    raw = tomllib.loads(rendezvous_text() + "\n" + extra)
    apply_overrides(raw, overrides or [], "<override>")
    return from_dict(raw, "s.toml")


CIRCLE = '[[obstacles]]\nid = "O1"\nshape = "circle"\ncenter = [1.2, 0.5]\nradius = 0.1\n'
SQUARE = '[[obstacles]]\nid = "P"\nshape = "polygon"\nvertices = [[1.5, 0.0], [1.5, 0.2], [1.7, 0.2], [1.7, 0.0]]\n'
WALL = '[[obstacles]]\nid = "W"\nshape = "wall"\npoints = [[1.0, 1.0], [1.5, 1.0]]\n'


# ----------------------------------------------------------------------------- the keys


def test_every_shape_is_read_and_assembled() -> None:
    sc = scenario(CIRCLE + SQUARE + WALL + '[safety]\nmethod = "cbf"\nmargin = 0.02\n')
    assert [o.shape for o in sc.obstacles] == ["circle", "polygon", "wall"]
    pb = assemble(sc)
    c, p, w = pb.obstacles
    assert isinstance(c, Circle) and isinstance(p, Polygon) and isinstance(w, Wall)
    assert c.radius == 0.1 and c.center.tolist() == [1.2, 0.5]
    assert w.points.tolist() == [[1.0, 1.0], [1.5, 1.0]]
    assert pb.safety == SafetySettings(method="cbf", margin=0.02)
    assert assemble(load("rendezvous")).safety == SafetySettings(method="none")
    assert assemble(load("rendezvous")).obstacles == ()


def test_gains_default_as_the_safety_settings() -> None:
    d = SafetySettings()
    names = [f.name for f in dataclasses.fields(SafetySettings)]
    assert names == ["method", "margin", "range", *SAFETY_GAINS]
    assert {k: getattr(d, k) for k in SAFETY_GAINS} == SAFETY_GAINS
    assert assemble(scenario("[safety]\nk1 = 2.5\n")).safety.k1 == 2.5


def test_a_clockwise_polygon_is_accepted() -> None:
    sc = scenario(
        SQUARE.replace(
            "[[1.5, 0.0], [1.5, 0.2], [1.7, 0.2], [1.7, 0.0]]", "[[1.5, 0.0], [1.7, 0.0], [1.7, 0.2], [1.5, 0.2]]"
        )
    )
    assert len(assemble(sc).obstacles[0].vertices) == 4


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            '[[obstacles]]\nid = "O1"\nshape = "blob"\n',
            "s.toml: obstacles[O1].shape: must be one of 'circle', 'polygon', 'wall', got 'blob'",
        ),
        (
            '[[obstacles]]\nid = "O1"\nshape = "circle"\ncenter = [1, 0.5]\n',
            "s.toml: obstacles[O1].radius: missing required key",
        ),
        (CIRCLE.replace("0.1\n", "-0.1\n"), "s.toml: obstacles[O1].radius: must be positive, got -0.1"),
        (
            CIRCLE.replace("[1.2, 0.5]", "[1.2, 2e6]"),
            "s.toml: obstacles[O1].center: every entry must be between -1e6 and 1e6",
        ),
        (
            CIRCLE + "points = [[0, 0], [1, 1]]\n",
            "s.toml: obstacles[O1].points: is only for shape = \"wall\", not 'circle'",
        ),
        (CIRCLE + "colour = 1\n", "s.toml: obstacles[O1].colour: unknown key"),
        (CIRCLE + CIRCLE, "s.toml: obstacles[O1].id: duplicate obstacle id 'O1'"),
        (CIRCLE.replace('"O1"', '"R1"'), "s.toml: obstacles[R1].id: id 'R1' is also a follower or target id"),
        (
            SQUARE.replace(
                "[[1.5, 0.0], [1.5, 0.2], [1.7, 0.2], [1.7, 0.0]]",
                "[[1.5, 0.0], [1.7, 0.0], [1.6, 0.05], [1.7, 0.2], [1.5, 0.2]]",
            ),
            "s.toml: obstacles[P].vertices: polygon P is not convex: it turns the other way at vertex 3 [1.6, 0.05]",
        ),
        (
            SQUARE.replace("[[1.5, 0.0], [1.5, 0.2], [1.7, 0.2], [1.7, 0.0]]", "[[1.5, 0.0], [1.6, 0.0], [1.7, 0.0]]"),
            "s.toml: obstacles[P].vertices: polygon P is degenerate: vertex 1 [1.5, 0] lies on the line through its",
        ),
        (
            SQUARE.replace("[[1.5, 0.0], [1.5, 0.2], [1.7, 0.2], [1.7, 0.0]]", "[[1.5, 0.0], [1.6, 0.0]]"),
            "s.toml: obstacles[P].vertices: polygon P must hold at least 3 [x, y] vertices, got 2",
        ),
        (
            WALL.replace("[[1.0, 1.0], [1.5, 1.0]]", "[[1.0, 1.0], [1.0, 1.0]]"),
            "s.toml: obstacles[W].points: wall W has both ends at [1, 1] (degenerate)",
        ),
        (WALL.replace("[[1.0, 1.0], [1.5, 1.0]]", "[[1.0, 1.0]]"), "s.toml: obstacles[W].points: must hold the 2 ends"),
        ('[safety]\nmethod = "orca"\n', "s.toml: safety.method: must be one of 'none', 'apf', 'cbf', got 'orca'"),
        ("[safety]\nmargin = -0.01\n", "s.toml: safety.margin: must be non-negative, got -0.01"),
        ("[safety]\nrange = 0.005\n", "s.toml: safety.range: must exceed margin (0.01 m), got 0.005"),
        ("[safety]\nk0 = -1\n", "s.toml: safety.k0: must be non-negative, got -1"),
        ("[safety]\napf_range = 0.6\n", "s.toml: safety.apf_range: must be at most range (0.5 m), got 0.6"),
        ("[safety]\napf_distance = 0.1\n", "s.toml: safety.apf_distance: must be less than apf_range (0.1 m), got 0.1"),
        ("[safety]\ngamma = 1\n", "s.toml: safety.gamma: unknown key"),
    ],
)
def test_one_line_errors(extra: str, message: str) -> None:
    with pytest.raises(ScenarioError) as e:
        scenario(extra)
    assert str(e.value).startswith(message), str(e.value)
    assert "\n" not in str(e.value)


def test_a_star_is_not_convex() -> None:
    star = [[math.cos(a) + 5, math.sin(a) + 5] for a in np.arange(5) * 4 * math.pi / 5]
    with pytest.raises(ScenarioError, match=r"obstacles\[P\]\.vertices: polygon P is not convex: its boundary winds 2"):
        scenario(f'[[obstacles]]\nid = "P"\nshape = "polygon"\nvertices = {star}\n')


def test_set_safety_method() -> None:
    sc = load("rendezvous", ["safety.method=cbf", "safety.margin=0.03"])
    assert sc.safety.method == "cbf" and sc.safety.margin == 0.03
    with pytest.raises(ScenarioError, match=r"safety\.method: must be one of"):
        load("rendezvous", ["safety.method=orca"])


def test_round_trip() -> None:
    sc = scenario(CIRCLE + SQUARE + WALL + '[safety]\nmethod = "apf"\nrange = 0.4\n')
    text = dump_toml(sc)
    assert loads(text, sc.source) == sc
    assert "[[obstacles]]" in text and "[safety]" in text
    assert "[safety]" not in dump_toml(load("rendezvous"))  # no avoidance: dumped as before


# ----------------------------------------------------------------------------- start refusals


def test_a_robot_starting_in_an_obstacle_is_refused_naming_both() -> None:
    # R1 at (0.2, 0.2), radius 0.04: a circle of radius 0.1 at (0.3, 0.2) reaches 0.04 m into its body
    with pytest.raises(ScenarioError) as e:
        scenario('[[obstacles]]\nid = "C"\nshape = "circle"\ncenter = [0.3, 0.2]\nradius = 0.1\n')
    assert str(e.value) == (
        "s.toml: obstacles[C].center: obstacle C overlaps robot R1 (its start body, radius 0.04 at [0.2, 0.2], "
        "reaches 0.04 m into it)"
    )
    # a wall 0.03 m from R3's centre (0.6, 0.15): 0.01 m into its body; touching (0.04) is allowed
    with pytest.raises(ScenarioError, match=r"obstacles\[W\]\.points: obstacle W overlaps robot R3"):
        scenario('[[obstacles]]\nid = "W"\nshape = "wall"\npoints = [[0.63, 0.0], [0.63, 0.3]]\n')
    scenario('[[obstacles]]\nid = "W"\nshape = "wall"\npoints = [[0.64, 0.0], [0.64, 0.3]]\n')
    with pytest.raises(ScenarioError, match=r"obstacles\[P\]\.vertices: obstacle P overlaps robot R1"):  # inside
        scenario('[[obstacles]]\nid = "P"\nshape = "polygon"\nvertices = [[0, 0], [1, 0], [0, 1]]\n')


def test_overlapping_robots_are_refused_when_avoidance_is_on() -> None:
    over = ["followers.R2.pose=[0.25, 0.2, 0.0]"]  # 0.05 m from R1: bodies overlap by 0.03 m
    assert scenario("", over).followers[1].pose[0] == 0.25  # no avoidance: allowed, as before
    with pytest.raises(ScenarioError) as e:
        scenario('[safety]\nmethod = "cbf"\n', over)
    assert (
        str(e.value)
        == "s.toml: followers[R2].pose: robot R2 starts overlapping robot R1 (their bodies must start apart)"
    )
    with pytest.raises(ScenarioError, match="robot R2 starts overlapping robot R1"):
        scenario(WALL, over)  # obstacles alone ask for avoidance too


def test_randomized_starts_are_refused_per_seed() -> None:
    sc = scenario(
        '[[obstacles]]\nid = "C"\nshape = "circle"\ncenter = [0.3, 0.2]\nradius = 0.05\n'
        "[randomize]\npose = [0.2, 0.2, 0.0]\n"
    )
    pb = assemble(sc)
    bad = [s for s in range(40) if _refused(pb, s)]
    assert bad and len(bad) < 40
    with pytest.raises(
        ScenarioError,
        match=rf"randomize\.pose: seed {bad[0]}: robot R\d's randomised start \[.*\] overlaps (obstacle C|robot R\d)",
    ):
        draw(pb, [bad[0]])
    ok = next(s for s in range(40) if s not in bad)
    (pose,) = draw(pb, [ok]).pose0
    assert np.linalg.norm(pose[:, :2] - [0.3, 0.2], axis=1).min() >= 0.09 - 1e-9


def _refused(pb, seed: int) -> bool:  # type: ignore[no-untyped-def]
    try:
        draw(pb, [seed])
    except ScenarioError:
        return True
    return False


# ----------------------------------------------------------------------------- corral check


def test_check_names_the_references_through_obstacles() -> None:
    # h = 0: every reference is the target (1.2, 0.5), inside the circle O1 for the whole run
    r = check_report(assemble(scenario(CIRCLE + '[safety]\nmethod = "cbf"\n')))
    av = r["avoidance"]
    assert [(c["follower"], c["obstacle"], c["time"]) for c in av["crossings"]] == [
        (f"R{i}", "O1", 0.0) for i in range(1, 5)
    ]
    assert av["crossings"][0]["until"] == 30.0
    assert av["crossings"][0]["depth"] == pytest.approx(0.1 + 0.04 + 0.01)
    text = format_report(r)
    assert (
        "  the reference of R1 passes through obstacle O1 from t = 0 s to 30 s (up to 0.15 m deep): "
        "it must leave its slot there" in text
    )
    assert "cbf keeps every robot's body at least margin 0.01 m" in text
    assert "turns right round the obstacles within deadlock_distance 0.1 m" in text
    assert "one boxed in on all sides may have to stop" in text
    assert "is relaxed (the farthest bodies' constraints give way most" in text
    assert "reference engine" not in text  # both engines run it
    assert not [w for w in r["warnings"] if "nothing avoids" in w]


def test_check_warns_when_nothing_avoids_the_obstacles() -> None:
    r = check_report(assemble(scenario(SQUARE)))
    assert r["avoidance"]["crossings"] == []  # the square lies away from the target
    assert any('method = "none": nothing avoids them' in w for w in r["warnings"])
    assert "no reference passes through an obstacle" in format_report(r)
    assert "avoidance" not in check_report(assemble(load("rendezvous")))


# ----------------------------------------------------------------------------- metrics on crafted logs


def crafted(sc, centres: np.ndarray, **channels: np.ndarray) -> Result:  # type: ignore[no-untyped-def]
    """A Result of double-integrator robots at the given centres (T, M, 2), error zero."""
    T, M = centres.shape[:2]
    x = np.zeros((T, M + 1, 4))
    x[:, :M, 0], x[:, :M, 2] = centres[..., 0], centres[..., 1]
    ref = x[:, :M].copy()
    arrays = {"t": np.arange(T) * sc.dt, "x": x, "ref": ref, "u": np.zeros((T, M, 2)), "xi": np.zeros((T, M, 4))}
    return Result(
        sc, arrays | channels, "continuous", "double-integrator", T - 1, "complete", None, 0.0, 0.0, 0.0, 0, np.inf, 1.0
    )


def test_metrics_closed_forms() -> None:
    sc = scenario(
        '[[obstacles]]\nid = "C"\nshape = "circle"\ncenter = [3.0, 0.0]\nradius = 0.5\n',
        ["dynamics=double-integrator", "duration=0.05"],
    )
    sc = dataclasses.replace(sc, followers=sc.followers[:2])
    # R1 runs through the circle (x = 2.0, 2.5, 2.9, 3.0, 2.0, 1.0) and R2 steps onto R1's body once
    x1 = np.array([2.0, 2.5, 2.9, 3.0, 2.0, 1.0])
    c = np.zeros((6, 2, 2))
    c[:, 0, 0] = x1
    c[:, 1] = [[0.0, 2.0], [0.0, 2.0], [2.9, 0.05], [0.0, 2.0], [0.0, 2.0], [0.0, 2.0]]
    flags = np.zeros((6, 2))
    flags[[1, 2], 0] = 1.0
    res = crafted(sc, c, filter_active=flags, infeasible=flags * 0)
    m = avoidance.avoidance_summary(res)
    assert m["min_gap"] == pytest.approx(0.05 - 0.08)  # centres 0.05 apart at sample 2, radii 0.04
    assert m["min_obstacle_gap"] == pytest.approx(-0.5 - 0.04)  # R1's centre at the circle's centre
    # contact events: R1 enters the circle once (samples 1..3: 2.5 - 0.04 < 2.5), R2 once (sample 2), the pair once
    assert m["collisions"] == 3
    assert m["filter_active_steps"] == 2 and m["infeasible_steps"] == 0
    # R1 is within range 0.5 of C up to sample 4 (gap 1.0 - 0.54 = 0.46), out at sample 5 (1.46); the error is
    # zero throughout, so it is back below the tolerance as soon as it leaves the range
    assert m["recovery_time"] == 0.0
    assert avoidance.applies(sc) and not avoidance.applies(load("rendezvous"))


def test_recovery_time_and_contact_events() -> None:
    t = np.arange(8.0)
    err = np.array([0, 0, 1, 1, 1, 0.5, 0.005, 0.001])
    near = np.array([0, 1, 1, 1, 0, 0, 0, 0], bool)
    assert avoidance.recovery_time(t, err, near, 0.01) == 2.0  # out of range at t = 4, below 0.01 from t = 6
    assert avoidance.recovery_time(t, err, np.zeros(8, bool), 0.01) is None  # never near
    assert avoidance.recovery_time(t, err, np.ones(8, bool), 0.01) is None  # still near at the end
    assert avoidance.recovery_time(t, np.ones(8), near, 0.01) is None  # never recovers
    assert avoidance.contact_events(np.array([[1, 0], [1, 1], [0, 1], [1, 1]], bool)) == 3


def test_summary_has_the_metrics_and_the_sweep_columns() -> None:
    from corral.sweep import flat

    sc = scenario(SQUARE, ["duration=0.5"])
    from corral import simulate

    res = simulate(assemble(sc), engine="reference")
    s = res.summary()
    for k in ("min_gap", "min_obstacle_gap", "collisions", "recovery_time", "filter_active_steps", "infeasible_steps"):
        assert k in s and k in flat(s)
    assert s["filter_active_steps"] == 0  # method none: no filter
    assert "min_gap" not in simulate(assemble(load("rendezvous", ["duration=0.5"])), engine="reference").summary()


# ----------------------------------------------------------------------------- the built-ins


def test_builtins_load_with_cbf_and_their_check_lists_the_crossings() -> None:
    for name in ("obstacles", "swap"):
        pb = assemble(load(name))
        assert pb.safety.method == "cbf" and pb.refusal is None
        assert pb.scenario.log_every == 1  # contacts counted at every plant step
    sc = load("obstacles")
    assert {o.shape for o in sc.obstacles} == {"circle", "polygon", "wall"}
    assert len(load("swap").followers) >= 12
    crossed = {c["obstacle"] for c in check_report(assemble(sc))["avoidance"]["crossings"]}
    assert crossed == {o.id for o in sc.obstacles}  # every obstacle is crossed by some slot's reference


@pytest.mark.slow
@pytest.mark.parametrize("name", ["obstacles", "swap"])
def test_builtins_run_collision_free_with_cbf_and_recover(name: str) -> None:
    from corral import simulate

    res = simulate(assemble(load(name)), engine="auto")
    s = res.summary()
    assert s["engine"] == "compiled"  # the filter has its kernel
    assert s["collisions"] == 0 and s["min_gap"] >= 0
    assert s["min_obstacle_gap"] is None or s["min_obstacle_gap"] >= 0
    assert s["final_error"] < res.scenario.tolerance
    # without the filter the same scenario collides: the filter is what prevents it
    none = simulate(assemble(load(name, ["safety.method=none"])), engine="reference")
    assert avoidance.avoidance_summary(none)["collisions"] > 0


# ----------------------------------------------------------------------------- world bodies and the picture


def test_a_world_makes_the_obstacles_static_bodies() -> None:
    import pymunk

    from corral.sim.caging import world_plant

    sc = load("transport")
    raw_obstacles = (
        Circle("C", np.array([0.2, 0.2]), 0.05),
        Polygon("P", np.array([[1.9, 0.1], [1.95, 0.1], [1.95, 0.15]])),
        Wall("W", np.array([[0.1, 1.9], [0.3, 1.9]])),
    )
    pb = dataclasses.replace(assemble(sc), obstacles=raw_obstacles)
    world = world_plant(pb)
    assert world.obstacles == raw_obstacles
    state = world.initial_state(pb.pose0[None])
    statics = [s for s in state.space.shapes if s.body.body_type == pymunk.Body.STATIC]
    kinds = [type(s).__name__ for s in statics]
    walls = 4 if sc.world is not None and sc.world.walls else 0
    assert kinds.count("Circle") == 1 and kinds.count("Poly") == 1 and kinds.count("Segment") == walls + 1
    (circle,) = [s for s in statics if isinstance(s, pymunk.Circle)]
    assert circle.radius == 0.05 and tuple(circle.offset) == (0.2, 0.2)


def test_trajectories_draw_the_obstacles() -> None:
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Polygon as PolygonPatch

    from corral import simulate
    from corral.viz.plotting import plot_trajectories

    res = simulate(assemble(load("obstacles", ["duration=0.2", "safety.method=none"])), engine="reference")
    ax = plot_trajectories(res).axes[0]
    assert sum(isinstance(p, CirclePatch) for p in ax.patches) == 2
    assert sum(isinstance(p, PolygonPatch) and len(p.get_xy()) >= 3 for p in ax.patches) == 1  # not the legend's
    assert {t.get_text() for t in ax.texts} >= {"C1", "C2", "P1", "W1"}
    assert "obstacle" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_filter_steps_count_control_updates_not_samples() -> None:
    """With a control period of 2 plant steps every update is logged twice (held): counted once."""
    sc = scenario('[safety]\nmethod = "cbf"\n', ["dynamics=double-integrator", "duration=0.06", "control_rate=50"])
    assert sc.hold == 2 and sc.steps == 6
    c = np.array([f.pose[:2] for f in sc.followers])[None].repeat(7, axis=0)
    flags = np.zeros((7, 4))
    flags[[2, 3], 1] = 1.0  # samples k = 2, 3: the update at k = 2, held
    flags[6, 0] = 1.0  # the last sample (k = 6) holds the update at k = 4
    flags[[4, 5], 0] = 1.0
    res = crafted(sc, c, filter_active=flags, infeasible=flags)
    m = avoidance.avoidance_summary(res)
    assert m["filter_active_steps"] == m["infeasible_steps"] == 2
    assert m["collisions"] == 0 and m["min_obstacle_gap"] is None and m["recovery_time"] is None
