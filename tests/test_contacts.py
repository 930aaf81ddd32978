"""Gaps and contact events at every plant step (issue 16 item 6), both engines.

The trackers of :mod:`corral.sim.contacts` against an independent count: the
same run logged at every plant step, its centres put through plain pairwise
distances (scipy's ``pdist``) and :func:`corral.obstacles.distance`, contacts as
sets from one sample to the next.  A contact shorter than the logging interval
is counted; with ``log_every = 1`` the per-step values equal the logged ones;
the compiled engine equals the reference; the compiled kernel and the reference
tracker alone equal brute force over random walks of random point sets (uneven
radii, crowds with many contacts, sparse sets with no pair near, a list
overflow) and random obstacles.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from corral import assemble, simulate
from corral.obstacles import Circle, Obstacle, Polygon, Wall, distance
from corral.problem import obstacle
from corral.runs import load as load_run
from corral.runs import save
from corral.safety_kernels import pack_obstacles
from corral.scenario import load, loads
from corral.sim import avoidance, compiled, contacts
from corral.sim.contacts import ContactSpec, ContactTracker
from corral.sim.result import Result
from test_avoidance_cases import escort_text, swap_text

GAP_TOL = 1e-12


def independent(c: np.ndarray, radii: np.ndarray, obstacles: Sequence[Obstacle]) -> tuple[float, float, int]:
    """(min gap, min obstacle gap, contact events) of the samples c (T, M, 2), by brute force."""
    M = c.shape[1]
    iu = np.triu_indices(M, 1)
    rsum = radii[iu[0]] + radii[iu[1]]
    before: set[tuple[int, int, int]] = set()
    events, gmin, omin = 0, math.inf, math.inf
    for ck in c:
        now = set()
        if M >= 2:
            g = pdist(ck) - rsum
            gmin = min(gmin, float(g.min()))
            now |= {(0, int(iu[0][p]), int(iu[1][p])) for p in np.flatnonzero(g < 0)}
        for k, ob in enumerate(obstacles):
            og = distance(ob, ck) - radii
            omin = min(omin, float(og.min()))
            now |= {(1, int(i), k) for i in np.flatnonzero(og < 0)}
        events += len(now - before)
        before = now
    return gmin, omin, events


def logged(res: Result) -> tuple[float, float, int]:
    sc = res.scenario
    radii = np.array([f.robot.radius for f in sc.followers])
    return independent(avoidance.centres(res), radii, [obstacle(o) for o in sc.obstacles])


def tracked(res: Result) -> tuple[float, float, int]:
    assert res.contacts is not None
    gap, ob = res.contacts["min_gap"], res.contacts["min_obstacle_gap"]
    return (
        math.inf if gap is None else gap,
        math.inf if ob is None else ob,
        res.contacts["collisions"],
    )


def assert_same(got: tuple[float, float, int], want: tuple[float, float, int], what: str) -> None:
    for a, b, name in zip(got[:2], want[:2], ("min_gap", "min_obstacle_gap"), strict=True):
        assert (a == b) if math.isinf(b) else abs(a - b) <= GAP_TOL, f"{what}: {name} {a!r} != {b!r}"
    assert got[2] == want[2], f"{what}: collisions {got[2]} != {want[2]}"


def _cut(text: str, duration: float) -> str:
    """The case's text with its duration cut (the campaign's runs are long: its robots must settle)."""
    return re.sub(r"^duration = .*$", f"duration = {duration:.1f}", text, count=1, flags=re.M)


def escort(seed: int) -> str:
    """A campaign escort without the filter, cut 2 s after its target has passed the obstacles."""
    text = escort_text(seed, "none")
    R = float(re.search(r'shape = "circle", radius = ([0-9.]+)', text).group(1))  # type: ignore[union-attr]
    speed = float(re.search(r"^speed = ([0-9.]+)", text, flags=re.M).group(1))  # type: ignore[union-attr]
    return _cut(text, (1.2 + 1.5 * R) / speed + 2.0)


def swap_with_obstacle(seed: int, log_every: int = 1) -> str:
    """A swap without the filter through a disc at its centre: robot-robot and robot-obstacle contacts."""
    text = _cut(swap_text(seed, "none"), 12.0).replace("log_every = 1", f"log_every = {log_every}")
    centre = next(line for line in text.splitlines() if line.startswith("position = "))
    return text + f'\n[[obstacles]]\nid = "O"\nshape = "circle"\ncenter = {centre.split(" = ")[1]}\nradius = 0.05\n'


def crossing(log_every: int) -> str:
    """Two small robots swapping places head on, fast: in contact for a few plant steps."""
    return f"""name = "crossing"
