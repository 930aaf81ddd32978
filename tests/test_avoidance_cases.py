"""Issue 16's campaign: seeded random swaps and escorts through obstacle fields.

Each case is scenario TOML text generated from a seed with
``numpy.random.default_rng(seed)`` and loaded with :func:`corral.scenario.loads`:

- a *swap*: 6-16 robots on a circle around a static target, one subgroup, a
  directed ring, an ``offsets`` formation sending each robot to the antipode of
  its start, so every straight path crosses the centre at about the same time;
- an *escort*: a subgroup ring (6-16 robots) caging a target moving at constant
  velocity through 2-4 random circles, polygons and walls placed across its path.

Both dynamics, every plant step logged, force and speed limits (``max_force``,
``max_speed``), on the compiled engine (which equals the reference one,
tests/test_safety_compiled.py).  With ``[safety] method = "cbf"``: no collision
and no negative gap in all 52, from the summary and recomputed here from the
logged centres against the obstacles' own geometry; with ``"none"`` the same
cases collide (all but one: a 7-robot unicycle swap whose robots miss each
other by 4 mm); the seed is the case's id and is in every failure message.

The formation's recovery (final error under ``tolerance``) is asserted case by
case: all 52 recover.  Before the escape round obstacles and the relaxed
neighbour's share (corral.safety), escort 119 touched and escorts 106, 110, 117
and 119 kept a robot pinned in a pocket.  ``deadlock_distance`` was chosen on
these cases; benchmarks/bench_avoidance_campaign.py measures the same three
properties on 100 seeds it was not chosen on (README, "Avoidance").  The runs
are long (swaps 100 s, escorts 70 s after the target stops): crowded swaps of
14-15 unicycles take 50-100 s to untangle (with 40 s, 3 swaps and 11 escorts
had not yet settled).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from corral import assemble, simulate
from corral.cli import main
from corral.obstacles import distance
from corral.scenario import loads
from corral.sim import avoidance

RADIUS = 0.04
HEAD_OFFSET = 0.03
DYNAMICS = ("unicycle", "double-integrator")


def _header(name: str, dynamics: str, duration: float, method: str) -> str:
    return f"""name = "{name}"
duration = {duration}
dt = 0.01
control_rate = 50.0
dynamics = "{dynamics}"
seed = 0
log_every = 1

[controller]
law = "continuous"
c = "auto"
mu = 0.05
kappa = 0.01
Q = [1.0, 1.0, 1.0, 1.0]
R = [1.0, 1.0]

[robot]
radius = {RADIUS}
head_offset = {HEAD_OFFSET}
mass = 0.2
inertia = 1.6e-4
max_speed = 0.3
max_force = 0.6

