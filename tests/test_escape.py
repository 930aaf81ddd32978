"""Deadlock resolution round obstacles and the pair share of a relaxed neighbour (issue 16).

- :func:`corral.safety.escape_direction` (the nominal's direction turned right
  until no blocking obstacle row is violated) against a brute-force sweep of
  directions, and its kernel against it;
- a robot driven into a V-shaped pocket whose apex lies on the line to its slot:
  pinned there without the escape (the right-hand bias alone cannot move it),
  at its slot with it, both engines alike;
- a neighbour whose QP was relaxed at the previous control step: the robot takes
  the whole of the pair's deficit (never less conservative than half);
- the reference engine hands a filter the channels it logged at the previous
  control step (``Observation.held``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from corral import assemble, simulate
from corral import safety_kernels as sk
from corral.safety import Constraints, SafetySettings, constraints, escape_direction
from corral.scenario import loads
from corral.sim import avoidance

POCKET = """name = "pocket"
duration = 40.0
dt = 0.01
control_rate = 50.0
dynamics = "double-integrator"
seed = 0

[controller]
law = "continuous"
c = "auto"
mu = 0.05
kappa = 0.01

[robot]
radius = 0.04
mass = 0.2
max_speed = 0.3
max_force = 0.6

[safety]
method = "cbf"

[[targets]]
id = "T"
position = [1.5, 0.05]

[[subgroups]]
id = "G"
targets = ["T"]
formation = { shape = "offsets", offsets = [[0.0, 0.0]] }

[[followers]]
id = "R1"
subgroup = "G"
pose = [0.0, 0.0, 0.0]

[[edges]]
from = "T"
to = "R1"
weight = 1.0

[[obstacles]]
id = "upper"
shape = "wall"
points = [[0.5, 0.0], [0.3, 0.3]]

[[obstacles]]
id = "lower"
shape = "wall"
points = [[0.5, 0.0], [0.3, -0.3]]
"""


def _rows(rng: np.random.Generator, k: int, dist: float) -> Constraints:
    ang = rng.uniform(0, 2 * math.pi, k)
    n = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    h = np.where(rng.uniform(size=k) < 0.7, rng.uniform(0, dist, k), rng.uniform(dist, 3 * dist, k))
    return Constraints(-n, np.zeros(k), h, n, np.zeros(k), k)


def _brute(u: np.ndarray, cons: Constraints, dist: float, steps: int = 36000) -> tuple[float, bool]:
    """The least clockwise angle from u's direction to a free one, by sweeping; (angle, found)."""
    near = cons.n[cons.h <= dist]
    th = math.atan2(u[1], u[0]) - np.arange(steps) * 2 * math.pi / steps
    d = np.stack([np.cos(th), np.sin(th)], axis=1)
    free = np.all(d @ near.T >= -1e-9, axis=1)
    k = np.flatnonzero(free)
    return (float(k[0]) * 2 * math.pi / steps, True) if len(k) else (math.nan, False)


def test_escape_direction_is_the_first_free_direction_clockwise():
    rng = np.random.default_rng(3)
    dist, seen = 0.1, {"turned": 0, "free": 0, "enclosed": 0}
    for _ in range(400):
        cons = _rows(rng, int(rng.integers(1, 5)), dist)
        u = rng.normal(size=2) * 3
        got = escape_direction(u, cons, dist)
        near = cons.n[cons.h <= dist]
        if len(near) and np.all(near @ u >= 0):  # the nominal is free: nothing to do
            assert got is None
            seen["free"] += 1
            continue
        ang, found = _brute(u, cons, dist)
        if not found or not len(near):  # enclosed (no free direction), or nothing blocking
            assert got is None
            seen["enclosed"] += bool(len(near))
            continue
        assert got is not None and abs(np.hypot(*got) - 1) < 1e-12
        assert np.all(near @ got >= -1e-12)  # free
        e = u / np.hypot(*u)
        mine = math.atan2(-(e[0] * got[1] - e[1] * got[0]), e @ got) % (2 * math.pi)
        assert mine <= ang + 1e-9 and ang - mine <= 2 * math.pi / 36000 + 1e-9, (mine, ang)
        seen["turned"] += 1
    assert min(seen.values()) > 10, seen


