"""The last-axis contract: every vectorised function of the maths, the law and the
plants treats leading axes as batch axes, so ``f(X)[b] == f(X[b])``; and the two
compositions of the law (one robot from its messages, the whole team through
L1 and L2) agree row by row."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import scipy.sparse
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from corral.law import ControlLaw, formation_state, local_error, local_errors, robot_step, team_step
from corral.model import (
    Robots,
    head_state,
    inverse_input_map,
    linear_rhs,
    unicycle_accelerations,
    unicycle_rhs,
)
from corral.sim.plants import DoubleIntegrator, HeadPointActuator, Unicycle

FLOATS = st.floats(-3.0, 3.0, allow_nan=False, width=64)


def batched(*shape: int) -> st.SearchStrategy[np.ndarray]:
    return arrays(np.float64, shape, elements=FLOATS)


def law_of(kind: str, rng: np.random.Generator) -> ControlLaw:
    return ControlLaw(K=rng.normal(size=(2, 4)), BtP=rng.normal(size=(2, 4)), c=1.7, mu=0.3, kappa=0.05, law=kind)


def robots(M: int, **limits: float) -> Robots:
    inf = np.full(M, np.inf)
    vals = {k: np.full(M, v) for k, v in limits.items()}
    base = dict(
        radius=np.full(M, 0.04),
        head_offset=np.linspace(0.02, 0.05, M),
        mass=np.linspace(0.15, 0.3, M),
        inertia=np.linspace(1e-4, 3e-4, M),
        max_speed=inf,
        max_angular_speed=inf,
        max_force=inf,
        max_torque=inf,
    )
    return Robots(**(base | vals))


def assert_per_copy(f: Callable[..., np.ndarray], *batched_args: np.ndarray) -> None:
    """f on the stacked arguments equals f on each copy, exactly."""
    whole = f(*batched_args)
    for b in range(batched_args[0].shape[0]):
        np.testing.assert_array_equal(whole[b], f(*(a[b] for a in batched_args)))


@settings(max_examples=25, deadline=None)
@given(batched(3, 5, 5), batched(3, 5, 2))
def test_model_functions_are_batch_safe(s: np.ndarray, u: np.ndarray) -> None:
    l, m, J = np.linspace(0.02, 0.05, 5), np.linspace(0.1, 0.3, 5), np.linspace(1e-4, 3e-4, 5)
    assert_per_copy(lambda x: head_state(x, l), s)
    assert_per_copy(lambda x, v: inverse_input_map(x, v, l, m, J), s, u)
    assert_per_copy(lambda x, v: unicycle_accelerations(x, v, l), s, u)
    assert_per_copy(lambda x, v: unicycle_rhs(x, v, m, J), s, u)
    assert_per_copy(linear_rhs, s[..., :4], u)


@pytest.mark.parametrize("kind", ["continuous", "discontinuous"])
@settings(max_examples=25, deadline=None)
@given(xi=batched(3, 6, 4), gamma=batched(3, 6, 2))
def test_the_law_is_batch_safe(kind: str, xi: np.ndarray, gamma: np.ndarray) -> None:
    """The defect this contract fixes: the law on (3, 6, 4) took ``s[:, 0]`` on the robot axis."""
    law = law_of(kind, np.random.default_rng(1))
    assert_per_copy(law.switching, xi)
    assert_per_copy(law, xi, gamma)
    # one robot's row is the same as its row of the team
    for i in range(6):
        np.testing.assert_array_equal(law(xi, gamma)[:, i], law(xi[:, i], gamma[:, i]))


@pytest.mark.parametrize("sparse", [False, True])
@settings(max_examples=25, deadline=None)
@given(z=batched(4, 7, 4), x_E=batched(4, 2, 4), seed=st.integers(0, 2**16))
def test_local_errors_are_batch_safe(sparse: bool, z: np.ndarray, x_E: np.ndarray, seed: int) -> None:
    rng = np.random.default_rng(seed)
    W = rng.uniform(0, 1, (7, 7)) * (rng.uniform(size=(7, 7)) < 0.4)
    np.fill_diagonal(W, 0)
    L2 = -rng.uniform(0, 1, (7, 2)) * (rng.uniform(size=(7, 2)) < 0.5)
    L1 = np.diag(W.sum(1) - L2.sum(1)) - W
    A1, A2 = (scipy.sparse.csr_array(L1), scipy.sparse.csr_array(L2)) if sparse else (L1, L2)
    whole = local_errors(A1, A2, z, x_E)
    for b in range(4):
        np.testing.assert_allclose(whole[b], local_errors(A1, A2, z[b], x_E[b]), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(whole[b], L1 @ z[b] + L2 @ x_E[b], rtol=1e-12, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(zs=batched(3, 4), zn=batched(3, 2, 4), xt=batched(3, 1, 4))
def test_local_error_is_batch_safe(zs: np.ndarray, zn: np.ndarray, xt: np.ndarray) -> None:
    w, wt = np.array([0.5, -0.25]), np.array([2.0])
    assert_per_copy(lambda a, b, c: local_error(a, b, w, c, wt), zs, zn, xt)


@pytest.mark.parametrize("limited", [False, True])
def test_plants_and_actuator_are_batch_safe(limited: bool) -> None:
    """Stepping B copies at once equals stepping each; saturation is per copy."""
    rng = np.random.default_rng(7)
    rob = robots(4, max_force=0.05, max_torque=2e-4, max_speed=0.2) if limited else robots(4)
    s = np.zeros((3, 4, 5))
    s[..., :3] = rng.uniform(-1, 1, (3, 4, 3))
    s[..., 3:] = rng.uniform(-0.1, 0.1, (3, 4, 2))
    u = rng.normal(scale=[[[0.01]], [[1.0]], [[3.0]]], size=(3, 4, 2))  # copy 0 stays inside the limits
    for plant in (Unicycle(rob), DoubleIntegrator(rob)):
        state = plant.initial_state(s[..., :3]) if isinstance(plant, DoubleIntegrator) else s
        act = plant.actuator()
        whole, sat = plant.step(state, u, 0.01, act)
        assert sat.shape == (3,)
        for b in range(3):
            one, sat_b = plant.step(state[b], u[b], 0.01, act)
            np.testing.assert_array_equal(whole[b], one)
            assert bool(sat[b]) == bool(sat_b)
        if limited and isinstance(plant, Unicycle):
            assert list(sat) == [False, True, True]
    _, hit = HeadPointActuator(rob)(s, u)
    assert_per_copy(lambda x, v: HeadPointActuator(rob)(x, v)[0], s, u)
    assert hit.shape == (3,)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**20), B=st.integers(1, 3))
def test_robot_step_equals_team_step_row_by_row(seed: int, B: int) -> None:
    """The agent's composition (own state, formation and the messages it hears)
    gives the same xi_i and u_i as the simulator's team composition, on random
    signed graphs, for every robot and every copy."""
    rng = np.random.default_rng(seed)
    M, T = int(rng.integers(2, 8)), int(rng.integers(1, 3))
    W = rng.uniform(-1, 1, (M, M)) * (rng.uniform(size=(M, M)) < 0.5)
    np.fill_diagonal(W, 0)
    WT = rng.uniform(0, 2, (M, T)) * (rng.uniform(size=(M, T)) < 0.5)
    L1 = np.diag(W.sum(1) + WT.sum(1)) - W
    L2 = -WT
    x_F, h = rng.normal(size=(B, M, 4)), rng.normal(size=(M, 4))
    gamma, x_E = rng.normal(size=(M, 2)), rng.normal(size=(B, T, 4))
    law = law_of("continuous", rng)
    xi, u = team_step(law, L1, L2, x_F, h, gamma, x_E)
    z = formation_state(x_F, h)  # what every robot publishes
    for i in range(M):
        nb, tg = np.flatnonzero(W[i]), np.flatnonzero(WT[i])
        xi_i, u_i = robot_step(law, x_F[:, i], h[i], gamma[i], z[:, nb], W[i, nb], x_E[:, tg], WT[i, tg])
        np.testing.assert_allclose(xi_i, xi[:, i], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(u_i, u[:, i], rtol=1e-12, atol=1e-12)
