r"""The bytes on the wire: corral's messages and the ROS 2 types, all in CDR packed with :mod:`struct`.

Every payload is OMG CDR (XCDR1, little-endian, the representation ROS 2 uses):
the encapsulation header ``b"\x00\x01\x00\x00"``, then the fields, each
aligned to its own size counted from the end of the header; a string is a
``uint32`` length (its bytes and the terminating NUL) then the bytes.  A DDS
writer pads a sample to a multiple of 4 bytes, so a decoder accepts up to 3
trailing zero bytes and nothing else.

Two families of types:

- corral's own, the full messages of :mod:`~corral.runtime.messages`, as the
  ROS 2 ``.msg`` types a ROS node could also read (``corral_msgs/msg/State``,
  ``Pose``, ``Command``; DDS type names ``corral_msgs::msg::dds_::State_``,
  ...): ``string sender, int64 seq, float64 stamp``, the arrays as fixed
  ``float64[n]``, the flag a ``bool``.  :func:`encode` and :func:`decode` (by the
  topic's kind, :func:`topic_kind`) are the pair every transport uses for them;
- the ROS 2 types a ROS node publishes and subscribes without a bridge:
  ``geometry_msgs/msg/PoseStamped`` (:func:`encode_pose_stamped`,
  :func:`decode_pose_stamped`: the pose of a :class:`~corral.runtime.messages.PoseMsg`
  with ``frame_id`` ``"world"``, yaw as a quaternion about z) and
  ``geometry_msgs/msg/Twist`` (:func:`encode_twist`, :func:`decode_twist`:
  ``linear.x = v``, ``angular.z = omega`` of a command's ``twist``; with
  ``holonomic`` ``linear.x, linear.y = vx, vy``).  They carry less than corral's
  types (no velocity estimate, no sequence number, no acceleration, no stop
  flag); :func:`pose_from_ros` and :func:`command_from_twist` make corral
  messages of them, the velocity estimated from the previous pose.

Stamps: corral's own types carry the run's time (``t = time.time() - start``,
:class:`~corral.runtime.live.Clock`), as every corral process keeps it; a ROS 2
header carries absolute time (seconds since the Unix epoch, ROS 2's system
clock).  The ROS encoders and decoders take that ``epoch`` (the run's
``start``): :func:`encode_pose_stamped` writes ``epoch + t``,
:func:`decode_pose_stamped` gives ``stamp - epoch``, each computed from whole
and fractional seconds apart so that a stamp near ``2**31`` s keeps its
nanoseconds (a float of ``sec + nanosec`` alone keeps about 0.2 microseconds).

A decoder returns None for bytes that are not a message of its type (a wrong
length, a bad header, a string without its NUL or not UTF-8, a bool neither 0
nor 1); it never raises.  It does not judge the numbers: a non-finite one
decodes and :func:`~corral.runtime.messages.valid` drops it.  :func:`receive`
is what a transport does with the bytes of one sample: decode, check (the
sender must be the robot whose topic it came on), count.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from .messages import CommandMsg, Message, PoseMsg, StateMsg, valid

_log = logging.getLogger(__name__)

#: The CDR encapsulation header of every payload: XCDR1 (plain CDR), little-endian, no options.
HEADER = b"\x00\x01\x00\x00"

#: The kind of a topic, the last part of its name (``transport.state_topic`` and the others).
Kind = Literal["state", "pose", "cmd_vel"]
KINDS: tuple[Kind, ...] = ("state", "pose", "cmd_vel")

#: The DDS type names, by what they carry.
TYPENAMES = {
    "state": "corral_msgs::msg::dds_::State_",
    "pose": "corral_msgs::msg::dds_::Pose_",
    "cmd_vel": "corral_msgs::msg::dds_::Command_",
    "pose_stamped": "geometry_msgs::msg::dds_::PoseStamped_",
    "twist": "geometry_msgs::msg::dds_::Twist_",
}

_U32 = struct.Struct("<I")
# after the sender string (padded to 8): seq, stamp and the numbers, all 8-aligned, the flag last
_STATE = struct.Struct("<qd4d4d?")
_POSE = struct.Struct("<qd3d3d")
_COMMAND = struct.Struct("<qd2d2d?")
_BODY = {"state": _STATE, "pose": _POSE, "cmd_vel": _COMMAND}
_SEQ_STAMP = struct.Struct("<qd")
_FLAG = (b"\x00", b"\x01")
_TIME = struct.Struct("<iI")
_SEVEN = struct.Struct("<7d")
_TWIST = struct.Struct("<6d")
_PADS = tuple(b"\x00" * k for k in range(8))
_INT32 = 2**31


def topic_kind(topic: str) -> Kind:
    """The kind of a topic, from the last part of its name.

    Parameters
    ----------
    topic : str
        ``"<prefix>/<robot>/state"``, ``"<robot>/pose"`` or ``"<robot>/cmd_vel"``.

    Returns
    -------
    {"state", "pose", "cmd_vel"}

    Raises
    ------
    ValueError
        For a name of none of these forms.
    """
    parts = topic.split("/")
    if len(parts) < 2 or parts[-1] not in KINDS or not all(parts):
        raise ValueError(f"{topic!r} is not a corral topic (<prefix>/<robot>/state, <robot>/pose or <robot>/cmd_vel)")
    return parts[-1]


def topic_robot(topic: str) -> str:
    """The robot whose topic it is (the part before its kind); see :func:`topic_kind`."""
    topic_kind(topic)
    return topic.split("/")[-2]


def _kind_of(msg: Message) -> Kind:
    if isinstance(msg, StateMsg):
        return "state"
    if isinstance(msg, PoseMsg):
        return "pose"
    if isinstance(msg, CommandMsg):
        return "cmd_vel"
    raise TypeError(f"not a corral message: {type(msg).__name__}")


def _string(s: str, at: int) -> bytes:
    """A CDR string at body offset ``at`` (4-aligned), padded so the next field is 8-aligned."""
    raw = s.encode() + b"\x00"
    end = at + 4 + len(raw)
    return _U32.pack(len(raw)) + raw + _PADS[-end % 8]


def _f8(a: object, n: int, name: str) -> bytes:
    """``n`` numbers as little-endian float64 bytes."""
    x = np.asarray(a, dtype="<f8")
    if x.shape != (n,):
        raise ValueError(f"{name} must have {n} numbers, got shape {x.shape}")
    return x.tobytes()


def encode(msg: Message) -> bytes:
    """The CDR bytes of a corral message (its ``corral_msgs`` type).

    Parameters
    ----------
    msg : StateMsg, PoseMsg or CommandMsg

    Returns
    -------
    bytes
        The header, ``sender``, ``seq``, ``stamp``, the arrays, the flag.

    Raises
    ------
    TypeError
        For anything else.
    ValueError
        For arrays of the wrong size (non-finite numbers are encoded as they are).
    """
    _kind_of(msg)
    head = HEADER + _string(msg.sender, 0) + _SEQ_STAMP.pack(msg.seq, msg.stamp)
    if isinstance(msg, StateMsg):
        return head + _f8(msg.z, 4, "z") + _f8(msg.head, 4, "head") + _FLAG[bool(msg.relaxed)]
    if isinstance(msg, PoseMsg):
        return head + _f8(msg.pose, 3, "pose") + _f8(msg.velocity, 3, "velocity")
    return head + _f8(msg.accel, 2, "accel") + _f8(msg.twist, 2, "twist") + _FLAG[bool(msg.stop)]


def _read_string(data: bytes, at: int) -> tuple[str, int] | None:
    """The string at payload offset ``at`` and the offset after it, or None."""
    if len(data) < at + 4:
        return None
    (n,) = _U32.unpack_from(data, at)
    end = at + 4 + n
    if n == 0 or end > len(data) or data[end - 1] != 0:
        return None
    try:
        return data[at + 4 : end - 1].decode(), end
    except UnicodeDecodeError:
        return None


def _tail_ok(data: bytes, end: int) -> bool:
    """The payload ends at ``end``, or after at most 3 zero bytes of padding."""
    extra = len(data) - end
    return 0 <= extra <= 3 and data[end:] == _PADS[extra]


def decode(kind: str, data: bytes) -> Message | None:
    """The corral message in CDR bytes, or None when they are not one.

    Parameters
    ----------
    kind : {"state", "pose", "cmd_vel"}
        What the topic carries (:func:`topic_kind`).
    data : bytes
        The payload, header included.

    Returns
    -------
    StateMsg, PoseMsg, CommandMsg or None
        None for a wrong length, a bad header, a bad string or flag; its arrays
        are read-only views of ``data``.
    """
    body = _BODY.get(kind)
    if body is None:
        return None
    if type(data) is not bytes:
        data = bytes(data)
    if data[:4] != HEADER:
        return None
    s = _read_string(data, 4)
    if s is None:
        return None
    sender, at = s
    at += -(at - 4) % 8
    end = at + body.size
    if not _tail_ok(data, end):
        return None
    seq, stamp = _SEQ_STAMP.unpack_from(data, at)
    f = at + 16
    if kind == "state":
        flag = data[end - 1]
        if flag > 1:
            return None
        z = np.frombuffer(data, "<f8", 4, f)
        return StateMsg(sender, seq, stamp, z, np.frombuffer(data, "<f8", 4, f + 32), bool(flag))
    if kind == "pose":
        return PoseMsg(sender, seq, stamp, np.frombuffer(data, "<f8", 3, f), np.frombuffer(data, "<f8", 3, f + 24))
    flag = data[end - 1]
    if flag > 1:
        return None
    return CommandMsg(
        sender, seq, stamp, np.frombuffer(data, "<f8", 2, f), np.frombuffer(data, "<f8", 2, f + 16), bool(flag)
    )


# ---------------------------------------------------------------------- the ROS 2 types


class RosPose(NamedTuple):
    """The content of a ``geometry_msgs/msg/PoseStamped`` (``stamp`` in seconds after the decoder's epoch)."""

    stamp: float
    frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]


