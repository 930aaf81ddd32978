"""Stages that declare their compiled form (issue 14, item 1): each built-in stage's
``kernel()`` packs exactly the parameters it computes with (checked against the
maths objects it was built from), :func:`corral.sim.compiled.supports` names the
first stage without one, and a built-in stage built with other parameters than
the problem's runs compiled and equals the reference loop.  Nothing here times
anything."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import scipy.sparse

from corral.formation import team_reference
from corral.problem import Problem, assemble
from corral.scenario import load
from corral.sim import compiled
from corral.sim.engine import build_loop, run_loop, simulate
from corral.sim.gcc import ClosedFormTargets, GroupController, GroupObserver, GrowthMonitor, ReferenceProbe
from corral.sim.layout import SLOTS, FilterRecord, KernelSpec
from corral.sim.plants import AccelerationActuator, DoubleIntegrator, HeadPointActuator, Unicycle
from corral.sim.stages import Observation, Sensed
from corral.targets import TargetSet


def problem(name: str, *overrides: str) -> Problem:
    return assemble(load(name, list(overrides)))


def dense(ptr: np.ndarray, idx: np.ndarray, w: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    return scipy.sparse.csr_array((w, idx, ptr), shape=shape).toarray()


# ----------------------------------------------------------------------------- each stage packs what it uses


def test_plants_and_actuators_pack_their_robots() -> None:
    pb = problem("enclosing", "robot.max_speed=0.3", "robot.max_force=2.0")
    r = pb.robots
    uni = Unicycle(r).kernel()
    assert (uni.slot, uni.code) == ("plant", "unicycle")
    for name in ("head_offset", "mass", "inertia", "max_speed", "max_angular_speed"):
        np.testing.assert_array_equal(uni.arrays[name], getattr(r, name))
    act = HeadPointActuator(r).kernel()
    assert (act.slot, act.code) == ("actuator", "head-point")
    for name in ("head_offset", "mass", "inertia", "max_force", "max_torque"):
        np.testing.assert_array_equal(act.arrays[name], getattr(r, name))
    di = DoubleIntegrator(r).kernel()
    assert (di.slot, di.code) == ("plant", "double-integrator")
    np.testing.assert_array_equal(di.arrays["head_offset"], r.head_offset)
    acc = AccelerationActuator().kernel()
    assert (acc.slot, acc.code, dict(acc.arrays)) == ("actuator", "acceleration", {})


@pytest.mark.parametrize("name", ["enclosing", "moving-targets", "formation"])
def test_the_observers_formation_rows_reproduce_h_of_t(name: str) -> None:
    """The rows are a ring's radius, rate and phase (or constant offsets): evaluated
    by hand they give the formation's own h(t)."""
    pb = problem(name)
    spec = GroupObserver.for_problem(pb).kernel()
    assert (spec.slot, spec.code, spec.why_not) == ("observer", "gcc", None)
    rows = spec.arrays["formation"]
    for t in (0.0, 0.37, 5.0, 123.4):
        ring = rows[:, 0] != 0.0
        r, a = rows[:, 1], rows[:, 3] + rows[:, 2] * t
        vs, g1, g2 = rows[:, 8], rows[:, 9], rows[:, 10]  # the sampled velocity and feed-forward's coefficients
        c, s = np.cos(a), np.sin(a)
        h = np.stack([r * c, -vs * s, r * s, vs * c], axis=-1)
        offsets = np.stack([rows[:, 4], 0 * r, rows[:, 5], 0 * r], axis=-1)
        h = np.where(ring[:, None], h, offsets)
        gam = np.where(ring[:, None], np.stack([g1 * s - g2 * c, -g1 * c - g2 * s], axis=-1), 0.0)
        want_h, want_gam = team_reference(pb.formation, t, pb.feedforward_period)
        np.testing.assert_allclose(h, want_h, rtol=0, atol=1e-12)
        np.testing.assert_allclose(gam, want_gam, rtol=0, atol=1e-12)
        np.testing.assert_allclose(h[:, [0, 2]], pb.formation.h(t)[:, [0, 2]], rtol=0, atol=1e-12)  # positions: h
        phase = rows[ring, 3]
        np.testing.assert_allclose(rows[ring, 6:8], np.stack([np.cos(phase), np.sin(phase)], -1), atol=1e-15)