duration = 4.0
dt = 0.01
control_rate = 100.0
dynamics = "double-integrator"
log_every = {log_every}

[controller]
law = "continuous"
c = "auto"
mu = 0.05
kappa = 0.01
Q = [1.0, 1.0, 1.0, 1.0]
R = [1.0, 1.0]

[robot]
radius = 0.01
head_offset = 0.03

[[targets]]
id = "T"
position = [0.0, 0.0]

[[subgroups]]
id = "G"
targets = ["T"]
formation = {{ shape = "offsets", offsets = [[-0.6, 0.0], [0.6, 0.0]] }}

[[followers]]
id = "R1"
subgroup = "G"
pose = [0.6, 0.0, 3.14159]

[[followers]]
id = "R2"
subgroup = "G"
pose = [-0.6, 0.0, 0.0]

[[edges]]
from = "T"
to = "R1"
weight = 1.0

[[edges]]
from = "R1"
to = "R2"
weight = 1.0

[[edges]]
from = "R2"
to = "R1"
weight = 1.0

[[obstacles]]
id = "far"
shape = "wall"
points = [[5.0, 5.0], [6.0, 5.0]]
"""


# ----------------------------------------------------------------------------- whole runs


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_contact_between_logged_samples_is_counted(engine: str) -> None:
    every_step = simulate(assemble(loads(crossing(1))), engine="reference")
    truth = logged(every_step)
    assert truth[2] == 1 and truth[0] < 0  # the two bodies overlap once, for a few steps
    res = simulate(assemble(loads(crossing(20))), engine=engine)
    assert res.engine == engine and len(res.t) < len(every_step.t) / 10
    assert_same(tracked(res), truth, f"{engine}, log_every = 20")
    assert res.summary()["collisions"] == 1
    # the logged samples miss it: the fallback of a Result without the tracker counts none
    assert logged(res)[2] == 0 and logged(res)[0] > 0
    assert replace(res, contacts=None).summary()["collisions"] == 0


@pytest.mark.parametrize(
    ("text", "what"),
    [
        (swap_with_obstacle(2), "swap 2 (unicycle, obstacle at the centre)"),
        (swap_with_obstacle(3), "swap 3 (double integrator, obstacle at the centre)"),
        (escort(104), "escort 104 (unicycle)"),
        (escort(105), "escort 105 (double integrator)"),
    ],
)
@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_every_step_logged_equals_the_tracker(text: str, what: str, engine: str) -> None:
    res = simulate(assemble(loads(text)), engine=engine)
    assert res.engine == engine and res.scenario.log_every == 1
    want = logged(res)
    assert want[2] > 0, f"{what}: the case must collide"
    assert_same(tracked(res), want, f"{what}, {engine}")


@pytest.mark.parametrize(
    "text",
    [swap_with_obstacle(s, 7) for s in (4, 5, 10)] + [escort(s) for s in (106, 107)],
    ids=["swap-4", "swap-5", "swap-10", "escort-106", "escort-107"],
)
def test_compiled_equals_reference(text: str) -> None:
    pb = assemble(loads(text))
    ref, got = simulate(pb, engine="reference"), simulate(pb, engine="compiled")
    assert (ref.engine, got.engine) == ("reference", "compiled")
    assert_same(tracked(got), tracked(ref), pb.scenario.name)
    assert tracked(ref)[2] > 0
    s_ref, s_got = ref.summary(), got.summary()
    assert s_got["collisions"] == s_ref["collisions"]


def test_a_batch_tracks_each_copy_alone() -> None:
    """Copies of a batch (shifted starts) each get what they get alone."""
    from corral.sim.engine import simulate_batch

    pb = assemble(loads(swap_with_obstacle(12, 3).replace("duration = 12.0", "duration = 4.0")))
    rng = np.random.default_rng(12)
    pose0 = np.asarray(pb.pose0)[None] + np.zeros((3, 1, 1))
    pose0[1:, :, :2] += rng.uniform(-0.05, 0.05, (2, pose0.shape[1], 2))
    alone = [tracked(simulate_batch(pb, pose0[b : b + 1], engine="reference")[0]) for b in range(3)]
    assert len(set(alone)) == 3 and all(a[2] > 0 for a in alone)
    for engine in ("reference", "compiled"):
        batch = simulate_batch(pb, pose0, engine=engine)
        for b in range(3):
            assert_same(tracked(batch[b]), alone[b], f"{engine}, copy {b}")


@pytest.mark.slow
@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
def test_the_builtin_obstacles_without_the_filter(dynamics: str) -> None:
    sc = load("obstacles", ["safety.method=none", f"dynamics={dynamics}"])
    pb = assemble(sc)
    ref, got = simulate(pb, engine="reference"), simulate(pb, engine="compiled")
    assert_same(tracked(ref), logged(ref), "obstacles, reference")
    assert_same(tracked(got), tracked(ref), "obstacles, compiled")
    assert tracked(ref)[1] < 0 and tracked(ref)[2] > 0  # it drives through them


@pytest.mark.slow
@pytest.mark.parametrize("name", ["obstacles", "swap"])
@pytest.mark.parametrize("method", ["apf", "cbf"])
def test_the_builtins_with_a_filter(name: str, method: str) -> None:
    pb = assemble(load(name, [f"safety.method={method}"]))
    ref, got = simulate(pb, engine="reference"), simulate(pb, engine="compiled")
    assert got.engine == "compiled"
    assert_same(tracked(ref), logged(ref), f"{name} {method}, reference")
    assert_same(tracked(got), logged(got), f"{name} {method}, compiled")
    assert_same(tracked(got), tracked(ref), f"{name} {method}, compiled against reference")


def test_a_loaded_run_reports_what_was_written(tmp_path: Path) -> None:
    res = simulate(assemble(loads(crossing(20))), engine="reference")
    back = load_run(save(res, tmp_path / "run", pictures=False))
    assert back.summary()["collisions"] == res.summary()["collisions"] == 1
    for key in ("min_gap", "min_obstacle_gap"):
        assert back.summary()[key] == res.summary()[key]


def test_runs_without_avoidance_track_nothing() -> None:
    pb = assemble(load("rendezvous", ["duration=0.2"]))
    assert ContactSpec.for_problem(pb) is None
    for engine in ("reference", "compiled"):
        res = simulate(pb, engine=engine)
        assert res.contacts is None and "collisions" not in res.summary()


# ----------------------------------------------------------------------------- the trackers alone


def random_obstacles(rng: np.random.Generator, L: float, n: int) -> tuple[Obstacle, ...]:
    out: list[Obstacle] = []
    for k in range(n):
        c = rng.uniform(0, L, 2)
        s = float(rng.uniform(0.02, 0.15) * L)
        kind = k % 3
        if kind == 0:
            out.append(Circle(f"c{k}", c, s))
        elif kind == 1:
            m = int(rng.integers(3, 7))
            a = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(m) / m
            out.append(Polygon(f"p{k}", c + s * np.stack([np.cos(a), np.sin(a)], axis=-1)))
        else:
            a = rng.uniform(0, 2 * np.pi)
            out.append(Wall(f"w{k}", np.stack([c, c + 2 * s * np.array([np.cos(a), np.sin(a)])])))
    return tuple(out)


def random_walk(rng: np.random.Generator, M: int, L: float, T: int) -> np.ndarray:
    """(T, M, 2) centres: steps of mixed sizes (still, tiny, small, jumps), so lists live and die."""
    c = np.empty((T, M, 2))
    c[0] = rng.uniform(0, L, (M, 2))
    scales = np.array([0.0, 1e-4, 1e-3, 1e-2, 0.1]) * L
    for k in range(1, T):
        c[k] = c[k - 1] + rng.choice(scales) * rng.normal(size=(M, 2))
    return c


def run_kernel(c: np.ndarray, radii: np.ndarray, obstacles: tuple[Obstacle, ...], brute_max: int) -> tuple:
    """The compiled engine's kernel over the samples c (T, M, 2), one copy: gaps, events, list valid."""
    spec = ContactSpec(radii, obstacles, pack_obstacles(obstacles))
    rec = spec.record()
    M = c.shape[1]
    state = contacts.compiled_state(1, M, rec, brute_max < M)
    grid = compiled.grid_scratch(M)
    xs, ys = np.ascontiguousarray(c[..., 0]), np.ascontiguousarray(c[..., 1])
    contacts.start_compiled(rec, xs[:1], ys[:1], brute_max, state, grid)
    for k in range(1, len(c)):
        contacts.track(0, xs[k], ys[k], xs[k - 1], ys[k - 1], False, brute_max, rec, *state, *grid)
    gap, events, valid = state[0][0], state[1][0], state[7][0]
    return float(gap[0]), float(gap[1]), int(events), bool(valid)


