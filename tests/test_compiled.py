"""The compiled engine (issue 9) against the reference engine: every built-in, both
plants, both laws, limits active, random signed graphs, log_every variants,
divergence, Ctrl-C and batches, to 1e-9; its law kernels against the NumPy law
on one row; its closest-pair search against the pairwise minimum.  Nothing here
times anything (the benchmarks do)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.spatial

from conftest import write_scenario
from corral import law_kernels
from corral.formation import CallableFormation, team_reference
from corral.law import ControlLaw, robot_step, team_step
from corral.problem import Problem, assemble
from corral.scenario import builtin_names, load
from corral.sim import compiled
from corral.sim.control import RunControl
from corral.sim.engine import Copies, build_loop, run_loop
from corral.sim.gcc import GroupController
from corral.sim.stages import Observation

TOL = 1e-9


def problem(source: str, *overrides: str, formations: dict[str, Any] | None = None) -> Problem:
    return assemble(load(source, list(overrides)), formations)


def both(pb: Problem, pose0: np.ndarray | None = None, law: str | None = None) -> tuple[Copies, Copies]:
    """(compiled, reference) outcomes of the default loop of pb from pose0 (B, M, 3)."""
    loop = build_loop(pb, law=law)
    assert compiled.supports(pb, loop) is None
    p0 = np.asarray(pb.pose0)[None] if pose0 is None else pose0
    return compiled.run_compiled(pb, p0, loop=loop), run_loop(loop, p0)


def close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    finite = np.isfinite(b)
    assert np.array_equal(finite, np.isfinite(a)), what
    scale = max(1.0, float(np.abs(b[finite]).max(initial=0.0)))
    np.testing.assert_allclose(a[finite], b[finite], rtol=TOL, atol=TOL * scale, err_msg=what)


def assert_same(got: Copies, ref: Copies) -> None:
    """Same per-copy outcome: status, message, steps, logged samples, measures."""
    assert got.status == ref.status
    assert got.error == ref.error
    np.testing.assert_array_equal(got.steps, ref.steps)
    np.testing.assert_array_equal(got.saturated, ref.saturated)
    np.testing.assert_array_equal(got.recorder.count, ref.recorder.count)
    assert set(got.recorder.channels) == set(ref.recorder.channels)
    for b in range(len(ref.status)):
        g, r = got.recorder.arrays(b), ref.recorder.arrays(b)
        for name in r:
            close(g[name], r[name], f"copy {b}, channel {name}")
    for name in ("effort", "variation", "min_distance"):
        close(getattr(got, name), getattr(ref, name), name)
    np.testing.assert_array_equal(got.settle, ref.settle)  # the convergence tracker
    close(got.conv, ref.conv, "conv")


# ----------------------------------------------------------------------------- built-in scenarios

#: The built-ins compared here: all but those with a rigid-body world (no compiled form)
#: or a safety filter (compared in tests/test_safety_compiled.py).
BUILTINS = [name for name in builtin_names() if load(name).world is None and load(name).safety.method == "none"]
#: Why it cannot run the others.
NO_KERNEL = {"world": "the plant World has no compiled form"}
#: Every one with both plants and both laws, limits active (enclosing limits speeds;
#: force and torque limits added), short runs.
LIMITS = ("robot.max_force=0.08", "robot.max_torque=3e-4")
CASES = [
    (name, dyn, law, lim)
    for name in BUILTINS
    for dyn, law, lim in [
        ("", "", ()),
        ("double-integrator" if name != "cluster" else "unicycle", "discontinuous", ()),
        ("unicycle", "continuous", LIMITS),
    ]
]


@pytest.mark.parametrize(
    ("name", "dynamics", "law", "limits"),
    [pytest.param(*c, marks=pytest.mark.slow) if c[0] == "swarm" else c for c in CASES],  # swarm: -m slow
)
def test_builtin_equals_reference(name: str, dynamics: str, law: str, limits: tuple[str, ...]) -> None:
    """To 1e-9 at every logged sample.  The discontinuous law's runs are short: once
    it chatters, the reference itself moves by more than 1e-9 when its start moves
    by one ulp (see the next test), so no other transcription can stay that close."""
    duration = 1.5 if law == "discontinuous" else 4.0
    overrides = [f"duration={duration}", *limits] + ([f"dynamics={dynamics}"] if dynamics else [])
    pb = problem(name, *overrides)
    got, ref = both(pb, law=law or None)
    assert ref.status == ["complete"]
    if pb.scenario.dynamics == "unicycle" and (limits or name == "enclosing"):
        assert int(ref.saturated[0]) > 0  # the limits act
    assert_same(got, ref)


def test_discontinuous_law_amplifies_rounding() -> None:
    """Why the discontinuous law is compared over short runs: once it chatters, moving
    the start by a few ulps moves the reference run itself by more than 1e-9 within
    4 s (the switching amplifies rounding).  Over that horizon the compiled run stays
    far inside the law's own jump of 2 mu in u, with the same measures to 1e-6."""
    pb = problem("enclosing", "duration=4", "dynamics=double-integrator")
    loop = build_loop(pb, law="discontinuous")
    p0 = np.asarray(pb.pose0)[None]
    ref = run_loop(loop, p0)
    nudged = run_loop(loop, p0 * (1.0 + 1e-15)).recorder.arrays(0)["u"]
    got = compiled.run_compiled(pb, p0, loop=loop)
    u_ref, u_got = ref.recorder.arrays(0)["u"], got.recorder.arrays(0)["u"]
    assert float(np.abs(nudged - u_ref).max()) > 1e-9  # rounding alone moves the reference this much
    mu = pb.require().mu
    assert float(np.abs(u_got - u_ref).max()) < 1e-3 * 2 * mu
    for name in ("effort", "variation", "min_distance"):
        np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=1e-6)