@pytest.mark.parametrize("name", ["enclosing", "swarm"])
def test_the_observers_graph_is_the_weight_matrix(name: str) -> None:
    """Dense L1 (small teams) or sparse (from SPARSE_FROM on): the packed rows are W's."""
    pb = problem(name)
    a = GroupObserver.for_problem(pb).kernel().arrays
    M, T = pb.network.M, pb.network.n_targets
    W = pb.network.W_csr.toarray()
    np.testing.assert_array_equal(dense(a["nb_ptr"], a["nb_idx"], a["nb_w"], (M, M)), W[:M, :M])
    np.testing.assert_array_equal(dense(a["tg_ptr"], a["tg_idx"], a["tg_w"], (M, T)), W[:M, M:])
    assert np.all(a["nb_w"] != 0.0) and np.all(a["tg_w"] != 0.0)  # no stored zeros
    for ptr, idx in ((a["nb_ptr"], a["nb_idx"]), (a["tg_ptr"], a["tg_idx"])):
        assert all(np.all(np.diff(idx[ptr[i] : ptr[i + 1]]) > 0) for i in range(M))  # a row in column order


def test_the_targets_rows_reproduce_the_target_motions() -> None:
    """Waypoint legs and constant velocities, through the compiled kernel, equal
    TargetSet.states(t), each copy shifted by its offsets."""
    pb = problem("moving-targets")
    T = pb.network.n_targets
    offsets = np.random.default_rng(3).uniform(-0.5, 0.5, (2, T, 2))
    spec = ClosedFormTargets(pb.targets, offsets).kernel()
    assert (spec.slot, spec.code) == ("targets", "closed-form")
    np.testing.assert_array_equal(spec.arrays["offsets"], offsets)
    assert len(spec.arrays["legs"]) > 0  # the scenario has waypoint targets
    xE = np.zeros((T, 4))
    for t in np.linspace(0.0, 60.0, 41):
        for b in range(2):
            compiled._targets_at(t, spec.arrays["target"], spec.arrays["legs"], spec.arrays["curves"], offsets[b], xE)
            want = pb.targets.states(t).copy()
            want[:, 0] += offsets[b, :, 0]
            want[:, 2] += offsets[b, :, 1]
            np.testing.assert_allclose(xE, want, rtol=0, atol=1e-12)
    assert "offsets" not in ClosedFormTargets(pb.targets).kernel().arrays


@pytest.mark.parametrize("law", ["continuous", "discontinuous"])
def test_the_controller_packs_its_gains(law: str) -> None:
    pb = problem("enclosing")
    ctrl = GroupController.for_problem(pb, law)
    spec = ctrl.kernel()
    cl = ctrl.control_law
    assert (spec.slot, spec.code) == ("controller", law)
    np.testing.assert_array_equal(spec.arrays["K"], cl.K)
    np.testing.assert_array_equal(spec.arrays["btp"], cl.BtP)
    assert dict(spec.params) == {"c": cl.c, "mu": cl.mu, "kappa": cl.kappa}


@pytest.mark.parametrize("name", ["enclosing", "swarm"])
def test_the_probe_packs_s_and_the_monitor_its_thresholds(name: str) -> None:
    pb = problem(name, "divergence.growth=7", "divergence.min_error=0.25")
    assert pb.steady is not None
    a = ReferenceProbe.for_problem(pb).kernel().arrays
    S = np.asarray(pb.steady.S)
    np.testing.assert_array_equal(dense(a["s_ptr"], a["s_idx"], a["s_w"], S.shape), S)
    spec = GrowthMonitor.for_problem(pb).kernel()
    assert (spec.slot, spec.code, dict(spec.params)) == ("monitor", "growth", {"growth": 7.0, "min_error": 0.25})


def test_the_packed_problem_has_a_fixed_filter_slot() -> None:
    pk = compiled.pack(problem("enclosing"))
    assert isinstance(pk.problem.filters, FilterRecord) and len(pk.problem.filters.codes) == 0
    assert pk.problem._fields == ("ints", "floats", "plant", "observer", "law", "filters", "probe", "contacts")
    assert pk.problem.contacts.on == 0  # the contact tracker's slot: set by run_packed for a run with avoidance


# ----------------------------------------------------------------------------- naming the stage without one


class MyController:
    law = "continuous"

    def __init__(self, inner: GroupController) -> None:
        self.inner = inner

    def __call__(self, obs: Observation) -> np.ndarray:
        return self.inner(obs)


