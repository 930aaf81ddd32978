"""Scientific fidelity (issue 8): what ``check`` accepts, ``run`` delivers, and
guarantees are stated only where proven.

Random networks here: 1-4 subgroups of 1-4 followers and 1-2 static targets each,
a random spanning structure inside every subgroup (Assumption 1), extra positive
edges, and zero-sum signed pairs from upstream followers into downstream ones
(Assumptions 2 and 3); double-integrator dynamics.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

import corral
from conftest import ENCLOSING_TEXT, MINIMAL_TEXT, mutate, write_scenario
from corral.cli import main
from corral.design import ceil_sig, design, lyapunov_phi, stable_gains
from corral.errors import AssumptionError
from corral.graph import Edge, build_network, check_assumptions, steady_state
from corral.model import A, B
from corral.report import BASES, SCOPE_TITLES, SCOPES, check_report, format_report

SQ3 = math.sqrt(3.0)
K_I = np.kron(np.eye(2), [[-1.0, -SQ3]])  # the gain for Q = I, R = I, by hand
BK = B @ K_I


# --------------------------------------------------------------------------- random scenarios


def random_scenario(
    seed: int,
    *,
    rate: float = 50.0,
    dt: float = 0.02,
    duration: float = 12.0,
    mu: float = 0.1,
    kappa: float = 0.01,
    w_max: float = 3.0,
    groups: tuple[int, int] = (1, 4),
) -> dict[str, Any]:
    """A random valid scenario as raw TOML data (see the module docstring)."""
    rng = np.random.default_rng(seed)
    p = int(rng.integers(groups[0], groups[1] + 1))
    raw: dict[str, Any] = {
        "name": f"random{seed}",
        "duration": duration,
        "dt": dt,
        "control_rate": rate,
        "dynamics": "double-integrator",
        "controller": {"law": "continuous", "c": "auto", "mu": mu, "kappa": kappa},
        "targets": [],
        "subgroups": [],
        "followers": [],
        "edges": [],
    }
    weights: dict[tuple[str, str], float] = {}

    def w() -> float:
        return round(float(rng.uniform(0.2, w_max)), 3)

    members = []
    for g in range(p):
        fs = [f"R{g}{i}" for i in range(int(rng.integers(1, 5)))]
        ts = [f"T{g}{k}" for k in range(int(rng.integers(1, 3)))]
        members.append(fs)
        raw["targets"] += [{"id": t, "position": [round(float(x), 3) for x in rng.uniform(0, 2, 2)]} for t in ts]
        shape = {"shape": "circle", "radius": 0.15, "angular_speed": 0.1} if rng.random() < 0.5 else {"shape": "none"}
        raw["subgroups"].append({"id": f"G{g}", "targets": ts, "formation": shape})
        raw["followers"] += [
            {"id": f, "subgroup": f"G{g}", "pose": [round(float(x), 3) for x in rng.uniform(0, 2, 3)]} for f in fs
        ]
        order = [str(x) for x in rng.permutation(fs)]
        for t in rng.choice(ts, size=int(rng.integers(1, len(ts) + 1)), replace=False):
            weights[(str(t), order[0])] = w()
        for m in range(1, len(order)):
            weights[(str(rng.choice(order[:m] + ts)), order[m])] = w()
        for _ in range(int(rng.integers(0, 3))):
            a, b = str(rng.choice(order + ts)), str(rng.choice(order))
            if a != b:
                weights[(a, b)] = w()
    for g in range(1, p):
        for _ in range(int(rng.integers(0, 3))):
            ups = [u for u in range(g) if len(members[u]) >= 2]
            if not ups:
                break
            j1, j2 = (str(x) for x in rng.choice(members[int(rng.choice(ups))], 2, replace=False))
            sink, x = str(rng.choice(members[g])), w()
            weights[(j1, sink)] = weights.get((j1, sink), 0.0) + x
            weights[(j2, sink)] = weights.get((j2, sink), 0.0) - x
    raw["edges"] = [{"from": a, "to": b, "weight": x} for (a, b), x in weights.items() if x != 0]
    return raw


def load_raw(tmp_path: Path, raw: dict[str, Any], name: str = "s.toml") -> corral.Scenario:
    return corral.load(str(write_scenario(tmp_path, tomli_w.dumps(raw), name)))


def shuffled(raw: dict[str, Any], seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    out = dict(raw)
    for key in ("targets", "subgroups", "followers", "edges"):
        out[key] = [raw[key][i] for i in rng.permutation(len(raw[key]))]
    return out


def laplacian(raw: dict[str, Any]) -> tuple[np.ndarray, list[str], list[list[int]]]:
    """L1 from the raw data, independently of corral, with the subgroups' follower
    indices in the file's subgroup order."""
    fs = [f["id"] for f in raw["followers"]]
    nodes = fs + [t["id"] for t in raw["targets"]]
    W = np.zeros((len(nodes), len(nodes)))
    for e in raw["edges"]:
        W[nodes.index(e["to"]), nodes.index(e["from"])] += e["weight"]
    L = np.diag(W.sum(axis=1)) - W
    blocks = [[i for i, f in enumerate(raw["followers"]) if f["subgroup"] == g["id"]] for g in raw["subgroups"]]
    return L[: len(fs), : len(fs)], fs, blocks


