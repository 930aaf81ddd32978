"""The generated ``swarm`` (issue 9, item 4) and ``[randomize]`` (item 5): what a
``[swarm]`` table generates, that it validates like any file and dumps as the
table, and that the randomised starts are drawn in one place, from the seed."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

import corral
from corral.errors import ScenarioError
from corral.scenario import SwarmSpec, dump_toml, from_dict, load, loads
from corral.scenario.generate import swarm_lists
from corral.sim import starts
from corral.sim.engine import simulate, simulate_seeds

BASE = {"name": "s", "duration": 2.0, "dt": 0.01, "dynamics": "unicycle"}


def swarm(**kw: object) -> corral.Scenario:
    return from_dict(BASE | {"swarm": kw}, "<swarm>")


# ----------------------------------------------------------------------------- [swarm]


def test_swarm_generates_subgroups_rings_targets_and_zero_sum_links() -> None:
    sc = swarm(subgroups=5, size=4, spacing=3.0, radius=0.3, start_radius=0.5, link_weight=0.2)
    assert [t.id for t in sc.targets] == ["T1", "T2", "T3", "T4", "T5"]
    assert [g.id for g in sc.subgroups] == ["G1", "G2", "G3", "G4", "G5"]
    assert len(sc.followers) == 20 and sc.followers[4].id == "R5" and sc.followers[4].subgroup == "G2"
    # targets on a 3-column grid, 3 m apart
    assert [t.position for t in sc.targets] == [(1.5, 1.5), (4.5, 1.5), (7.5, 1.5), (1.5, 4.5), (4.5, 4.5)]
    for g, t in zip(sc.subgroups, sc.targets, strict=True):
        assert g.targets == (t.id,)
        assert (g.formation.shape, g.formation.radius, g.formation.angular_speed) == ("circle", 0.3, 0.15)
    # every follower starts on its target's 0.5 m circle, at its slot's phase
    by_group = {g.id: t for g, t in zip(sc.subgroups, sc.targets, strict=True)}
    for j, f in enumerate(sc.followers):
        cx, cy = by_group[f.subgroup].position
        assert np.hypot(f.pose[0] - cx, f.pose[1] - cy) == pytest.approx(0.5)
        assert np.arctan2(f.pose[1] - cy, f.pose[0] - cx) % (2 * np.pi) == pytest.approx(
            (2 * np.pi * (j % 4) / 4) % (2 * np.pi), abs=1e-12
        )
    edges = {(e.source, e.sink): e.weight for e in sc.edges}
    assert len(edges) == len(sc.edges) == 5 + 5 * 4 + 2 * 4
    for k in range(5):
        ids = [f"R{4 * k + j + 1}" for j in range(4)]
        assert edges[(f"T{k + 1}", ids[0])] == 1.0  # one informed follower
        for j in range(4):  # a directed ring
            assert edges[(ids[j], ids[(j + 1) % 4])] == 1.0
        if k:  # the signed zero-sum pair from the subgroup before
            assert edges[(f"R{4 * k - 3}", ids[0])] == 0.2 and edges[(f"R{4 * k - 2}", ids[0])] == -0.2
    pb = corral.assemble(sc)
    assert pb.assumptions_hold
    assert pb.order == tuple(g.id for g in sc.subgroups)
    # each subgroup tracks its own target only: the zero-sum links vanish in steady state
    assert pb.steady is not None
    np.testing.assert_allclose(pb.steady.S, np.kron(np.eye(5), np.ones((4, 1))), atol=1e-12)


def test_builtin_swarm_is_a_few_hundred_robots_and_set_changes_its_size() -> None:
    sc = load("swarm")
    assert sc.swarm == SwarmSpec() and len(sc.followers) == 300 and len(sc.subgroups) == 30
    small = load("swarm", ["swarm.subgroups=3", "swarm.size=4"])
    assert len(small.followers) == 12 and small.swarm is not None and small.swarm.subgroups == 3


def test_a_small_swarm_converges() -> None:
    sc = load("swarm", ["swarm.subgroups=2", "swarm.size=3", "duration=12"])
    res = simulate(corral.assemble(sc), engine="reference")
    m = res.metrics()
    assert res.status == "complete" and m["convergence_time"] is not None and m["final_error"] < 1e-3


def test_swarm_dumps_as_its_table_and_reads_back_the_same() -> None:
    sc = load("swarm", ["swarm.subgroups=1000", "swarm.size=10", "randomize.pose=[0.05,0.05,3.14]"])
    assert len(sc.followers) == 10**4  # generated and validated
    text = dump_toml(sc, "swarm")
    doc = tomllib.loads(text)
    assert doc["swarm"]["subgroups"] == 1000 and doc["randomize"]["pose"] == [0.05, 0.05, 3.14]
    assert not {"targets", "subgroups", "followers", "edges"} & set(doc)
    assert len(text) < 2000
    back = loads(text, "<dumped>")
    assert dataclasses.replace(back, source=sc.source) == sc
    assert dump_toml(back, "swarm") == text


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"swarm": {"subgroups": 2, "size": 1}}, "swarm.size: must be at least 2 with 2 subgroups"),
        ({"swarm": {"size": 0}}, "swarm.size: must be a positive"),
        ({"swarm": {"spacing": 0.5}}, "swarm.spacing: must exceed twice the larger of radius and start_radius"),
        ({"swarm": {"subgroups": 10**5, "size": 11}}, "swarm.subgroups: 100000 subgroups of 11 make 1100000"),
        ({"swarm": {"colour": "red"}}, "swarm.colour: unknown key"),
        ({"swarm": 3}, "swarm: must be a table"),
        ({"swarm": {}, "followers": []}, "swarm: generates the targets, subgroups, followers and edges"),
    ],
)
def test_swarm_errors_name_the_field(raw: dict[str, object], message: str) -> None:
    with pytest.raises(ScenarioError, match="^<swarm>: " + message.replace("(", r"\(").replace(")", r"\)")):
        from_dict(BASE | raw, "<swarm>")


def test_a_bad_swarm_override_names_the_field() -> None:
    with pytest.raises(ScenarioError, match=r"swarm\.size: must be a positive"):
        load("swarm", ["swarm.size=0"])


def test_swarm_lists_read_as_a_file_give_the_same_team() -> None:
    """The generated lists are plain file data: written out as ``[[followers]]`` etc.
    they give the same scenario but for ``swarm``."""
    spec = SwarmSpec(subgroups=3, size=2)
    explicit = from_dict(BASE | swarm_lists(spec), "<explicit>")
    generated = from_dict(BASE | {"swarm": dataclasses.asdict(spec)}, "<explicit>")
    assert dataclasses.replace(generated, swarm=None) == explicit


# ----------------------------------------------------------------------------- [randomize]


def test_randomize_reads_writes_and_refuses_negative_half_widths() -> None:
    sc = load("enclosing", ["randomize.pose=[0.05,0.05,3.14]"])
    assert sc.randomize.pose == (0.05, 0.05, 3.14) and sc.randomize.target_position == (0.0, 0.0)
    assert "[randomize]" in dump_toml(sc)
    assert "[randomize]" not in dump_toml(load("enclosing"))  # nothing randomised: nothing written
    with pytest.raises(ScenarioError, match=r"randomize\.target_position: every entry must be a half-width between 0"):
        load("enclosing", ["randomize.target_position=[-0.1,0]"])
    with pytest.raises(ScenarioError, match=r"randomize\.pose: must be an array of 3 numbers"):
        load("enclosing", ["randomize.pose=[0.1,0.1]"])


def test_draws_come_from_the_seed_in_one_documented_order() -> None:
    sc = load("enclosing", ["randomize.pose=[0.05,0.04,3.0]", "randomize.target_position=[0.1,0.2]"])
    pb = corral.assemble(sc)
    M, T = 6, 3
    got = starts.draw(pb, [0, 5, -1])
    for b, seed in enumerate([0, 5, -1]):
        g = np.random.default_rng(seed % 2**64)
        dpose = (2 * g.random((M, 3)) - 1) * [0.05, 0.04, 3.0]
        dtarget = (2 * g.random((T, 2)) - 1) * [0.1, 0.2]
        np.testing.assert_array_equal(got.pose0[b], pb.pose0 + dpose)
        assert got.target_offsets is not None
        np.testing.assert_array_equal(got.target_offsets[b], dtarget)
    plain = starts.draw(corral.assemble(load("enclosing")), [0, 1])
    assert plain.target_offsets is None
    np.testing.assert_array_equal(plain.pose0, np.stack([pb.pose0, pb.pose0]))


@pytest.mark.parametrize(
    "sets",
    [
        ["randomize.pose=[0.05,0.05,3.14]", "randomize.target_position=[0.1,0.1]"],
        ["randomize.pose=[0.05,0.05,3.14]"],
    ],
)
def test_copy_b_of_a_batch_over_seeds_is_the_run_with_seed_b(sets: list[str]) -> None:
    """Copy b of :func:`simulate_seeds` equals ``corral run``'s :func:`simulate` of the
    scenario with ``seed = b``, array for array (and so do their summaries)."""
    sc = load("moving-targets", ["duration=1.5", *sets])
    seeds = [0, 1, 2]
    batch = simulate_seeds(corral.assemble(sc), seeds)
    for b, seed in enumerate(seeds):
        one = simulate(corral.assemble(dataclasses.replace(sc, seed=seed)))
        assert batch[b].scenario == one.scenario
        assert set(batch[b].arrays) == set(one.arrays)
        for k in one.arrays:
            np.testing.assert_array_equal(batch[b].arrays[k], one.arrays[k], err_msg=k)
        assert batch[b].summary() | {"wall_time_s": 0} == one.summary() | {"wall_time_s": 0}
    assert not np.array_equal(batch[0].arrays["x"], batch[1].arrays["x"])  # the seeds differ


def test_randomised_targets_move_their_whole_motion() -> None:
    sc = load("moving-targets", ["duration=0.5", "randomize.target_position=[0.3,0.3]", "seed=4"])
    pb = corral.assemble(sc)
    res = simulate(pb)
    offsets = starts.draw(pb, [4]).target_offsets
    assert offsets is not None
    M = res.M
    plain = simulate(corral.assemble(load("moving-targets", ["duration=0.5"])))
    shift = np.zeros((offsets.shape[1], 4))
    shift[:, 0], shift[:, 2] = offsets[0, :, 0], offsets[0, :, 1]
    np.testing.assert_allclose(res.x[:, M:], plain.x[:, M:] + shift, rtol=0, atol=1e-15)


def test_a_randomised_run_folder_reruns_the_same(tmp_path: Path) -> None:
    from corral.cli import main

    args = ["--set", "duration=1", "--set", "randomize.pose=[0.05,0.05,1]", "--set", "seed=3", "--quiet"]
    assert main(["run", "formation", "--out", str(tmp_path / "a"), *args]) == 0
    assert main(["run", str(tmp_path / "a" / "scenario.toml"), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    with np.load(tmp_path / "a" / "run.npz") as a, np.load(tmp_path / "b" / "run.npz") as b:
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])
    written = tomllib.loads((tmp_path / "a" / "scenario.toml").read_text())
    assert written["seed"] == 3 and written["randomize"] == {"pose": [0.05, 0.05, 1.0], "target_position": [0.0, 0.0]}
