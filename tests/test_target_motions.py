"""The smooth target motions (issue 20, item 1): circle, Lissajous, spline and a
Python callable.  Each motion's velocity and acceleration against finite
differences of its position and velocity, its sigma against a dense sample, a
spline's geometry (through its waypoints, its mean speed, clamped or periodic),
the compiled engine against the reference for a scenario with every new motion
(also shifted per copy), the file keys' checks and ``assemble(targets=...)``."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import corral
from corral.errors import CorralError, ScenarioError
from corral.problem import assemble, target_motion
from corral.scenario import from_dict, load
from corral.sim import compiled
from corral.sim.engine import build_loop, run_loop
from corral.sim.gcc import ClosedFormTargets
from corral.targets import (
    CallableTarget,
    CircularMotion,
    ConstantVelocity,
    Lissajous,
    Spline,
    TargetSet,
    Waypoints,
    lissajous_sigma,
    motion_paths,
)
from test_compiled import assert_same

SQUARE = [(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)]

#: Every new motion (and a few variants of each).
MOTIONS: dict[str, Any] = {
    "circle": CircularMotion((0.5, -0.2), 0.8, 0.7, 0.3),
    "circle-clockwise": CircularMotion((0.0, 0.0), 1.5, -0.4),
    "figure-eight": Lissajous((1.0, 2.0), (0.6, 0.3), (0.5, 1.0), (0.2, -0.1)),
    "lissajous-3-2": Lissajous((0.0, 0.0), (1.0, 0.5), (0.9, 0.6), (1.0, 0.0)),
    "lissajous-incommensurate": Lissajous((0.0, 0.0), (1.0, 1.0), (1.0, math.sqrt(2.0))),
    "spline-open": Spline([(0.0, 0.0), (1.0, 0.5), (2.0, -0.5), (3.0, 0.0)], speed=0.4),
    "spline-closed": Spline(SQUARE, speed=0.5, closed=True),
}


def dense(m: Any, horizon: float, n: int = 200_001) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    ts = np.linspace(0.0, horizon, n)
    return (ts, *motion_paths(m, ts))


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_velocity_and_acceleration_are_the_derivatives(name: str) -> None:
    """Central differences of the position give the velocity, of the velocity
    the acceleration (to O(h^2)); paths(ts) equals state(t) and accel(t)."""
    m = MOTIONS[name]
    h = 1e-4
    ts = np.linspace(0.05, 30.0, 301)
    ts = ts[~np.isin(np.round(ts, 6), np.round(getattr(m, "_t1", np.array([])), 6))]  # not on a spline knot
    p, v, a = motion_paths(m, ts)
    pp, vp, _ = motion_paths(m, ts + h)
    pm, vm, _ = motion_paths(m, ts - h)
    scale_v, scale_a = max(1.0, float(np.abs(v).max())), max(1.0, float(np.abs(a).max()))
    np.testing.assert_allclose((pp - pm) / (2 * h), v, atol=1e-6 * scale_v)
    np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=1e-6 * scale_a)
    for k in (0, 57, 300):
        t = float(ts[min(k, len(ts) - 1)])
        j = min(k, len(ts) - 1)
        np.testing.assert_allclose(m.state(t), [p[j, 0], v[j, 0], p[j, 1], v[j, 1]], rtol=0, atol=1e-12)
        np.testing.assert_allclose(m.accel(t), a[j], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_sigma_bounds_a_dense_sample_and_is_tight(name: str) -> None:
    """sigma >= every sampled |u| (a true bound); and within 1e-6 of the sample's
    maximum where it is exact (circle, rational Lissajous, spline), while the
    incommensurate Lissajous's is the sup over all time, sqrt(ax^2 wx^4 + ay^2 wy^4)."""
    m = MOTIONS[name]
    horizon = 200.0 if "incommensurate" in name else 80.0
    _, _, _, a = dense(m, horizon)
    top = float(np.hypot(a[:, 0], a[:, 1]).max())
    assert top <= m.sigma * (1 + 1e-12)
    if "incommensurate" in name:
        assert m.sigma == pytest.approx(math.sqrt(1.0 + 4.0), rel=1e-12)
        assert top > 0.99 * m.sigma  # it comes close
    else:
        assert m.sigma - top <= 1e-6 * m.sigma