def grid_bound(L1: np.ndarray, blocks: list[list[int]]) -> float:
    """The Theorem 1 bound of the old design (copied as the reference): the per-block
    M-matrix formula, block i scaled by eps**i (blocks in information-flow order),
    eps the best of an 81-point geometric grid."""

    def mm(L: np.ndarray) -> np.ndarray:
        one = np.ones(len(L))
        return np.linalg.solve(L.T, one) / np.linalg.solve(L, one)

    def t1(phi: np.ndarray) -> float:
        Phi = np.diag(phi)
        lam = np.linalg.eigvalsh(Phi @ L1 + L1.T @ Phi).min()
        return float(phi.max() / lam) if lam > 0 else math.inf

    M = len(L1)
    off = L1 - np.diag(np.diag(L1))
    if np.all(off <= 0) and t1(mm(L1)) < math.inf:
        return t1(mm(L1))
    base, level = np.empty(M), np.empty(M)
    for b, idx in enumerate(blocks):
        base[idx] = mm(L1[np.ix_(idx, idx)])
        level[idx] = b
    return min(t1(base * eps**level) for eps in np.geomspace(1.0, 1e-8, 81))


def flow_order(L1: np.ndarray, blocks: list[list[int]]) -> list[list[int]]:
    """The blocks sorted so that L1 is block lower-triangular (a topological order)."""
    left, done = list(range(len(blocks))), []
    while left:
        for b in left:
            hears = {a for a in left if a != b and np.any(L1[np.ix_(blocks[b], blocks[a])] != 0)}
            if not hears:
                done.append(b)
                left.remove(b)
                break
    return [blocks[b] for b in done]


def hurwitz_everywhere(L1: np.ndarray, c: float) -> bool:
    return all(np.linalg.eigvals(A + c * lam * BK).real.max() < 0 for lam in np.linalg.eigvals(L1))


def formation_errors(res: Any) -> np.ndarray:
    """(T,) largest formation error (head point from its reference) over the followers."""
    x, ref = res.x[:, : res.M], res.ref
    return np.hypot(x[..., 0] - ref[..., 0], x[..., 2] - ref[..., 2]).max(axis=1)


# --------------------------------------------------------------------------- Phi and the bounds


@pytest.mark.parametrize("seed", range(6))
def test_design_is_independent_of_the_file_order(seed: int, tmp_path: Path) -> None:
    """Followers, targets, subgroups and edges listed in another order give the same
    design, bit for bit: the same c, bounds and Phi (per follower)."""
    raw = random_scenario(100 + seed, groups=(2, 4))
    ref = corral.assemble(load_raw(tmp_path, raw)).require()
    for k in range(3):
        pb = corral.assemble(load_raw(tmp_path, shuffled(raw, 1000 * seed + k), f"shuffled{k}.toml"))
        d = pb.require()
        assert d.c == ref.c
        assert d.bounds.theorem1 == ref.bounds.theorem1
        assert d.bounds.proven == ref.bounds.proven
        assert d.bounds.c_star == ref.bounds.c_star
        assert sorted(d.bounds.subgroups) == sorted(ref.bounds.subgroups)
        assert d.sampled_radius == ref.sampled_radius
        phi = dict(zip(pb.network.followers, d.phi.phi, strict=True))
        phi_ref = dict(zip([f["id"] for f in raw["followers"]], ref.phi.phi, strict=True))
        assert phi == phi_ref


