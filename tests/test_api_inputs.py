"""The public Python API refuses what no run can take, naming the argument (issue 18, class 7).

And the compiled engine itself stays robust: a non-finite start handed to it
directly (past the API's checks) or a state that overflows mid-run ends as
"diverged", promptly (a subprocess with a timeout guards against a hang).  That a
SIGINT stops a compiled ``corral run`` is in tests/test_interrupted_time.py.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import corral
from corral.sim.control import RunControl
from corral.sim.engine import simulate_seeds

SRC = str(Path(__file__).resolve().parents[1] / "src")


def rendezvous() -> corral.Problem:
    return corral.assemble(corral.load("rendezvous", ["duration=0.2"]))


PB = rendezvous()
SC = corral.load("formation", ["duration=1"])
N = sum(f.subgroup == SC.subgroups[0].id for f in SC.followers)  # 5 followers in subgroup G


def poses(entry: tuple[int, int, int] | None = None, value: float = np.nan, copies: int = 2) -> np.ndarray:
    p = np.repeat(np.asarray(PB.pose0)[None], copies, axis=0)
    if entry is not None:
        p[entry] = value
    return p


def formation(fn: Callable[[float], Any]) -> dict[str, corral.CallableFormation]:
    return {"G": corral.CallableFormation(N, fn)}


def zeros(t: float) -> np.ndarray:
    return np.zeros((N, 4))


def fail(t: float) -> np.ndarray:
    raise KeyError("no such row")


BAD_CALLS: list[tuple[str, Callable[[], Any], list[str]]] = [
    ("engine", lambda: corral.simulate(PB, engine="fast"), ["simulate: engine:", "'compiled'", "'fast'"]),
    ("engine type", lambda: corral.simulate_batch(PB, poses(), engine=None), ["simulate_batch: engine:", "None"]),
    ("law", lambda: corral.simulate(PB, law="bangbang"), ["simulate: law:", "'continuous'", "'bangbang'"]),
    ("hold 0", lambda: corral.simulate(PB, hold=0), ["simulate: hold:", "positive whole number", "got 0"]),
    ("hold float", lambda: corral.simulate(PB, hold=1.5), ["simulate: hold:", "got 1.5"]),
    ("pb", lambda: corral.simulate("rendezvous"), ["simulate: pb:", "must be a Problem", "str"]),
    ("control", lambda: corral.simulate(PB, control=lambda: True), ["simulate: control:", "RunControl"]),
    ("progress", lambda: corral.simulate(PB, progress=3), ["simulate: progress:", "callable", "int"]),
    ("nan x", lambda: corral.simulate_batch(PB, poses((1, 1, 0))), ["pose0[1, 1, 0]", "robot R2's start x", "nan"]),
    (
        "inf heading",
        lambda: corral.simulate_batch(PB, poses((0, 3, 2), np.inf)),
        ["pose0[0, 3, 2]", "R4's start heading", "inf"],
    ),
    ("-inf y", lambda: corral.simulate_batch(PB, poses((0, 0, 1), -np.inf)), ["pose0[0, 0, 1]", "R1's start y"]),
    ("shape", lambda: corral.simulate_batch(PB, poses()[:, :3]), ["pose0:", "shape (B, 4, 3)", "(2, 3, 3)"]),
    ("one copy", lambda: corral.simulate_batch(PB, PB.pose0), ["pose0:", "shape (B, 4, 3)", "(4, 3)"]),
    ("no copy", lambda: corral.simulate_batch(PB, np.zeros((0, 4, 3))), ["pose0:", "at least one copy"]),
    ("strings", lambda: corral.simulate_batch(PB, [[["a", 0, 0]] * 4]), ["pose0:", "array of numbers"]),
    (
        "offsets",
        lambda: corral.simulate_batch(PB, poses(), target_offsets=np.full((2, 1, 2), np.nan)),
        ["target_offsets[0, 0, 0]", "target T's shift in x", "nan"],
    ),
    ("offsets shape", lambda: corral.simulate_batch(PB, poses(), target_offsets=np.zeros((2, 2))), ["(2, 1, 2)"]),
    (
        "own start",
        lambda: corral.simulate(dataclasses.replace(PB, pose0=poses((0, 2, 0), np.nan, 1)[0])),
        ["simulate: pb.pose0[2, 0]", "robot R3's start x"],
    ),
    ("seeds empty", lambda: simulate_seeds(PB, []), ["simulate_seeds: seeds:", "at least one"]),
    ("seeds text", lambda: simulate_seeds(PB, ["1"]), ["simulate_seeds: seeds:", "whole numbers"]),
    (
        "unknown subgroup",
        lambda: corral.assemble(SC, formations={"G9": corral.CallableFormation(N, zeros)}),
        ["formations['G9']", "no subgroup 'G9'", "its subgroups are G"],
    ),
    (
        "not a formation",
        lambda: corral.assemble(SC, formations={"G": np.zeros((N, 4))}),
        ["formations['G']", "ndarray"],
    ),
    ("formations type", lambda: corral.assemble(SC, formations=[zeros]), ["assemble: formations", "dict", "list"]),
    ("scenario type", lambda: corral.assemble("formation"), ["assemble: sc", "Scenario", "str"]),
    (
        "slots",
        lambda: corral.assemble(SC, formations={"G": corral.CallableFormation(N - 1, lambda t: np.zeros((N - 1, 4)))}),
        ["formations['G']", f"{N - 1} slots", f"{N} followers"],
    ),
    (
        "wrong shape",
        lambda: corral.assemble(SC, formations=formation(lambda t: np.zeros((N, 3)))),
        ["subgroup G", "fn(t = 0)", f"shape ({N}, 4)", f"got shape ({N}, 3)"],
    ),
    (
        "not numbers",
        lambda: corral.assemble(SC, formations=formation(lambda t: {"x": 1})),
        ["subgroup G", f"numbers of shape ({N}, 4)", "dict"],
    ),
    ("nan", lambda: corral.assemble(SC, formations=formation(lambda t: np.full((N, 4), np.nan))), ["not finite"]),
    ("raises", lambda: corral.assemble(SC, formations=formation(fail)), ["subgroup G", "raised KeyError", "no such"]),
    (
        "later shape",
        lambda: corral.assemble(SC, formations=formation(lambda t: zeros(t) if t < 0.5 else np.zeros(2))),
        ["subgroup G", "fn(t = 0.5", "got shape (2,)"],
    ),
    ("size", lambda: corral.CallableFormation(0, zeros), ["CallableFormation: size", "got 0"]),
    ("fn", lambda: corral.CallableFormation(N, np.zeros((N, 4))), ["CallableFormation: fn", "callable", "ndarray"]),
    ("step", lambda: corral.CallableFormation(N, zeros, step=-1e-3), ["CallableFormation: step", "-0.001"]),
    (
        "controller shape",
        lambda: corral.simulate(PB, controller=lambda obs: np.zeros((1, 3, 2))),
        ["the controller must return inputs of shape (1, 4, 2)", "got shape (1, 3, 2)"],
    ),
    ("controller type", lambda: corral.simulate(PB, controller=5), ["simulate: controller:", "callable", "int"]),
    (
        "filter result",
        lambda: corral.simulate(PB, filters=[lambda obs, u: u]),
        ["filters[0] must return (inputs, logged channels)", "ndarray"],
    ),
    (
        "filter shape",
        lambda: corral.simulate(PB, filters=[lambda obs, u: (u[:, :2], {})]),
        ["filters[0] must return inputs of shape (1, 4, 2)", "(1, 2, 2)"],
    ),
    ("filters type", lambda: corral.simulate(PB, filters="cbf"), ["simulate: filters:", "callable"]),
    ("ring size", lambda: corral.Ring(0, 1.0), ["Ring: size", "got 0"]),
    ("ring radius", lambda: corral.Ring(3, float("nan")), ["Ring: radius", "finite", "nan"]),
    ("offsets nan", lambda: corral.Offsets(((0.0, 0.0), (np.inf, 1.0))), ["Offsets: offsets[1]", "not finite"]),
    ("offsets pairs", lambda: corral.Offsets(((0.0, 0.0, 1.0),)), ["Offsets:", "(dx, dy) pairs", "(1, 3)"]),
    ("riccati Q", lambda: corral.riccati_gain(np.full((4, 4), np.nan), np.eye(2)), ["riccati_gain: Q:", "finite"]),
    ("riccati R", lambda: corral.riccati_gain(np.eye(4), np.eye(3)), ["riccati_gain: R:", "(2, 2)", "(3, 3)"]),
    ("robot_view law", lambda: corral.robot_view(PB, "R1", law="x"), ["robot_view: law:", "unknown law 'x'"]),
    ("robot_views", lambda: corral.robot_views("enclosing"), ["problem: must be a Problem", "str"]),
    ("team_csr", lambda: corral.team_csr(None), ["team_csr: problem:", "NoneType"]),
    ("steady_state", lambda: corral.steady_state(PB), ["steady_state: net:", "Network", "Problem"]),
    ("check_assumptions", lambda: corral.check_assumptions(3), ["check_assumptions: net:", "int"]),
    ("controller", lambda: corral.GroupController.for_problem("x"), ["GroupController.for_problem: pb:", "str"]),
    ("controller law", lambda: corral.GroupController.for_problem(PB, "x"), ["for_problem: law:", "'x'"]),
    (
        "load overrides",
        lambda: corral.load("rendezvous", "duration=1"),
        ["load: overrides:", "KEY=VALUE", "'duration=1'"],
    ),
    ("load name", lambda: corral.load(3), ["load: name_or_path:", "int"]),
    ("loads", lambda: corral.loads(b"duration = 1"), ["loads: text:", "bytes"]),
]


@pytest.mark.parametrize(("case", "call", "words"), BAD_CALLS, ids=[c[0] for c in BAD_CALLS])
def test_a_bad_argument_is_one_corral_error_naming_it(case: str, call: Callable[[], Any], words: list[str]) -> None:
    with pytest.raises(corral.CorralError) as e:
        call()
    text = str(e.value)
    assert "\n" not in text
    for w in words:
        assert w in text, (w, text)


def test_an_obstacle_start_through_the_api_is_refused_like_the_files() -> None:
    pb = corral.assemble(corral.load("obstacles", ["duration=0.1"]))
    p = np.repeat(np.asarray(pb.pose0)[None], 2, axis=0)
    p[1, 2, :2] = pb.scenario.obstacles[1].center
    with pytest.raises(corral.CorralError, match=r"simulate_batch: pose0\[1\]: robot R3's start .* overlaps obstacle"):
        corral.simulate_batch(pb, p)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_starts_are_refused_on_both_engines(engine: str, value: float) -> None:
    """Before any step: a sink sees nothing."""
    seen: list[Any] = []
    control = RunControl(on_block=seen.append)
    with pytest.raises(corral.CorralError, match=r"pose0\[0, 0, 0\]"):
        corral.simulate_batch(PB, poses((0, 0, 0), value), engine=engine, control=control)
    with pytest.raises(corral.CorralError, match=r"pb\.pose0\[0, 0\]"):
        corral.simulate(dataclasses.replace(PB, pose0=poses((0, 0, 0), value, 1)[0]), engine=engine, control=control)
    assert seen == []


def test_a_formation_that_turns_nan_mid_run_diverges() -> None:
    """Finite at t = 0 (assemble's check), NaN from t = 0.5 s: the run says "diverged"."""
    sc = corral.load("formation", ["duration=1", "log_every=1"])

    def h(t: float) -> np.ndarray:
        return np.full((N, 4), np.nan) if t >= 0.5 else np.zeros((N, 4))

    f = corral.CallableFormation(N, h, dfn=lambda t: np.zeros((N, 4)))
    pb = corral.assemble(dataclasses.replace(sc, duration=0.4), formations={"G": f})  # feasible over [0, 0.4]
    res = corral.simulate(dataclasses.replace(pb, scenario=sc), engine="reference")
    assert res.status == "diverged" and "non-finite" in str(res.error)
    assert 0.4 < float(res.t[-1]) < 0.5  # the last finite sample, before the formation's NaN


CHILD = """
import sys
import numpy as np
import corral
from corral.sim import compiled
from corral.sim.engine import build_loop, run_loop
base = ["duration=2", "dynamics=double-integrator", "divergence.growth=1e300"]
pb = corral.assemble(corral.load("enclosing", base))
pose0 = np.stack([pb.pose0, pb.pose0 + 0.01])
pose0[0, 0, 0] = float(sys.argv[1])  # robot R1's x, past the API's checks
wild = corral.assemble(corral.load("enclosing", [*base, "controller.c=1e5"]))  # overflows part way
for name in ("compiled", "reference"):
    for p, start in ((pb, pose0), (wild, wild.pose0[None])):
        loop = build_loop(p)
        out = compiled.run_compiled(p, start, loop=loop) if name == "compiled" else run_loop(loop, start)
        print(name, out.status, [int(k) for k in out.steps])
"""


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_the_engines_end_a_non_finite_or_overflowing_copy_as_diverged(value: str) -> None:
    """The issue's hang (the compiled engine's first closest-pair search on a NaN
    never ended): now both engines end a non-finite start as "diverged" at step 0
    and finish the good copy, and a run that overflows part way diverges at the
    same step in both."""
    p = subprocess.run(
        [sys.executable, "-c", CHILD, value],
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, "PYTHONPATH": SRC},
    )
    assert p.returncode == 0, p.stderr
    got: dict[str, list[str]] = {}
    for ln in p.stdout.splitlines():
        name, rest = ln.split(" ", 1)
        got.setdefault(name, []).append(rest)
    assert got["compiled"] == got["reference"], got
    start, wild = got["compiled"]
    assert start == "['diverged', 'complete'] [0, 200]"
    status, steps = wild.split("] [")
    assert status == "['diverged'" and 0 < int(steps.strip("]")) < 200, wild


