"""References the robots can follow (issue 15, item 2), and the feed-forward exact for the zero-order hold.

``corral check`` evaluates every follower's reference ``h_i + (S x_E)_i`` over the
run and refuses what the robots cannot follow (too fast, too far from their start,
out of the world, a held feed-forward's residual above the tolerance); the
sampled feed-forward makes a rotating formation tracked exactly at the samples.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest
from hypothesis import given

from corral.cli import main
from corral.formation import Ring, ring_velocity_scale, sampled_reference
from corral.graph import steady_state
from corral.problem import Problem, assemble
from corral.references import AMPLIFICATION_WARN, check_references, feedforward_residual, s_amplification
from corral.report import check_report, format_report
from corral.scenario import builtin_names, from_dict, load
from corral.sim.engine import simulate
from test_graph_properties import SETTINGS, Graph, valid_graphs

ROBOT = {"radius": 0.04, "head_offset": 0.03, "mass": 0.2, "inertia": 1.6e-4, "max_speed": 0.2}


def runaway(levels: int = 4, weight: float = 50.0, dynamics: str = "unicycle") -> dict[str, Any]:
    """The issue's runaway network: subgroups in a chain, each of two followers A_k, B_k
    hearing different targets of their subgroup (so they disagree on a reference);
    A_{k+1} hears A_k with +weight and B_k with -weight (zero row sum, Assumption 3),
    so S multiplies the upstream disagreement by ``weight`` at every level."""
    targets, subgroups, followers, edges = [], [], [], []
    for k in range(1, levels + 1):
        ta, tb, a, b, x = f"T{k}a", f"T{k}b", f"A{k}", f"B{k}", 0.4 * k
        targets += [{"id": ta, "position": [x, 0.3]}, {"id": tb, "position": [x, 0.7]}]
        subgroups.append(
            {
                "id": f"G{k}",
                "targets": [ta, tb],
                "formation": {"shape": "circle", "radius": 0.1, "angular_speed": 0.2},
            }
        )
        followers += [
            {"id": a, "subgroup": f"G{k}", "pose": [x, 0.35, 0.0]},
            {"id": b, "subgroup": f"G{k}", "pose": [x, 0.65, 0.0]},
        ]
        edges += [{"from": ta, "to": a, "weight": 1.0}, {"from": tb, "to": b, "weight": 1.0}]
        if k > 1:
            edges += [
                {"from": f"A{k - 1}", "to": a, "weight": weight},
                {"from": f"B{k - 1}", "to": a, "weight": -weight},
            ]
    return {
        "name": "runaway",
        "duration": 20.0,
        "dt": 0.01,
        "control_rate": 20.0,
        "dynamics": dynamics,
        "controller": {"law": "continuous", "c": "auto", "mu": 0.05, "kappa": 0.01},
        "robot": ROBOT,
        "targets": targets,
        "subgroups": subgroups,
        "followers": followers,
        "edges": edges,
    }


def ring_scenario(feedforward: str, rate: float = 20.0, duration: float = 60.0, **over: Any) -> dict[str, Any]:
    """Four double integrators on a ring turning at 0.5 rad/s around one static target,
    starting on their slots at rest; logged at every control instant."""
    n, r, w = 4, 0.3, 0.5
    dt = 1.0 / rate
    raw: dict[str, Any] = {
        "name": "ring",
        "duration": duration,
        "dt": dt,
        "control_rate": rate,
        "dynamics": "double-integrator",
        "log_every": 1,
        "controller": {"law": "continuous", "c": "auto", "mu": 0.0, "kappa": 0.01, "feedforward": feedforward},
        "targets": [{"id": "T", "position": [1.0, 0.5]}],
        "subgroups": [{"id": "G", "targets": ["T"], "formation": {"shape": "circle", "radius": r, "angular_speed": w}}],
        "followers": [
            {
                "id": f"R{j + 1}",
                "subgroup": "G",
                "pose": [1.0 + r * math.cos(2 * math.pi * j / n), 0.5 + r * math.sin(2 * math.pi * j / n), 0.0],
            }
            for j in range(n)
        ],
        "edges": [{"from": "T", "to": "R1", "weight": 1.0}]
        + [{"from": f"R{j}", "to": f"R{j + 1}", "weight": 1.0} for j in range(1, n)],
    }
    return raw | over


def pb_of(raw: dict[str, Any]) -> Problem:
    return assemble(from_dict(raw, "<test>"))


# ----------------------------------------------------------------------------- refusals


def test_the_issues_fast_formation_is_refused_naming_the_follower_and_the_speed(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """enclosing with G1 turning at 1 rad/s on its 0.4 m circle needs 0.4 m/s against 0.2."""
    rc = main(["check", "enclosing", "--set", "subgroups.G1.formation.angular_speed=1.0"])
    out = capsys.readouterr().out
    assert rc == 2
    refused = [line for line in out.splitlines() if line.startswith("refused:")]
    assert len(refused) == 1
    assert re.search(r"R[123]'s reference moves at 0\.40 m/s at t = [0-9.]+ s, max_speed is 0\.2 m/s", refused[0])
    assert "result: the assumptions hold, but the robots cannot follow their references" in out
    pb = assemble(load("enclosing", ["subgroups.G1.formation.angular_speed=1.0"]))
    assert pb.design is not None and pb.design.refusal is None  # the gains are fine: the references are not
    rc2 = check_references(pb)
    assert rc2 is not None
    assert {f.follower for f in rc2.findings} == {"R1", "R2", "R3"}  # G1's followers, not G2's
    assert rc2.peak_speed == pytest.approx(0.4 * 1.0, rel=1e-9)  # r w, the ring's own speed (static targets)


def test_a_refused_reference_stops_run_unless_forced(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    over = ["--set", "subgroups.G1.formation.angular_speed=1.0", "--set", "duration=0.2"]
    rc = main(["run", "enclosing", *over, "--out", str(tmp_path / "a"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "R1's reference moves at 0.40 m/s" in err and "--force" in err
    rc = main(["run", "enclosing", *over, "--out", str(tmp_path / "b"), "--quiet", "--force"])
    assert rc in (0, 1)  # it ran


def test_the_runaway_network_holds_the_assumptions_and_is_refused_naming_a_follower() -> None:
    pb = pb_of(runaway())
    assert pb.assumptions_hold, pb.violations
    assert pb.design is not None and pb.design.refusal is None  # the design alone would accept it
    assert pb.steady is not None
    S = pb.steady.S
    assert S.min() < -1e4  # references kilometres away
    np.testing.assert_allclose(S.sum(axis=1), 1.0, atol=1e-6)
    assert pb.refusal is not None
    assert re.search(r"A[234]'s reference lies [0-9.e+]+ m from its start", pb.refusal)
    assert "max_speed is 0.2 m/s" in pb.refusal
    r = check_report(pb)
    assert not r["ok"] and r["refusal"] == pb.refusal and r["design_refusal"] is None
    assert r["references"]["amplification"] == pytest.approx(np.abs(S).sum(axis=1).max())
    assert any("||S||_inf" in w for w in r["warnings"])
    assert "refused: the references cannot be followed: A2" in format_report(r)


def test_the_runaway_network_with_the_continuous_feed_forward_has_a_residual_above_the_tolerance() -> None:
    """The issue's double-integrator run stuck at 1.8 cm: the held gamma(t_k) amplified by L1^-1."""
    pb = pb_of(runaway(dynamics="double-integrator") | {"tolerance": 0.01})
    raw = runaway(dynamics="double-integrator")
    raw["controller"] = raw["controller"] | {"feedforward": "continuous"}
    cont = feedforward_residual(pb_of(raw))
    assert cont["position"] > 0.01 and cont["follower"] == "A4"
    assert feedforward_residual(pb)["position"] < 1e-9  # the sampled feed-forward removes it
    rc = check_references(pb_of(raw))
    assert rc is not None and any(f.kind == "residual" for f in rc.findings)