def test_circle_and_lissajous_formulas() -> None:
    c = MOTIONS["circle"]
    assert c.sigma == 0.8 * 0.7**2  # r w^2, exactly
    (cx, cy), r = c.center, c.radius
    for t in (0.0, 1.3, 17.0):
        x = c.state(t)
        a = 0.7 * t + 0.3
        np.testing.assert_allclose([x[0], x[2]], [cx + r * math.cos(a), cy + r * math.sin(a)], atol=1e-14)
        assert math.hypot(x[0] - cx, x[2] - cy) == pytest.approx(r, rel=1e-14)
    np.testing.assert_allclose(c.position, [c.state(0.0)[0], c.state(0.0)[2]], atol=1e-15)
    assert CircularMotion((0.0, 0.0), 2.0, 0.0).sigma == 0.0  # at rest
    e = MOTIONS["figure-eight"]
    x = e.state(2.0)
    assert x[0] == pytest.approx(1.0 + 0.6 * math.sin(0.5 * 2.0 + 0.2))
    assert x[2] == pytest.approx(2.0 + 0.3 * math.sin(1.0 * 2.0 - 0.1))
    # the figure-eight's sup in closed form: |u|^2 = A s + 16 B' ... with s = sin^2: max of a parabola in s
    A, B = (1.0 * 1.0) ** 2, (1.0 * 4.0) ** 2  # ax wx^2 = 1, ay wy^2 = 4 (wy = 2 wx)
    s = min(1.0, (A + 4 * B) / (8 * B))  # |u|^2 = A s + B 4 s (1 - s) at zero phases
    assert lissajous_sigma((1.0, 1.0), (1.0, 2.0), (0.0, 0.0)) == pytest.approx(
        math.sqrt(A * s + 4 * B * s * (1 - s)), rel=1e-6
    )
    # 1:3 is rational (in floating point within 1e-12): with these phases the two sines never peak together
    one_three = Lissajous((0.0, 0.0), (9.0, 1.0), (0.1, 0.3), (0.0, 0.5))
    _, _, _, a = dense(one_three, 20 * math.pi)  # its common period
    top = float(np.hypot(a[:, 0], a[:, 1]).max())
    assert top <= one_three.sigma <= top * (1 + 1e-6) and one_three.sigma < 0.995 * math.sqrt(2 * 0.09**2)
    assert lissajous_sigma((1.0, 2.0), (0.0, 0.5), (0.3, 0.0)) == 2.0 * 0.25  # an axis at rest: exact


def test_splines_pass_through_their_waypoints_at_their_mean_speed() -> None:
    for m in (MOTIONS["spline-open"], MOTIONS["spline-closed"]):
        knots = np.concatenate([[0.0], m._t1])
        p = motion_paths(m, knots)[0]
        pts = np.asarray(m.waypoints + ((m.waypoints[0],) if m.closed else ()))
        np.testing.assert_allclose(p, pts, atol=1e-12)
        ts, pos, _, _ = dense(m, m.period * (1 - 1e-12))
        length = float(np.hypot(*np.diff(pos, axis=0).T).sum())
        assert length / m.period == pytest.approx(m.speed, rel=1e-6)  # arc length / duration = speed
        assert m.length == pytest.approx(length, rel=1e-6)
        speeds = np.hypot(*motion_paths(m, ts)[1].T)
        assert speeds.max() <= m.max_speed * (1 + 1e-12) and speeds.max() >= m.max_speed * (1 - 1e-6)
    o = MOTIONS["spline-open"]
    np.testing.assert_allclose(o.state(0.0)[[1, 3]], 0.0, atol=1e-15)  # clamped: starts at rest
    np.testing.assert_allclose(o.state(o.period * (1 - 1e-15))[[1, 3]], 0.0, atol=1e-9)
    for t in (o.period, o.period + 5.0):  # then rests at the last waypoint
        np.testing.assert_array_equal(o.state(t), [3.0, 0.0, 0.0, 0.0])
        np.testing.assert_array_equal(o.accel(t), [0.0, 0.0])
    c = MOTIONS["spline-closed"]
    for t in (0.3, 2.0, 7.7):  # periodic: loops forever, smooth through the first waypoint
        np.testing.assert_allclose(c.state(t + 3 * c.period), c.state(t), atol=1e-9)
    np.testing.assert_allclose(c.state(c.period - 1e-9), c.state(0.0), atol=1e-8)
    assert c.position == SQUARE[0]


def test_spline_refuses_too_few_points_and_bad_speeds() -> None:
    with pytest.raises(CorralError, match="open spline needs at least 2 distinct waypoints, got 1"):
        Spline([(1.0, 1.0), (1.0, 1.0)], 1.0)
    with pytest.raises(CorralError, match="closed spline needs at least 3 distinct waypoints, got 2"):
        Spline([(0.0, 0.0), (1.0, 0.0), (0.0, 0.0)], 1.0, closed=True)
    with pytest.raises(CorralError, match="speed must be a finite speed > 0"):
        Spline(SQUARE, 0.0)