def test_optimised_bound_never_above_the_old_grid() -> None:
    """On random signed networks the Theorem 1 bound is never above the old 81-point
    eps grid's, and the proven bound (the cascade's) is lower still."""
    ratios, cascade = [], []
    n = 0
    for seed in range(200):
        raw = random_scenario(seed, groups=(2, 4))
        L1, fs, blocks = laplacian(raw)
        if not np.any(L1 - np.diag(np.diag(L1)) > 0):
            continue
        n += 1
        ordered = flow_order(L1, blocks)
        old = grid_bound(L1, ordered)
        choice = lyapunov_phi(L1, ordered, labels=fs)
        assert choice.bound <= old * (1 + 1e-6)
        phi = np.asarray(choice.phi)
        Phi = np.diag(phi)
        assert choice.bound == pytest.approx(phi.max() / np.linalg.eigvalsh(Phi @ L1 + L1.T @ Phi).min(), rel=1e-9)
        ratios.append(old / choice.bound)
        d = design(np.eye(4), np.eye(2), L1, tuple(map(tuple, ordered)), np.ones(len(fs)), c=None, mu=0.0, kappa=0.01,
                   law="continuous", sigma=0.0, labels=fs)  # fmt: skip
        assert d.bounds.proof == "cascade"
        assert d.bounds.cascade <= d.bounds.theorem1 * (1 + 1e-6)
        cascade.append(old / d.bounds.cascade)
        if n == 30:
            break
    assert n == 30
    assert np.median(ratios) > 1.5  # a real improvement, not a tie
    assert np.median(cascade) >= np.median(ratios)


@pytest.mark.parametrize("seed", range(20))
def test_bounds_are_sufficient_for_every_mode(seed: int) -> None:
    """At the proven bound and at the Theorem 1 bound, ``A + c lambda B K`` is Hurwitz
    for every eigenvalue of L1; c* is never above the gain margin, hence never above
    either bound."""
    raw = random_scenario(300 + seed)
    L1, fs, blocks = laplacian(raw)
    d = design(np.eye(4), np.eye(2), L1, tuple(map(tuple, flow_order(L1, blocks))), np.ones(len(fs)), c=None,
               mu=0.0, kappa=0.01, law="continuous", sigma=0.0, labels=fs)  # fmt: skip
    b = d.bounds
    assert b.c_star <= b.margin * (1 + 1e-9)
    assert b.margin <= b.proven * (1 + 1e-9) and b.proven <= b.theorem1 * (1 + 1e-6)
    for c in (b.proven, b.theorem1, d.c):
        assert hurwitz_everywhere(L1, c)
    # the whole stacked loop of eq. (12) too
    assert np.linalg.eigvals(np.kron(np.eye(len(fs)), A) + b.proven * np.kron(L1, BK)).real.max() < 0


def ring(n: int, w: float, b: float) -> np.ndarray:
    """L1 of a directed ring of n followers, weights w, one hearing a target with b."""
    L1 = np.eye(n) * w - np.roll(np.eye(n), 1, axis=1) * w
    L1[0, 0] += b
    return L1