def run_reference(c: np.ndarray, radii: np.ndarray, obstacles: tuple[Obstacle, ...]) -> tuple:
    tr = ContactTracker(ContactSpec(radii, obstacles, pack_obstacles(obstacles)), 1)
    for ck in c:
        tr.update(ck[None], np.array([True]))
    return float(tr.min_gap[0]), float(tr.min_obstacle_gap[0]), int(tr.collisions[0])


#: (robots, box side, radius range, obstacles, steps): crowds, uneven radii, sparse sets
CASES = [
    (40, 1.0, (0.02, 0.06), 3, 150),  # a crowd: many contacts
    (60, 1.0, (0.005, 0.12), 4, 150),  # very uneven radii
    (30, 100.0, (0.01, 0.02), 2, 150),  # no pair near another
    (60, 0.05, (0.03, 0.05), 1, 40),  # everything overlaps everything: the list overflows
    (300, 3.0, (0.01, 0.05), 2, 12),  # above DENSE_MAX: the reference's k-d tree
]


def case(M: int, L: float, radius: tuple[float, float], K: int, T: int, seed: int) -> tuple:
    """(centres (T, M, 2), radii (M,), obstacles) of a random case."""
    rng = np.random.default_rng(1000 * seed + M)
    radii = rng.uniform(*radius, M)
    obstacles = random_obstacles(rng, L, K)
    return random_walk(rng, M, L, T), radii, obstacles