def test_escape_kernel_equals_reference():
    rng = np.random.default_rng(4)
    rows = sk.work_rows(8)
    for _ in range(300):
        k = int(rng.integers(1, 6))
        cons = _rows(rng, k, 0.1)
        rows.h[:k], rows.nrm[:k] = cons.h, cons.n
        u = rng.normal(size=2)
        dx, dy, turned = sk.escape_direction(u[0], u[1], rows, k, 0.1)
        ref = escape_direction(u, cons, 0.1)
        assert turned == (ref is not None)
        if ref is not None:
            assert np.abs(np.array([dx, dy]) - ref).max() <= 1e-15


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_a_robot_in_a_pocket_escapes_round_it(engine):
    """The apex of a V lies on the line to the slot: the escape backs out along an arm and round it."""
    sc = loads(POCKET, "pocket.toml")
    res = simulate(assemble(sc), engine=engine)
    s = res.summary() | dict(avoidance.avoidance_summary(res))
    assert s["collisions"] == 0 and s["min_obstacle_gap"] >= 0.0
    assert s["final_error"] < sc.tolerance, s["final_error"]
    # without it (no obstacle blocks within 0 m beyond the safe distance) the robot stays at the apex
    pinned = simulate(assemble(loads(POCKET.replace('method = "cbf"', 'method = "cbf"\ndeadlock_distance = 0.0'))))
    assert pinned.summary()["final_error"] > 1.0
    assert abs(float(pinned.x_F[-1, 0, 0]) - 0.44) < 0.01  # at the apex, the safe distance short of it


def test_pocket_compiled_equals_reference():
    pb = assemble(loads(POCKET.replace("duration = 40.0", "duration = 12.0"), "pocket.toml"))
    ref, com = simulate(pb, engine="reference"), simulate(pb, engine="compiled")
    assert np.abs(np.asarray(ref.arrays["x"]) - np.asarray(com.arrays["x"])).max() <= 1e-9
    assert np.array_equal(ref.arrays["filter_active"], com.arrays["filter_active"])


def test_a_relaxed_neighbour_leaves_the_whole_deficit_to_the_robot():
    rng = np.random.default_rng(5)
    st = SafetySettings(method="cbf")
    for _ in range(50):
        head = np.array([0.0, rng.normal(scale=0.3), 0.0, rng.normal(scale=0.3)])
        p, v = rng.uniform(-0.3, 0.3, (6, 2)), rng.normal(scale=0.3, size=(6, 2))
        others = np.stack([p[:, 0], v[:, 0], p[:, 1], v[:, 1]], axis=1)
        r, o = np.full(6, 0.04), np.zeros(6)
        relaxed = rng.uniform(size=6) < 0.5
        half = constraints(head, 0.04, 0.0, others, r, o, (), st)
        mine = constraints(head, 0.04, 0.0, others, r, o, (), st, relaxed)
        full = 2.0 * half.b  # the pair's whole bound
        expect = np.where(relaxed & (full < 0), full, half.b)
        assert np.allclose(mine.b, expect, rtol=0, atol=1e-15)
        assert np.all(mine.b <= half.b)  # never less conservative than half each
        assert np.array_equal(mine.a, half.a)


class Spy:
    """A filter that flags every robot relaxed at its odd calls and records what it was handed."""

    def __init__(self) -> None:
        self.seen: list[object] = []

    def __call__(self, obs, u):  # type: ignore[no-untyped-def]
        self.seen.append(obs.held.get("infeasible"))
        flag = np.full(u.shape[:-1], float(len(self.seen) % 2))
        return u, {"infeasible": flag}


def test_the_engine_hands_a_filter_its_previous_channels():
    sc = loads(POCKET.replace("duration = 40.0", "duration = 0.2").replace('method = "cbf"', 'method = "none"'))
    spy = Spy()
    simulate(assemble(sc), filters=[spy], engine="reference")
    assert spy.seen[0] is None and len(spy.seen) == 10  # 0.2 s at 50 Hz
    for k in range(1, len(spy.seen)):
        assert np.all(np.asarray(spy.seen[k]) == float(k % 2)), k  # what call k-1 returned
