"""Sparse assembly and checks at scale (issue 9, item 3).

The sparse implementation (W and L in CSR, the assumptions by scipy.sparse.csgraph,
S by forward substitution over the subgroups, the design from the subgroups'
diagonal blocks) is compared with the dense path it replaced (``tests/dense_ref``,
frozen) on random networks, to 1e-10 relative; then a swarm of 10^4 followers is
assembled and checked.  Nothing here is timed (``benchmarks/bench_assembly.py`` is).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

import corral
import corral.design as design_mod
from corral.cli import main
from corral.errors import AssumptionError
from corral.graph import (
    Edge,
    Network,
    build_network,
    check_assumption1_paper,
    check_assumptions,
    find_cycle,
    informed_targets,
    steady_state,
    subgroup_order,
)
from corral.problem import assemble
from corral.report import check_report, format_report
from dense_ref import dense_design, dense_network
from dense_ref import graph as dense_graph

RTOL = 1e-10

# --------------------------------------------------------------------------- generators


def swarm_network(
    k: int, n: int, *, link: float = 0.01, rng: np.random.Generator | None = None, back: bool = False
) -> Network:
    """A swarm-shaped team: k subgroups of n followers, inside each a directed ring
    and one informed follower, one target per subgroup, from each subgroup to the
    next a zero-sum pair (+link, -link) into its first follower.  ``rng`` draws
    every weight (so no two blocks are alike); ``back`` adds a pair from the last
    subgroup to the first (a cycle of subgroups: Assumption 2 fails)."""

    def w(x: float) -> float:
        return x if rng is None else float(x * rng.uniform(0.5, 2.0))

    followers, fgroup, edges = [], [], []
    for g in range(k):
        fs = [f"R{g * n + j + 1}" for j in range(n)]
        followers += fs
        fgroup += [f"G{g + 1}"] * n
        edges.append(Edge(f"T{g + 1}", fs[0], w(1.0)))
        edges += [Edge(fs[j], fs[(j + 1) % n], w(1.0)) for j in range(n)] if n > 1 else []
        if g and n > 1:
            up = [f"R{(g - 1) * n + 1}", f"R{(g - 1) * n + 2}"]
            lw = w(link)
            edges += [Edge(up[0], fs[0], lw), Edge(up[1], fs[0], -lw)]
    if back and k > 1 and n > 1:
        lw = w(link)
        edges += [Edge(f"R{(k - 1) * n + 1}", "R1", lw), Edge(f"R{(k - 1) * n + 2}", "R1", -lw)]
    targets = [f"T{g + 1}" for g in range(k)]
    groups = [f"G{g + 1}" for g in range(k)]
    return build_network(followers, fgroup, targets, groups, groups, edges)


def random_network(seed: int, *, cycle: bool = False, unbalanced: bool = False, coupled: bool = True) -> Network:
    """A random team: 1-5 subgroups of 1-6 followers (file order shuffled against
    the information flow), 1-2 targets each heard by a random subset (so some
    followers are partially informed), a random spanning structure from the informed
    followers plus extra edges, and signed zero-sum pairs along a random order of
    the subgroups.  ``cycle`` adds a pair against that order, ``unbalanced`` one
    whose weights do not sum to zero (Assumption 3 fails)."""
    rng = np.random.default_rng(seed)
    p = int(rng.integers(2 if (cycle or unbalanced) else 1, 6))
    groups = [f"G{g}" for g in range(p)]
    members = [[f"R{g}_{i}" for i in range(int(rng.integers(2 if p > 1 else 1, 7)))] for g in range(p)]
    owned = [[f"T{g}_{k}" for k in range(int(rng.integers(1, 3)))] for g in range(p)]
    weights: dict[tuple[str, str], float] = {}

    def w() -> float:
        return float(rng.uniform(0.2, 3.0))

    for fs, ts in zip(members, owned, strict=True):
        order = [str(x) for x in rng.permutation(fs)]
        for t in rng.choice(ts, size=int(rng.integers(1, len(ts) + 1)), replace=False):
            weights[(str(t), order[0])] = w()
        for m in range(1, len(order)):
            weights[(str(rng.choice(order[:m] + ts)), order[m])] = w()
        for _ in range(int(rng.integers(0, 3))):
            a, b = str(rng.choice(order + ts)), str(rng.choice(order))
            if a != b:
                weights[(a, b)] = w()
    flow = [int(x) for x in rng.permutation(p)]
    pairs = [(flow[i], flow[j]) for i in range(p) for j in range(i + 1, p) if coupled and rng.random() < 0.6]
    if cycle:
        pairs.append((flow[-1], flow[0]))
    for a, b in pairs:  # subgroup b hears subgroup a
        u1, u2 = (str(x) for x in rng.choice(members[a], size=2, replace=False))
        sink = str(rng.choice(members[b]))
        x = w()
        weights[(u1, sink)], weights[(u2, sink)] = x, -x
    if unbalanced:
        a, b = flow[0], flow[-1]
        weights[(members[a][0], members[b][0])] = w()
    followers = [f for fs in members for f in fs]
    fgroup = [groups[g] for g, fs in enumerate(members) for _ in fs]
    tg = [(t, groups[g]) for g, ts in enumerate(owned) for t in ts]
    perm = rng.permutation(len(followers))
    return build_network(
        [followers[i] for i in perm],
        [fgroup[i] for i in perm],
        [t for t, _ in tg],
        [g for _, g in tg],
        groups,
        [Edge(a, b, x) for (a, b), x in weights.items()],
    )


def swarm_raw(k: int, n: int, link: float = 0.01) -> dict[str, Any]:
    """The swarm of :func:`swarm_network` as raw scenario data (static targets on a
    grid, circle formations, followers at rest around their target)."""
    side = math.ceil(math.sqrt(k))
    raw: dict[str, Any] = {
        "name": f"swarm{k}x{n}",
        "duration": 1.0,
        "dt": 0.01,
        "control_rate": 50.0,
        "dynamics": "double-integrator",
        "controller": {"law": "continuous", "c": "auto", "mu": 0.05, "kappa": 0.01},
        "targets": [],
        "subgroups": [],
        "followers": [],
        "edges": [],
    }
    for g in range(k):
        cx, cy = 2.0 * (g % side) + 1.0, 2.0 * (g // side) + 1.0
        raw["targets"].append({"id": f"T{g + 1}", "position": [cx, cy]})
        raw["subgroups"].append(
            {
                "id": f"G{g + 1}",
                "targets": [f"T{g + 1}"],
                "formation": {"shape": "circle", "radius": 0.3, "angular_speed": 0.15},
            }
        )
        for j in range(n):
            a = 2 * math.pi * j / n
            pose = [cx + 0.6 * math.cos(a), cy + 0.6 * math.sin(a), 0.0]
            raw["followers"].append({"id": f"R{g * n + j + 1}", "subgroup": f"G{g + 1}", "pose": pose})
    for e in swarm_network(k, n, link=link).edges:
        raw["edges"].append({"from": e.source, "to": e.sink, "weight": e.weight})
    return raw


# --------------------------------------------------------------------------- against the dense path


def close(a: float, b: float, rtol: float = RTOL) -> bool:
    return a == b or (math.isfinite(a) and math.isfinite(b) and abs(a - b) <= rtol * max(abs(a), abs(b)))


def assert_like_dense(net: Network, periods: Sequence[float] = (0.02,)) -> None:
    """Everything the sparse path computes equals the dense reference's (messages
    exactly, numbers to 1e-10 relative)."""
    ref = dense_network(net)
    np.testing.assert_array_equal(net.W, ref.W)
    np.testing.assert_array_equal(net.L, ref.L)
    np.testing.assert_array_equal(net.target_weights(), ref.target_weights())
    got = {k: [str(e) for e in v] for k, v in check_assumptions(net).items()}
    want = {k: [str(e) for e in v] for k, v in dense_graph.check_assumptions(ref).items()}
    assert got == want
    assert check_assumption1_paper(net) == dense_graph.check_assumption1_paper(ref)
    assert informed_targets(net) == dense_graph.informed_targets(ref)
    assert find_cycle(net) == dense_graph.find_cycle(ref)
    try:
        want_order: tuple[str, ...] | None = dense_graph.subgroup_order(ref)
    except AssumptionError:
        want_order = None
    if want_order is None:
        with pytest.raises(AssumptionError):
            subgroup_order(net)
    else:
        assert subgroup_order(net) == want_order
    try:
        want_S = dense_graph.steady_state(ref)
    except AssumptionError as e:
        with pytest.raises(AssumptionError) as got_e:
            steady_state(net)
        assert str(got_e.value) == str(e)
        return
    st = steady_state(net)
    np.testing.assert_allclose(st.S, want_S.S, rtol=RTOL, atol=1e-12)
    assert st.warnings == want_S.warnings
    x = np.random.default_rng(0).normal(size=(3, net.n_targets, 4))
    np.testing.assert_allclose(st.apply(x), np.matmul(want_S.S, x), rtol=RTOL, atol=1e-12)
    if want_order is None:
        return  # the old assembly designed only in the subgroup order
    blocks = tuple(net.members(g) for g in want_order)
    for period in periods:
        for law, c in (("continuous", None), ("discontinuous", None), ("continuous", 3.0)):
            args = (np.eye(4), np.eye(2), net.L1_csr, blocks, net.target_weights())
            kw: dict[str, Any] = {"c": c, "mu": 0.1, "kappa": 0.01, "law": law, "sigma": 0.0, "period": period}
            try:
                want = dense_design(ref, period=period, law=law, c=c, order=want_order)
            except ValueError:  # e.g. a row of L1 with a negative diagonal (Assumption 3 fails): no Phi
                with pytest.raises(ValueError):
                    design_mod.design(*args, **kw, labels=net.followers)
                continue
            assert_designs_equal(design_mod.design(*args, **kw, labels=net.followers), want)


def assert_designs_equal(got: Any, want: Any, theorem1: bool = True) -> None:
    b, r = got.bounds, want.bounds
    pairs = [
        ("cascade", b.cascade, r.cascade),
        ("margin", b.margin, r.margin),
        ("c_star", b.c_star, r.c_star),
        ("c", got.c, want.c),
        ("c_proposed", got.c_proposed, want.c_proposed),
        ("beta", got.beta, want.beta),
        ("sampled_radius", got.sampled_radius, want.sampled_radius),
    ]
    pairs += [(f"subgroup {k}", x, y) for k, (x, y) in enumerate(zip(b.subgroups, r.subgroups, strict=True))]
    if theorem1:
        pairs += [("theorem1", b.theorem1, r.theorem1), ("proven", b.proven, r.proven)]
        pairs += [("theorem2", got.theorem2 or 0.0, want.theorem2 or 0.0)]
    for name, x, y in pairs:
        assert close(x, y), (name, x, y)
    assert len(b.c_star_windows) == len(r.c_star_windows)
    for (lo1, hi1), (lo2, hi2) in zip(b.c_star_windows, r.c_star_windows, strict=True):
        assert close(lo1, lo2, 1e-8) and close(hi1, hi2, 1e-8)
    assert (b.signed, b.triangular, b.proof) == (r.signed, r.triangular, r.proof)
    assert got.subgroup_methods == want.subgroup_methods
    assert (got.refusal is None) == (want.refusal is None)
    assert got.warnings == want.warnings
    if theorem1:
        assert got.phi.method == want.phi.method
        np.testing.assert_allclose(got.phi.phi, want.phi.phi, rtol=RTOL)
        for (k1, v1), (k2, v2) in zip(got.phi.compared, want.phi.compared, strict=True):
            assert k1 == k2 and close(v1, v2), (k1, v1, v2)
        np.testing.assert_allclose(got.phi.level_scales, want.phi.level_scales, rtol=RTOL)


@pytest.mark.parametrize(
    "seed", [s if s < 4 else pytest.param(s, marks=pytest.mark.slow) for s in range(16)]
)  # the rest in -m slow
def test_random_networks_match_the_dense_path(seed: int) -> None:
    """Signed, partially informed, shuffled: the same assumptions (word for word),
    subgroup order, S and its warnings, and the same design (Phi, every bound, c*,
    c, the sampled radius), at two control rates."""
    assert_like_dense(random_network(seed), periods=(0.02, 0.2))


@pytest.mark.parametrize("seed", [s if s < 2 else pytest.param(s, marks=pytest.mark.slow) for s in range(8)])
def test_non_negative_networks_match_the_dense_path(seed: int) -> None:
    """No links between subgroups: the global Theorem 1 bound from the blocks alone."""
    assert_like_dense(random_network(1000 + seed, coupled=False))


@pytest.mark.parametrize("seed", [s if s < 2 else pytest.param(s, marks=pytest.mark.slow) for s in range(8)])
def test_failing_networks_match_the_dense_path(seed: int) -> None:
    """A cycle of subgroups (Assumption 2) or an unbalanced link (Assumption 3):
    the same messages, the same cycle, the same S where it exists."""
    assert_like_dense(random_network(2000 + seed, cycle=seed % 2 == 0, unbalanced=seed % 2 == 1))


@pytest.mark.parametrize(("k", "n"), [(1, 5), (6, 4), (12, 5)])
def test_random_swarms_match_the_dense_path(k: int, n: int) -> None:
    """Swarm-shaped teams with every weight drawn (distinct blocks), beyond the
    SDP's size (60 followers: the block-scaled Phi)."""
    assert_like_dense(swarm_network(k, n, link=0.2, rng=np.random.default_rng(k * n)))


