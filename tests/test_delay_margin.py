"""The delay margin of the sampled loop, and ``[runtime] max_delay`` for ``c = "auto"``.

Everything here is checked against the whole team, built in this file from its
Laplacian (4M states, ``L1 (x) Bd K_eff``, never the per-eigenvalue blocks the
package uses): simulated from random starts, or its full delayed companion matrix
of size ``4M (d + 1)``.  The zero-order hold, the gains ``K`` and ``P`` for
``Q = I``, ``R = I`` and the boundary-layer gain are written out by hand
(gcc-math.md sections 2 and 3).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from corral import assemble, load
from corral.cli import main
from corral.design import DELAY_MAX_PERIODS, delay_margin, design
from corral.report import check_report, format_report

SQ3 = math.sqrt(3.0)
# Independent of the package: the Q = I, R = I gain and Riccati solution, per axis.
K = np.kron(np.eye(2), [[-1.0, -SQ3]])
P = np.kron(np.eye(2), [[SQ3, 1.0], [1.0, SQ3]])
B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
MU, KAPPA = 0.05, 0.01


def hold(T: float) -> tuple[np.ndarray, np.ndarray]:
    """The zero-order hold of the double integrator per axis, in closed form."""
    return np.kron(np.eye(2), [[1.0, T], [0.0, 1.0]]), np.kron(np.eye(2), [[T * T / 2], [T]])


def k_eff(c: float, mu: float = MU, kappa: float = KAPPA) -> np.ndarray:
    """``c K - (mu / kappa) B'P``: the continuous law's gain inside its boundary layer."""
    return np.asarray(c * K - (mu / kappa) * (B.T @ P))


def team_companion(L1: np.ndarray, c: float, T: float, d: int) -> np.ndarray:
    """The whole team's delayed loop, stacked over its history.

    ``x_{k+1} = (I (x) Ad) x_k + (L1 (x) Bd K_eff) x_{k-d}``; state ``(x_k, ..., x_{k-d})``.
    """
    M = len(L1)
    Ad, Bd = hold(T)
    n = 4 * M
    F = np.zeros((n * (d + 1), n * (d + 1)))
    F[:n, :n] = np.kron(np.eye(M), Ad)
    F[:n, n * d :] += np.kron(L1, Bd @ k_eff(c))
    for j in range(1, d + 1):
        F[n * j : n * (j + 1), n * (j - 1) : n * j] = np.eye(n)
    return F


def team_radius(L1: np.ndarray, c: float, T: float, d: int) -> float:
    """Spectral radius of :func:`team_companion`."""
    return float(np.abs(np.linalg.eigvals(team_companion(L1, c, T, d))).max())


def log_growth(L1: np.ndarray, c: float, T: float, d: int, steps: int, seed: int) -> float:
    """``ln(|x_steps| / |x_{steps/2}|)`` of the whole team's delayed loop from random starts (every past state random).

    The history is a ring of the last ``d + 1`` states, rescaled as it goes (the
    log of the scale kept), so a fast growth does not overflow.
    """
    M = len(L1)
    Ad, Bd = hold(T)
    own = np.kron(np.eye(M), Ad)
    net = np.kron(L1, Bd @ k_eff(c))
    ring = np.random.default_rng(seed).standard_normal((d + 1, 4 * M))  # ring[k % (d + 1)] is x_k
    log_scale = log_half = 0.0
    for k in range(d, d + steps):
        x = own @ ring[k % (d + 1)] + net @ ring[(k - d) % (d + 1)]
        ring[(k + 1) % (d + 1)] = x  # overwrites x_{k-d}, no longer needed
        size = float(np.linalg.norm(x))
        if not 1e-50 < size < 1e50:
            ring /= size
            log_scale += math.log(size)
        if k == d + steps // 2:
            log_half = log_scale + math.log(float(np.linalg.norm(ring[(k + 1) % (d + 1)])))
    return log_scale + math.log(float(np.linalg.norm(ring[(d + steps) % (d + 1)]))) - log_half


def random_L1(seed: int) -> np.ndarray:
    """A random directed follower Laplacian: 2-6 followers, weights in [0.5, 2], one or two hearing the target.

    Every follower is reached from an informed one along a random tree, and random
    extra edges are added, so L1 is a nonsingular M-matrix (Assumption 1) whose
    eigenvalues are often complex.
    """
    rng = np.random.default_rng(seed)
    M = int(rng.integers(2, 7))
    W = np.zeros((M, M))
    for i in range(1, M):  # a tree: i hears an earlier follower
        W[i, int(rng.integers(0, i))] = rng.uniform(0.5, 2.0)
    for _ in range(int(rng.integers(0, M + 1))):
        i, j = (int(v) for v in rng.integers(0, M, 2))
        if i != j:
            W[i, j] = rng.uniform(0.5, 2.0)
    b = np.zeros(M)
    b[0] = rng.uniform(0.5, 2.0)
    if M > 2 and rng.random() < 0.5:
        b[int(rng.integers(1, M))] = rng.uniform(0.5, 2.0)
    return np.diag(W.sum(axis=1) + b) - W


def auto(L1: np.ndarray, rate: float, **kw: object):  # type: ignore[no-untyped-def]
    """corral's design for this L1 (one subgroup, c = "auto" unless given) at ``rate``."""
    M = len(L1)
    return design(
        np.eye(4),
        np.eye(2),
        L1,
        (tuple(range(M)),),
        np.ones(M),
        c=kw.pop("c", None),  # type: ignore[arg-type]
        mu=MU,
        kappa=KAPPA,
        law="continuous",
        sigma=0.0,
        period=1.0 / rate,
        **kw,  # type: ignore[arg-type]
    )


