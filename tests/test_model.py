"""Robot model: the linear head-point model and the corrected inverse input map
(gcc-math.md section 2).  Everything is checked against closed forms, finite
differences of the head point along the unicycle flow, or numpy.linalg.solve."""

from __future__ import annotations

import numpy as np
import pytest

from corral.model import (
    BBAR,
    BTILDE,
    POS,
    VEL,
    A,
    B,
    head_state,
    inverse_input_map,
    linear_rhs,
    unicycle_accelerations,
    unicycle_rhs,
    wrap_angle,
)


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 5) unicycle states with non-trivial heading, speed and turn rate."""
    return np.column_stack(
        [
            rng.uniform(-2, 2, n),
            rng.uniform(-2, 2, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-1, 1, n),
            rng.uniform(-2, 2, n),
        ]
    )


def head_accel_fd(s: np.ndarray, sdot: np.ndarray, l: np.ndarray | float, eps: float = 1e-6) -> np.ndarray:
    """Head-point acceleration [hx'', hy''] as the derivative of head_state's velocity
    entries along the unicycle vector field (central difference, O(eps^2))."""
    hp = head_state(s + eps * sdot, l)
    hm = head_state(s - eps * sdot, l)
    return (hp[:, list(VEL)] - hm[:, list(VEL)]) / (2 * eps)


def head_accel_analytic(s: np.ndarray, sdot: np.ndarray, l: np.ndarray | float) -> np.ndarray:
    """Second derivative of eq. (5), by hand."""
    th, v, w = s[:, 2], s[:, 3], s[:, 4]
    dv, dw = sdot[:, 3], sdot[:, 4]
    c, sn = np.cos(th), np.sin(th)
    ax = dv * c - v * w * sn - l * dw * sn - l * w * w * c
    ay = dv * sn + v * w * c + l * dw * c - l * w * w * sn
    return np.column_stack([ax, ay])


def map_matrix(th: np.ndarray, l: np.ndarray, m: np.ndarray, J: np.ndarray) -> np.ndarray:
    """(n, 2, 2) matrix of the inverse input map, gcc-math.md section 2."""
    c, s = np.cos(th), np.sin(th)
    return np.stack([np.stack([c / m, -l * s / J], -1), np.stack([s / m, l * c / J], -1)], -2)


# --------------------------------------------------------------------------- A, B, BBAR, BTILDE


def test_A_is_two_double_integrators() -> None:
    assert A.shape == (4, 4)
    x = np.array([1.0, 2.0, 3.0, 4.0])  # [hx, hx', hy, hy']
    np.testing.assert_array_equal(A @ x, [2.0, 0.0, 4.0, 0.0])
    # nilpotent of index 2 per axis: A^2 = 0
    np.testing.assert_array_equal(A @ A, np.zeros((4, 4)))


def test_typo_B_is_4x2() -> None:
    """The paper prints B as the 2 x 2 matrix [[1, 0], [0, 0]]; with the 4-entry state
    [hx, hx', hy, hy'] the input enters the two velocity rows, so B is 4 x 2."""
    assert B.shape == (4, 2)
    u = np.array([5.0, -7.0])
    np.testing.assert_array_equal(B @ u, [0.0, 5.0, 0.0, -7.0])
    assert np.linalg.matrix_rank(B) == 2  # full column rank
    # (A, B) controllable: [B, AB] has rank 4
    assert np.linalg.matrix_rank(np.hstack([B, A @ B])) == 4
    # each input drives one axis as a double integrator: x'' = u
    x, u = np.array([1.0, 2.0, 3.0, 4.0]), np.array([5.0, -7.0])
    np.testing.assert_array_equal(A @ (A @ x + B @ u), [5.0, 0.0, -7.0, 0.0])


def test_bbar_annihilates_b() -> None:
    assert BBAR.shape == (2, 4)
    np.testing.assert_array_equal(BBAR @ B, np.zeros((2, 2)))
    assert np.linalg.matrix_rank(BBAR) == 2  # a basis of the left null space
    # it picks the position entries
    x = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(BBAR @ x, x[list(POS)])


def test_btilde_is_left_inverse() -> None:
    expected = np.linalg.inv(B.T @ B) @ B.T
    np.testing.assert_allclose(BTILDE, expected, atol=1e-15)
    np.testing.assert_allclose(BTILDE @ B, np.eye(2), atol=1e-15)
    x = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(BTILDE @ x, x[list(VEL)])


def test_model_matrices_are_read_only() -> None:
    for m in (A, B, BBAR, BTILDE):
        with pytest.raises(ValueError):
            m[0, 0] = 1.0


def test_linear_rhs_matches_matrices(rng: np.random.Generator) -> None:
    x = rng.normal(size=(7, 4))
    u = rng.normal(size=(7, 2))
    np.testing.assert_allclose(linear_rhs(x, u), x @ A.T + u @ B.T, atol=1e-14)


def test_wrap_angle() -> None:
    th = np.array([0.0, np.pi, -np.pi, 3 * np.pi, 7.0, -7.0])
    w = wrap_angle(th)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(th), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(th), atol=1e-12)


# --------------------------------------------------------------------------- head point


def test_head_state_velocity_is_time_derivative_of_position(rng: np.random.Generator) -> None:
    s = random_states(rng, 20)
    l = rng.uniform(0.01, 0.5, 20)
    sdot = unicycle_rhs(s, rng.normal(size=(20, 2)), 1.0, 1.0)
    eps = 1e-6
    hp, hm = head_state(s + eps * sdot, l), head_state(s - eps * sdot, l)
    dpos = (hp[:, list(POS)] - hm[:, list(POS)]) / (2 * eps)
    np.testing.assert_allclose(head_state(s, l)[:, list(VEL)], dpos, atol=1e-7)
    # eq. (5): the head is l ahead of the centre
    h = head_state(s, l)
    np.testing.assert_allclose(np.hypot(h[:, 0] - s[:, 0], h[:, 2] - s[:, 1]), l, atol=1e-12)


# --------------------------------------------------------------------------- inverse input map


def test_inverse_map_gives_head_acceleration_u(rng: np.random.Generator) -> None:
    """Corrected eq. (6): f, tau from the map make the head point accelerate by u,
    i.e. x' = A x + B u exactly, with per-robot l, m, J."""
    n = 50
    s = random_states(rng, n)
    u = rng.normal(size=(n, 2))
    l, m, J = rng.uniform(0.01, 0.5, n), rng.uniform(0.1, 3, n), rng.uniform(1e-4, 1e-1, n)
    ft = inverse_input_map(s, u, l, m, J)
    sdot = unicycle_rhs(s, ft, m, J)
    np.testing.assert_allclose(head_accel_fd(s, sdot, l), u, atol=1e-6)
    np.testing.assert_allclose(head_accel_analytic(s, sdot, l), u, atol=1e-10)
    # the whole linear state derivative
    eps = 1e-6
    xdot = (head_state(s + eps * sdot, l) - head_state(s - eps * sdot, l)) / (2 * eps)
    np.testing.assert_allclose(xdot, linear_rhs(head_state(s, l), u), atol=1e-6)


