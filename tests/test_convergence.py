"""Convergence that is real (issue 15, items 3 and 4): convergence judged on the whole
local error |xi_i| at every control step by both engines, a sampled switching law's
period-2 limit cycle reported as such with its amplitude, the final velocity error,
and enclosed_fraction null for a subgroup whose robots do not span an area."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import corral
from corral.sim.metrics import (
    convergence_index,
    convergence_time,
    enclosed_fraction,
    formation_error,
    local_error_max,
    spans_area,
    velocity_error,
)
from corral.sim.result import series_metrics

#: The chattering case: the discontinuous law sampled at 20 Hz, logged at the control period.
CHATTER = ["controller.law=discontinuous", "control_rate=20", "controller.mu=0.5", "duration=15"]


def _run(name: str, sets: list[str], engine: str = "auto") -> corral.Result:
    return corral.simulate(corral.assemble(corral.load(name, sets)), engine=engine)


@pytest.fixture(scope="module")
def chatter() -> corral.Result:
    return _run("rendezvous", CHATTER)


def test_a_period_2_limit_cycle_is_not_converged(chatter: corral.Result) -> None:
    """Position samples see little (the old definition called this converged at about
    7.5 s, final error ~1e-8 m at 30 s), yet the velocities and |xi_F| cycle with a period of
    two control steps: not converged, with the cycle's amplitude and velocity error."""
    res, s = chatter, chatter.summary()
    tol = res.scenario.tolerance
    assert convergence_time(res.t, res.max_error, tol) is not None  # what the position error at the samples says
    assert s["final_error"] < 0.1 * tol
    assert s["converged"] is False and s["convergence_time"] is None
    assert s["max_xi_after_convergence"] is None and s["max_error_after_convergence"] is None
    v = velocity_error(res.x_F[-1], res.ref[-1]).max()
    assert s["final_velocity_error"] == pytest.approx(v, rel=1e-12) and v > 0.01
    # the amplitude: the largest |xi_F| over the last tenth, well above the tolerance
    tail = res.t >= 0.9 * res.scenario.duration - 1e-9
    assert s["limit_cycle_amplitude"] == pytest.approx(res.xi_norm[tail].max(), rel=1e-9)
    assert s["limit_cycle_amplitude"] > 3 * tol
    # period 2: the head velocities flip between consecutive control steps, |xi_F| stays put
    vx = res.x_F[tail][:, 0, 1] - res.ref[tail][:, 0, 1]
    assert (np.sign(vx[1:]) != np.sign(vx[:-1])).all()
    assert np.ptp(res.xi_norm[tail]) < 0.01 * res.xi_norm[tail].max()


def test_a_run_still_on_its_way_is_no_limit_cycle() -> None:
    """Cut short at 8 s, enclosing's positions are within the tolerance at the samples
    but its velocities are not yet: not converged, and not a cycle (|xi_F| still
    decays over the last tenth), on both engines."""
    for engine in ("compiled", "reference"):
        s = _run("enclosing", ["duration=8"], engine=engine).summary()
        assert s["converged"] is False and s["limit_cycle_amplitude"] is None, engine
        assert s["xi_norm_last_twentieth"] < 0.9 * s["xi_norm_last_tenth"], engine


def test_the_reference_engine_sees_the_same_limit_cycle(chatter: corral.Result) -> None:
    ref = _run("rendezvous", CHATTER, engine="reference").summary()
    got = chatter.summary()
    assert chatter.engine == "compiled"
    assert ref["converged"] is False and ref["convergence_time"] is None
    assert got["limit_cycle_amplitude"] == pytest.approx(ref["limit_cycle_amplitude"], rel=1e-6)
    assert got["final_velocity_error"] == pytest.approx(ref["final_velocity_error"], rel=1e-6)