def test_a_run_too_short_to_reach_is_a_note_not_a_refusal() -> None:
    """enclosing cut to 2 s: R1 needs 0.207 m/s to reach its reference by the end, but the
    reference lies inside the scenario's region, so it is a note (the run will not converge)."""
    pb = assemble(load("enclosing", ["duration=2"]))
    assert pb.refusal is None
    rc = pb.references
    assert rc is not None and not rc.findings
    assert len(rc.notes) == 1 and "R1's reference lies 0.413 m from its start" in rc.notes[0]
    assert "note: the run ends before" in format_report(check_report(pb))


@pytest.mark.parametrize("name", builtin_names())
def test_every_built_in_is_still_accepted(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", name]) == 0
    out = capsys.readouterr().out
    assert "references h_i + (S x_E)_i" in out and "CANNOT FOLLOW" not in out
    assert "||S||_inf = 1 " in out  # every built-in's S is a convex combination


def test_leaving_the_world_is_refused() -> None:
    """transport's arena is 2 x 1 m: boxes driven to x = 2.5 take the cage through the wall."""
    pb = assemble(load("transport", ["targets.T1.waypoints=[[2.5, 0.45]]", "targets.T2.waypoints=[[2.5, 0.55]]"]))
    assert pb.refusal is not None and "leaves the world at t = " in pb.refusal and "2 x 1 m arena" in pb.refusal


def test_an_acceleration_beyond_the_force_is_refused() -> None:
    """moving-targets' waypoint targets accelerate along their paths: a robot whose
    max_force / mass is 0.005 m/s^2 cannot follow; a turning ring needs no forward force."""
    pb = assemble(load("moving-targets", ["robot.max_force=0.001"]))  # 0.005 m/s^2 for a 0.2 kg robot
    assert pb.refusal is not None and "accelerates along its path" in pb.refusal
    assert "max_force / mass is 0.005 m/s^2" in pb.refusal
    ring = assemble(load("enclosing", ["robot.max_force=0.001"]))  # turning needs no forward force
    assert ring.refusal is None


@SETTINGS
@given(valid_graphs(signed=False))
def test_the_amplification_of_S_is_one_for_non_negative_weights(g: Graph) -> None:
    S = steady_state(g.network()).S_csr
    value, row = s_amplification(S)
    dense = np.abs(S.toarray()).sum(axis=1)
    assert value == pytest.approx(dense.max(), abs=1e-12)
    assert value == pytest.approx(1.0, abs=1e-9) and 0 <= row < S.shape[0]


def test_the_amplification_is_warned_above_the_threshold() -> None:
    pb = pb_of(runaway(levels=2, weight=2 * AMPLIFICATION_WARN))
    rc = check_references(pb)
    assert rc is not None and rc.amplification == pytest.approx(1 + 4 * AMPLIFICATION_WARN)  # 1 + 2 x 2w
    assert rc.amplification_follower == "A2" and rc.warnings


# ----------------------------------------------------------------------------- the feed-forward


def test_the_ring_velocity_scale_makes_the_discrete_ring_consistent() -> None:
    """p_{k+1} = p_k + T v_k + T^2/2 g_k, v_{k+1} = v_k + T g_k holds for p_k = r e^{iwkT}
    exactly with v_k = alpha i w p_k and g_k = (v_{k+1} - v_k) / T (complex arithmetic, independent
    of the module's real formulas)."""
    for w, T in ((0.5, 0.05), (3.0, 0.1), (-1.2, 0.02)):
        a = ring_velocity_scale(w, T)
        p = 0.3 * np.exp(1j * w * T * np.arange(50))
        v = a * 1j * w * p
        g = (v[1:] - v[:-1]) / T
        np.testing.assert_allclose(p[1:], p[:-1] + T * v[:-1] + T * T / 2 * g, rtol=0, atol=1e-15)
        ring = Ring(1, 0.3, w)
        h, gam = sampled_reference(ring, 0.0, T)
        np.testing.assert_allclose(h[0, [1, 3]], [v[0].real, v[0].imag], atol=1e-15)
        np.testing.assert_allclose(gam[0], [g[0].real, g[0].imag], atol=1e-14)


def sample_errors(raw: dict[str, Any], engine: str) -> tuple[np.ndarray, np.ndarray]:
    """Position error |x - ref| (T, M) and |xi_F| (T,) at every control instant."""
    res = simulate(pb_of(raw), engine=engine)
    assert res.status == "complete"
    d = res.x_F[..., [0, 2]] - res.ref[..., [0, 2]]
    return np.hypot(d[..., 0], d[..., 1]), np.sqrt((res.xi**2).sum(axis=(-2, -1)))


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_the_sampled_feed_forward_tracks_a_rotating_ring_to_rounding_at_20_hz(engine: str) -> None:
    err, xi = sample_errors(ring_scenario("sampled"), engine)
    late = err[-20:]  # after convergence (the last second)
    assert late.max() < 1e-12, late.max()
    assert xi[-20:].max() < 1e-12
    cerr, cxi = sample_errors(ring_scenario("continuous"), engine)
    # the held gamma(t_k) levels off at O(T): its residual, as feedforward_residual predicts it
    pred = feedforward_residual(pb_of(ring_scenario("continuous")))
    assert 1e-5 < cerr[-100:].max() < 1e-3  # 0.3 mm here (w = 0.5 rad/s); 1.5e-6 m in enclosing
    assert cerr[-100:].max() == pytest.approx(pred["position"], rel=0.05)
    assert cxi[-100:].max() == pytest.approx(pred["xi"], rel=0.05)
    assert cerr[-100:].max() > 1e4 * late.max()


def test_both_engines_agree_with_the_sampled_feed_forward() -> None:
    raw = ring_scenario("sampled", duration=5.0)
    a, b = simulate(pb_of(raw), engine="reference"), simulate(pb_of(raw), engine="compiled")
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.ref, b.ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-10)