def test_experiment_1_at_1_ms_equals_reference() -> None:
    """Control at every plant step (hold = 1), logging every step."""
    pb = problem("enclosing", "dt=0.001", "control_rate=1000", "duration=1.5", "log_every=1")
    assert_same(*both(pb))


@pytest.mark.parametrize(("every", "duration"), [(1, 1.0), (7, 1.23), (2000, 1.0), (3, 0.05)])
def test_log_every_variants_equal_reference(every: int, duration: float) -> None:
    pb = problem("moving-targets", f"log_every={every}", f"duration={duration}", "control_rate=25")
    assert_same(*both(pb))


def test_neighbour_lists_equal_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """The closest-pair search of large teams (neighbour lists on a hashed grid),
    forced on a small one: the same min_distance as every pair checked."""
    monkeypatch.setattr(compiled, "BRUTE_MAX", 0)
    for name in ("rendezvous", "enclosing"):  # rendezvous: the robots meet (min_distance -> 0)
        assert_same(*both(problem(name, "duration=6")))


@pytest.mark.parametrize(
    "case",
    [
        ("enclosing", "duration=4"),  # speed limits
        ("formation", "duration=3", *LIMITS),  # force and torque limits
        ("moving-targets", "duration=3"),  # none
        # unstable: turns of over 0.1 rad a stage, computed directly
        ("rendezvous", "controller.c=8", "control_rate=5", "divergence.growth=3", "divergence.min_error=0.1"),
    ],
)
def test_blocked_unicycle_step_equals_reference(case: tuple[str, ...], monkeypatch: pytest.MonkeyPatch) -> None:
    """Large teams step the unicycles stage by stage over blocks of robots; forced on
    small ones here."""
    monkeypatch.setattr(compiled, "FEW", 0)
    got, ref = both(problem(*case, "log_every=1"))
    assert_same(got, ref)


# ----------------------------------------------------------------------------- random graphs