# ----------------------------------------------------------------------------- both engines


def trial(duration: float = 3.0) -> dict[str, Any]:
    """moving-targets with T1 on a circle, T2 on a figure-eight and T3 on a closed spline."""
    raw = tomllib.loads((Path(corral.__file__).parent / "scenario/builtin/moving-targets.toml").read_text())
    raw["duration"] = duration
    raw["targets"] = [
        {"id": "T1", "motion": "circle", "center": [0.6, 0.3], "radius": 0.2, "angular_speed": 0.3, "phase": 0.4},
        {
            "id": "T2",
            "motion": "lissajous",
            "position": [0.8, 0.3],
            "amplitude": [0.3, 0.1],
            "frequency": [0.2, 0.4],
            "phase": [0.0, 0.5],
        },
        {
            "id": "T3",
            "motion": "spline",
            "waypoints": [[1.7, 0.8], [1.3, 0.9], [0.9, 0.7], [1.2, 0.5]],
            "speed": 0.06,
            "closed": True,
        },
    ]
    return raw


@pytest.mark.parametrize("open_spline", [False, True])
def test_compiled_equals_reference_for_every_new_motion(open_spline: bool) -> None:
    """To 1e-9 at every logged sample, each copy's targets shifted by its own
    ``[randomize] target_position`` offsets."""
    raw = trial()
    if open_spline:
        raw["targets"][2]["closed"] = False
        raw["targets"][2]["speed"] = 0.5  # arrives within the run, then rests
    pb = assemble(from_dict(raw, "<trial>"))
    assert pb.refusal is None and pb.targets.sigma > 0
    offsets = np.random.default_rng(2).uniform(-0.1, 0.1, (2, 3, 2))
    pose0 = np.stack([pb.pose0] * 2)
    loop = build_loop(pb, target_offsets=offsets)
    assert compiled.supports(pb, loop) is None
    got, ref = compiled.run_compiled(pb, pose0, loop=loop), run_loop(loop, pose0)
    assert ref.status == ["complete", "complete"]
    assert_same(got, ref)
    x_E = [ref.recorder.arrays(b)["x"][:, pb.network.M :] for b in range(2)]
    shift = x_E[1][..., [0, 2]] - x_E[0][..., [0, 2]]
    np.testing.assert_allclose(shift, np.broadcast_to(offsets[1] - offsets[0], shift.shape), atol=1e-12)


def test_the_kernel_evaluates_every_motion_as_its_class() -> None:
    """``_targets_at`` on the packed rows equals TargetSet.states(t), with offsets,
    before, across and long after a spline's period."""
    motions = (ConstantVelocity((1.0, 2.0), (0.1, -0.2)), Waypoints((0, 0), [(1, 1)], 0.2, 0.3), *MOTIONS.values())
    ts = TargetSet(motions)
    offsets = np.random.default_rng(4).uniform(-0.5, 0.5, (1, len(motions), 2))
    spec = ClosedFormTargets(ts, offsets).kernel()
    xE = np.zeros((len(motions), 4))
    for t in np.concatenate([np.linspace(0.0, 40.0, 97), [1e4 + 0.3]]):
        compiled._targets_at(t, spec.arrays["target"], spec.arrays["legs"], spec.arrays["curves"], offsets[0], xE)
        want = ts.states(t).copy()
        want[:, 0] += offsets[0, :, 0]
        want[:, 2] += offsets[0, :, 1]
        np.testing.assert_allclose(xE, want, rtol=0, atol=1e-12 * max(1.0, t))


# ----------------------------------------------------------------------------- the file's keys


def test_file_keys_build_the_motions() -> None:
    pb = assemble(from_dict(trial(), "<trial>"))
    c, li, sp = pb.targets.motions
    assert isinstance(c, CircularMotion) and c.center == (0.6, 0.3) and c.phase == 0.4
    assert isinstance(li, Lissajous) and li.frequency == (0.2, 0.4)
    assert isinstance(sp, Spline) and sp.closed and sp.position == (1.7, 0.8)
    sc = pb.scenario
    assert sc.targets[0].position == pytest.approx((0.6 + 0.2 * math.cos(0.4), 0.3 + 0.2 * math.sin(0.4)))
    assert sc.targets[2].position == (1.7, 0.8)  # a spline's start: its first waypoint
    assert pb.targets.sigma == max(m.sigma for m in pb.targets.motions)
    assert pb.design is not None and pb.design.sigma == pb.targets.sigma