@pytest.mark.parametrize(("n", "w", "b"), [(4, 3.0, 0.2), (6, 2.0, 0.1), (3, 1.0, 0.05), (5, 1.0, 1.0)])
def test_c_star_is_the_exact_threshold(n: int, w: float, b: float) -> None:
    """A directed ring gives L1 complex eigenvalues and a positive c*: just above it
    every mode is Hurwitz (and for every larger c, on a dense grid), just below some
    mode is not; it is far below the Theorem 1 bound."""
    L1 = ring(n, w, b)
    d = design(np.eye(4), np.eye(2), L1, (tuple(range(n)),), np.eye(n)[0] * b, c=None, mu=0.0, kappa=0.01,
               law="continuous", sigma=0.0)  # fmt: skip
    cs = d.bounds.c_star
    assert cs > 0
    assert hurwitz_everywhere(L1, cs * (1 + 1e-6))
    assert not hurwitz_everywhere(L1, cs * (1 - 1e-6))
    assert all(hurwitz_everywhere(L1, c) for c in np.geomspace(cs * 1.001, 100 * d.bounds.theorem1, 60))
    assert cs < d.bounds.margin <= d.bounds.theorem1
    # the per-eigenvalue sets are unbounded above (the LQR gain margin: Re(c lambda) >= 1/2 suffices)
    for lam in np.linalg.eigvals(L1):
        ivs = stable_gains(complex(lam), BK)
        assert math.isinf(ivs[-1][1]) and ivs[-1][0] <= 1 / (2 * lam.real) * (1 + 1e-9)


def test_c_star_is_zero_for_real_eigenvalues() -> None:
    """A chain (L1 triangular, real eigenvalues): every c > 0 stabilises the linear
    part of the double integrator with Q = I, R = I (s^2 + sqrt3 g s + g)."""
    L1 = np.array([[1.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.0, -2.0, 2.0]])
    d = design(np.eye(4), np.eye(2), L1, ((0, 1, 2),), np.array([1.0, 0, 0]), c=None, mu=0.0, kappa=0.01,
               law="continuous", sigma=0.0)  # fmt: skip
    assert d.bounds.c_star == 0.0 and d.bounds.c_star_windows == ()
    assert hurwitz_everywhere(L1, 1e-4)


def test_large_team_uses_the_schur_block_scaling() -> None:
    """Beyond SDP_MAX_FOLLOWERS followers the global SDP is skipped: the Phi is the
    block-scaled one, positive definite, and the report says so."""
    p, n = 6, 10  # 60 followers
    M = p * n
    L1 = np.zeros((M, M))
    for g in range(p):
        base = g * n
        L1[base, base] += 1.0  # hears its target
        for i in range(1, n):
            L1[base + i, base + i - 1] -= 1.0
            L1[base + i, base + i] += 1.0
        if g:
            L1[base, base - n] -= 0.5  # a zero-sum pair from the upstream subgroup
            L1[base, base - n + 1] += 0.5
    blocks = tuple(tuple(range(g * n, (g + 1) * n)) for g in range(p))
    choice = lyapunov_phi(L1, blocks)
    assert choice.method == "block-scaled" and "SDP not solved" in choice.note
    phi = np.asarray(choice.phi)
    assert phi.min() > 0
    assert np.linalg.eigvalsh(np.diag(phi) @ L1 + L1.T @ np.diag(phi)).min() > 0
    assert len(choice.level_scales) == p and choice.level_scales[0] == 1.0


# --------------------------------------------------------------------------- simulation


@pytest.mark.parametrize("seed", range(3))
def test_c_at_the_proven_bound_converges(seed: int, tmp_path: Path) -> None:
    """c exactly at the proven bound (rounded up), fast loop: the formation converges."""
    raw = random_scenario(500 + seed, rate=100.0, dt=0.01, duration=20.0, mu=0.05, w_max=2.0, groups=(2, 3))
    d = corral.assemble(load_raw(tmp_path, raw)).require()
    raw["controller"]["c"] = ceil_sig(d.bounds.proven)
    pb = corral.assemble(load_raw(tmp_path, raw, "at-bound.toml"))
    assert pb.design is not None and pb.design.c_proven and pb.design.warnings == ()
    res = corral.simulate(pb)
    e = formation_errors(res)
    assert np.isfinite(res.xi).all()
    assert e[-1] < e[0] / 100