[safety]
method = "{method}"
margin = 0.01
range = 0.5
"""


def _ring(n: int) -> str:
    out = ['[[edges]]\nfrom = "T"\nto = "R1"\nweight = 1.0\n']
    for i in range(n):
        out.append(f'[[edges]]\nfrom = "R{i + 1}"\nto = "R{(i + 1) % n + 1}"\nweight = 1.0\n')
    return "\n".join(out)


def swap_text(seed: int, method: str = "cbf") -> str:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(6, 17))
    dynamics = DYNAMICS[seed % 2]
    R = float(rng.uniform(0.45, 0.7))
    phase = float(rng.uniform(0, 2 * math.pi))
    centre = rng.uniform(-1.0, 1.0, 2)
    ang = phase + 2 * math.pi * np.arange(n) / n
    # the ring spacing keeps the starts apart: 2 R sin(pi / n) > 2 radius + margin
    offsets = ", ".join(f"[{-R * math.cos(a):.6f}, {-R * math.sin(a):.6f}]" for a in ang)
    text = _header(f"swap-{seed}", dynamics, 100.0, method)
    text += f'\n[[targets]]\nid = "T"\nposition = [{centre[0]:.6f}, {centre[1]:.6f}]\n'
    text += f'\n[[subgroups]]\nid = "G"\ntargets = ["T"]\nformation = {{ shape = "offsets", offsets = [{offsets}] }}\n'
    for i, a in enumerate(ang):
        x, y = centre[0] + R * math.cos(a), centre[1] + R * math.sin(a)
        th = math.atan2(-math.sin(a), -math.cos(a))
        text += f'\n[[followers]]\nid = "R{i + 1}"\nsubgroup = "G"\npose = [{x:.6f}, {y:.6f}, {th:.6f}]\n'
    return text + "\n" + _ring(n)


def escort_text(seed: int, method: str = "cbf") -> str:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(6, 17))
    dynamics = DYNAMICS[seed % 2]
    # a ring large enough for n bodies with room between them
    # (the filter keeps head points 2 (radius + head_offset) + margin apart: room for that, and more)
    R = max(0.25, 1.6 * n * (2 * (RADIUS + HEAD_OFFSET) + 0.03) / (2 * math.pi))
    speed = float(rng.uniform(0.08, 0.15))
    field = 1.2  # the obstacles lie across the path up to about here
    length = field + 1.5 * R + 0.8  # the target stops with its ring out of their sensing range
    duration = round(length / speed + 70.0, 1)
    text = _header(f"escort-{seed}", dynamics, duration, method)
    text += (
        f'\n[[targets]]\nid = "T"\nposition = [0.0, 0.0]\nmotion = "waypoints"\n'
        f"waypoints = [[{length}, 0.0]]\nspeed = {speed:.4f}\nmax_accel = 0.05\n"
    )
    text += (
        f'\n[[subgroups]]\nid = "G"\ntargets = ["T"]\n'
        f'formation = {{ shape = "circle", radius = {R:.4f}, angular_speed = 0.2 }}\n'
    )
    for i in range(n):
        a = 2 * math.pi * i / n
        text += (
            f'\n[[followers]]\nid = "R{i + 1}"\nsubgroup = "G"\n'
            f"pose = [{R * math.cos(a):.6f}, {R * math.sin(a):.6f}, {a + math.pi / 2:.6f}]\n"
        )
    k = int(rng.integers(2, 5))
    xs = np.linspace(0.5 + R, field + R * 0.5, k) if field + 0.5 * R > 0.5 + R else np.full(k, 0.5 + R)
    for j in range(k):
        x0 = float(xs[j] + rng.uniform(-0.05, 0.05))
        y0 = float(rng.uniform(-R, R))
        kind = ("circle", "polygon", "wall")[int(rng.integers(0, 3))]
        s = float(rng.uniform(0.04, 0.09))
        text += f'\n[[obstacles]]\nid = "O{j + 1}"\nshape = "{kind}"\n'
        if kind == "circle":
            text += f"center = [{x0:.4f}, {y0:.4f}]\nradius = {s:.4f}\n"
        elif kind == "polygon":
            a0 = float(rng.uniform(0, 2 * math.pi))
            m = int(rng.integers(3, 6))
            qa = a0 + 2 * math.pi * np.arange(m) / m
            vs = ", ".join(f"[{x0 + s * math.cos(q):.4f}, {y0 + s * math.sin(q):.4f}]" for q in qa)
            text += f"vertices = [{vs}]\n"
        else:
            a0 = float(rng.uniform(0, math.pi))
            d = np.array([math.cos(a0), math.sin(a0)]) * 1.5 * s
            text += f"points = [[{x0 - d[0]:.4f}, {y0 - d[1]:.4f}], [{x0 + d[0]:.4f}, {y0 + d[1]:.4f}]]\n"
    return text + "\n" + _ring(n)


SWAPS = list(range(0, 26))
ESCORTS = list(range(100, 126))
QUICK = {1, 103}  # the quick suite's cases: a double-integrator swap and escort
#: a swap whose robots just miss each other without the filter (min gap 4 mm)
NO_CONTACT_WITHOUT = {("swap", 14)}


def _params(seeds: list[int], kind: str, known: set[tuple[str, int]]) -> list[object]:
    out = []
    for s in seeds:
        marks: list[object] = [] if s in QUICK else [pytest.mark.slow]
        if (kind, s) in known:
            marks.append(pytest.mark.xfail(strict=True, reason=f"known: {kind} seed {s}"))
        out.append(pytest.param(kind, s, id=f"{kind}-seed{s}", marks=marks))
    return out


CASES = _params(SWAPS, "swap", set()) + _params(ESCORTS, "escort", set())


def _run(kind: str, seed: int, method: str):  # type: ignore[no-untyped-def]
    text = (swap_text if kind == "swap" else escort_text)(seed, method)
    pb = assemble(loads(text, f"{kind}-{seed}.toml"))
    res = simulate(pb, engine="compiled")
    return res, res.summary() | dict(avoidance.avoidance_summary(res)), pb.obstacles


def _gaps(res, obstacles) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Smallest robot-robot and robot-obstacle gaps over every logged step, recomputed here."""
    c = res.pose[..., :2] if res.pose is not None else res.x_F[..., [0, 2]]
    d = np.linalg.norm(c[:, :, None, :] - c[:, None, :, :], axis=-1)
    m = c.shape[1]
    robot = float(d[:, ~np.eye(m, dtype=bool)].min()) - 2 * RADIUS
    obs = [float(distance(ob, c).min()) - RADIUS for ob in obstacles]
    return robot, min(obs, default=math.inf)