# --------------------------------------------------------------------------- the margin itself


@pytest.mark.parametrize("seed", range(8))
def test_margin_matches_a_simulation_of_the_whole_team(seed: int) -> None:
    """On random networks at 50 and 100 Hz: the whole team, every state d periods
    old, decays from random starts at d = margin and grows at d = margin + 1."""
    L1 = random_L1(seed)
    rate = (50.0, 100.0)[seed % 2]
    d = auto(L1, rate)
    assert d.delay_status == "computed" and d.delay_margin is not None and d.delay_margin < DELAY_MAX_PERIODS
    m, T = d.delay_margin, 1.0 / rate
    assert log_growth(L1, d.c, T, m, 6000, seed) < 0.0
    assert log_growth(L1, d.c, T, m + 1, 6000, seed) > 0.0
    for k in range(m + 1):  # every shorter delay too, by the full companion matrix
        assert team_radius(L1, d.c, T, k) < 1.0
    assert team_radius(L1, d.c, T, m + 1) >= 1.0
    assert d.delay_margin_s == pytest.approx(m * T)


def test_margin_with_complex_eigenvalues_and_the_pure_function() -> None:
    """A directed ring whose L1 has complex eigenvalues: :func:`delay_margin` on
    its eigenvalues is the largest d whose full team companion is stable, for
    several gains, and a cap below the margin is returned as the cap."""
    L1 = np.array([[2.0, 0.0, -1.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
    eigs = np.linalg.eigvals(L1)
    assert np.abs(eigs.imag).max() > 0.1
    T = 0.02
    for c in (0.5, 1.0, 2.0, 4.0):
        m = delay_margin(eigs, k_eff(c), T)
        radii = [team_radius(L1, c, T, k) for k in range(m + 2)]
        assert all(r < 1 for r in radii[: m + 1]) and radii[m + 1] >= 1, (c, m, radii)
        if m > 0:
            assert delay_margin(eigs, k_eff(c), T, d_max=m - 1) == m - 1
    # no delay at all is stable with a gain that destabilises the undelayed loop
    assert delay_margin(eigs, k_eff(0.5, mu=0.5), 0.1) == -1
    ad, bd = hold(0.1)
    radius0 = float(np.abs(np.linalg.eigvals(np.kron(np.eye(3), ad) + np.kron(L1, bd @ k_eff(0.5, mu=0.5)))).max())
    assert radius0 >= 1


@pytest.mark.parametrize(("rate", "c"), [(10.0, 2.5), (50.0, 2.5), (10.0, None), (20.0, 1.0), (100.0, 8.0)])
def test_zero_delay_agrees_with_sampled_stability(rate: float, c: float | None) -> None:
    """The margin is -1 ("unstable", None in the report) exactly where the undelayed
    sampled loop is unstable, on enclosing and on random networks."""
    pb = assemble(load("enclosing", [f"control_rate={rate:g}"] + ([] if c is None else [f"controller.c={c}"])))
    ds = [pb.design] + [auto(random_L1(s), rate, c=c) for s in range(4)]
    for d in ds:
        assert (d.delay_status == "unstable") is (not d.sampled_stable)
        assert (d.delay_margin is None) is (not d.sampled_stable)
        assert d.sampled_stable is (d.sampled_radius < 1)


@pytest.mark.parametrize("seed", [1, 2])
def test_delayed_nonlinear_run_converges_inside_the_margin_only(seed: int) -> None:
    """The law itself (corral.law, the boundary layer and its saturation), held at
    50 Hz on double integrators (exact hold), every state d periods old: from
    starts far outside the boundary layer the team converges to its static target
    for d = margin, and one period more leaves it cycling at the boundary layer's
    scale (millimetres), never converging."""
    from corral.law import ControlLaw, team_step

    L1 = random_L1(seed)
    M, T = len(L1), 0.02
    d = auto(L1, 1 / T)
    assert d.delay_margin is not None and d.delay_margin >= 1
    law = ControlLaw.from_design(d)
    L2 = -L1.sum(axis=1, keepdims=True)  # the target's column: every row of [L1 L2] sums to zero
    Ad, Bd = hold(T)
    zero_h, zero_g, target = np.zeros((M, 4)), np.zeros((M, 2)), np.zeros((1, 4))

    def final_error(delay: int) -> float:
        x = np.random.default_rng(seed).uniform(-1.0, 1.0, (M, 4))
        ring = np.repeat(x[None], delay + 1, axis=0)  # the history before t = 0 is the start itself
        worst = 0.0
        for k in range(2000):  # 40 s
            _, u = team_step(law, L1, L2, ring[(k - delay) % (delay + 1)], zero_h, zero_g, target)
            x = x @ Ad.T + u @ Bd.T
            ring[(k + 1) % (delay + 1)] = x
            if k >= 1750:
                worst = max(worst, float(np.abs(x).max()))
        return worst

    assert final_error(d.delay_margin) < 1e-6
    assert final_error(d.delay_margin + 1) > 1e-4


# --------------------------------------------------------------------------- [runtime] max_delay


def test_auto_c_covers_max_delay_or_refuses_naming_what_helps() -> None:
    """enclosing at 50 Hz tolerates 2 periods: max_delay = 0.04 s keeps its c;
    0.05 s (3 periods) is refused, naming the largest tolerated delay (checked on
    every tried c by the team's companion) and a rate at which it is covered
    (checked there by the team's companion: c steps down)."""
    base = assemble(load("enclosing")).design
    L1 = assemble(load("enclosing")).network.L1_csr.toarray()
    T = 0.02
    kept = assemble(load("enclosing", ["runtime.max_delay=0.04"])).design
    assert kept.refusal is None and kept.c == base.c and kept.max_delay_periods == 2
    assert all(team_radius(L1, kept.c, T, k) < 1 for k in range(3))

    refused = assemble(load("enclosing", ["runtime.max_delay=0.05"])).design
    assert refused.max_delay_periods == 3 and refused.refusal is not None
    assert refused.max_tolerated_delay == 2
    tries = [refused.c_proposed, refused.bounds.proven]
    for c in tries:  # the ends of the tried range: neither tolerates 3 periods
        assert max(team_radius(L1, c, T, k) for k in range(4)) >= 1
    assert "the largest delay any of them tolerates is 2 control periods (0.04 s)" in refused.refusal
    rate = refused.delay_required_rate
    assert rate is not None and rate > 50
    assert f"raise control_rate to at least {rate:g} Hz" in refused.refusal and "\n" not in refused.refusal

    at = assemble(load("enclosing", ["runtime.max_delay=0.05", f"control_rate={rate:g}", f"dt={1 / rate!r}"])).design
    need = math.ceil(0.05 * rate - 1e-9)
    assert at.refusal is None and at.max_delay_periods == need
    assert at.delay_margin is not None and at.delay_margin >= need
    assert at.c_proven and at.c < at.c_proposed  # stepped down to a proven c that tolerates it
    assert all(team_radius(L1, at.c, 1 / rate, k) < 1 for k in range(need + 1))
    assert max(team_radius(L1, at.c_proposed, 1 / rate, k) for k in range(need + 1)) >= 1


def test_max_delay_no_rate_helps() -> None:
    """0.3 s is beyond what any proven c of enclosing tolerates at any rate up to
    the 50-period cap (166.7 Hz): refused with no rate, the largest tolerated delay
    still named; the ends of the tried range are checked on the team's companion at 100 Hz."""
    d = assemble(load("enclosing", ["runtime.max_delay=0.3"])).design
    assert d.refusal is not None and d.delay_required_rate is None and d.max_delay_periods == 15
    assert "no control_rate up to 166.7 Hz helps" in d.refusal
    assert "the largest delay any of them tolerates is 2 control periods" in d.refusal
    L1 = assemble(load("enclosing")).network.L1_csr.toarray()
    for c in (d.c_proposed, d.bounds.proven):  # at 100 Hz 0.3 s is 30 periods; both are unstable at 8
        assert team_radius(L1, c, 1 / 100, 8) >= 1


def test_given_c_below_max_delay_is_a_warning() -> None:
    """A given c whose margin is below max_delay: a warning naming both, no refusal."""
    d = assemble(load("enclosing", ["runtime.max_delay=0.1", "controller.c=2.251"])).design
    assert d.refusal is None and d.delay_margin == 2
    hits = [w for w in d.warnings if "max_delay" in w]
    assert len(hits) == 1 and "2 control periods (0.04 s)" in hits[0] and "0.1 s (5 control periods)" in hits[0]
    ok = assemble(load("enclosing", ["runtime.max_delay=0.04", "controller.c=2.251"])).design
    assert not [w for w in ok.warnings if "max_delay" in w]


# --------------------------------------------------------------------------- the report and the CLI


def test_check_report_carries_the_margin() -> None:
    """JSON ``sampled_data.delay_margin_s`` and ``delay_margin_periods`` and the text
    line; null (and "none") where even the undelayed loop is unstable."""
    r = check_report(assemble(load("enclosing")))
    sd = r["sampled_data"]
    assert sd["delay_margin_periods"] == 2 and sd["delay_margin_s"] == pytest.approx(0.04)
    assert sd["delay_margin_status"] == "computed" and sd["max_delay_s"] is None
    text = format_report(json.loads(json.dumps(r, default=str)))
    line = [ln for ln in text.splitlines() if "delay margin" in ln]
    assert line == [
        "  delay margin: 2 control periods (0.04 s at 50 Hz): the loop stays stable when every state the law uses "
        "is up to that old [numerical: the delayed sampled loop's spectral radius]"
    ]
    bad = check_report(assemble(load("enclosing", ["control_rate=10", "controller.c=2.5"])))
    sd = bad["sampled_data"]
    assert sd["stable"] is False and sd["delay_margin_s"] is None and sd["delay_margin_periods"] is None
    assert sd["delay_margin_status"] == "unstable"
    assert "  delay margin: none: the sampled loop is unstable" in format_report(bad)
    demand = format_report(check_report(assemble(load("enclosing", ["runtime.max_delay=0.04"]))))
    assert "[runtime] max_delay 0.04 s = 2 periods: covered" in demand


def test_cli_check_refuses_max_delay_on_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    """``corral check enclosing --set runtime.max_delay=0.05`` exits 2 with the refusal on one line."""
    assert main(["check", "enclosing", "--set", "runtime.max_delay=0.05"]) == 2
    out = capsys.readouterr().out.splitlines()
    refused = [ln for ln in out if ln.startswith("refused: ")]
    assert len(refused) == 1
    assert "max_delay = 0.05 s (3 control periods)" in refused[0] and "raise control_rate to at least" in refused[0]
    assert "NOT covered" in "\n".join(out)
    assert main(["check", "enclosing", "--set", "runtime.max_delay=0.04"]) == 0
    capsys.readouterr()
