"""Issue 20, item 2: a subgroup's ``topology``, ``informed`` and ``weight`` keys stand
for edges written one by one.  Each helper's edges equal a hand-written graph, an
explicit ``[[edges]]`` entry overrides or adds, the resolved file is explicit and
loads back to the same graph, the keys are refused where they make no sense, and
a target shared by two subgroups runs exactly as two copies of it."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from corral.errors import AssumptionError, ScenarioError
from corral.graph import Edge, build_network, check_assumptions, steady_state
from corral.problem import assemble
from corral.scenario import dump_toml, load, loads
from corral.scenario.topology import TOPOLOGIES, subgroup_edges, topology_pairs
from corral.sim.engine import simulate

HEAD = """
name = "topo"
duration = 1.0
dt = 0.01
dynamics = "double-integrator"

[[targets]]
id = "T1"
position = [0.0, 0.0]

[[targets]]
id = "T2"
position = [1.0, 0.0]
"""


def followers(group: str, ids: list[str], x0: float = 0.0) -> str:
    return "".join(
        f'\n[[followers]]\nid = "{f}"\nsubgroup = "{group}"\npose = [{x0 + 0.3 * k}, 0.5, 0.0]\n'
        for k, f in enumerate(ids)
    )


def edges(pairs: list[tuple[str, str, float]]) -> str:
    return "".join(f'\n[[edges]]\nfrom = "{a}"\nto = "{b}"\nweight = {w}\n' for a, b, w in pairs)


def subgroup(gid: str, targets: list[str], extra: str = "") -> str:
    return f'\n[[subgroups]]\nid = "{gid}"\ntargets = {targets!r}\n{extra}\n'.replace("'", '"')


R = ["R1", "R2", "R3", "R4"]
#: Each helper over R1..R4 written out by hand (``from -> to``: ``to`` listens to ``from``).
HAND = {
    "ring": [("R1", "R2"), ("R2", "R3"), ("R3", "R4"), ("R4", "R1")],
    "bidirectional-ring": [
        ("R1", "R2"), ("R2", "R1"), ("R2", "R3"), ("R3", "R2"),
        ("R3", "R4"), ("R4", "R3"), ("R4", "R1"), ("R1", "R4"),
    ],
    "chain": [("R1", "R2"), ("R2", "R3"), ("R3", "R4")],
    "star": [("R1", "R2"), ("R1", "R3"), ("R1", "R4")],
    "complete": [(a, b) for a in R for b in R if a != b],
}  # fmt: skip


def test_every_topology_has_a_hand_written_graph() -> None:
    assert set(HAND) == set(TOPOLOGIES)


@pytest.mark.parametrize("name", TOPOLOGIES)
def test_each_helper_gives_the_hand_written_graph(name: str) -> None:
    """The helper's scenario and the hand-written one have the same edges (set) and the
    same Laplacian; informed R2 hears both targets with the helper's weight."""
    w = 2.5
    helper = (
        HEAD + subgroup("G", ["T1", "T2"], f'topology = "{name}"\ninformed = ["R2"]\nweight = {w}') + followers("G", R)
    )
    hand = [("T1", "R2", w), ("T2", "R2", w)] + [(a, b, w) for a, b in HAND[name]]
    written = HEAD + subgroup("G", ["T1", "T2"]) + followers("G", R) + edges(hand)
    a, b = loads(helper), loads(written)
    assert sorted((e.source, e.sink, e.weight) for e in a.edges) == sorted(hand)
    assert len(a.edges) == len(hand)  # each pair once
    np.testing.assert_array_equal(assemble(a).network.L, assemble(b).network.L)


def test_pairs_are_in_file_order_and_small_groups_have_no_self_loops() -> None:
    assert topology_pairs("ring", ["b", "a"]) == [("b", "a"), ("a", "b")]
    assert topology_pairs("bidirectional-ring", ["a", "b"]) == [("a", "b"), ("b", "a")]
    for name in TOPOLOGIES:
        assert topology_pairs(name, ["a"]) == []
    assert subgroup_edges(["a", "b"], ["T1", "T2"], None, ["b", "a"], 1.0) == [
        ("T1", "b", 1.0), ("T2", "b", 1.0), ("T1", "a", 1.0), ("T2", "a", 1.0),
    ]  # fmt: skip
    with pytest.raises(ValueError, match="unknown topology 'tree'"):
        topology_pairs("tree", ["a", "b"])