def random_scenario(seed: int) -> str:
    """A random valid scenario: 1-3 subgroups of 2-4 followers and 1-2 targets (static,
    constant-velocity or waypoints), a spanning tree from an informed follower in each,
    extra positive edges, zero-sum signed pairs into downstream subgroups, a random
    formation, plant, law, rates and limits."""
    rng = np.random.default_rng(seed)
    pick = lambda *xs: xs[int(rng.integers(len(xs)))]  # noqa: E731
    rate = pick(100.0, 50.0, 25.0)
    lines = [
        f'name = "random-{seed}"',
        f"duration = {pick(1.0, 1.5)}",
        "dt = 0.01",
        f"control_rate = {rate}",
        f'dynamics = "{pick("unicycle", "double-integrator")}"',
        f"log_every = {pick(1, 2, 5)}",
        "[controller]",
        f'law = "{pick("continuous", "discontinuous")}"',
        "c = " + pick('"auto"', "2.0", "4.0"),
        f"mu = {pick(0.0, 0.05, 0.2)}",
        "kappa = 0.01",
        "[robot]",
    ]
    for key, value in (("max_speed", 0.3), ("max_angular_speed", 3.0), ("max_force", 0.1), ("max_torque", 4e-4)):
        if rng.uniform() < 0.5:
            lines.append(f"{key} = {value}")
    groups: list[tuple[str, list[str], list[str]]] = []
    edges: list[tuple[str, str, float]] = []
    n_t = 0
    for g in range(int(rng.integers(1, 4))):
        gid = f"G{g}"
        targets = [f"T{n_t + k}" for k in range(int(rng.integers(1, 3)))]
        n_t += len(targets)
        followers = [f"R{g}_{j}" for j in range(int(rng.integers(2, 5)))]
        groups.append((gid, targets, followers))
        for tid in targets:
            x, y = rng.uniform(0, 2, 2)
            lines += ["[[targets]]", f'id = "{tid}"', f"position = [{x:.3f}, {y:.3f}]"]
            motion = pick("static", "constant-velocity", "waypoints")
            if motion == "constant-velocity":
                lines += ['motion = "constant-velocity"', f"velocity = [{rng.uniform(-0.1, 0.1):.3f}, 0.02]"]
            elif motion == "waypoints":
                lines += [
                    'motion = "waypoints"',
                    f"waypoints = [[{x + 0.1:.3f}, {y:.3f}], [{x + 0.1:.3f}, {y + 0.2:.3f}]]",
                    "speed = 0.1",
                    "max_accel = 0.5",
                ]
        shape = pick(
            '{ shape = "circle", radius = 0.2, angular_speed = 0.3 }',
            '{ shape = "polygon", radius = 0.15, rotation = 0.5 }',
            "offsets",
            '{ shape = "none" }',
        )
        if shape == "offsets":
            offs = ", ".join(f"[{a:.2f}, {b:.2f}]" for a, b in rng.uniform(-0.2, 0.2, (len(followers), 2)))
            shape = f'{{ shape = "offsets", offsets = [{offs}] }}'
        lines += ["[[subgroups]]", f'id = "{gid}"', f"targets = {targets!r}".replace("'", '"'), f"formation = {shape}"]
        for tid in targets:
            edges.append((tid, followers[0], float(pick(0.5, 1.0, 2.0))))
        for j in range(1, len(followers)):
            edges.append((followers[int(rng.integers(j))], followers[j], float(pick(0.5, 1.0, 1.5))))
            if rng.uniform() < 0.4 and len(targets) > 1:
                edges.append((targets[-1], followers[j], 1.0))
        if g > 0:
            up = groups[int(rng.integers(g))][2]
            w = float(pick(0.25, 0.5, 1.0))
            edges += [(up[0], followers[-1], w), (up[1], followers[-1], -w)]
    for gid, _, followers in groups:
        for fid in followers:
            x, y = rng.uniform(0, 2, 2)
            lines += ["[[followers]]", f'id = "{fid}"', f'subgroup = "{gid}"']
            lines.append(f"pose = [{x:.3f}, {y:.3f}, {rng.uniform(-3, 3):.3f}]")
    for a, b, w in edges:
        lines += ["[[edges]]", f'from = "{a}"', f'to = "{b}"', f"weight = {w}"]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("seed", range(12))
def test_random_signed_graphs_equal_reference(seed: int, tmp_path: Path) -> None:
    pb = problem(str(write_scenario(tmp_path, random_scenario(seed))))
    assert pb.assumptions_hold, pb.violations
    got, ref = both(pb)
    assert_same(got, ref)