@pytest.mark.parametrize("params", CASES, ids=[f"M{c[0]}-L{c[1]}" for c in CASES])
@pytest.mark.parametrize("seed", [0, 1])
def test_trackers_equal_brute_force(params: tuple, seed: int) -> None:
    c, radii, obstacles = case(*params, seed)
    want = independent(c, radii, obstacles)
    M = c.shape[1]
    what = f"M={M} L={params[1]} seed={seed}"
    assert_same(run_kernel(c, radii, obstacles, brute_max=0)[:3], want, what + " (kernel, neighbour list)")
    assert_same(run_kernel(c, radii, obstacles, brute_max=M)[:3], want, what + " (kernel, every pair)")
    assert_same(run_reference(c, radii, obstacles), want, what + " (reference)")


def test_the_cases_cover_what_they_claim() -> None:
    """Crowds collide, the sparse sets have no pair near, the overlapping one overflows the list."""
    c, radii, obstacles = case(*CASES[0], 0)
    assert independent(c, radii, obstacles)[2] > 10
    c, radii, obstacles = case(*CASES[2], 0)
    gmin, _, events = independent(c, radii, ())  # (its robots jump into obstacles)
    assert events == 0 and gmin > 10 * radii.max()
    c, radii, obstacles = case(*CASES[3], 0)
    assert not run_kernel(c, radii, obstacles, brute_max=0)[3]  # the last rebuild's list was too short