@pytest.mark.parametrize(("kind", "seed"), CASES)
def test_cbf_keeps_every_step_collision_free(kind: str, seed: int) -> None:
    res, s, obstacles = _run(kind, seed, "cbf")
    case = f"{kind} seed={seed} ({res.M} robots, {res.dynamics})"
    assert res.scenario.log_every == 1, case  # every plant step logged, so every step is checked
    print(
        f"{case}: final_error {s['final_error']:.4g} tolerance {res.scenario.tolerance}",
        f"infeasible {s['infeasible_steps']}",
    )
    assert s["collisions"] == 0, f"{case}: {s['collisions']} contacts"
    assert s["min_gap"] >= 0, f"{case}: min_gap {s['min_gap']}"
    assert s["min_obstacle_gap"] is None or s["min_obstacle_gap"] >= 0, (
        f"{case}: min_obstacle_gap {s['min_obstacle_gap']}"
    )
    robot, obs = _gaps(res, obstacles)
    assert robot >= 0, f"{case}: recomputed robot gap {robot}"
    assert obs >= 0, f"{case}: recomputed obstacle gap {obs}"
    assert robot == pytest.approx(s["min_gap"], abs=1e-9), case
    if kind == "escort":
        assert obs == pytest.approx(s["min_obstacle_gap"], abs=1e-9), case


@pytest.mark.parametrize(("kind", "seed"), CASES)
def test_cbf_recovers_the_formation(kind: str, seed: int) -> None:
    res, s, _ = _run(kind, seed, "cbf")
    case = f"{kind} seed={seed} ({res.M} robots, {res.dynamics})"
    assert s["final_error"] < res.scenario.tolerance, f"{case}: final_error {s['final_error']:.3g}"
    if kind == "escort":  # it left the obstacles' range and settled after that
        assert s["recovery_time"] is not None, case


@pytest.mark.parametrize(
    ("kind", "seed"), _params(SWAPS, "swap", NO_CONTACT_WITHOUT) + _params(ESCORTS, "escort", NO_CONTACT_WITHOUT)
)
def test_without_the_filter_the_same_cases_collide(kind: str, seed: int) -> None:
    res, s, obstacles = _run(kind, seed, "none")
    robot, obs = _gaps(res, obstacles)
    assert s["collisions"] > 0 and min(robot, obs) < 0, f"{kind} seed={seed}: no contact without the filter"


def test_a_sweep_over_the_method_writes_the_avoidance_columns(tmp_path: Path) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(swap_text(1).replace("duration = 100.0", "duration = 1.5"))
    out = tmp_path / "s"
    assert main(["sweep", str(path), "--param", "safety.method=none,cbf", "--out", str(out), "--quiet"]) == 0
    with (out / "runs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["safety.method"] for r in rows] == ["none", "cbf"]
    cols = ("min_gap", "min_obstacle_gap", "collisions", "filter_active_steps", "infeasible_steps")
    for k in cols:
        assert k in rows[0], k
    none, cbf = rows
    assert none["filter_active_steps"] in ("", "0") and int(cbf["filter_active_steps"]) > 0
    assert float(cbf["min_gap"]) >= 0 and int(cbf["collisions"]) == 0