@pytest.mark.parametrize(
    ("change", "field", "message"),
    [
        ({"radius": 0.0}, "radius", "must be"),
        ({"center": None}, "center", "required"),
        ({"position": [9.0, 9.0]}, "position", "is derived for this motion"),
        ({"amplitude": [1.0, 1.0]}, "amplitude", "is only for motion = \"lissajous\", not 'circle'"),
        ({"velocity": [0.1, 0.0]}, "velocity", "must be [0, 0] for motion = 'circle'"),
        ({"motion": "spline"}, "angular_speed", "is only for motion = \"circle\", not 'spline'"),
        ({"motion": "lissajous", "center": None, "radius": None, "angular_speed": None}, "position", "required"),
    ],
)
def test_circle_keys_are_checked(change: dict[str, Any], field: str, message: str) -> None:
    raw = trial()
    t = raw["targets"][0]
    for k, v in change.items():
        if v is None:
            t.pop(k, None)
        else:
            t[k] = v
    if change.get("motion") == "lissajous":
        t.pop("phase")
        t |= {"amplitude": [1.0, 1.0], "frequency": [1.0, 2.0]}
    with pytest.raises(ScenarioError, match=f"targets\\[T1\\]\\.{field}") as e:
        from_dict(raw, "<trial>")
    assert message in str(e.value)


@pytest.mark.parametrize(
    ("change", "field", "message"),
    [
        ({"waypoints": [[1.0, 1.0], [1.0, 1.0], [2.0, 2.0], [1.0, 1.0]]}, "waypoints", "at least 3 distinct"),
        ({"closed": False, "waypoints": [[1.0, 1.0], [1.0, 1.0]]}, "waypoints", "at least 2 distinct"),
        ({"speed": -1.0}, "speed", "must be"),
        ({"closed": 1}, "closed", "true or false"),
        ({"max_accel": 1.0}, "max_accel", "is only for motion = \"waypoints\", not 'spline'"),
        ({"position": [1.7, 0.8]}, "", ""),  # the first waypoint: accepted
    ],
)
def test_spline_keys_are_checked(change: dict[str, Any], field: str, message: str) -> None:
    raw = trial()
    raw["targets"][2] |= change
    if not field:
        assert from_dict(raw, "<trial>").targets[2].position == (1.7, 0.8)
        return
    with pytest.raises(ScenarioError, match=f"targets\\[T3\\]\\.{field}") as e:
        from_dict(raw, "<trial>")
    assert message in str(e.value)


def test_a_lissajous_frequency_of_zero_is_a_still_axis() -> None:
    raw = trial()
    raw["targets"][1]["frequency"] = [0.0, 0.4]
    pb = assemble(from_dict(raw, "<trial>"))
    assert pb.targets.motions[1].sigma == 0.1 * 0.4**2


# ----------------------------------------------------------------------------- a Python motion


def spin(t: float) -> tuple[list[float], list[float]]:
    """A unit circle at 1 rad/s about (1, 0.5): |u| = 1."""
    c, s = math.cos(t), math.sin(t)
    return [1.0 + c, -s, 0.5 + s, c], [-c, -s]


def test_callable_target_runs_on_the_reference_engine() -> None:
    sc = load("moving-targets", ["duration=1"])
    pb = assemble(sc, targets={"T3": corral.CallableTarget(spin, sigma=1.0)})
    m = pb.targets.motions[2]
    assert isinstance(m, CallableTarget) and m.label == "targets[T3]" and m.warning is None
    assert m.max_speed == pytest.approx(1.0)
    assert pb.targets.sigma == 1.0 and pb.design is not None and pb.design.sigma == 1.0
    loop = build_loop(pb)
    assert compiled.supports(pb, loop) == (
        "the targets ClosedFormTargets has no compiled form: a Python-callable target motion (CallableTarget)"
    )
    res = corral.simulate(pb)
    assert res.engine == "reference"
    x_T3 = res.x[:, pb.network.M + 2]
    want = np.array([spin(float(t))[0] for t in res.t])
    np.testing.assert_allclose(x_T3, want, atol=1e-12)