def test_typo_inverse_map_sign(rng: np.random.Generator) -> None:
    """The paper prints the second entry of the right-hand side as
    u_y + v w cos th; it must be u_y - v w cos th.  With the corrected sign the head
    point accelerates by u; with the printed one it is off by 2 v w cos th in y."""
    n = 40
    s = random_states(rng, n)
    s[:, 3] = rng.uniform(0.2, 1.0, n) * rng.choice([-1, 1], n)  # v away from 0
    s[:, 4] = rng.uniform(0.5, 2.0, n) * rng.choice([-1, 1], n)  # w away from 0
    s[:, 2] = rng.uniform(-1.0, 1.0, n)  # cos th away from 0
    u = rng.normal(size=(n, 2))
    l, m, J = 0.03, 0.2, 1.6e-4
    th, v, w = s[:, 2], s[:, 3], s[:, 4]
    c, sn = np.cos(th), np.sin(th)
    mat = map_matrix(th, np.full(n, l), np.full(n, m), np.full(n, J))

    # corrected right-hand side, solved independently of the library
    rhs_ok = np.column_stack([u[:, 0] + v * w * sn + l * w * w * c, u[:, 1] - v * w * c + l * w * w * sn])
    ft_ok = np.linalg.solve(mat, rhs_ok[..., None])[..., 0]
    np.testing.assert_allclose(inverse_input_map(s, u, l, m, J), ft_ok, rtol=1e-9, atol=1e-12)
    acc_ok = head_accel_fd(s, unicycle_rhs(s, ft_ok, m, J), l)
    np.testing.assert_allclose(acc_ok, u, atol=1e-5)

    # the paper's printed sign
    rhs_paper = np.column_stack([u[:, 0] + v * w * sn + l * w * w * c, u[:, 1] + v * w * c + l * w * w * sn])
    ft_paper = np.linalg.solve(mat, rhs_paper[..., None])[..., 0]
    acc_paper = head_accel_fd(s, unicycle_rhs(s, ft_paper, m, J), l)
    err = acc_paper - u
    assert np.all(np.linalg.norm(err, axis=1) > 0.1)
    np.testing.assert_allclose(err[:, 0], 0.0, atol=1e-5)
    np.testing.assert_allclose(err[:, 1], 2 * v * w * c, rtol=1e-5, atol=1e-5)