def test_followers_are_taken_in_file_order_not_by_id() -> None:
    text = HEAD + subgroup("G", ["T1", "T2"], 'topology = "chain"\ninformed = ["B"]') + followers("G", ["B", "A", "C"])
    assert [(e.source, e.sink) for e in loads(text).edges] == [("T1", "B"), ("T2", "B"), ("B", "A"), ("A", "C")]


def test_explicit_edges_override_the_weight_or_add() -> None:
    text = (
        HEAD
        + subgroup("G", ["T1", "T2"], 'topology = "ring"\ninformed = ["R1"]')
        + followers("G", R)
        + edges([("R2", "R3", 4.0), ("R3", "R1", 0.5), ("T1", "R3", 3.0)])
    )
    got = [(e.source, e.sink, e.weight) for e in loads(text).edges]
    assert got == [
        ("T1", "R1", 1.0), ("T2", "R1", 1.0),
        ("R1", "R2", 1.0), ("R2", "R3", 4.0), ("R3", "R4", 1.0), ("R4", "R1", 1.0),  # R2 -> R3 overridden in place
        ("R3", "R1", 0.5), ("T1", "R3", 3.0),  # added after the generated ones
    ]  # fmt: skip


def test_the_resolved_file_is_explicit_and_loads_back_to_the_same_graph() -> None:
    text = (
        HEAD
        + subgroup("G", ["T1"], 'topology = "bidirectional-ring"\ninformed = ["R1", "R3"]\nweight = 0.5')
        + subgroup("H", ["T2"], 'topology = "star"')
        + followers("G", R)
        + followers("H", ["S1", "S2", "S3"], 2.0)
        + edges([("T2", "S1", 1.0), ("R1", "S2", 0.2), ("R2", "S2", -0.2)])
    )
    sc = loads(text)
    dumped = dump_toml(sc)
    raw = tomllib.loads(dumped)
    for g in raw["subgroups"]:
        assert not {"topology", "informed", "weight"} & set(g), g
    back = loads(dumped, "<dumped>")
    assert dataclasses.replace(back, source=sc.source) == sc
    a, b = assemble(sc), assemble(back)
    np.testing.assert_array_equal(a.network.L, b.network.L)
    assert a.assumptions_hold and b.assumptions_hold
    # the graph itself: 8 + 2 + 2 + 1 + 2 edges, G's informed followers at 0.5
    assert {(e.source, e.sink): e.weight for e in sc.edges}[("T1", "R3")] == 0.5
    assert len(sc.edges) == 8 + 2 + 2 + 1 + 2


def test_a_swarm_still_writes_only_its_table() -> None:
    sc = loads(
        'name = "s"\nduration = 1.0\ndt = 0.1\ndynamics = "double-integrator"\n[swarm]\nsubgroups = 2\nsize = 3\n'
    )
    text = dump_toml(sc)
    assert "[swarm]" in text and "[[edges]]" not in text and "topology" not in text


BAD = [
    ("weight = 2.0", "subgroups[G].weight", "give one of them"),
    ('topology = "tree"', "subgroups[G].topology", "ring"),
    ('topology = "ring"\nweight = -1.0', "subgroups[G].weight", "must be positive"),
    ('topology = "ring"\nweight = 0.0', "subgroups[G].weight", "must be positive"),
    ('topology = "ring"\nweight = 1e9', "subgroups[G].weight", "between 1e-6 and 1e6"),
    ('informed = ["S1"]', "subgroups[G].informed", "'S1' is of subgroup 'H'"),
    ('informed = ["X9"]', "subgroups[G].informed", "'X9' is an unknown follower id"),
    ('informed = ["R1", "R1"]', "subgroups[G].informed", "listed twice"),
]