def test_unreached_followers_match_the_dense_path() -> None:
    """A follower no target reaches: the same Assumption 1 message and the same
    singular-L1 error from the steady state."""
    net = build_network(
        ["R1", "R2", "R3"],
        ["G1"] * 3,
        ["T1"],
        ["G1"],
        ["G1"],
        [Edge("T1", "R1", 1.0), Edge("R1", "R2", 1.0), Edge("R3", "R2", 1.0)],
    )
    assert_like_dense(net)
    with pytest.raises(AssumptionError, match="R3"):
        steady_state(net)


def test_above_the_size_limit_the_global_theorem1_bound_is_not_computed(monkeypatch: pytest.MonkeyPatch) -> None:
    """With links between subgroups and more followers than THEOREM1_MAX_FOLLOWERS,
    Phi is each subgroup's own and the global bound is reported as not computed;
    everything the cascade proof and the sampled loop need is the dense path's."""
    net = swarm_network(5, 4, link=0.3, rng=np.random.default_rng(3))
    monkeypatch.setattr(design_mod, "THEOREM1_MAX_FOLLOWERS", 10)
    pb_like = dense_network(net)
    want = dense_design(pb_like)
    order = subgroup_order(net)
    got = design_mod.design(
        np.eye(4), np.eye(2), net.L1_csr, tuple(net.members(g) for g in order), net.target_weights(),
        c=None, mu=0.1, kappa=0.01, law="continuous", sigma=0.0, period=0.02, labels=net.followers,
    )  # fmt: skip
    assert_designs_equal(got, want, theorem1=False)
    assert math.isinf(got.bounds.theorem1) and got.bounds.proof == "cascade"
    assert got.phi.method == "per-subgroup" and "not computed" in got.phi.note
    phi = np.asarray(got.phi.phi)
    for g in order:  # each subgroup's own Phi, largest entry 1
        assert phi[list(net.members(g))].max() == pytest.approx(1.0)