@pytest.mark.parametrize(
    ("name", "sets"),
    [("rendezvous", ["duration=15"]), ("enclosing", ["duration=20"]), ("formation", ["dynamics=double-integrator"])],
)
def test_converging_runs_still_converge_at_the_same_order_of_time(name: str, sets: list[str]) -> None:
    """A run that converges converges, at a time of the order of the old position-only,
    logged-only one (velocities settle later than positions: not earlier, and not
    by more than a factor of two), at a control instant, on both engines alike."""
    res = _run(name, sets)
    s = res.summary()
    sc = res.scenario
    old = convergence_time(res.t, res.max_error, sc.tolerance)
    assert s["converged"] is True and old is not None
    assert old <= s["convergence_time"] + 1 / sc.control_rate and s["convergence_time"] <= 2 * old
    k = s["convergence_time"] / sc.dt
    assert k == pytest.approx(round(k)) and round(k) % sc.hold == 0  # a control step
    assert s["max_xi_after_convergence"] < sc.tolerance
    assert s["max_error_after_convergence"] == pytest.approx(res.max_error[res.t >= s["convergence_time"]].max())
    assert s["limit_cycle_amplitude"] is None and s["xi_norm_last_tenth"] < sc.tolerance
    ref = _run(name, sets, engine="reference").summary()
    for key in ("convergence_time", "converged"):
        assert ref[key] == s[key], key
    for key in ("max_xi_after_convergence", "xi_norm_last_tenth", "xi_norm_last_twentieth", "final_velocity_error"):
        assert ref[key] == pytest.approx(s[key], rel=1e-6, abs=1e-12), key


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_logged_every_step_the_tracker_is_the_numpy_definition(engine: str) -> None:
    """Logging every plant step, every control step is a logged sample: the engines'
    tracker gives exactly what the NumPy definitions give on the logs."""
    res = _run("rendezvous", ["duration=12", "log_every=1"], engine=engine)
    tol = res.scenario.tolerance
    xm = local_error_max(res.xi)
    s = res.summary()
    tc = convergence_time(res.t, xm, tol)
    assert tc is not None and s["convergence_time"] == tc
    assert s["max_xi_after_convergence"] == pytest.approx(float(xm[res.t >= tc].max()), rel=1e-12)
    tail = res.t >= (res.scenario.steps - res.scenario.steps // 10) * res.scenario.dt - 1e-9
    assert s["xi_norm_last_tenth"] == pytest.approx(float(res.xi_norm[tail].max()), rel=1e-12)
    last = res.t >= (res.scenario.steps - res.scenario.steps // 20) * res.scenario.dt - 1e-9
    assert s["xi_norm_last_twentieth"] == pytest.approx(float(res.xi_norm[last].max()), rel=1e-12)


def test_the_tracker_watches_the_control_steps_between_logged_samples() -> None:
    """A local error above the tolerance at a control step that is not logged still
    counts: with one sample a second the tracked convergence time lies at a control
    step between samples, after the last control step the tracker saw above it."""
    dense = _run("rendezvous", ["duration=12", "log_every=1"])
    sparse = _run("rendezvous", ["duration=12", "log_every=100"])
    tol = dense.scenario.tolerance
    assert sparse.summary()["convergence_time"] == dense.summary()["convergence_time"]
    tc = dense.summary()["convergence_time"]
    assert tc not in set(sparse.t.tolist())  # between two logged samples
    above = local_error_max(dense.xi) >= tol
    assert above[dense.t < tc].any() and not above[dense.t >= tc].any()


def test_a_saved_run_reports_the_same_convergence(chatter: corral.Result, tmp_path: Path) -> None:
    """corral.runs keeps the tracker (through summary.json): the loaded run's summary is
    the one written, limit cycle included."""
    from corral import runs

    back = runs.load(runs.save(chatter, tmp_path / "run", pictures=False))
    keys = (
        "convergence_time", "converged", "limit_cycle_amplitude", "xi_norm_last_tenth", "xi_norm_last_twentieth",
        "final_velocity_error",
    )  # fmt: skip
    assert {k: back.summary()[k] for k in keys} == {k: chatter.summary()[k] for k in keys}


def test_without_the_tracker_convergence_is_judged_at_the_logged_samples() -> None:
    """Logs alone (a run saved before the tracker existed): |xi_i| at the logged samples,
    positions and velocities both: a velocity error above the tolerance is not converged."""
    sc = corral.load("enclosing")
    T, M, N = 8, len(sc.followers), len(sc.followers) + len(sc.targets)
    logs = {"t": np.arange(T)[None] * 1.0, "x": np.zeros((1, T, N, 4)), "ref": np.zeros((1, T, M, 4))}
    logs["xi"] = np.zeros((1, T, M, 4))
    logs["xi"][0, :, 1, 3] = 2 * sc.tolerance  # robot 1's velocity part of xi, never settling
    got = series_metrics(sc, logs)[0]
    assert got["convergence_time"] is None and got["converged"] is False
    logs["xi"][0, 5:, 1, 3] = 0.0
    got = series_metrics(sc, logs)[0]
    assert got["convergence_time"] == 5.0 and got["converged"] is True
    assert got["max_xi_after_convergence"] == 0.0


# ----------------------------------------------------------------------------- degenerate hulls


def _enclosing_logs(where: np.ndarray, unicycle: bool) -> tuple[corral.Scenario, dict[str, np.ndarray]]:
    """Logs of ``enclosing`` (two subgroups of three robots, G1 with two targets) whose
    every subgroup's robots sit at ``where`` (T, 3, 2) relative to a centre of its own
    where its targets are, every error zero (converged at 0)."""
    sc = corral.load("enclosing")
    T, M = where.shape[0], len(sc.followers)
    N = M + len(sc.targets)
    x = np.zeros((1, T, N, 4))
    centre = {g.id: np.array([1.0 + 2.0 * n, 1.0]) for n, g in enumerate(sc.subgroups)}
    slot = {g.id: 0 for g in sc.subgroups}
    for i, f in enumerate(sc.followers):
        x[0, :, i, 0:3:2] = centre[f.subgroup] + where[:, slot[f.subgroup]]
        slot[f.subgroup] += 1
    owner = {tid: g.id for g in sc.subgroups for tid in g.targets}
    for j, tg in enumerate(sc.targets):
        x[0, :, M + j, 0:3:2] = centre[owner[tg.id]]
    logs = {"t": np.arange(T)[None] * 0.1, "x": x, "ref": x[:, :, :M].copy(), "xi": np.zeros((1, T, M, 4))}
    if unicycle:
        logs["pose"] = np.concatenate([x[:, :, :M, 0:3:2], np.zeros((1, T, M, 1))], axis=-1)
    return sc, logs


TRIANGLE = 0.3 * np.array([[1.0, 0.0], [-0.5, 0.866], [-0.5, -0.866]])


@pytest.mark.parametrize("unicycle", [True, False])
@pytest.mark.parametrize(
    ("what", "where", "expect"),
    [
        ("a triangle around the target", TRIANGLE, 1.0),
        ("collapsed onto the target", 1e-3 * TRIANGLE, None),  # area far below a robot's footprint
        ("exactly on the target", 0.0 * TRIANGLE, None),
        ("on a line through the target", np.array([[-0.3, 0.0], [0.0, 0.0], [0.3, 0.0]]), None),
        ("almost on a line", np.array([[-0.5, 0.0], [0.0, 0.004], [0.5, -0.004]]), None),  # 0.4 % of its extent
    ],
)
def test_degenerate_hulls_give_null(what: str, where: np.ndarray, expect: float | None, unicycle: bool) -> None:
    """The compiled pass and the NumPy definition agree: a hull that spans no area is
    null, the same whichever test would have run; a real enclosure is 1.0."""
    T = 5
    sc, logs = _enclosing_logs(np.repeat(where[None], T, axis=0), unicycle)
    got = series_metrics(sc, logs)[0]["enclosed_fraction"]
    assert got == {"T1": expect, "T2": expect, "T3": expect}, what
    pos = logs["pose"][0, :, :3, :2] if unicycle else logs["x"][0, :, :3][..., [0, 2]]
    target = logs["x"][0, :, 6][:, [0, 2]]  # T1, G1's (R1-R3)
    assert enclosed_fraction(logs["t"][0], pos, target, 0.0, 0.04) == expect, what


def test_samples_without_an_area_are_left_out_of_the_fraction() -> None:
    """Half the samples collapsed, half a triangle around the target: 1.0 over the half
    that spans an area."""
    where = np.stack([TRIANGLE] * 3 + [0.0 * TRIANGLE] * 3)
    sc, logs = _enclosing_logs(where, True)
    assert series_metrics(sc, logs)[0]["enclosed_fraction"] == {"T1": 1.0, "T2": 1.0, "T3": 1.0}


def test_large_subgroups_collapsed_give_null_too() -> None:
    """More than 12 robots (scipy's path) collapsed onto their target: null, as for three."""
    sc = corral.load("swarm", ["swarm.subgroups=1", "swarm.size=14"])
    M, T = len(sc.followers), 4
    N = M + len(sc.targets)
    rng = np.random.default_rng(0)
    x = np.zeros((1, T, N, 4))
    x[0, :, M, 0:3:2] = sc.targets[0].position
    x[0, :, :M, 0:3:2] = np.array(sc.targets[0].position) + 1e-3 * rng.normal(size=(T, M, 2))
    logs = {"t": np.arange(T)[None] * 0.1, "x": x, "ref": x[:, :, :M].copy(), "xi": np.zeros((1, T, M, 4))}
    assert series_metrics(sc, logs)[0]["enclosed_fraction"] == {sc.targets[0].id: None}
    x[0, :, :M, 0:3:2] = np.array(sc.targets[0].position) + rng.normal(size=(T, M, 2))
    assert series_metrics(sc, logs)[0]["enclosed_fraction"][sc.targets[0].id] is not None


def test_spans_area_against_the_hull_by_hand() -> None:
    """The area rule on shapes whose areas are known: a unit square spans, a square of
    side 0.05 (area 0.0025 < pi 0.04^2) does not, a 1 x 0.005 sliver (0.5 % of its
    extent) does not, a 1 x 0.2 rectangle does."""

    def rect(w: float, h: float) -> np.ndarray:
        return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])

    got = spans_area(np.stack([rect(1, 1), rect(0.05, 0.05), rect(1, 0.005), rect(1, 0.2)]), 0.04)
    assert got.tolist() == [True, False, False, True]


def test_rendezvous_has_no_enclosure_to_report() -> None:
    """rendezvous collapses its robots onto the target (h = 0): no hull, null (was 0.0)."""
    s = _run("rendezvous", ["duration=15"]).summary()
    assert s["converged"] and s["enclosed_fraction"] == {"T": None}


def test_enclosing_still_encloses() -> None:
    s = _run("enclosing", ["duration=20"]).summary()
    assert s["enclosed_fraction"] == {"T1": 1.0, "T2": 1.0, "T3": 1.0}


def test_position_and_velocity_errors_are_the_two_halves_of_head_minus_ref() -> None:
    rng = np.random.default_rng(1)
    x, ref = rng.normal(size=(3, 5, 4)), rng.normal(size=(3, 5, 4))
    both = np.sqrt(formation_error(x, ref) ** 2 + velocity_error(x, ref) ** 2)
    np.testing.assert_allclose(both, np.linalg.norm(x - ref, axis=-1), rtol=1e-14)
    assert int(convergence_index(np.array([0.5, 0.005]), 0.01)) == 1