def test_a_large_sparse_team_equals_reference(tmp_path: Path) -> None:
    """70 followers: the reference goes sparse (L1, L2 and a k-d tree for the closest
    pair), the compiled engine uses its neighbour lists."""
    lines = ['name = "ring70"', "duration = 0.5", "dt = 0.01", 'dynamics = "unicycle"', "log_every = 5"]
    lines += ["[[targets]]", 'id = "T"', "position = [0.0, 0.0]", "[[subgroups]]", 'id = "G"', 'targets = ["T"]']
    lines.append('formation = { shape = "circle", radius = 1.0, angular_speed = 0.2 }')
    rng = np.random.default_rng(3)
    for i in range(70):
        x, y = rng.uniform(-2, 2, 2)
        lines += ["[[followers]]", f'id = "R{i}"', 'subgroup = "G"', f"pose = [{x:.4f}, {y:.4f}, 0.5]"]
        lines += ["[[edges]]", 'from = "T"', f'to = "R{i}"']
        if i:
            lines += ["[[edges]]", f'from = "R{i - 1}"', f'to = "R{i}"']
    pb = problem(str(write_scenario(tmp_path, "\n".join(lines) + "\n")))
    assert_same(*both(pb))


# ----------------------------------------------------------------------------- early stops

OVERFLOW = ("dynamics=double-integrator", "divergence.growth=1e300")


@pytest.mark.parametrize(
    "overrides",
    [
        (*OVERFLOW, "controller.c=1e200", "duration=5", "log_every=1"),  # a non-finite state
        (*OVERFLOW, "controller.c=1e200", "duration=5", "log_every=7"),  # ... between logged steps
        ("cluster", "controller.c=1e6", "control_rate=20", "duration=20", "log_every=3"),  # a non-finite input
        ("cluster", "controller.c=30", "control_rate=5", "duration=30"),  # the growth monitor
        # ... unicycles: an unstable unicycle loop explodes within a second (w' ~ 1/l), so the monitor
        # stops it early, before its rounding is amplified beyond 1e-9 of the values
        (
            "rendezvous",
            "controller.c=8",
            "control_rate=5",
            "divergence.growth=3",
            "divergence.min_error=0.1",
            "log_every=1",
        ),
    ],
)
def test_diverging_runs_equal_reference(overrides: tuple[str, ...]) -> None:
    """Same status, same message (time and robot), same logged samples."""
    name, rest = (overrides[0], overrides[1:]) if "=" not in overrides[0] else ("enclosing", overrides)
    pb = problem(name, *rest)
    got, ref = both(pb)
    assert ref.status == ["diverged"]
    assert_same(got, ref)


