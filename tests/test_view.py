"""The per-robot view (:mod:`corral.view`): one follower's slice of a problem, and the
controller built from it alone.

The property test assembles random signed problems (the random graphs of
``test_graph_properties``: random partitions, a hidden acyclic subgroup order,
zero-sum signed links between subgroups, informed followers; ring or offsets
formations; random bodies) and checks, for both laws, that every follower's
controller, fed only what it hears (its neighbours' published ``z_j`` and the
targets it hears), gives its row of the simulator's team step; and that the
view's neighbours and weights are exactly those of the graph that was drawn.
"""

from __future__ import annotations

import dataclasses
import doctest
import tomllib
from collections import Counter
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import corral.view
from corral.errors import AssumptionError, CorralError
from corral.formation import Offsets, Ring, team_reference
from corral.graph import Network, SteadyState
from corral.law import ControlLaw, team_step
from corral.model import Robots
from corral.problem import Problem, assemble
from corral.scenario import from_dict, load, resolve
from corral.view import Body, RobotController, RobotView, robot_view, robot_views, team_csr
from test_graph_properties import Graph, valid_graphs

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
LAWS = ("continuous", "discontinuous")


# --------------------------------------------------------------------------- random problems


@dataclasses.dataclass
class Drawn:
    graph: Graph
    raw: dict[str, Any]
    problem: Problem
    bodies: dict[str, dict[str, float]]  # follower -> the body keys the file gave it


@st.composite
def problems(draw: st.DrawFn, law: str, min_groups: int = 1) -> Drawn:
    """A random signed graph made into a scenario (random formations and bodies) and assembled."""
    g = draw(valid_graphs(min_groups=min_groups))
    subgroups = []
    for grp in g.groups:
        n = len(g.members(grp))
        if draw(st.booleans()):
            formation: dict[str, Any] = {
                "shape": "circle",
                "radius": draw(st.floats(0.1, 1.0)),
                "angular_speed": draw(st.floats(-0.5, 0.5)),
                "rotation": draw(st.floats(-3.0, 3.0)),
            }
        else:
            formation = {
                "shape": "offsets",
                "offsets": [[draw(st.floats(-1, 1)), draw(st.floats(-1, 1))] for _ in range(n)],
            }
        subgroups.append({"id": grp, "targets": g.targets_of(grp), "formation": formation})
    bodies = {f: {"mass": draw(st.floats(0.1, 0.5)), "head_offset": draw(st.floats(0.01, 0.05))} for f in g.followers}
    raw: dict[str, Any] = {
        "name": "random",
        "duration": 1.0,
        "dt": 0.01,
        "control_rate": draw(st.sampled_from([100.0, 50.0, 20.0])),
        "dynamics": "unicycle",
        "controller": {"law": law, "c": "auto", "mu": draw(st.floats(0.0, 0.5)), "kappa": 0.02},
        "targets": [{"id": t, "position": [float(k), -1.0]} for k, t in enumerate(g.targets)],
        "subgroups": subgroups,
        "followers": [
            {"id": f, "subgroup": fg, "pose": [float(i), 1.0, 0.0], **bodies[f]}
            for i, (f, fg) in enumerate(zip(g.followers, g.follower_group, strict=True))
        ],
        "edges": [{"from": a, "to": b, "weight": w} for (a, b), w in g.weights.items() if w != 0],
    }
    pb = assemble(from_dict(raw, "<random>"))
    return Drawn(g, raw, pb, bodies)


def in_edges(g: Graph, sink: str) -> tuple[dict[str, float], dict[str, float]]:
    """The followers and targets ``sink`` listens to, with weights, from the drawn graph."""
    nb = {a: w for (a, b), w in g.weights.items() if b == sink and w != 0 and a in g.followers}
    tg = {a: w for (a, b), w in g.weights.items() if b == sink and w != 0 and a in g.targets}
    return nb, tg