def test_a_batch_of_a_world_runs_its_copies_one_at_a_time() -> None:
    """The rigid-body world takes one copy at a time: a batch over seeds of transport
    (what ``corral sweep transport --seeds N`` runs; it was an internal error) gives
    each seed's own run."""
    over = ["duration=0.1", "randomize.pose=[0.02, 0.02, 0.1]"]
    pb = corral.assemble(corral.load("transport", over))
    got = simulate_seeds(pb, [0, 1])
    for s, res in zip([0, 1], got, strict=True):
        one = corral.simulate(corral.assemble(corral.load("transport", [*over, f"seed={s}"])))
        assert res.status == one.status == "complete" and res.scenario.seed == s
        np.testing.assert_array_equal(res.x, one.x)
    assert not np.array_equal(got[0].x, got[1].x)


# ----------------------------------------------------------------------------- the law's public functions


def _law() -> Any:
    from corral.law import ControlLaw

    return ControlLaw(
        K=-np.array([[1.0, 2, 0, 0], [0, 0, 1, 2]]), BtP=np.zeros((2, 4)), c=1.0, mu=0.0, kappa=0.0, law="discontinuous"
    )


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (
            lambda: corral.local_errors(np.eye(2), -np.ones((2, 1)), np.zeros((2, 3)), np.zeros((1, 4))),
            "local_errors: z_F: must have shape (..., n, 4), got (2, 3)",
        ),
        (
            lambda: corral.local_errors(np.eye(3), -np.ones((2, 1)), np.zeros((2, 4)), np.zeros((1, 4))),
            "local_errors: L1: must be a (2, 2) matrix",
        ),
        (
            lambda: corral.local_errors(np.eye(2), -np.ones((2, 2)), np.zeros((2, 4)), np.zeros((1, 4))),
            "local_errors: L2: must be a (2, 1) matrix",
        ),
        (
            lambda: corral.local_errors(np.eye(2), -np.ones((2, 1)), np.zeros((2, 4)), "x"),
            "local_errors: x_E: must be an array of numbers",
        ),
        (
            lambda: corral.local_error(np.zeros(4), np.zeros((2, 4)), np.ones(3), np.zeros((0, 4)), np.zeros(0)),
            "local_error: z_neighbours: must have shape (..., 3, 4), got (2, 4)",
        ),
        (
            lambda: corral.local_error(np.zeros(3), np.zeros((0, 4)), np.zeros(0), np.zeros((0, 4)), np.zeros(0)),
            "local_error: z_self: must have shape (..., 4), got (3,)",
        ),
        (
            lambda: corral.robot_step(
                _law(),
                np.zeros(4),
                np.zeros(4),
                np.zeros(2),
                np.zeros((0, 4)),
                np.zeros(0),
                np.zeros((1, 4)),
                np.ones(2),
            ),
            "local_error: x_targets: must have shape (..., 2, 4), got (1, 4)",
        ),
        (
            lambda: corral.team_step(
                _law(),
                np.eye(1),
                -np.ones((1, 1)),
                np.zeros((1, 4)),
                np.zeros((1, 4)),
                np.zeros((1, 3)),
                np.zeros((1, 4)),
            ),
            "ControlLaw: gamma: must have shape (..., 2), got (1, 3)",
        ),
    ],
)
def test_the_law_functions_name_a_wrong_shape(call: Any, words: str) -> None:
    """The law's public functions (local_errors, local_error, robot_step, team_step) refuse wrong shapes in one line."""
    with pytest.raises(corral.CorralError) as e:
        call()
    assert words in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_the_law_functions_still_agree_row_by_row() -> None:
    """The checks change no value: team_step's row i equals robot_step of robot i (a chain behind one target)."""
    law = _law()
    L1 = np.array([[1.0, 0.0], [-2.0, 2.0]])
    L2 = np.array([[-1.0], [0.0]])
    x = np.array([[1.0, 0.5, 0.0, 0.1], [3.0, 0.0, 1.0, 0.0]])
    xi, u = corral.team_step(law, L1, L2, x, np.zeros((2, 4)), np.zeros((2, 2)), np.zeros((1, 4)))
    xi1, u1 = corral.robot_step(
        law, x[1], np.zeros(4), np.zeros(2), x[:1], np.array([2.0]), np.zeros((0, 4)), np.zeros(0)
    )
    np.testing.assert_allclose(xi[1], xi1, atol=0)
    np.testing.assert_allclose(u[1], u1, atol=0)