@pytest.mark.parametrize("chunk", [0, *(pytest.param(c, marks=pytest.mark.slow) for c in (1, 2, 3))])  # 40 with -m slow
def test_what_check_accepts_converges(chunk: int, tmp_path: Path) -> None:
    """40 random networks with c = "auto" at 50 Hz: every one check accepts converges
    when simulated (12 s: the formation error shrinks at least thirtyfold, xi stays finite);
    every one it refuses names a control rate at which it accepts."""
    accepted = 0
    for seed in range(10 * chunk, 10 * chunk + 10):
        raw = random_scenario(seed)
        pb = corral.assemble(load_raw(tmp_path, raw, f"r{seed}.toml"))
        rep = check_report(pb)
        assert all(v for k, v in rep["assumptions"].items() if k != "1_paper")
        if not rep["ok"]:
            assert pb.refusal is not None and rep["refusal"] == pb.refusal
            rate = pb.design.required_rate if pb.design is not None else None
            assert rate is not None and f"at least {rate:g} Hz" in pb.refusal
            fast = math.ceil(rate)  # a whole rate, so that dt = 1 / rate divides the 12 s
            raw2 = raw | {"control_rate": float(fast), "dt": 1.0 / fast}
            assert check_report(corral.assemble(load_raw(tmp_path, raw2, f"r{seed}-fast.toml")))["ok"]
            continue
        accepted += 1
        d = pb.require()
        assert d.sampled_radius < 1 and d.c_proven
        res = corral.simulate(pb)
        e = formation_errors(res)
        assert res.status == "complete" and np.isfinite(res.xi).all(), seed
        assert e[-1] < e[0] / 30, (seed, e[0], e[-1])  # deep cascades converge slowest: about 100x here
    assert accepted >= 5


# --------------------------------------------------------------------------- guarantees


def report(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any], str]:
    rc = main(["check", *args, "--json"])
    r = json.loads(capsys.readouterr().out)
    assert main(["check", *args]) == rc
    return rc, r, capsys.readouterr().out


def guarantee_lines(text: str) -> list[str]:
    lines, on = [], False
    for ln in text.splitlines():
        if ln in (*SCOPE_TITLES.values(), "not guaranteed"):
            on = True
            continue
        if on and not ln.startswith("  "):
            on = False
        if on and not ln.startswith("      "):
            lines.append(ln.strip())
    return lines