def ros_time(stamp: float, epoch: float = 0.0) -> tuple[int, int]:
    """``builtin_interfaces/Time`` of the time ``epoch + stamp`` (s): ``(sec, nanosec)``, ``0 <= nanosec < 10**9``.

    Parameters
    ----------
    stamp : float
        A run time (s), or an absolute time with ``epoch = 0``.
    epoch : float
        The run's start (Unix seconds); its whole seconds are added apart, exactly.

    Returns
    -------
    (int, int)

    Raises
    ------
    ValueError
        For a non-finite time or one outside int32 seconds.

    Examples
    --------
    >>> ros_time(0.25, epoch=1_800_000_000.5)
    (1800000000, 750000000)
    """
    if not (math.isfinite(stamp) and math.isfinite(epoch)):
        raise ValueError(f"a ROS 2 time must be finite, got {stamp} after epoch {epoch}")
    whole = math.floor(epoch)
    rest = (epoch - whole) + stamp
    sec = math.floor(rest)
    ns = round((rest - sec) * 1e9)
    if ns >= 1_000_000_000:
        sec, ns = sec + 1, ns - 1_000_000_000
    sec += whole
    if not -_INT32 <= sec < _INT32:
        raise ValueError(f"a ROS 2 time must fit int32 seconds, got {stamp} after epoch {epoch}")
    return sec, ns


