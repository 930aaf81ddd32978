"""What ``check`` prints as holding for the run holds on the logged run (issue 15).

Every run-scope guarantee marked as holding is checked against the logged run of
the same problem: ``|xi_F(t)|`` from the logged ``xi`` at every logged time
against the printed envelope ``C |xi_F(0)| exp(-r t) + D``; a line that needs no
input limit to act is never marked holding on a run that saturates.  The envelope
itself is checked against a brute-force evaluation of the held loop's transition
on a fine grid, and the cascade's Case III (followers on both sides of the
boundary layer) by a reproducible search for states breaking the rate.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import corral
from corral.design import design
from corral.model import A, B
from corral.report import check_report, guarantees
from corral.sampled import envelope
from test_fidelity import load_raw, random_scenario

# --------------------------------------------------------------------------- against the logged run


def assert_run_keeps_its_guarantees(pb: Any) -> dict[str, Any]:
    """Simulate ``pb`` and check every run-scope line marked holding; returns the lines."""
    gs = [g for g in guarantees(pb) if g["scope"] == "run"]
    res = corral.simulate(pb)
    xi = np.linalg.norm(np.asarray(res.xi).reshape(len(res.t), -1), axis=1)
    t = np.asarray(res.t)
    out = {}
    for g in gs:
        out[g["statement"]] = g
        if not g["holds"]:
            continue
        e = g["envelope"]
        assert e["C"] is not None and e["rate"] is not None and e["offset"] is not None, g["statement"]
        bound = e["C"] * xi[0] * np.exp(-e["rate"] * t) + e["offset"]
        worst = int(np.argmax(xi - bound))
        assert xi[worst] <= bound[worst] * (1 + 1e-9) + 1e-12, (g["statement"], t[worst], xi[worst], bound[worst])
        if any(c["text"].startswith("no input limit acting") for c in g["conditions"]):
            assert res.saturated_steps == 0, g["statement"]
    return out


BUILTIN_QUICK = [
    ("rendezvous", ()),
    ("rendezvous", ("controller.law=discontinuous",)),
    ("rendezvous", ("robot.max_speed=0.02",)),
    ("formation", ("control_rate=20",)),
    ("formation", ("control_rate=20", "dt=0.005", "log_every=1")),  # every plant step: 9 of 10 between samples
]
BUILTIN_SLOW = [
    ("formation", ()),
    ("cluster", ()),
    ("moving-targets", ()),
    ("enclosing", ()),
    ("transport", ()),
    ("formation", ("controller.law=discontinuous", "control_rate=20")),
    ("moving-targets", ("controller.law=discontinuous",)),
    ("cluster", ("control_rate=20",)),
    ("enclosing", ("robot.max_speed=8", "robot.max_angular_speed=300")),  # the README's: limits that cannot act
]


@pytest.mark.parametrize(
    ("name", "sets"),
    [*BUILTIN_QUICK, *(pytest.param(n, s, marks=pytest.mark.slow) for n, s in BUILTIN_SLOW)],
    ids=[f"{n}-{'-'.join(s) or 'as-shipped'}" for n, s in BUILTIN_QUICK + BUILTIN_SLOW],
)
def test_builtins_keep_what_check_promises(name: str, sets: tuple[str, ...]) -> None:
    assert_run_keeps_its_guarantees(corral.assemble(corral.load(name, list(sets))))


def test_the_issues_three_examples() -> None:
    """The discontinuous law (its rate does not apply: it chatters), a speed limit that
    acts (nothing needing no limits holds) and 20 Hz (the slower sampled rate is promised)."""
    pb = corral.assemble(corral.load("rendezvous", ["controller.law=discontinuous"]))
    (rate,) = [g for g in guarantees(pb) if g["scope"] == "run" and "either law" not in g["statement"]]
    assert not rate["holds"]
    assert "needs the continuous (boundary-layer) law: the sampled discontinuous law chatters" in [
        c["text"] for c in rate["conditions"] if not c["holds"]
    ]
    pb = corral.assemble(corral.load("rendezvous", ["robot.max_speed=0.02"]))
    run = [g for g in guarantees(pb) if g["scope"] == "run"]
    assert run and not any(g["holds"] for g in run)
    assert all(any("> max_speed 0.02" in c["text"] for c in g["conditions"] if not c["holds"]) for g in run)
    r = check_report(pb)
    assert r["guarantee"] is None
    pb = corral.assemble(corral.load("formation", ["control_rate=20"]))
    (rate,) = [g for g in guarantees(pb) if g["scope"] == "run" and "either law" not in g["statement"]]
    rho = pb.require().sampled_radius
    own = -math.log(rho) * 20
    assert rate["holds"] and rate["envelope"]["rate"] <= min(pb.require().beta / 2, own) + 1e-12
    assert check_report(pb)["guarantee"].startswith("[numerical] the run at 20 Hz")


def test_headline_is_a_run_line_and_continuous_time_lines_say_so() -> None:
    for name in ("rendezvous", "formation", "cluster"):
        r = check_report(corral.assemble(corral.load(name)))
        assert r["guarantee"] is not None and "the run at" in r["guarantee"]
        assert {g["scope"] for g in r["guarantees"]} == {"run", "continuous-time"}
        for g in r["guarantees"]:
            assert "nan" not in g["statement"] and "inf" not in g["statement"].replace("info", "")


#: Robot limits of the random cases: none (double integrator), tight (they act) and
#: loose (unicycles whose limits the design's peak input shows cannot act, on some).
LIMITS = {
    "none": None,
    "tight": {"max_speed": 0.3, "max_angular_speed": 6.0},
    "loose": {"max_speed": 2.0, "max_angular_speed": 60.0},
}


def random_case(seed: int, law: str, limits: str, rate: float) -> dict[str, Any]:
    raw = random_scenario(seed, rate=rate, dt=1.0 / rate, duration=10.0, mu=0.1, groups=(1, 3))
    raw["controller"]["law"] = law
    if LIMITS[limits] is not None:
        raw["dynamics"] = "unicycle"
        raw["robot"] = dict(LIMITS[limits])
    return raw


QUICK_RANDOM = [(1, "continuous", "none", 50.0), (2, "discontinuous", "tight", 20.0), (11, "continuous", "loose", 50.0)]
SLOW_RANDOM = [
    (seed, law, limits, rate)
    for seed in range(10, 16)
    for law in ("continuous", "discontinuous")
    for limits in LIMITS
    for rate in (20.0, 50.0, 100.0)
]


@pytest.mark.parametrize(
    ("seed", "law", "limits", "rate"),
    [*QUICK_RANDOM, *(pytest.param(*c, marks=pytest.mark.slow) for c in SLOW_RANDOM)],
)
def test_random_networks_keep_what_check_promises(
    seed: int, law: str, limits: str, rate: float, tmp_path: Path
) -> None:
    pb = corral.assemble(load_raw(tmp_path, random_case(seed, law, limits, rate)))
    if pb.design is None or pb.refusal is not None:
        pytest.skip("refused")
    lines = assert_run_keeps_its_guarantees(pb)
    assert lines  # the run-scope lines exist wherever the design is not refused


# --------------------------------------------------------------------------- the envelope itself


@pytest.mark.parametrize("T", [0.01, 0.05])
def test_envelope_bounds_the_held_transition_everywhere(T: float) -> None:
    """|Psi(tau) Phi^k| e^{r (kT + tau)} <= C on a fine grid, Psi from expm of the
    augmented system (independent of corral.sampled's closed form)."""
    import scipy.linalg

    L1 = np.array([[1.0, 0, 0], [-1.0, 1.0, 0], [0, -2.0, 2.0]])
    K = np.kron(np.eye(2), [[-1.0, -math.sqrt(3.0)]])
    Keff = 1.5 * K
    env = envelope(L1, Keff, T, 0.183)
    assert env.computed and env.offset == 0.0
    M = 3
    Acl = np.kron(np.eye(M), A)
    Bcl = np.kron(L1, B @ Keff)

    def psi(tau: float) -> np.ndarray:  # xi(tau) = Psi xi_0 with u held at Keff-feedback of xi_0
        aug = np.zeros((8 * M, 8 * M))
        aug[: 4 * M, : 4 * M] = Acl
        aug[: 4 * M, 4 * M :] = Bcl
        E = scipy.linalg.expm(aug * tau)
        return E[: 4 * M, : 4 * M] + E[: 4 * M, 4 * M :]

    Phi = psi(T)
    P = np.eye(4 * M)
    worst = 0.0
    taus = np.linspace(0, T, 9)
    Ps = [psi(float(x)) for x in taus]
    for k in range(int(40 / T)):
        for tau, Ps_ in zip(taus, Ps, strict=True):
            worst = max(worst, np.linalg.norm(Ps_ @ P, 2) * math.exp(env.rate * (k * T + tau)))
        P = Phi @ P
    assert worst <= env.C
    assert 50 * worst > env.C  # and not vacuous


# --------------------------------------------------------------------------- Case III of the cascade


def case_iii_states(rng: np.random.Generator, n: int, m: int, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """``n`` stacks of s_i = B'P xi_i (n, m, 2), mostly with followers on both sides of
    the boundary layer, and which are inside (n, m).

    Sizes kappa (0..1) inside and kappa (1 + exponential) outside, the fraction inside
    random per state; directions clustered around one (where an inside row loses most:
    s_i' f_j = |s_i| |f_j|) with a random spread.
    """
    inside = rng.random((n, m)) < rng.random((n, 1))
    scale = rng.choice([0.1, 1.0, 10.0], (n, 1))
    size = np.where(inside, rng.uniform(0.0, 1.0, (n, m)), 1.0 + rng.exponential(scale, (n, m))) * kappa
    ang = rng.uniform(0, 2 * np.pi, (n, 1)) + rng.normal(0, 1, (n, m)) * rng.choice([0, 0.01, 0.1, 1], (n, 1))
    return size[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1), inside


def case_iii_search(L: np.ndarray, b: np.ndarray, n: int, seed: int, mu: float, kappa: float) -> tuple[float, float]:
    """The README's Case III on one subgroup block (non-negative weights), c = the proven
    bound itself (the least slack an accepted c has), sigma = 0, at ``n`` states.

    Returns the worst of ``G - (sum_(i out) phi_i b_i (n_i - kappa) + kappa rho' Phi L rho)``
    (the proof's inequality, relative to |G|; >= 0 up to rounding) and of
    ``(V' + beta V) / V`` (its conclusion, the rate; <= 0), both computed directly
    from the law, V' from the closed loop (24).
    """
    m = len(L)
    d = design(np.eye(4), np.eye(2), L, (tuple(range(m)),), b, c=None, mu=mu, kappa=kappa, law="continuous", sigma=0.0)
    P, K, phi, c, beta = np.asarray(d.P), np.asarray(d.K), np.asarray(d.phi.phi), d.bounds.proven, d.beta
    BtP = B.T @ P
    pinv, null = np.linalg.pinv(BtP), scipy_null(BtP)
    rng = np.random.default_rng(seed)
    s, inside = case_iii_states(rng, n, m, kappa)
    extra = rng.normal(size=(n, m, 2)) * rng.choice([0, 1e-2, 1e-1, 1], (n, 1, 1)) * kappa
    xi = s @ pinv.T + extra @ null.T  # B'P xi_i = s_i
    norm = np.linalg.norm(s, axis=-1)
    nn = np.maximum(norm, kappa)
    f = s / nn[..., None]  # eq. (22)
    rho = norm / nn
    G = np.einsum("i,nik,ij,njk->n", phi, s, L, f)
    lower = np.where(inside, 0.0, phi * b * (nn - kappa)).sum(axis=1) + kappa * np.einsum(
        "ni,i,ni->n", rho, phi, rho @ L.T
    )
    gap = float(((G - lower) / np.maximum(np.abs(G), 1e-300)).min())
    u = c * np.einsum("ij,njk->nik", L, xi @ K.T) - mu * np.einsum("ij,njk->nik", L, f)
    xd = xi @ A.T + u @ B.T
    V = np.einsum("i,nij,jk,nik->n", phi, xi, P, xi)
    Vd = 2 * np.einsum("i,nij,jk,nik->n", phi, xi, P, xd)
    return gap, float(((Vd + beta * V) / V).max())


def scipy_null(M: np.ndarray) -> np.ndarray:
    import scipy.linalg

    return np.asarray(scipy.linalg.null_space(M))


def random_block(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    m = int(rng.integers(2, 6))
    W = np.zeros((m, m))
    b = np.zeros(m)
    order = rng.permutation(m)
    b[order[0]] = rng.uniform(0.2, 3)
    for k in range(1, m):
        W[order[k], order[rng.integers(0, k)]] = rng.uniform(0.2, 3)
    for _ in range(int(rng.integers(0, 3))):
        i, j = rng.integers(0, m, 2)
        if i != j:
            W[i, j] += rng.uniform(0.2, 3)
    if rng.random() < 0.5:
        b[order[rng.integers(0, m)]] += rng.uniform(0.2, 3)
    return np.diag(W.sum(1) + b) - W, b


@pytest.mark.parametrize(
    ("networks", "states"), [(2, 3000), pytest.param(40, 80000, marks=pytest.mark.slow)], ids=["quick", "slow"]
)
def test_case_iii_inequality_and_rate(networks: int, states: int) -> None:
    """The README's proof of Case III: on random subgroup blocks, for mu/kappa from 0.5 to
    500, at states with followers on both sides of the boundary layer, the switching
    term G is at least the proof's lower bound and V' <= -beta V holds (sigma = 0)."""
    rng = np.random.default_rng(15)
    for k in range(networks):
        L, b = random_block(rng)
        for mu, kappa in ((0.05, 0.1), (0.05, 0.01), (5.0, 0.01)):
            gap, rate = case_iii_search(L, b, states, seed=k, mu=mu, kappa=kappa)
            assert gap >= -1e-12 and rate <= 0.0, (k, mu, kappa, gap, rate, L, b)
