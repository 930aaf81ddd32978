"""Robot model: the linearised head-point dynamics and the unicycle it comes from.

Conventions (gcc-math.md section 2): SI units, radians.  The linear state of a
robot is its head point ``[hx, hx', hy, hy']`` (shape ``(..., 4)``); a unicycle
state is ``[px, py, th, v, w]`` (``(..., 5)``).  Every function here works on the
last axis and treats all leading axes (robots, batch copies) alike, so
``f(X)[b] == f(X[b])``.

The paper prints ``B`` as 2 x 2 and the second row of the inverse input map with
the wrong sign on ``v w cos th``; both are corrected here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._arrays import Array

#: Per-robot drift, eq. (6): two decoupled double integrators, state [hx, hx', hy, hy'].
A: Array = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
A.flags.writeable = False
#: Input matrix, 4 x 2 (the paper prints a 2 x 2 matrix).
B: Array = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
B.flags.writeable = False
#: Left annihilator of B (``BBAR @ B == 0``): picks the position entries.
BBAR: Array = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
BBAR.flags.writeable = False
#: Left inverse of B, ``(B'B)^-1 B'``: picks the velocity entries.  Used in gamma.
BTILDE: Array = np.asarray(np.linalg.solve(B.T @ B, B.T), dtype=float)
BTILDE.flags.writeable = False


@dataclass(frozen=True)
class Robots:
    """Per-follower physical parameters, each an (M,) array; limits are +inf when off.

    Attributes
    ----------
    radius : (M,) ndarray
        Body radius (m).
    head_offset : (M,) ndarray
        Distance ``l`` of the controlled head point ahead of the centre (m).
    mass : (M,) ndarray
        Mass (kg).
    inertia : (M,) ndarray
        Moment of inertia about the vertical axis (kg m^2).
    max_speed, max_angular_speed : (M,) ndarray
        Saturation of ``v`` (m/s) and ``w`` (rad/s).
    max_force, max_torque : (M,) ndarray
        Saturation of the force (N) and torque (N m).
    """

    radius: Array
    head_offset: Array
    mass: Array
    inertia: Array
    max_speed: Array
    max_angular_speed: Array
    max_force: Array
    max_torque: Array


POS = (0, 2)  #: indices of the position entries of a linear state
VEL = (1, 3)  #: indices of the velocity entries


def wrap_angle(theta: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Wrap angles to ``[-pi, pi)``; the one helper used everywhere.

    Parameters
    ----------
    theta : float or ndarray
        Angles (rad), any shape.

    Returns
    -------
    ndarray
        The same angles in ``[-pi, pi)``, same shape.

    Examples
    --------
    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
    """
    return (np.asarray(theta, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def head_state(pose_vel: Array, head_offset: Array | float) -> Array:
    """Linear head-point state of unicycles (eq. 5 and its derivative).

    Parameters
    ----------
    pose_vel : (..., 5) ndarray
        Unicycle states ``[px, py, th, v, w]`` (m, m, rad, m/s, rad/s).
    head_offset : float or ndarray
        ``l`` (m), a scalar or broadcastable to ``pose_vel.shape[:-1]`` (e.g. (M,)).

    Returns
    -------
    (..., 4) ndarray
        ``[hx, hx', hy, hy']``.

    Examples
    --------
    >>> head_state(np.array([0.0, 0.0, np.pi / 2, 1.0, 0.0]), 0.1).round(12)
    array([0. , 0. , 0.1, 1. ])
    """
    s = np.asarray(pose_vel, dtype=float)
    px, py, th, v, w = s[..., 0], s[..., 1], s[..., 2], s[..., 3], s[..., 4]
    c, sn = np.cos(th), np.sin(th)
    l = np.asarray(head_offset, dtype=float)
    return np.stack([px + l * c, v * c - l * w * sn, py + l * sn, v * sn + l * w * c], axis=-1)


def inverse_input_map(
    pose_vel: Array,
    u: Array,
    head_offset: Array | float,
    mass: Array | float,
    inertia: Array | float,
) -> Array:
    """Force and torque that make the head point accelerate by ``u``.

    The corrected eq. (6) map (gcc-math.md section 2)::

        [cos/m  -l sin/J] [f  ]   [u_x + v w sin + l w^2 cos]
        [sin/m   l cos/J] [tau] = [u_y - v w cos + l w^2 sin]

    Parameters
    ----------
    pose_vel : (..., 5) ndarray
        Unicycle states ``[px, py, th, v, w]``.
    u : (..., 2) ndarray
        Head-point accelerations (m/s^2).
    head_offset, mass, inertia : float or ndarray
        ``l`` (m), ``m`` (kg), ``J`` (kg m^2): scalars or broadcast against the
        leading axes.

    Returns
    -------
    (..., 2) ndarray
        ``[f, tau]`` (N, N m).
    """
    acc = unicycle_accelerations(pose_vel, u, head_offset)
    return np.stack(
        [np.asarray(mass, dtype=float) * acc[..., 0], np.asarray(inertia, dtype=float) * acc[..., 1]],
        axis=-1,
    )


def unicycle_accelerations(pose_vel: Array, u: Array, head_offset: Array | float) -> Array:
    """The ``[v', w']`` that realise head-point acceleration ``u``.

    ``v' = u_x cos th + u_y sin th + l w^2``, ``w' = (u_y cos th - u_x sin th - v w) / l``:
    the inverse input map with mass and inertia divided out.

    Parameters
    ----------
    pose_vel : (..., 5) ndarray
        Unicycle states ``[px, py, th, v, w]``.
    u : (..., 2) ndarray
        Head-point accelerations (m/s^2).
    head_offset : float or ndarray
        ``l`` (m), broadcast against the leading axes.

    Returns
    -------
    (..., 2) ndarray
        ``[v', w']`` (m/s^2, rad/s^2).
    """
    s = np.asarray(pose_vel, dtype=float)
    th, v, w = s[..., 2], s[..., 3], s[..., 4]
    c, sn = np.cos(th), np.sin(th)
    l = np.asarray(head_offset, dtype=float)
    ux, uy = u[..., 0], u[..., 1]
    return np.stack([ux * c + uy * sn + l * w * w, (uy * c - ux * sn - v * w) / l], axis=-1)


def unicycle_rhs(pose_vel: Array, force_torque: Array, mass: Array | float, inertia: Array | float) -> Array:
    """Time derivative of the unicycle state, eq. (4).

    Parameters
    ----------
    pose_vel : (..., 5) ndarray
        Unicycle states ``[px, py, th, v, w]``.
    force_torque : (..., 2) ndarray
        ``[f, tau]`` (N, N m).
    mass, inertia : float or ndarray
        Broadcast against the leading axes.

    Returns
    -------
    (..., 5) ndarray
        ``[px', py', th', v', w']``.
    """
    s = np.asarray(pose_vel, dtype=float)
    th, v, w = s[..., 2], s[..., 3], s[..., 4]
    return np.stack(
        [
            v * np.cos(th),
            v * np.sin(th),
            w,
            force_torque[..., 0] / np.asarray(mass, dtype=float),
            force_torque[..., 1] / np.asarray(inertia, dtype=float),
        ],
        axis=-1,
    )


def linear_rhs(x: Array, u: Array) -> Array:
    """The linear head-point dynamics ``x' = A x + B u``.

    Parameters
    ----------
    x : (..., 4) ndarray
        Head-point states ``[hx, hx', hy, hy']``.
    u : (..., 2) ndarray
        Head-point accelerations.

    Returns
    -------
    (..., 4) ndarray
        ``x'``.
    """
    out = np.empty_like(x)
    out[..., 0] = x[..., 1]
    out[..., 1] = u[..., 0]
    out[..., 2] = x[..., 3]
    out[..., 3] = u[..., 1]
    return out