def from_ros_time(sec: int, nanosec: int, epoch: float = 0.0) -> float:
    """The run time (s) of the ROS 2 time ``(sec, nanosec)``: that time less ``epoch``.

    The inverse of :func:`ros_time` (to a nanosecond, for a run time whose
    float holds one).

    Examples
    --------
    >>> from_ros_time(1800000000, 750000000, epoch=1_800_000_000.5)
    0.25
    """
    whole = math.floor(epoch)
    return (sec - whole) + (nanosec * 1e-9 - (epoch - whole))


def encode_pose_stamped(msg: PoseMsg, frame_id: str = "world", epoch: float = 0.0) -> bytes:
    """The CDR bytes of a ``geometry_msgs/msg/PoseStamped`` of a tracked pose.

    Parameters
    ----------
    msg : PoseMsg
        Its stamp (run time) plus ``epoch`` goes in the header, ``[x, y, theta]``
        in the pose (``z = 0``, the quaternion of a rotation by ``theta`` about z).
    frame_id : str
        The header's frame.
    epoch : float
        The run's start (Unix seconds): the header is absolute time, as ROS 2 stamps are.

    Returns
    -------
    bytes

    Raises
    ------
    ValueError
        For a stamp that a ROS 2 time cannot hold (:func:`ros_time`) or a pose
        of the wrong size.
    """
    sec, ns = ros_time(float(msg.stamp), epoch)
    x, y, th = struct.unpack("<3d", _f8(msg.pose, 3, "pose"))
    return (
        HEADER
        + _TIME.pack(sec, ns)
        + _string(frame_id, 8)
        + _SEVEN.pack(x, y, 0.0, 0.0, 0.0, math.sin(th / 2), math.cos(th / 2))
    )