class MyPlant:
    """The unicycle's dynamics, wrapped: a plant of the user's, without a kernel."""

    def __init__(self, inner: Unicycle) -> None:
        self.inner, self.name = inner, "unicycle"

    def initial_state(self, pose0: np.ndarray) -> Any:
        return self.inner.initial_state(pose0)

    def sense(self, state: Any) -> Sensed:
        return self.inner.sense(state)

    def step(self, state: Any, u: np.ndarray, dt: float, actuator: Any) -> Any:
        return self.inner.step(state, u, dt, actuator)


class MyTargets:
    def __init__(self, targets: TargetSet) -> None:
        self.targets = targets

    def initial(self, batch: int) -> None:
        return None

    def states(self, ts: Any, t: float, sensed: Sensed) -> np.ndarray:
        return np.broadcast_to(self.targets.states(t), (*sensed.heads.shape[:-2], len(self.targets.motions), 4))

    def advance(self, ts: Any, obs: Observation, dt: float) -> None:
        return None


class SayNo:
    """A filter that declares it cannot be compiled."""

    def __call__(self, obs: Observation, u: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        return u, {}

    def kernel(self) -> KernelSpec | None:
        return None


class Unknown(SayNo):
    def kernel(self) -> KernelSpec | None:
        return KernelSpec("filter", "cbf")


def test_supports_names_the_stage_without_a_kernel() -> None:
    pb = problem("enclosing", "duration=0.5")  # each case runs once on the reference engine
    plant = Unicycle(pb.robots)
    mine = MyController(GroupController.for_problem(pb))
    cases = {
        "the controller MyController has no compiled form": {"controller": mine},
        "the plant MyPlant has no compiled form": {"plant": MyPlant(plant), "actuator": plant.actuator()},
        "the targets MyTargets has no compiled form": {"targets": MyTargets(pb.targets)},
        "the filter SayNo has no compiled form": {"filters": [SayNo()]},
        "the filter Unknown declares a kernel the compiled engine does not have (filter 'cbf')": {
            "filters": [Unknown()]
        },
        "the actuator AccelerationActuator has no compiled form with the plant Unicycle": {
            "actuator": AccelerationActuator()
        },
    }
    for why, stages in cases.items():
        loop = build_loop(pb, **stages)
        assert compiled.supports(pb, loop) == why
        with pytest.raises(ValueError, match="cannot run this problem"):
            compiled.pack(pb, loop)
        assert simulate(pb, **stages, engine="auto").engine == "reference"  # type: ignore[arg-type]
    assert compiled.supports(pb, build_loop(pb)) is None
    assert set(SLOTS) == set(compiled.KERNELS)


def test_an_actuator_of_other_robots_than_the_plant_is_refused() -> None:
    pb = problem("enclosing")
    heavy = replace(pb.robots, mass=2.0 * pb.robots.mass)
    loop = build_loop(pb, plant=Unicycle(pb.robots), actuator=HeadPointActuator(heavy))
    assert compiled.supports(pb, loop) == "the actuator HeadPointActuator drives other robots than the plant Unicycle"


# ----------------------------------------------------------------------------- a stage packs its own parameters


@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
def test_a_plant_with_other_robots_runs_compiled_and_equals_the_reference(dynamics: str) -> None:
    """The compiled engine reads the robots the plant was built with, not the problem's."""
    pb = problem("enclosing", "duration=4", f"dynamics={dynamics}", "robot.max_force=0.5")
    r = pb.robots
    other = replace(r, head_offset=1.5 * r.head_offset, mass=3.0 * r.mass, max_force=0.5 * r.max_force)
    plant = (Unicycle if dynamics == "unicycle" else DoubleIntegrator)(other)
    loop = build_loop(pb, plant=plant)
    assert compiled.supports(pb, loop) is None
    got, ref = compiled.run_compiled(pb, pb.pose0[None], loop=loop), run_loop(loop, pb.pose0[None])
    assert got.status == ref.status == ["complete"]
    np.testing.assert_array_equal(got.saturated, ref.saturated)
    if dynamics == "unicycle":
        assert int(ref.saturated[0]) > 0  # the plant's own force limit acted
    for name, a in ref.recorder.arrays(0).items():
        np.testing.assert_allclose(got.recorder.arrays(0)[name], a, rtol=1e-9, atol=1e-9, err_msg=name)
    base = compiled.run_compiled(pb, pb.pose0[None], loop=build_loop(pb)).recorder.arrays(0)["x"]
    assert np.abs(base - got.recorder.arrays(0)["x"]).max() > 1e-6  # and they are not the problem's robots
    assert simulate(pb, plant=plant).engine == "compiled"