def team_rows(pb: Problem, t: float, x_F: np.ndarray, x_E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The simulator's team step: every row at once, through L1 and L2."""
    law = ControlLaw.from_design(pb.require())
    h, gam = team_reference(pb.formation, t, pb.feedforward_period)  # what the observer feeds the law
    return team_step(law, pb.network.L1, pb.network.L2, x_F, h, gam, x_E)


def agents_step(
    ctl: list[RobotController], t: float, x_F: np.ndarray, x_E: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Every follower on its own: each publishes its z_i, then steps on what it hears."""
    z = np.stack([c.publish(t, x_F[..., c.view.index, :]) for c in ctl], axis=-2)
    out = [
        c.step(t, x_F[..., c.view.index, :], z[..., c.view.neighbour_index, :], x_E[..., c.view.target_index, :])
        for c in ctl
    ]
    return np.stack([o[0] for o in out], axis=-2), np.stack([o[1] for o in out], axis=-2)


# --------------------------------------------------------------------------- the property


@pytest.mark.parametrize("law", LAWS)
@SETTINGS
@given(data=st.data(), seed=st.integers(0, 2**20))
def test_each_robots_controller_equals_its_row_of_the_team_step(law: str, data: st.DataObject, seed: int) -> None:
    d = data.draw(problems(law))
    pb, g = d.problem, d.graph
    views = robot_views(pb)
    ctl = [RobotController(v) for v in views]
    rng = np.random.default_rng(seed)
    M, T = pb.network.M, pb.network.n_targets
    for _ in range(3):
        t = float(rng.uniform(0.0, 20.0))
        x_F, x_E = rng.normal(size=(M, 4)), rng.normal(size=(T, 4))
        xi, u = team_rows(pb, t, x_F, x_E)
        xi_a, u_a = agents_step(ctl, t, x_F, x_E)
        h = team_reference(pb.formation, t, pb.feedforward_period)[0]
        np.testing.assert_allclose(xi_a, xi, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(u_a, u, rtol=1e-12, atol=1e-12)
        for i, c in enumerate(ctl):  # control() is step()'s u
            np.testing.assert_array_equal(
                c.control(t, x_F[i], (x_F - h)[c.view.neighbour_index], x_E[c.view.target_index]),
                u_a[i],
            )
    # a batch of copies goes through the same rows
    x_F, x_E = rng.normal(size=(2, M, 4)), rng.normal(size=(2, T, 4))
    xi, u = team_rows(pb, 0.5, x_F, x_E)
    np.testing.assert_allclose(agents_step(ctl, 0.5, x_F, x_E)[1], u, rtol=1e-12, atol=1e-12)
    # and each view holds exactly the drawn graph's row, with the scenario's law
    for v in views:
        nb, tg = in_edges(g, v.id)
        assert dict(zip(v.neighbours, v.neighbour_weights.tolist(), strict=True)) == nb
        assert dict(zip(v.targets, v.target_weights.tolist(), strict=True)) == tg
        assert v.law.law == law and v.law.c == pb.require().c


@pytest.mark.parametrize("law", LAWS)
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), seed=st.integers(0, 2**20))
def test_the_compiled_row_kernels_give_the_same_controller(law: str, data: st.DataObject, seed: int) -> None:
    """``compiled=True`` runs the numba row kernels the compiled engine inlines."""
    pb = data.draw(problems(law)).problem
    rng = np.random.default_rng(seed)
    M, T = pb.network.M, pb.network.n_targets
    ctl = [RobotController(v, compiled=True) for v in robot_views(pb)]
    t = float(rng.uniform(0.0, 20.0))
    x_F, x_E = rng.normal(size=(M, 4)), rng.normal(size=(T, 4))
    xi, u = team_rows(pb, t, x_F, x_E)
    xi_a, u_a = agents_step(ctl, t, x_F, x_E)
    np.testing.assert_allclose(xi_a, xi, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(u_a, u, rtol=1e-12, atol=1e-12)


@SETTINGS
@given(data=st.data())
def test_views_hold_their_csr_rows_their_formation_slot_body_and_reference(data: st.DataObject) -> None:
    d = data.draw(problems("continuous"))
    pb = d.problem
    rows = team_csr(pb)
    M, T = pb.network.M, pb.network.n_targets
    # the CSR arrays are the network's own blocks and S
    for block, dense in ((rows.neighbours, pb.network.W[:M, :M]), (rows.targets, pb.network.W[:M, M:])):
        assert block.indptr.dtype == block.indices.dtype == np.int64 and len(block.indptr) == M + 1
        rebuilt = np.zeros(dense.shape)
        for i in range(M):
            idx, w = block.row(i)
            assert np.all(np.diff(idx) > 0) and np.all(w != 0)
            rebuilt[i, idx] = w
        np.testing.assert_array_equal(rebuilt, dense)
    assert pb.steady is not None
    S = np.zeros((M, T))
    for i in range(M):
        idx, w = rows.reference.row(i)
        S[i, idx] = w
    np.testing.assert_array_equal(S, pb.steady.S)
    views = robot_views(pb)
    assert [v.index for v in views] == list(range(M))
    t = 1.7
    x_E = np.random.default_rng(0).normal(size=(T, 4))
    for v in views:
        one = robot_view(pb, v.id)
        for name in ("neighbour", "target", "reference"):
            idx, w = getattr(rows, name + ("s" if name != "reference" else "")).row(v.index)
            for view in (v, one):
                np.testing.assert_array_equal(getattr(view, f"{name}_index"), idx)
                np.testing.assert_array_equal(getattr(view, f"{name}_weights"), w)
        assert one.neighbours == v.neighbours and one.targets == v.targets and one.body == v.body
        assert v.neighbours == tuple(pb.network.followers[j] for j in v.neighbour_index)
        assert v.reference_targets == tuple(pb.network.targets[k] for k in v.reference_index)
        assert v.subgroup == d.graph.follower_group[v.index]
        assert v.informed == bool(in_edges(d.graph, v.id)[1])
        # the formation row is the team's row, evaluated for this robot alone
        # (the sampled reference and feed-forward the team's observer feeds the law)
        h, gam = team_reference(pb.formation, t, pb.feedforward_period)
        np.testing.assert_array_equal(v.formation.h(t), h[v.index])
        np.testing.assert_array_equal(v.formation.hdot(t), pb.formation.hdot(t)[v.index])
        np.testing.assert_allclose(v.formation.gamma(t), gam[v.index], rtol=1e-14, atol=1e-14)
        assert isinstance(v.formation.formation, Ring | Offsets)
        ref = pb.reference(t, x_E)[v.index]
        ref[[1, 3]] += (h - pb.formation.h(t))[v.index, [1, 3]]  # eq. 19 with the sampled velocity entries
        np.testing.assert_allclose(v.reference(t, x_E[v.reference_index]), ref, atol=1e-12)
        # the body the file gave it (and the [robot] defaults for the rest)
        assert v.body.mass == d.bodies[v.id]["mass"] and v.body.head_offset == d.bodies[v.id]["head_offset"]
        assert v.body.inertia == float(pb.robots.inertia[v.index]) and v.body.max_speed == np.inf
        # the period the engine holds the law over
        assert v.period == pytest.approx(1.0 / d.raw["control_rate"], rel=1e-12)
        assert v.period == pb.scenario.dt * pb.scenario.hold


# --------------------------------------------------------------------------- built-ins and errors


def test_enclosing_views_list_exactly_the_files_edges() -> None:
    """Read independently of corral: the [[edges]] of the built-in file, by sink."""
    raw = tomllib.loads(resolve("enclosing").read_text())
    followers = {f["id"] for f in raw["followers"]}
    pb = assemble(load("enclosing"))
    views = {v.id: v for v in robot_views(pb)}
    assert set(views) == followers
    for fid, v in views.items():
        heard = {e["from"]: e.get("weight", 1.0) for e in raw["edges"] if e["to"] == fid}
        assert dict(zip(v.neighbours, v.neighbour_weights.tolist(), strict=True)) == {
            k: w for k, w in heard.items() if k in followers
        }
        assert dict(zip(v.targets, v.target_weights.tolist(), strict=True)) == {
            k: w for k, w in heard.items() if k not in followers
        }
        assert v.subgroup == next(f["subgroup"] for f in raw["followers"] if f["id"] == fid)
        assert v.period == pytest.approx(1.0 / raw.get("control_rate", 1.0 / raw["dt"]))
    assert views["R4"].neighbours == ("R1", "R2") and views["R4"].targets == ("T3",)
    assert views["R4"].neighbour_weights.tolist() == [0.5, -0.5]


def test_an_unknown_robot_is_named_with_the_known_ones() -> None:
    pb = assemble(load("enclosing"))
    with pytest.raises(CorralError) as e:
        robot_view(pb, "R99")
    msg = str(e.value)
    assert "\n" not in msg and "'R99'" in msg and "R1, R2, R3, R4, R5, R6" in msg
    with pytest.raises(CorralError, match="'T1': a target, not a follower"):
        robot_view(pb, "T1")
    big = assemble(load("swarm", ["swarm.subgroups=5", "swarm.size=4"]))
    with pytest.raises(CorralError, match=r"the followers are R1, R2, .*R12, \.\.\. \(20 in all\)$"):
        robot_view(big, "nobody")


def test_a_problem_without_design_has_no_views() -> None:
    sc = load("enclosing")
    cut = dataclasses.replace(sc, edges=tuple(e for e in sc.edges if not e.source.startswith("T")))
    pb = assemble(cut)
    assert not pb.assumptions_hold
    with pytest.raises(AssumptionError, match="Assumption 1"):
        robot_view(pb, "R1")
    with pytest.raises(AssumptionError):
        robot_views(pb)


def test_law_override_and_bad_inputs() -> None:
    pb = assemble(load("enclosing"))
    v = robot_view(pb, "R1", law="discontinuous")
    assert v.law.law == "discontinuous" and robot_view(pb, "R1").law.law == pb.require().law
    with pytest.raises(ValueError, match="unknown law"):
        robot_view(pb, "R1", law="bang-bang")
    ctl = RobotController(robot_view(pb, "R3"))  # hears R1 and R2, no target
    with pytest.raises(ValueError, match=r"robot R3: z_neighbours must be \(\.\.\., 2 x 4\), got shape \(3, 4\)"):
        ctl.control(0.0, np.zeros(4), np.zeros((3, 4)), np.zeros((0, 4)))
    with pytest.raises(ValueError, match="robot R3: x_self"):
        ctl.publish(0.0, np.zeros(3))
    with pytest.raises(ValueError, match="not a batch"):
        RobotController(ctl.view, compiled=True).control(
            0.0, np.zeros((2, 4)), np.zeros((2, 2, 4)), np.zeros((2, 0, 4))
        )


def test_views_are_frozen_and_read_only() -> None:
    v = robot_view(assemble(load("enclosing")), "R4")
    with pytest.raises(dataclasses.FrozenInstanceError):
        v.index = 0  # type: ignore[misc]
    for a in (v.neighbour_index, v.neighbour_weights, v.target_index, v.target_weights, v.reference_weights):
        assert not a.flags.writeable
    assert [f.name for f in dataclasses.fields(Body)] == list(Robots.__dataclass_fields__)
    assert isinstance(v, RobotView)


# --------------------------------------------------------------------------- at scale


class _Counted:
    """Counts reads of the named attributes (the team's arrays and their dense forms)."""

    WATCHED = frozenset({"W_csr", "L_csr", "WF_csr", "WT_csr", "L1_csr", "L2_csr", "S_csr", "edges"})
    DENSE = frozenset({"W", "L", "L1", "L2", "S"})

    def __getattribute__(self, name: str) -> Any:
        if name in _Counted.WATCHED | _Counted.DENSE:
            object.__getattribute__(self, "__dict__").setdefault("_reads", Counter())[name] += 1
        return super().__getattribute__(name)

    @property
    def reads(self) -> Counter[str]:
        return object.__getattribute__(self, "__dict__").get("_reads", Counter())


class CountedNetwork(_Counted, Network):
    pass


class CountedSteady(_Counted, SteadyState):
    pass


def test_views_of_ten_thousand_followers_are_built_in_one_pass() -> None:
    """``robot_views`` reads each of the team's sparse blocks a fixed number of times
    (never once per robot, never densified), and every view is its CSR row."""
    pb = assemble(load("swarm", ["swarm.subgroups=1000", "swarm.size=10"]))
    net, steady = pb.network, pb.steady
    assert net.M == 10**4 and steady is not None
    counted_net = CountedNetwork(**{f.name: getattr(net, f.name) for f in dataclasses.fields(net)})
    counted_s = CountedSteady(**{f.name: getattr(steady, f.name) for f in dataclasses.fields(steady)})
    watched = dataclasses.replace(pb, network=counted_net, steady=counted_s)
    views = robot_views(watched)
    reads = counted_net.reads + counted_s.reads
    assert not set(reads) & _Counted.DENSE, reads
    assert max(reads.values()) <= 2 and sum(reads.values()) <= 8, reads
    assert len(views) == net.M
    rows = team_csr(pb)
    assert rows.neighbours.indptr[-1] == 1000 * 10 + 2 * 999 and rows.targets.indptr[-1] == 1000
    for v in views:
        idx, w = rows.neighbours.row(v.index)
        np.testing.assert_array_equal(v.neighbour_index, idx)
        np.testing.assert_array_equal(v.neighbour_weights, w)
        idx, w = rows.targets.row(v.index)
        np.testing.assert_array_equal(v.target_index, idx)
        np.testing.assert_array_equal(v.target_weights, w)
    # the generated edges: a ring inside each subgroup, the target into the first, the signed link
    first, second = views[10], views[11]  # R11 (first of G2) and R12
    assert first.neighbours == ("R1", "R2", "R20") and first.neighbour_weights.tolist() == [0.01, -0.01, 1.0]
    assert first.targets == ("T2",) and first.reference_targets == ("T2",)
    assert second.neighbours == ("R11",) and not second.informed
    assert first.formation.slot == 0 and second.formation.slot == 1


def test_the_examples_in_the_docstrings_run() -> None:
    result = doctest.testmod(corral.view, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 10 and result.failed == 0


@pytest.mark.parametrize("name", ["enclosing", "cluster", "swarm"])
def test_the_compiled_pack_holds_the_rows_the_views_hold(name: str) -> None:
    """The compiled engine's neighbour, target and S rows are :func:`team_csr`'s, bit for bit."""
    from corral.sim import compiled

    pb = assemble(load(name))
    p, rows = compiled.pack(pb), team_csr(pb)
    o, s = p.problem.observer, p.problem.probe
    theirs = (o.nb_ptr, o.nb_idx, o.nb_w, o.tg_ptr, o.tg_idx, o.tg_w, s.s_ptr, s.s_idx, s.s_w)
    for mine, packed in zip((*rows.neighbours, *rows.targets, *rows.reference), theirs, strict=True):
        assert mine.dtype == packed.dtype and mine.tobytes() == packed.tobytes()


def test_a_python_formation_is_evaluated_for_its_slot_alone() -> None:
    """A :class:`~corral.formation.CallableFormation` replacing a subgroup's: each
    view's row is the team's row, and the controller takes ``[]`` when it hears nothing."""
    from corral.formation import CallableFormation

    def fn(t: float) -> np.ndarray:
        return np.array([[np.cos(t + j), -np.sin(t + j), np.sin(t + j), np.cos(t + j)] for j in range(3)]) * 0.2

    def dfn(t: float) -> np.ndarray:
        return np.array([[-np.sin(t + j), -np.cos(t + j), np.cos(t + j), -np.sin(t + j)] for j in range(3)]) * 0.2

    pb = assemble(load("enclosing"), formations={"G1": CallableFormation(3, fn, dfn)})
    views = robot_views(pb)
    for v in views:
        for t in (0.0, 0.3, 7.0):
            h, gam = team_reference(pb.formation, t, pb.feedforward_period)  # G1: (h'(t + T) - h'(t)) / T
            np.testing.assert_array_equal(v.formation.h(t), h[v.index])
            np.testing.assert_array_equal(v.formation.hdot(t), pb.formation.hdot(t)[v.index])
            np.testing.assert_array_equal(v.formation.gamma(t), gam[v.index])
    assert isinstance(views[0].formation.formation, CallableFormation) and views[2].formation.slot == 2
    r3 = RobotController(views[2])
    z = np.zeros((2, 4))
    np.testing.assert_array_equal(r3.control(1.0, np.ones(4), z, []), r3.control(1.0, np.ones(4), z, np.zeros((0, 4))))