def decode_pose_stamped(data: bytes, epoch: float = 0.0) -> RosPose | None:
    """The content of ``geometry_msgs/msg/PoseStamped`` CDR bytes, or None when they are not one.

    Its ``stamp`` is the header's time less ``epoch`` (:func:`from_ros_time`): the
    run time, with ``epoch`` the run's start.
    """
    if type(data) is not bytes:
        data = bytes(data)
    if len(data) < 16 or data[:4] != HEADER:
        return None
    sec, ns = _TIME.unpack_from(data, 4)
    s = _read_string(data, 12)
    if s is None:
        return None
    frame, at = s
    at += -(at - 4) % 8
    if not _tail_ok(data, at + _SEVEN.size):
        return None
    p = _SEVEN.unpack_from(data, at)
    return RosPose(from_ros_time(sec, ns, epoch), frame, (p[0], p[1], p[2]), (p[3], p[4], p[5], p[6]))


def yaw(q: tuple[float, float, float, float]) -> float:
    """The rotation about z of a quaternion ``(x, y, z, w)`` (any norm), in (-pi, pi]."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def pose_from_ros(sender: str, seq: int, ros: RosPose, previous: PoseMsg | None = None) -> PoseMsg:
    """A corral pose from a ROS one, its velocity the finite difference from ``previous``.

    Parameters
    ----------
    sender : str
        The robot whose topic it came on.
    seq : int
        The receiver's count of that robot's ROS poses.
    ros : RosPose
        What arrived.
    previous : PoseMsg, optional
        The last pose made so for the same robot: the velocity is
        ``(pose - previous.pose) / dt`` with the heading's change wrapped to
        (-pi, pi]; zero without one or when ``dt <= 0``.

    Returns
    -------
    PoseMsg
        Non-finite numbers stay so (:func:`~corral.runtime.messages.valid` drops them).
    """
    th = yaw(ros.orientation)
    pose = np.array([ros.position[0], ros.position[1], th])
    vel = np.zeros(3)
    if previous is not None:
        dt = ros.stamp - float(previous.stamp)
        if dt > 0.0:
            d = pose - np.asarray(previous.pose, dtype=float)
            d[2] = math.remainder(d[2], math.tau) if math.isfinite(d[2]) else d[2]
            vel = d / dt
    return PoseMsg(sender, seq, ros.stamp, pose, vel)


def encode_twist(msg: CommandMsg, holonomic: bool = False) -> bytes:
    """The CDR bytes of a ``geometry_msgs/msg/Twist`` of a command.

    Parameters
    ----------
    msg : CommandMsg
        Its ``twist``; a stop command sends zeros.
    holonomic : bool
        ``twist`` is ``[vx, vy]`` (``linear.x``, ``linear.y``), not ``[v, omega]``
        (``linear.x``, ``angular.z``).

    Returns
    -------
    bytes
    """
    a, b = (0.0, 0.0) if msg.stop else struct.unpack("<2d", _f8(msg.twist, 2, "twist"))
    if holonomic:
        return HEADER + _TWIST.pack(a, b, 0.0, 0.0, 0.0, 0.0)
    return HEADER + _TWIST.pack(a, 0.0, 0.0, 0.0, 0.0, b)


def decode_twist(data: bytes) -> tuple[float, float, float, float, float, float] | None:
    """``(linear.x, .y, .z, angular.x, .y, .z)`` of ``geometry_msgs/msg/Twist`` CDR bytes, or None."""
    if type(data) is not bytes:
        data = bytes(data)
    if data[:4] != HEADER or not _tail_ok(data, 4 + _TWIST.size):
        return None
    return _TWIST.unpack_from(data, 4)


def command_from_twist(
    sender: str, seq: int, stamp: float, twist: tuple[float, ...], holonomic: bool = False
) -> CommandMsg:
    """A corral command from a ROS Twist: no acceleration (zeros), not a stop.

    A Twist with any non-finite component gives a non-finite ``twist`` (so
    :func:`~corral.runtime.messages.valid` drops it), even in a component
    corral does not use.
    """
    bad = not all(math.isfinite(v) for v in twist)
    pair = [twist[0], twist[1] if holonomic else twist[5]]
    return CommandMsg(sender, seq, stamp, np.zeros(2), np.array([math.nan, math.nan] if bad else pair))


# ---------------------------------------------------------------------- receiving


@dataclass
class WireCounters:
    """What a network transport counted (all its subscriptions together).

    Attributes
    ----------
    sent : int
        Messages published.
    received : int
        Payloads that arrived on a subscribed topic.
    delivered : int
        Messages passed to a callback.
    dropped_malformed : int
        Payloads that did not decode.
    dropped_invalid : int
        Decoded messages that failed :func:`~corral.runtime.messages.valid`:
        a non-finite number, or a sender other than the topic's robot.
    ignored : int
        ROS-typed copies of what a corral transport also sent in full (DDS).
    callback_errors : int
        Callbacks that raised (logged, never passed on to the middleware's thread).
    """

    sent: int = 0
    received: int = 0
    delivered: int = 0
    dropped_malformed: int = 0
    dropped_invalid: int = 0
    ignored: int = 0
    callback_errors: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    @property
    def dropped(self) -> int:
        """Every payload dropped (malformed or invalid)."""
        return self.dropped_malformed + self.dropped_invalid


def check(msg: Message | None, owner: str, counters: WireCounters) -> Message | None:
    """Count a decoded payload and give it back if it is valid and ``owner``'s, else None.

    Parameters
    ----------
    msg : Message or None
        What decoding gave (None: malformed).
    owner : str
        The robot whose topic it arrived on: the only sender accepted there.
    counters : WireCounters
        Updated (under its lock).

    Returns
    -------
    Message or None
    """
    ok = msg is not None and valid(msg, frozenset((owner,)))
    with counters.lock:
        counters.received += 1
        if msg is None:
            counters.dropped_malformed += 1
        elif not ok:
            counters.dropped_invalid += 1
    return msg if ok else None


def receive(kind: str, owner: str, data: bytes, counters: WireCounters) -> Message | None:
    """What a transport does with the bytes of one sample of corral's types: :func:`decode` then :func:`check`."""
    return check(decode(kind, data), owner, counters)


def check_sent(topic: str, msg: Message) -> None:
    """Refuse a message that every receiver of ``topic`` would drop as not its robot's.

    Raises
    ------
    ValueError
        For a topic that is not a corral topic, a message of another kind or of another sender.
    """
    kind = topic_kind(topic)
    want = {"state": StateMsg, "pose": PoseMsg, "cmd_vel": CommandMsg}[kind]
    if type(msg) is not want:
        raise ValueError(f"{topic!r} carries {want.__name__}, not {type(msg).__name__}")
    if msg.sender != topic_robot(topic):
        raise ValueError(f"{topic!r} is {topic_robot(topic)}'s topic, not {msg.sender}'s")


def call_back(callback: Callable[[Message], None], msg: Message, counters: WireCounters) -> None:
    """Call back; an exception is logged and counted, never passed to the middleware's thread."""
    try:
        callback(msg)
    except Exception:
        with counters.lock:
            counters.callback_errors += 1
        _log.exception("a subscriber's callback raised on %s's %s", msg.sender, type(msg).__name__)
        return
    with counters.lock:
        counters.delivered += 1