@pytest.mark.parametrize(("keys", "field", "words"), BAD)
def test_bad_helper_keys_are_refused_in_one_line(keys: str, field: str, words: str) -> None:
    text = HEAD + subgroup("G", ["T1"], keys) + subgroup("H", ["T2"], 'topology = "ring"\ninformed = ["S1"]')
    text += followers("G", ["R1", "R2"]) + followers("H", ["S1", "S2"], 2.0)
    with pytest.raises(ScenarioError) as e:
        loads(text, "f.toml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"f.toml: {field}: ") and words in msg, msg


def test_a_generated_weight_out_of_ratio_names_the_subgroup() -> None:
    text = HEAD + subgroup("G", ["T1", "T2"], 'topology = "ring"\ninformed = ["R1"]\nweight = 1e-5')
    text += followers("G", ["R1", "R2"]) + edges([("R1", "R2", 100.0)])
    with pytest.raises(ScenarioError, match=r"subgroups\[G\]\.weight: \|weight\| 1e-05 is 1e\+07 times smaller than"):
        loads(text)


# ----------------------------------------------------------------------------- shared targets

SHARED_HEAD = """
name = "shared"
duration = 1.0
dt = 0.01
dynamics = "double-integrator"

[[targets]]
id = "T"
position = [0.5, 0.5]
motion = "constant-velocity"
velocity = [0.05, 0.02]
"""
COPY = '\n[[targets]]\nid = "Tcopy"\nposition = [0.5, 0.5]\nmotion = "constant-velocity"\nvelocity = [0.05, 0.02]\n'
BODY = (
    """
[[subgroups]]
id = "G"
targets = ["T"]
formation = { shape = "circle", radius = 0.2, angular_speed = 0.3 }
topology = "ring"
informed = ["R1"]

[[subgroups]]
id = "H"
targets = ["%s"]
formation = { shape = "polygon", radius = 0.5 }
topology = "bidirectional-ring"
informed = ["S1"]
"""
    + followers("G", ["R1", "R2", "R3"])
    + followers("H", ["S1", "S2", "S3", "S4"], 1.0)
    + edges([("R1", "S2", 0.3), ("R2", "S2", -0.3)])
)


def test_two_subgroups_sharing_a_target_run_as_two_copies_of_it() -> None:
    """A target listed by two subgroups is two leader nodes with the same motion: L1
    and the design are identical, the shared column of L2 and S is the sum of the
    copies' columns, and the followers' runs agree to round-off (S x sums the two
    copies' terms in another order)."""
    shared = loads(SHARED_HEAD + BODY % "T")
    copied = loads(SHARED_HEAD + COPY + BODY % "Tcopy")
    a, b = assemble(shared), assemble(copied)
    assert a.assumptions_hold and b.assumptions_hold
    assert a.network.target_groups == (("G", "H"),)
    np.testing.assert_array_equal(a.network.L1, b.network.L1)
    np.testing.assert_array_equal(a.network.L2[:, 0], b.network.L2.sum(axis=1))
    assert a.steady is not None and b.steady is not None
    np.testing.assert_allclose(a.steady.S[:, 0], b.steady.S.sum(axis=1), rtol=0, atol=1e-15)
    assert a.design is not None and b.design is not None and a.design.c == b.design.c
    ra, rb = simulate(a), simulate(b)
    M = ra.M
    assert ra.arrays["x"].shape[1] == M + 1 and rb.arrays["x"].shape[1] == M + 2
    np.testing.assert_allclose(ra.arrays["x"][:, :M], rb.arrays["x"][:, :M], rtol=0, atol=1e-12)
    for k in ("u", "xi", "ref"):
        np.testing.assert_allclose(ra.arrays[k], rb.arrays[k], rtol=0, atol=1e-12)
    assert np.abs(ra.arrays["xi"]).max() > 1e-3  # the runs do something
    sa, sb = ra.summary(), rb.summary()
    for k in ("final_error", "converged", "convergence_time"):
        assert sa[k] == sb[k]


def test_a_shared_target_is_the_own_target_of_both_subgroups_and_no_other() -> None:
    net = build_network(
        ["R1", "S1", "U1"], ["G", "H", "K"], ["T", "V"], [("G", "H"), "K"], ["G", "H", "K"],
        [Edge("T", "R1", 1.0), Edge("T", "S1", 1.0), Edge("V", "U1", 1.0)],
    )  # fmt: skip
    assert check_assumptions(net) == {"1": [], "2": [], "3": []}
    assert net.target_group == ("G", "K") and net.target_groups == (("G", "H"), ("K",))
    np.testing.assert_array_equal(steady_state(net).S, [[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(AssumptionError, match="follower U1 \\(subgroup K\\) listens to target T of subgroup G, H"):
        build_network(["R1", "U1"], ["G", "K"], ["T", "V"], [("G", "H"), "K"], ["G", "H", "K"], [Edge("T", "U1", 1.0)])


def test_a_target_listed_by_no_subgroup_or_twice_by_one_is_still_refused() -> None:
    base = SHARED_HEAD + COPY + BODY % "T"
    with pytest.raises(ScenarioError, match=r"targets\[Tcopy\]\.id: target 'Tcopy' belongs to no subgroup"):
        loads(base)
    with pytest.raises(ScenarioError, match="target 'T' listed twice"):
        loads((SHARED_HEAD + BODY % "T").replace('targets = ["T"]', 'targets = ["T", "T"]', 1))


def test_builtins_still_own_each_target_once() -> None:
    for name in ("enclosing", "transport"):
        net = assemble(load(name)).network
        assert all(len(g) == 1 for g in net.target_groups)
