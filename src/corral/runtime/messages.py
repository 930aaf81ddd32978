"""What the processes of a distributed run send each other, and how it is checked.

Three kinds of message, each stamped with the time its content was measured
(``stamp``, s, on the run's clock) and a per-sender sequence number:

- :class:`StateMsg`: an agent's published state for its out-neighbours: its
  ``z_i = x_i - h_i(t)`` (the law's eq. 11 input, :meth:`corral.view.RobotController.publish`),
  its head-point state, and whether its safety QP was relaxed;
- :class:`PoseMsg`: the tracker's pose of a robot or target (what a camera
  system publishes; ROS 2 ``geometry_msgs/msg/PoseStamped`` on ``rt/<robot>/pose``),
  with the velocity the tracker estimates;
- :class:`CommandMsg`: an agent's command to its robot: the head-point
  acceleration and the velocity command it integrates into (ROS 2
  ``geometry_msgs/msg/Twist`` on ``rt/<robot>/cmd_vel``).

:func:`valid` is the one check every receiver applies: a message with a
non-finite number, a wrong size or an unknown sender is dropped and counted,
never raised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._arrays import Array


@dataclass(frozen=True)
class StateMsg:
    """An agent's state, for its out-neighbours.

    Attributes
    ----------
    sender : str
        The follower's id.
    seq : int
        Its sequence number (increasing).
    stamp : float
        When the state was measured (s).
    z : (4,) ndarray
        ``x_i - h_i(stamp)``.
    head : (4,) ndarray
        The head-point state ``[x, vx, y, vy]`` (for neighbours' safety filters).
    relaxed : bool
        Its safety QP was relaxed at its last control step.
    """

    sender: str
    seq: int
    stamp: float
    z: Array
    head: Array
    relaxed: bool = False


@dataclass(frozen=True)
class PoseMsg:
    """A tracked pose.

    Attributes
    ----------
    sender : str
        The robot's or target's id.
    seq : int
        The tracker's sequence number.
    stamp : float
        When the pose was measured (s).
    pose : (3,) ndarray
        ``[x, y, theta]`` of the centre.
    velocity : (3,) ndarray
        ``[vx, vy, omega]``, the tracker's estimate.
    """

    sender: str
    seq: int
    stamp: float
    pose: Array
    velocity: Array


@dataclass(frozen=True)
class CommandMsg:
    """An agent's command to its robot.

    Attributes
    ----------
    sender : str
        The follower's id.
    seq : int
        The agent's sequence number.
    stamp : float
        The control instant it was computed for (s).
    accel : (2,) ndarray
        The head-point acceleration (m/s^2).
    twist : (2,) ndarray
        ``[v, omega]``: the velocity command it integrates into (m/s, rad/s).
    stop : bool
        A stop command (stale neighbours past ``stop_after``).
    """

    sender: str
    seq: int
    stamp: float
    accel: Array
    twist: Array
    stop: bool = False


Message = StateMsg | PoseMsg | CommandMsg


def _finite(*arrays: Array) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(a, dtype=float)))) for a in arrays)


def valid(msg: object, senders: frozenset[str] | None = None) -> bool:
    """Whether a received message may be used: the right sizes, every number finite, a known sender.

    Parameters
    ----------
    msg : object
        What was decoded.
    senders : frozenset of str, optional
        The senders this receiver listens to (None: any).

    Returns
    -------
    bool
    """
    if senders is not None and getattr(msg, "sender", None) not in senders:
        return False
    if not math.isfinite(float(getattr(msg, "stamp", math.nan))):
        return False
    if isinstance(msg, StateMsg):
        return np.shape(msg.z) == (4,) and np.shape(msg.head) == (4,) and _finite(msg.z, msg.head)
    if isinstance(msg, PoseMsg):
        return np.shape(msg.pose) == (3,) and np.shape(msg.velocity) == (3,) and _finite(msg.pose, msg.velocity)
    if isinstance(msg, CommandMsg):
        return np.shape(msg.accel) == (2,) and np.shape(msg.twist) == (2,) and _finite(msg.accel, msg.twist)
    return False