def test_callable_target_faster_than_its_sigma_is_a_warning() -> None:
    sc = load("moving-targets", ["duration=10"])
    pb = assemble(sc, targets={"T1": CallableTarget(spin, sigma=0.5)})
    (w,) = [w for w in pb.warnings if w.startswith("targets[T1]: ")]
    assert "reaches 1 m/s^2" in w and "above its sigma = 0.5 m/s^2" in w and "at t = " in w


def test_callable_target_arguments_are_checked() -> None:
    sc = load("moving-targets", ["duration=1"])
    with pytest.raises(CorralError, match="CallableTarget: sigma must be a finite bound >= 0"):
        CallableTarget(spin, sigma=-1.0)
    with pytest.raises(CorralError, match="CallableTarget: sigma must be"):
        CallableTarget(spin, sigma=math.inf)
    with pytest.raises(CorralError, match="CallableTarget: fn must be a callable"):
        CallableTarget(3, sigma=1.0)  # type: ignore[arg-type]

    def boom(t: float) -> Any:
        raise RuntimeError("no")

    with pytest.raises(CorralError, match=r"targets\[T2\]: fn\(t = 0\) raised RuntimeError: no"):
        assemble(sc, targets={"T2": CallableTarget(boom, sigma=1.0)})
    with pytest.raises(CorralError, match=r"targets\[T2\]: fn\(t = 0\) must return a pair .* shapes \(3,\) and \(2,\)"):
        assemble(sc, targets={"T2": CallableTarget(lambda t: ([0, 0, 0], [0, 0]), sigma=1.0)})
    with pytest.raises(CorralError, match=r"targets\[T2\]: fn\(t = 0\) gives a state that is not finite at entry 1"):
        assemble(sc, targets={"T2": CallableTarget(lambda t: ([0, math.nan, 0, 0], [0, 0]), sigma=1.0)})
    with pytest.raises(CorralError, match=r"targets\['T9'\]: no target 'T9' in .*its targets are T1, T2, T3"):
        assemble(sc, targets={"T9": CallableTarget(spin, sigma=1.0)})
    with pytest.raises(CorralError, match=r"targets\['T1'\] must be a target motion"):
        assemble(sc, targets={"T1": "circle"})  # type: ignore[dict-item]
    pb = assemble(sc, targets={"T1": Spline(SQUARE, 0.1, closed=True)})  # a built-in motion from Python
    assert compiled.supports(pb, build_loop(pb)) is None


def test_extreme_values_are_one_line_errors_or_finite_motions() -> None:
    """Each numeric key of the new motions at numbers beyond a float and at the
    edges of its range: a one-line ScenarioError naming the target and the key,
    or a motion whose sigma and states are finite."""
    from test_big_numbers import HUGE

    base = trial()
    for k, t in enumerate(base["targets"]):
        for key, v in t.items():
            if key in ("id", "motion", "closed"):
                continue
            shape = np.shape(v)
            for value in (*HUGE, 1e6, -1e6, 1e-9, 1e-300, 0.0):
                raw = trial()
                raw["targets"][k][key] = np.full(shape, value).tolist() if shape else value
                try:
                    m = target_motion(from_dict(raw, "<trial>").targets[k])
                except ScenarioError as e:
                    assert "\n" not in str(e) and f"targets[T{k + 1}].{key}" in str(e), str(e)
                    continue
                assert math.isfinite(m.sigma), (key, value)
                assert np.isfinite(m.state(12.3)).all() and np.isfinite(m.accel(12.3)).all(), (key, value)
    raw = trial()
    raw["targets"][2]["waypoints"][1] = [1.7, 0.8 + 1e-12]
    with pytest.raises(ScenarioError, match=r"targets\[T3\]\.waypoints: points 1 and 2 are 1e-12 m apart"):
        from_dict(raw, "<trial>")


def test_the_readme_example_reads_as_it_says() -> None:
    """The README's TOML example of the three motions is valid and means what its comments say."""
    text = (Path(__file__).parents[1] / "README.md").read_text()
    block = text.split("For example:\n\n```toml\n", 1)[1].split("```", 1)[0]
    raw = trial()
    raw["targets"] = tomllib.loads(block)["targets"]
    sc = from_dict(raw, "README.md")
    c, e, s = (target_motion(t) for t in sc.targets)
    assert sc.targets[0].position == (1.5, 0.0)
    np.testing.assert_allclose(e.state(3.0)[[0, 2]], [0.8 * math.sin(0.6), 2.0 + 0.4 * math.sin(1.2)])
    assert isinstance(s, Spline) and s.closed and s.position == (3.0, 0.0) and s.length / s.period == pytest.approx(0.1)
    assert c.sigma == 0.5 * 0.3**2
