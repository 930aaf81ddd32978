"""The distributed runtime in one process: agents built from their views, the lockstep launch (issue 17).

- with no faults, ``launch --transport inproc`` equals ``corral run`` of the same
  scenario (unicycles, double integrators, the safety filter, a rigid-body world);
- what one agent does with what it hears: prediction at constant velocity, stale
  inputs held then stopped, malformed and unknown senders dropped and counted;
- faults: with 30 % loss and 20 ms delay ``enclosing`` still converges;
- the CLI: one-line errors for bad fault values, the run folder and its counts.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from corral import assemble, load, simulate
from corral.cli import main
from corral.runs import load as load_run
from corral.runtime.agent import STOP_TIME, Agent, agents_for
from corral.runtime.launch import launch_inproc
from corral.runtime.messages import PoseMsg, StateMsg
from corral.runtime.transport import Faults
from corral.scenario.spec import RuntimeSpec
from corral.view import RobotController, robot_view


def _equal(name: str, overrides: list[str]) -> float:
    pb = assemble(load(name, overrides))
    a, b = launch_inproc(pb), simulate(pb)
    assert a.status == b.status == "complete"
    assert a.network is not None and a.network["messages_dropped"] == 0 and a.network["stale_events"] == 0
    return max(float(np.abs(np.asarray(a.arrays[k]) - np.asarray(b.arrays[k])).max()) for k in ("x", "u"))


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("enclosing", ["duration=2"]),
        ("rendezvous", ["duration=2", "dynamics=double-integrator"]),
        ("swap", ["duration=3"]),  # the cbf filter in each agent
        pytest.param("moving-targets", ["duration=3"], marks=pytest.mark.slow),
        pytest.param("obstacles", ["duration=6"], marks=pytest.mark.slow),
        pytest.param("transport", ["duration=3"], marks=pytest.mark.slow),  # a rigid-body world
    ],
)
def test_inproc_launch_equals_corral_run(name, overrides):
    assert _equal(name, overrides) <= 1e-9


def _agent(robot: str = "R3", **runtime) -> Agent:
    pb = assemble(load("enclosing"))
    return Agent(robot_view(pb, robot), RuntimeSpec(**runtime), headings=True)


def _pose(sender: str, t: float, xy=(0.0, 0.0), th=0.0, vel=(0.0, 0.0, 0.0)) -> PoseMsg:
    return PoseMsg(sender, 1, t, np.array([*xy, th]), np.array(vel, dtype=float))


def test_an_agent_computes_what_its_row_of_the_law_computes_from_predicted_inputs():
    a = _agent("R3")  # in-neighbours R1 and R2, no target
    assert a.view.neighbours == ("R1", "R2")
    a.receive(_pose("R3", 1.0, (0.3, 0.1), 0.4, (0.05, 0.02, 0.1)))
    z1, z2 = np.array([0.1, 0.2, -0.1, 0.05]), np.array([-0.2, 0.0, 0.3, -0.1])
    a.receive(StateMsg("R1", 1, 0.98, z1, np.zeros(4)))
    a.receive(StateMsg("R2", 1, 1.0, z2, np.zeros(4)))
    cmd = a.command(1.02)
    assert cmd is not None and not cmd.stop
    # independently: the view's controller on the same inputs extrapolated by hand
    c = np.cos(0.4)
    v = 0.05 * c + 0.02 * np.sin(0.4)
    from corral.model import head_state

    head = head_state(np.array([0.3, 0.1, 0.4, v, 0.1]), a.view.body.head_offset)
    head = head + 0.02 * np.array([head[1], 0, head[3], 0])
    zs = np.array([z1 + 0.04 * np.array([z1[1], 0, z1[3], 0]), z2 + 0.02 * np.array([z2[1], 0, z2[3], 0])])
    want = RobotController(a.view).control(1.02, head, zs, np.zeros((0, 4)))
    assert np.allclose(cmd.accel, want, atol=1e-12)
    b = _agent("R3", predict=False)
    for m in (_pose("R3", 1.0, (0.3, 0.1), 0.4, (0.05, 0.02, 0.1)), StateMsg("R1", 1, 0.98, z1, np.zeros(4))):
        b.receive(m)
    b.receive(StateMsg("R2", 1, 1.0, z2, np.zeros(4)))
    head0 = head_state(np.array([0.3, 0.1, 0.4, v, 0.1]), a.view.body.head_offset)
    stale = RobotController(b.view).control(1.02, head0, np.array([z1, z2]), np.zeros((0, 4)))
    assert np.allclose(b.command(1.02).accel, stale, atol=1e-12)
    assert not np.allclose(stale, want)  # prediction changes it


def test_stale_inputs_hold_the_last_command_then_stop():
    a = _agent("R3", stale_timeout=0.1, stop_after=0.2)
    a.receive(_pose("R3", 0.0, vel=(0.1, 0.0, 0.0)))
    for j in ("R1", "R2"):
        a.receive(StateMsg(j, 1, 0.0, np.ones(4) * 0.1, np.zeros(4)))
    first = a.command(0.0)
    assert first is not None and not first.stop and a.counters.stale_events == 0
    a.receive(_pose("R3", 0.25, vel=(0.1, 0.0, 0.0)))  # its own pose keeps coming; the neighbours fall silent
    held = a.command(0.25)  # R1 and R2 are 0.25 s old > 0.1: stale, held
    assert held is not None and np.array_equal(held.accel, first.accel) and not held.stop
    assert a.counters.stale_events == 1 and a.counters.held_steps == 1
    a.receive(_pose("R3", 0.5, vel=(0.1, 0.0, 0.0)))
    stop = a.command(0.5)  # 0.25 s into the stale state > stop_after: a stop
    assert stop is not None and stop.stop and np.array_equal(stop.twist, [0.0, 0.0])
    head = a.own_head(0.5)
    assert np.allclose(stop.accel, -np.array([head[1], head[3]]) / STOP_TIME)
    for j in ("R1", "R2"):
        a.receive(StateMsg(j, 2, 0.5, np.ones(4) * 0.1, np.zeros(4)))
    assert not a.command(0.5).stop and a.counters.stale_events == 1  # fresh again: one event in all


def test_malformed_and_unknown_messages_are_dropped_and_counted():
    a = _agent("R3")
    assert not a.receive(StateMsg("R1", 1, 0.0, np.array([0, np.nan, 0, 0.0]), np.zeros(4)))
    assert not a.receive(StateMsg("R5", 1, 0.0, np.zeros(4), np.zeros(4)))  # not an in-neighbour
    assert not a.receive(_pose("R1", 0.0))  # another robot's pose: no filter, so not its business
    assert not a.receive(PoseMsg("R3", 1, 0.0, np.array([0, 0, np.inf]), np.zeros(3)))
    assert not a.receive("garbage")  # type: ignore[arg-type]
    assert a.counters.dropped == 5 and a.counters.received == 0
    assert a.receive(StateMsg("R1", 1, 0.0, np.zeros(4), np.zeros(4))) and a.counters.received == 1


def test_agents_are_built_from_their_views_alone():
    pb = assemble(load("swap"))
    agents = agents_for(pb)
    assert [a.id for a in agents] == list(pb.network.followers)
    assert all(a.safety is not None and a.safety.method == "cbf" for a in agents)
    r = agents_for(assemble(load("enclosing")))[2]
    assert r.listens_to() == frozenset({"R1", "R2"}) and r.safety is None


@pytest.mark.slow
def test_enclosing_converges_with_30_percent_loss_and_20_ms_delay():
    pb = assemble(load("enclosing", ["duration=40"]))
    res = launch_inproc(pb, Faults(loss=0.3, delay=0.02, seed=1))
    s = res.summary()
    assert s["final_error"] < 0.05, s["final_error"]
    assert 0.25 < s["messages_dropped"] / s["messages_sent"] < 0.35
    assert s["latency_ms"]["p50"] >= 20.0 - 1e-6


def test_faults_slow_convergence_but_the_counts_are_what_was_asked():
    pb = assemble(load("enclosing", ["duration=2"]))
    res = launch_inproc(pb, Faults(loss=0.2, delay=0.04, seed=3))
    n = res.network
    assert n is not None and n["faults"] == {"loss": 0.2, "delay": 0.04, "jitter": 0.0, "seed": 3}
    assert abs(n["messages_dropped"] / n["messages_sent"] - 0.2) < 0.05
    assert n["latency_ms"]["p50"] >= 40.0 - 1e-6  # every message is at least that old when used
    again = launch_inproc(pb, Faults(loss=0.2, delay=0.04, seed=3))
    assert np.array_equal(again.arrays["x"], res.arrays["x"])  # deterministic: the same seed, the same run


def test_the_cli_launch_writes_a_run_folder_with_the_counts(tmp_path: Path, capsys):
    out = tmp_path / "l"
    assert main(["launch", "enclosing", "--set", "duration=1", "--loss", "0.1", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["transport"] == "inproc" and s["messages_sent"] > 0 and "latency_ms" in s
    assert load_run(out).network["faults"]["loss"] == 0.1


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--loss", "1.5"], "--loss must be a probability in [0, 1), got '1.5'"),
        (["--loss", "x"], "--loss must be a probability"),
        (["--delay", "-1"], "--delay must be seconds in [0, 3600]"),
        (["--jitter", "inf"], "--jitter must be seconds in [0, 3600]"),
        (["--seed", "x"], "argument --seed: invalid int value"),
        (["--transport", "carrier-pigeon"], "argument --transport: invalid choice"),
    ],
)
def test_bad_launch_arguments_get_one_line_errors(args, words, capsys):
    assert main(["launch", "enclosing", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_a_twist_drives_the_robot_through_its_own_velocity_loop():
    """twist_to_accel is the head acceleration whose force and torque make v' = (v_cmd - v)/tau, w' = ...."""
    from corral.model import inverse_input_map
    from corral.runtime.agent import twist_to_accel

    pb = assemble(load("enclosing"))
    body = robot_view(pb, "R1").body
    rng = np.random.default_rng(2)
    for _ in range(50):
        th, v, w = rng.uniform(-3, 3), rng.normal(scale=0.2), rng.normal(scale=1.0)
        pose, vel = np.array([0.1, -0.2, th]), np.array([v * np.cos(th), v * np.sin(th), w])
        cmd = rng.normal(scale=[0.2, 1.0])
        u = twist_to_accel(pose, vel, cmd, body, 0.02)
        f, tau = inverse_input_map(np.array([0.1, -0.2, th, v, w]), u, body.head_offset, body.mass, body.inertia)
        assert np.isclose(f / body.mass, (cmd[0] - v) / 0.02) and np.isclose(tau / body.inertia, (cmd[1] - w) / 0.02)
    di = twist_to_accel(np.zeros(3), np.array([0.1, -0.1, 0.0]), np.array([0.3, 0.0]), body, 0.5, headings=False)
    assert np.allclose(di, [0.4, 0.2])


@pytest.mark.slow
@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
def test_a_world_that_takes_twists_converges(dynamics):
    pb = assemble(load("enclosing", ["duration=20", "runtime.command=twist", f"dynamics={dynamics}"]))
    s = launch_inproc(pb).summary()
    assert s["converged"] and s["final_error"] < 1e-4, s["final_error"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["enclosing", "cluster"])
def test_a_lockstep_launch_at_the_delay_margin_converges_and_at_four_times_it_does_not(name):
    """Every state the law uses d periods old (the tracker's latency, no prediction): check's delay margin."""
    from corral.report import check_report

    pb = assemble(load(name))
    d = check_report(pb)["sampled_data"]["delay_margin_periods"]
    T = 1.0 / pb.scenario.control_rate
    assert d is not None and d >= 1
    runs = {}
    for mult in (1, 4):
        sets = ["duration=40", f"runtime.tracker_latency={mult * d * T}", "runtime.predict=false"]
        runs[mult] = launch_inproc(assemble(load(name, sets))).summary()
    assert runs[1]["converged"], runs[1]["final_error"]
    assert not runs[4]["converged"], runs[4]["final_error"]


def test_the_tracker_adds_its_noise_to_the_followers_poses_only():
    from corral.runtime.agent import Tracker
    from corral.sim.stages import Observation

    rt = RuntimeSpec(tracker_noise=0.01, tracker_heading_noise=0.05)
    tr = Tracker(("R1",), ("T",), (0.03,), rt, np.random.default_rng(0))
    heads = np.array([[[1.0, 0.1, 2.0, 0.0]]])
    pose = np.array([[[0.97, 2.0, 0.0]]])
    obs = Observation(0.5, heads, np.array([[[5.0, 0.0, 6.0, 0.0]]]), pose[..., :2], np.ones(1), pose,
                      np.zeros((1, 4)), np.zeros((1, 2)), np.zeros((1, 1, 4)))  # fmt: skip
    got = np.array([tr.measure(obs)[0][1].pose for _ in range(4000)])
    assert np.allclose(got.std(axis=0), [0.01, 0.01, 0.05], rtol=0.06)
    assert np.allclose(got.mean(axis=0), [0.97, 2.0, 0.0], atol=3e-3)
    assert np.allclose(tr.truth["R1"][0], [0.97, 2.0, 0.0])  # the truth stays exact
    target = tr.measure(obs)[1][1]
    assert target.sender == "T" and np.array_equal(target.pose, [5.0, 6.0, 0.0])