@pytest.mark.parametrize(
    "args",
    [
        ("enclosing",),
        ("cluster",),
        ("moving-targets",),
        ("formation", "--set", "controller.law=discontinuous"),
        ("enclosing", "--set", "controller.c=0.5"),
        ("enclosing", "--set", "control_rate=10"),
    ],
    ids=["enclosing", "cluster", "moving-targets", "discontinuous", "c-low", "refused"],
)
def test_every_guarantee_carries_its_basis(args: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> None:
    rc, r, text = report(capsys, *args)
    assert r["guarantees"], "no guarantee listed"
    for g in r["guarantees"]:
        run = g["scope"] == "run"
        assert set(g) == {"statement", "basis", "reference", "conditions", "holds", "scope"} | (
            {"envelope"} if run else set()
        )
        assert g["basis"] in BASES and g["scope"] in SCOPES and g["reference"]
        assert "nan" not in g["statement"] and " inf" not in g["statement"]
        assert all(set(c) == {"text", "holds"} for c in g["conditions"])
        assert g["holds"] == all(c["holds"] for c in g["conditions"])
    lines = guarantee_lines(text)
    assert len(lines) == len(r["guarantees"])
    for ln in lines:
        assert any(ln.startswith(f"[{b}] ") for b in BASES), ln
    if r["guarantee"] is not None:  # the headline is a run-scope line that holds
        assert any(r["guarantee"] == f"[{g['basis']}] {g['statement']}" for g in r["guarantees"] if g["scope"] == "run")
    if rc != 0:  # a refused design guarantees nothing
        assert not any(t in text for t in SCOPE_TITLES.values()) and r["guarantee"] is None


def test_signed_weights_are_the_cascade_not_the_theorem(capsys: pytest.CaptureFixture[str]) -> None:
    """enclosing and cluster couple their subgroups with signed weights: the paper's
    theorem is listed as not applying (non-negative weights fail), corral's cascade
    proof holds, and no Theorem 2 ball is printed."""
    for name in ("enclosing", "cluster"):
        rc, r, text = report(capsys, name)
        assert rc == 0
        (thm,) = [g for g in r["guarantees"] if g["basis"] == "theorem"]
        assert not thm["holds"]
        assert "all weights non-negative (the paper's (15)/(26))" in [
            c["text"] for c in thm["conditions"] if not c["holds"]
        ]
        (casc,) = [g for g in r["guarantees"] if "cascade" in g["statement"]]
        # the boundary-layer cascade needs the paper's Case III, which the README proves (issue 15)
        assert casc["basis"] == "corral-proof" and casc["scope"] == "continuous-time"
        assert casc["holds"] and "README" in casc["reference"] and "Case III" in casc["reference"]
        assert any("per-subgroup (cascade) bound" in c["text"] for c in casc["conditions"])
        assert r["theorem2_bound"] is None and "Theorem 2 bound" not in text
        assert r["guarantee"] is None or r["guarantee"].startswith("[numerical] the run at ")
    _, r, _ = report(capsys, "cluster", "--set", "controller.law=discontinuous")
    (casc,) = [g for g in r["guarantees"] if "cascade" in g["statement"]]
    assert casc["basis"] == "corral-proof" and "Case III" not in casc["reference"]  # no boundary layer


def test_rates_are_those_proven(capsys: pytest.CaptureFixture[str]) -> None:
    """V decays as exp(-beta t); |xi_F|, which V bounds through its square, as exp(-beta t / 2)."""
    _, r, text = report(capsys, "formation")
    (thm,) = [g for g in r["guarantees"] if g["basis"] == "theorem"]
    assert thm["holds"]
    beta = r["beta"]
    assert f"exp(-{beta / 2:.3g} t)" in thm["statement"] and f"V decays as exp(-{beta:.3g} t)" in thm["statement"]
    assert "|xi_F| as exp(-beta t / 2)" in text


def test_theorem2_ball_only_where_it_is_proven(capsys: pytest.CaptureFixture[str]) -> None:
    """moving-targets (non-negative weights, sigma < mu): the ball; below the Theorem 1
    bound, with mu <= sigma or with the discontinuous law: none."""
    _, r, text = report(capsys, "moving-targets")
    assert r["theorem2_bound"] is not None and r["theorem2_bound"] > 0 and "Theorem 2 bound" in text
    below = f"controller.c={0.9 * r['c']['theorem1']}"
    for extra in (below, "controller.mu=0.01", "controller.law=discontinuous"):
        _, r2, text2 = report(capsys, "moving-targets", "--set", extra)
        assert r2["theorem2_bound"] is None and "Theorem 2 bound" not in text2, extra


# --------------------------------------------------------------------------- the paper's inequality (15)


def switching_gap(d: Any, L1: np.ndarray, b: np.ndarray, xi: np.ndarray) -> float:
    """The left side minus the right side of the paper's (15), divided by -2 mu:
    ``sum_i phi_i s_i' sum_j L1_ij f_j - sum_i phi_i b_i |s_i|`` with ``s_i = B'P xi_i``
    and ``f = s / |s|``; (15) holds when this is >= 0."""
    s = xi @ np.asarray(d.P) @ B  # (M, 2) rows s_i' = xi_i' P B
    f = s / np.linalg.norm(s, axis=1, keepdims=True)
    phi = np.asarray(d.phi.phi)
    return float(np.sum(phi * np.sum(s * (L1 @ f), axis=1)) - np.sum(phi * b * np.linalg.norm(s, axis=1)))


def worst_case_xi(d: Any, L1: np.ndarray, i: int, eps: float = 1e-3) -> np.ndarray:
    """xi with s_i = e1, and every other s_k of size eps pointing along +e1 where
    follower i weighs k positively and along -e1 where negatively: the gap is
    ``2 phi_i sum_(w_ik < 0) w_ik + O(eps)``."""
    M = L1.shape[0]
    s = np.zeros((M, 2))
    s[i] = [1.0, 0.0]
    for k in range(M):
        if k != i:
            s[k] = [eps if L1[i, k] <= 0 else -eps, 0.0]  # L1_ik = -w_ik
    BtP = B.T @ np.asarray(d.P)
    return np.asarray(np.linalg.lstsq(BtP, s.T, rcond=None)[0].T)


@pytest.mark.parametrize("name", ["enclosing", "cluster", "formation", "moving-targets"])
def test_paper_inequality_15_needs_nonnegative_weights(name: str) -> None:
    """The paper's (15) (and (26)), which Theorems 1 and 2 rest on, holds for every
    xi with non-negative weights (random and constructed xi) and fails with the
    signed inter-subgroup weights of enclosing and cluster: at the constructed xi the
    gap is 2 phi_i sum of i's negative weights."""
    pb = corral.assemble(corral.load(name))
    d = pb.require()
    L1 = np.asarray(pb.network.L1)
    b = np.asarray(pb.network.target_weights())
    phi = np.asarray(d.phi.phi)
    rng = np.random.default_rng(8)
    gaps = [switching_gap(d, L1, b, rng.normal(size=(pb.network.M, 4))) for _ in range(200)]
    built = []
    for i in range(pb.network.M):
        gap = switching_gap(d, L1, b, worst_case_xi(d, L1, i))
        neg = float(np.minimum(-L1[i], 0.0).sum() - min(-L1[i, i], 0.0))  # sum of i's negative weights
        assert gap == pytest.approx(2 * phi[i] * neg, abs=0.02)
        built.append(gap)
    if d.bounds.signed:
        assert min(built) < -0.1
    else:
        assert min(gaps + built) >= -1e-9


# --------------------------------------------------------------------------- Assumption 1, both readings


DISTORTED_TEXT = mutate(
    MINIMAL_TEXT,
    ('targets = ["T1"]', 'targets = ["T1", "T2"]'),
    ("[[subgroups]]", '[[targets]]\nid = "T2"\nposition = [1.0, 0.0]\n\n[[subgroups]]'),
    ('from = "R1"\nto = "R2"', 'from = "T2"\nto = "R2"'),
)


def test_partially_informed_followers_are_named(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """R1 hears only T1 and R2 only T2 of G1's two targets: the paper's Assumption 1
    fails (neither is well-informed nor uninformed), corral's holds; both are said,
    with what corral guarantees instead."""
    rc, r, text = report(capsys, str(write_scenario(tmp_path, DISTORTED_TEXT)))
    assert rc == 0
    assert r["assumptions"] == {"1": True, "2": True, "3": True, "1_paper": False}
    assert r["partially_informed"] == {
        "R1": {"hears": ["T1"], "misses": ["T2"]},
        "R2": {"hears": ["T2"], "misses": ["T1"]},
    }
    assert len(r["violations"]["1_paper"]) == 2 and not r["violations"]["1"]
    assert "1: holds" in text and "the paper's reading" in text and "FAILS" in text
    assert "R1 hears T1 but not T2" in text and "R2 hears T2 but not T1" in text
    assert any("the paper's Assumption 1 fails" in w for w in r["warnings"])
    bases = {g["basis"]: g for g in r["guarantees"]}
    assert not bases["theorem"]["holds"]
    assert bases["corral-proof"]["holds"] and "corral's S" in bases["corral-proof"]["statement"]
    # enclosing: R1 hears both of G1's targets, the others none: the paper's reading holds
    rc, r, _ = report(capsys, "enclosing")
    assert r["assumptions"]["1_paper"] is True and r["partially_informed"] == {}


# --------------------------------------------------------------------------- a singular L1


COINCIDING = [
    Edge("T1", "R2", 1.0),
    Edge("R2", "R1", 1.0),  # R1 hears no target, follows R2 (a = 1)
    Edge("T2", "R4", 1.0),
    Edge("R4", "R3", 2.0),  # R3 hears no target, follows R4 (b = 2)
    Edge("R1", "R3", -1.0),  # R3 hears GA with -a, +a
    Edge("R2", "R3", 1.0),
    Edge("R3", "R1", -2.0),  # R1 hears GB with -b, +b
    Edge("R4", "R1", 2.0),
]


def coinciding_network() -> Any:
    return build_network(
        ["R1", "R2", "R3", "R4"], ["GA", "GA", "GB", "GB"], ["T1", "T2"], ["GA", "GB"], ["GA", "GB"], COINCIDING
    )


def test_coinciding_signed_rows_are_named_as_the_cause() -> None:
    """Every follower is reached from a target (Assumption 1 holds) and the zero sums
    hold (Assumption 3), but the subgroups hear each other, and the signed weights
    make the rows of R1 and R3 of L1 equal: L1 is singular because of the cycle
    (Assumption 2), not because a follower is unreached."""
    net = coinciding_network()
    L1 = np.asarray(net.L1)
    np.testing.assert_array_equal(L1[0], L1[2])  # [a, -a, b, -b] twice
    res = check_assumptions(net)
    assert not res["1"] and not res["3"] and res["2"]
    with pytest.raises(AssumptionError) as ei:
        steady_state(net)
    err = ei.value
    assert err.assumption == "2"
    assert set(err.culprits) == {"R1", "R3"}
    msg = str(err)
    assert "same row of L1" in msg and "R1" in msg and "R3" in msg
    assert "GA -> GB -> GA" in msg or "GB -> GA -> GB" in msg
    assert "every follower is reached" in msg and "not reached by any target" not in msg


def test_dependent_signed_rows_are_named_too() -> None:
    """R3's row of L1 twice R1's (not equal): the dependent rows are named, and the
    cause is still the cycle."""
    edges = [Edge("T1", "R2", 1.0), Edge("R2", "R1", 1.0), Edge("T2", "R4", 1.0), Edge("R4", "R3", 4.0)]
    edges += [Edge("R1", "R3", -2.0), Edge("R2", "R3", 2.0), Edge("R3", "R1", -2.0), Edge("R4", "R1", 2.0)]
    net = build_network(
        ["R1", "R2", "R3", "R4"], ["GA", "GA", "GB", "GB"], ["T1", "T2"], ["GA", "GB"], ["GA", "GB"], edges
    )
    L1 = np.asarray(net.L1)
    np.testing.assert_array_equal(L1[2], 2 * L1[0])
    with pytest.raises(AssumptionError) as ei:
        steady_state(net)
    assert ei.value.assumption == "2"
    assert set(ei.value.culprits) == {"R1", "R3"}
    assert "linearly dependent" in str(ei.value) and "every follower is reached" in str(ei.value)


def test_coinciding_rows_in_check(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    raw = tomllib.loads(MINIMAL_TEXT)
    raw["targets"] = [{"id": "T1", "position": [0.0, 0.0]}, {"id": "T2", "position": [1.0, 0.0]}]
    raw["subgroups"] = [{"id": "GA", "targets": ["T1"]}, {"id": "GB", "targets": ["T2"]}]
    raw["followers"] = [
        {"id": f, "subgroup": g, "pose": [float(i), 0.0, 0.0]}
        for i, (f, g) in enumerate([("R1", "GA"), ("R2", "GA"), ("R3", "GB"), ("R4", "GB")])
    ]
    raw["edges"] = [{"from": e.source, "to": e.sink, "weight": e.weight} for e in COINCIDING]
    rc, r, text = report(capsys, str(write_scenario(tmp_path, tomli_w.dumps(raw))))
    assert rc == 2
    assert r["assumptions"]["1"] is True and r["assumptions"]["2"] is False
    assert any("same row of L1" in v and "R1" in v and "R3" in v for v in r["violations"]["2"])
    assert "not reached by any target" not in text


# --------------------------------------------------------------------------- warnings on the Problem


def test_problem_warnings_are_what_check_prints(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """A given c outside what the theory and the sampled loop allow: warnings (one line
    each) on the Problem, the same in check's report, exit 0."""
    text = mutate(ENCLOSING_TEXT, ('c = "auto"', "c = 0.01"), ("control_rate = 50.0", "control_rate = 10.0"))
    path = write_scenario(tmp_path, text)
    pb = corral.assemble(corral.load(str(path)))
    assert pb.refusal is None
    ws = pb.warnings
    assert all("\n" not in w for w in ws)
    assert any("below the proven" in w for w in ws)
    rc, r, out = report(capsys, str(path))
    assert rc == 0 and r["warnings"] == list(ws)
    for w in ws:
        assert f"warning: {w}" in out
    # refused instead with c = "auto"
    pb = corral.assemble(corral.load(str(path), ['controller.c="auto"']))
    assert pb.refusal is not None and pb.design is not None and pb.design.refusal == pb.refusal
    assert "control_rate" in pb.refusal and pb.design.c == pb.design.c_proposed
    assert format_report(check_report(pb)).endswith("result: the assumptions hold, but the design is refused")