# --------------------------------------------------------------------------- at scale


@pytest.mark.slow
def test_swarm_of_ten_thousand_followers_assembles_and_checks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """10^4 followers in 1000 subgroups of 10: assembled and checked; S is one 1 per
    row (the upstream followers agree, so the signed links cancel), and every bound
    is that of one subgroup (all blocks alike: L1's spectrum is one block's)."""
    k, n = 1000, 10
    path = tmp_path / "swarm.toml"
    path.write_text(tomli_w.dumps(swarm_raw(k, n)))
    pb = assemble(corral.load(str(path)))
    M = k * n
    assert pb.network.M == M and pb.assumptions_hold
    S = pb.steady.S_csr  # type: ignore[union-attr]
    assert S.shape == (M, k) and S.nnz == M
    own = np.asarray([int(g[1:]) - 1 for g in pb.network.follower_group])
    np.testing.assert_allclose(S.toarray()[np.arange(M), own], 1.0, rtol=0, atol=1e-12)
    d = pb.require()
    one = dense_design(dense_network(swarm_network(1, n)), mu=0.05)
    b = d.bounds
    assert b.proof == "cascade" and math.isinf(b.theorem1) and d.phi.method == "per-subgroup"
    assert len(b.subgroups) == k and all(close(x, one.bounds.theorem1) for x in b.subgroups)
    assert close(b.margin, one.bounds.margin) and close(b.c_star, one.bounds.c_star)
    assert close(d.sampled_radius, one.sampled_radius) and d.c == one.c
    rep = check_report(pb)
    assert rep["ok"] and rep["steady_state"] is None and rep["steady_state_entries"]["nonzeros"] == M
    text = format_report(rep)
    assert "Theorem 1 not computed" in text and f"{M} x {k} with {M} non-zero entries" in text
    assert main(["check", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["c"]["cascade"] == b.cascade and out["c"]["theorem1"] is None
    assert len(out["steady_state_entries"]["entries"]) == M


def test_dense_forms_are_refused_for_large_teams() -> None:
    """The dense accessors refuse what would not fit (and say what to use)."""
    net = swarm_network(600, 10)
    assert net.L1_csr.shape == (6000, 6000) and net.W_csr.nnz == 600 * 11 + 2 * 599
    with pytest.raises(ValueError, match="W_csr"):
        _ = net.W
    with pytest.raises(ValueError, match="L1_csr"):
        _ = net.L1
    st = steady_state(net)
    assert st.S_csr.nnz == 6000
    big = swarm_network(6000, 2)  # S is 12000 x 6000
    with pytest.raises(ValueError, match="L2_csr"):
        _ = big.L2
    with pytest.raises(ValueError, match="S_csr"):
        _ = steady_state(big).S


def test_a_long_chain_of_subgroups_is_ordered_and_its_cycle_found() -> None:
    """5000 subgroups in a chain: ordered without recursion; closed into a ring,
    the cycle is reported whole (the first a depth-first search meets)."""
    chain = swarm_network(5000, 2)
    assert subgroup_order(chain) == tuple(f"G{g + 1}" for g in range(5000))
    assert find_cycle(chain) is None
    ring = swarm_network(5000, 2, back=True)
    cyc = find_cycle(ring)
    assert cyc == (*(f"G{g + 1}" for g in range(5000)), "G1")
    errs = check_assumptions(ring)["2"]
    assert len(errs) == 1 and "G4999 -> G5000 -> G1" in str(errs[0])


def test_identical_blocks_give_the_exact_spectrum() -> None:
    """A chain of identical subgroups makes L1 defective (a Jordan chain through the
    links): a dense eigensolver scatters its eigenvalues (the old path's margin and
    c* drifted with the number of subgroups), the blocks give them exactly."""
    one = dense_design(dense_network(swarm_network(1, 10)))
    for k in (2, 30):
        net = swarm_network(k, 10, link=0.01)
        pb_d = design_mod.design(
            np.eye(4), np.eye(2), net.L1_csr, tuple(net.members(g) for g in subgroup_order(net)),
            net.target_weights(), c=None, mu=0.1, kappa=0.01, law="continuous", sigma=0.0, period=0.02,
            labels=net.followers,
        )  # fmt: skip
        assert close(pb_d.bounds.margin, one.bounds.margin) and close(pb_d.bounds.c_star, one.bounds.c_star)
    dense_eigs = np.linalg.eigvals(dense_network(swarm_network(30, 10)).L1)
    assert abs(1 / (2 * dense_eigs.real.min()) - one.bounds.margin) > 1e-6 * one.bounds.margin