def test_the_logged_ref_carries_the_sampled_velocity() -> None:
    """ref's velocity entries are what the law tracks (alpha h'); its positions are h's."""
    raw = ring_scenario("sampled", duration=1.0)
    pb = pb_of(raw)
    res = simulate(pb, engine="reference")
    T = 1.0 / raw["control_rate"]
    alpha = ring_velocity_scale(0.5, T)
    for k in (0, 7):
        t = float(res.t[k])
        true = pb.reference(t, pb.targets.states(t))
        np.testing.assert_allclose(res.ref[k][:, [0, 2]], true[:, [0, 2]], atol=1e-15)
        np.testing.assert_allclose(res.ref[k][:, [1, 3]], alpha * true[:, [1, 3]], atol=1e-15)


def test_a_residual_above_the_tolerance_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """A fast ring at 5 Hz with gamma(t_k) held and a tolerance of 1 mm."""
    raw = ring_scenario("continuous", rate=5.0) | {"tolerance": 1e-3}
    raw["subgroups"][0]["formation"] = {"shape": "circle", "radius": 0.5, "angular_speed": 1.5}
    pb = pb_of(raw)
    res = feedforward_residual(pb)
    assert res["position"] > 1e-3
    assert pb.refusal is not None and "held feed-forward (continuous)" in pb.refusal
    assert "above the tolerance 0.001 m" in pb.refusal
    raw["controller"] = raw["controller"] | {"feedforward": "sampled"}
    assert pb_of(raw).refusal is None  # the exact feed-forward has none


def test_a_python_formation_gets_the_velocity_difference_over_the_period() -> None:
    from corral.formation import CallableFormation

    f = CallableFormation(1, lambda t: [[math.sin(t), math.cos(t), 0.0, 0.0]])
    g = sampled_reference(f, 1.0, 0.1)[1]
    assert g[0, 0] == pytest.approx((math.cos(1.1) - math.cos(1.0)) / 0.1, rel=1e-12) and g[0, 1] == 0.0
    pb = assemble(load("enclosing"), formations={"G1": CallableFormation(3, lambda t: np.zeros((3, 4)))})
    assert feedforward_residual(pb)["computed"] is False