def test_interrupted_run_keeps_what_was_computed(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stop asked through the run control after three chunks: "interrupted" at the
    step reached, and the samples logged so far equal the reference run's."""
    polls = {"n": 0}

    def after_three() -> bool:
        polls["n"] += 1
        return polls["n"] > 3

    monkeypatch.setattr(compiled, "CHUNK_WORK", 6 * 40)  # 40 steps in the first chunk
    pb = problem("enclosing", "duration=10", "log_every=1")
    loop = build_loop(pb)
    got = compiled.run_compiled(pb, pb.pose0[None], loop=loop, control=RunControl(should_stop=after_three))
    k = int(got.steps[0])
    assert got.status == ["interrupted"]
    assert 40 * 3 <= k < pb.scenario.steps
    assert got.error == [f"interrupted at t = {k * pb.scenario.dt:.6g} s"]
    arrays = got.recorder.arrays(0)
    assert len(arrays["t"]) == k + 1  # steps 0 .. k, every one logged (k: the state it stopped at)
    ref = run_loop(loop, pb.pose0[None]).recorder.arrays(0)
    for name, a in arrays.items():
        close(a[:k], ref[name][:k], name)
    close(arrays["x"][k], ref["x"][k], "x")


def test_pythons_own_keyboard_interrupt_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    """A Ctrl-C with no handler of corral's (a notebook): Python raises KeyboardInterrupt
    inside the first chunk; the run still returns, "interrupted" with its start logged."""

    def interrupt(run: Any, k_stop: int) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(compiled, "_run_chunk", interrupt)
    pb = problem("formation", "duration=1")
    got = compiled.run_compiled(pb, pb.pose0[None])
    assert got.status == ["interrupted"] and int(got.steps[0]) == 0
    assert got.recorder.arrays(0)["t"].tolist() == [0.0]


def test_batch_copies_equal_single_runs() -> None:
    """Copy b of a batch equals a run from copy b's poses alone, one copy diverging
    while the others go on, and the whole batch equals the reference batch."""
    pb = problem("enclosing", "duration=3", "dynamics=double-integrator", "divergence.growth=1e300")
    pose0 = np.stack([pb.pose0, pb.pose0 + 0.05, pb.pose0 - 0.03])
    pose0[1, 2, :2] = 1e308  # copy 1 overflows
    got, ref = both(pb, pose0)
    assert got.status[0] == got.status[2] == "complete" and got.status[1] == "diverged"
    assert_same(got, ref)
    loop = build_loop(pb)
    for b in range(3):
        one = compiled.run_compiled(pb, pose0[b : b + 1], loop=loop)
        assert one.status == [got.status[b]] and one.error == [got.error[b]]
        for name, a in one.recorder.arrays(0).items():
            np.testing.assert_array_equal(a, got.recorder.arrays(b)[name])
        for name in ("effort", "variation", "min_distance", "saturated", "steps"):
            np.testing.assert_array_equal(getattr(one, name), getattr(got, name)[b : b + 1])


def test_per_copy_target_offsets_equal_reference() -> None:
    """``[randomize]`` shifts each copy's targets (waypoint legs included)."""
    pb = problem("moving-targets", "duration=2")
    rng = np.random.default_rng(5)
    offsets = rng.uniform(-0.2, 0.2, (3, pb.network.n_targets, 2))
    pose0 = np.stack([pb.pose0] * 3)
    loop = build_loop(pb, target_offsets=offsets)
    assert compiled.supports(pb, loop) is None
    got, ref = compiled.run_compiled(pb, pose0, loop=loop), run_loop(loop, pose0)
    assert_same(got, ref)
    x_E = [got.recorder.arrays(b)["x"][0, pb.network.M :] for b in range(3)]
    assert np.abs(x_E[1] - x_E[0]).max() > 0.01  # the copies' targets differ


def test_progress_is_reported_to_the_end() -> None:
    seen: list[tuple[int, int]] = []
    pb = problem("cluster", "duration=1")
    compiled.run_compiled(pb, pb.pose0[None], lambda k, n: seen.append((k, n)))
    assert seen[0] == (0, 100) and seen[-1] == (100, 100)
    assert [k for k, _ in seen] == sorted(k for k, _ in seen)


# ----------------------------------------------------------------------------- what runs where


def test_supports_names_what_it_cannot_run() -> None:
    for name in builtin_names():
        pb = problem(name)
        expected = NO_KERNEL["world"] if load(name).world else None  # the safety filter has its kernel
        assert compiled.supports(pb, build_loop(pb)) == expected
    pb = problem("formation")
    circle = CallableFormation(5, lambda t: np.zeros((5, 4)))
    odd = problem("formation", formations={"G": circle})
    assert compiled.supports(odd, build_loop(odd)) == (
        "the observer GroupObserver has no compiled form: a Python-callable formation (CallableFormation)"
    )

    class Custom(GroupController):
        pass

    custom = Custom.for_problem(pb)
    assert compiled.supports(pb, build_loop(pb, controller=custom)) == (
        "the controller Custom has no compiled form of its own (it inherits GroupController.kernel)"
    )

    def passthrough(obs: Observation, u: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        return u, {}

    assert compiled.supports(pb, build_loop(pb, filters=[passthrough])) == "the filter function has no compiled form"
    with pytest.raises(ValueError, match="Python-callable formation"):
        compiled.run_compiled(odd, odd.pose0[None])


# ----------------------------------------------------------------------------- one law


@pytest.mark.parametrize("kind", ["continuous", "discontinuous"])
@pytest.mark.parametrize("mu", [0.0, 0.3])
def test_law_kernels_on_one_row_equal_the_numpy_law(kind: str, mu: float) -> None:
    """What a single robot's controller calls (the compiled kernels, from Python, on
    its own row) equals :func:`corral.law.robot_step`, on random inputs, including
    xi = 0 and |s| below kappa."""
    rng = np.random.default_rng(7)
    for trial in range(200):
        law = ControlLaw(K=rng.normal(size=(2, 4)), BtP=rng.normal(size=(2, 4)), c=1.7, mu=mu, kappa=0.05, law=kind)
        n, k = int(rng.integers(0, 5)), int(rng.integers(0, 3))
        scale = 10.0 ** rng.integers(-6, 2)
        x, h = rng.normal(size=4) * scale, rng.normal(size=4) * scale
        if trial % 10 == 0:
            x = h.copy()  # z = 0
        gam = rng.normal(size=2)
        z_nb, w_nb = rng.normal(size=(n, 4)) * scale, rng.uniform(-1, 2, n)
        x_t, w_t = rng.normal(size=(k, 4)) * scale, rng.uniform(0, 2, k)
        if trial % 10 == 0:
            z_nb[:] = 0.0
            x_t[:] = x - h
        xi_ref, u_ref = robot_step(law, x, h, gam, z_nb, w_nb, x_t, w_t)
        xi, u = law_kernels.robot_step(x, h, gam, z_nb, w_nb, x_t, w_t, *law_kernels.gains(law))
        np.testing.assert_allclose(xi, xi_ref, rtol=1e-12, atol=1e-12 * scale)
        np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-12)
        f = np.zeros((1, 2))
        g = law_kernels.gains(law)
        law_kernels.switching(0, xi[None], g.btp, g.kappa, g.continuous, f)
        np.testing.assert_allclose(f[0], law.switching(xi), rtol=1e-12, atol=1e-12)


def test_logged_u_and_xi_equal_team_step_on_the_logged_states() -> None:
    """The compiled loop's xi is eq. (11) of the logged states at every sample, and its
    u is the law of them at every sample taken at a control instant."""
    pb = problem("moving-targets", "duration=3", "log_every=1")
    sc = pb.scenario
    got = compiled.run_compiled(pb, pb.pose0[None], loop=build_loop(pb))
    a = got.recorder.arrays(0)
    law = ControlLaw.from_design(pb.require())
    L1, L2 = np.asarray(pb.network.L1), np.asarray(pb.network.L2)
    M = pb.network.M
    for k, t in enumerate(a["t"]):
        h, gam = team_reference(pb.formation, float(t), pb.feedforward_period)  # the sampled feed-forward
        xi, u = team_step(law, L1, L2, a["x"][k, :M], h, gam, a["x"][k, M:])
        np.testing.assert_allclose(a["xi"][k], xi, rtol=TOL, atol=TOL)
        if k % sc.hold == 0 and k < sc.steps:
            np.testing.assert_allclose(a["u"][k], u, rtol=TOL, atol=TOL)


# ----------------------------------------------------------------------------- the closest pair


@pytest.mark.parametrize("layout", ["uniform", "clustered", "collinear", "coincident", "far"])
def test_closest_pair_is_the_pairwise_minimum(layout: str) -> None:
    """The running minimum over random walks of 300 points (neighbour lists, rebuilt
    as the points move) equals scipy's pairwise minimum step by step."""
    rng = np.random.default_rng(11)
    M = 300
    p = rng.uniform(0, 10, (M, 2))
    if layout == "clustered":
        p = rng.normal(size=(M, 2)) * np.where(np.arange(M) < 250, 0.01, 3.0)[:, None]
    elif layout == "collinear":
        p[:, 1] = 2.0
    elif layout == "coincident":
        p[7] = p[3]
    elif layout == "far":
        p[0] = 1e12
    grid = compiled.grid_scratch(M)
    D = np.array([compiled._initial_min(p[:, 0].copy(), p[:, 1].copy(), *grid, *compiled._NO_LIST)])
    assert D[0] == pytest.approx(scipy.spatial.distance.pdist(p).min(), rel=1e-15, abs=0)
    lists = compiled.neighbour_lists(1, M, True)
    running = float(D[0])
    rebuilt = 0
    for _ in range(60):
        p = p + rng.normal(size=(M, 2)) * 0.02
        age = int(lists[6][0])
        compiled._closest(0, p[:, 0].copy(), p[:, 1].copy(), D, 0, compiled.SKIN, *lists, *grid)
        rebuilt += int(lists[6][0]) <= age
        running = min(running, float(scipy.spatial.distance.pdist(p).min()))
        assert D[0] == running
    if layout == "coincident":
        assert D[0] == 0.0  # and nothing can be closer: no more searches
    else:
        assert rebuilt >= 1
    if layout in ("uniform", "collinear", "far"):
        assert rebuilt < 60  # and the lists were used between rebuilds