def test_inverse_map_matrix_determinant(rng: np.random.Generator) -> None:
    """det = l/(mJ) for every heading: never zero for l > 0."""
    n = 100
    th = rng.uniform(-np.pi, np.pi, n)
    l, m, J = rng.uniform(0.01, 1, n), rng.uniform(0.1, 5, n), rng.uniform(1e-4, 1, n)
    det = np.linalg.det(map_matrix(th, l, m, J))
    np.testing.assert_allclose(det, l / (m * J), rtol=1e-10)
    assert np.all(det > 0)


def test_inverse_map_equals_linear_solve(rng: np.random.Generator) -> None:
    n = 200
    s = random_states(rng, n)
    s[:, 2] = rng.uniform(-10, 10, n)  # any heading, unwrapped
    u = rng.normal(scale=3.0, size=(n, 2))
    l, m, J = rng.uniform(0.01, 0.5, n), rng.uniform(0.1, 3, n), rng.uniform(1e-4, 1e-1, n)
    th, v, w = s[:, 2], s[:, 3], s[:, 4]
    c, sn = np.cos(th), np.sin(th)
    rhs = np.column_stack([u[:, 0] + v * w * sn + l * w * w * c, u[:, 1] - v * w * c + l * w * w * sn])
    expected = np.linalg.solve(map_matrix(th, l, m, J), rhs[..., None])[..., 0]
    got = inverse_input_map(s, u, l, m, J)
    assert got.shape == (n, 2)
    np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-10)
    # mass and inertia drop out of the accelerations
    acc = unicycle_accelerations(s, u, l)
    np.testing.assert_allclose(acc, expected / np.column_stack([m, J]), rtol=1e-8, atol=1e-10)


def test_unicycle_rhs_is_eq4(rng: np.random.Generator) -> None:
    s = random_states(rng, 5)
    ft = rng.normal(size=(5, 2))
    d = unicycle_rhs(s, ft, 2.0, 0.5)
    np.testing.assert_allclose(d[:, 0], s[:, 3] * np.cos(s[:, 2]))
    np.testing.assert_allclose(d[:, 1], s[:, 3] * np.sin(s[:, 2]))
    np.testing.assert_allclose(d[:, 2], s[:, 4])
    np.testing.assert_allclose(d[:, 3], ft[:, 0] / 2.0)
    np.testing.assert_allclose(d[:, 4], ft[:, 1] / 0.5)


def _rk4(f, s: np.ndarray, dt: float, steps: int) -> np.ndarray:
    for _ in range(steps):
        k1 = f(s)
        k2 = f(s + 0.5 * dt * k1)
        k3 = f(s + 0.5 * dt * k2)
        k4 = f(s + dt * k3)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def test_unicycle_head_follows_double_integrator() -> None:
    """Closed loop with the corrected map: under constant u the head point follows
    x(t) = x0 + v0 t + u t^2 / 2 exactly; the paper's sign drifts away."""
    l, m, J = 0.2, 0.5, 0.01
    s0 = np.array([[0.0, 0.0, 0.3, 0.2, 0.5], [1.0, -1.0, -2.0, -0.1, -0.3]])
    u = np.array([[0.3, -0.2], [-0.1, 0.25]])
    T, steps = 2.0, 2000

    def flow(s: np.ndarray) -> np.ndarray:
        return unicycle_rhs(s, inverse_input_map(s, u, l, m, J), m, J)

    h0 = head_state(s0, l)
    sT = _rk4(flow, s0, T / steps, steps)
    hT = head_state(sT, l)
    expect_pos = h0[:, list(POS)] + h0[:, list(VEL)] * T + 0.5 * u * T * T
    expect_vel = h0[:, list(VEL)] + u * T
    np.testing.assert_allclose(hT[:, list(POS)], expect_pos, atol=1e-8)
    np.testing.assert_allclose(hT[:, list(VEL)], expect_vel, atol=1e-8)

    def paper_flow(s: np.ndarray) -> np.ndarray:
        th, v, w = s[:, 2], s[:, 3], s[:, 4]
        c, sn = np.cos(th), np.sin(th)
        rhs = np.column_stack([u[:, 0] + v * w * sn + l * w * w * c, u[:, 1] + v * w * c + l * w * w * sn])
        mat = map_matrix(th, np.full(len(s), l), np.full(len(s), m), np.full(len(s), J))
        return unicycle_rhs(s, np.linalg.solve(mat, rhs[..., None])[..., 0], m, J)

    hP = head_state(_rk4(paper_flow, s0, T / steps, steps), l)
    assert np.abs(hP[:, list(POS)] - expect_pos).max() > 1e-2
