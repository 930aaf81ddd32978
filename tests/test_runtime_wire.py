"""The bytes on the wire (issue 17): round trips, cyclonedds's own CDR encoder as the oracle, malformed input."""

import math
import struct
from dataclasses import dataclass

import numpy as np
import pytest
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int64
from hypothesis import given, settings
from hypothesis import strategies as st

from corral.runtime import wire
from corral.runtime.messages import CommandMsg, PoseMsg, StateMsg, valid
from ros_idl import (  # ROS 2's types, the oracle
    Header_,
    Point_,
    Pose_,
    PoseStamped_,
    Quaternion_,
    Time_,
    Twist_,
    Vector3_,
)

# ---------------------------------------------------------------- the oracle: cyclonedds's IDL types, written here
# from the ROS 2 .msg definitions (geometry_msgs, std_msgs, builtin_interfaces) and corral_msgs as wire.py documents


@dataclass
class CState_(IdlStruct, typename="corral_msgs::msg::dds_::State_"):
    sender: str
    seq: int64
    stamp: float64
    z: array[float64, 4]
    head: array[float64, 4]
    relaxed: bool


@dataclass
class CPose_(IdlStruct, typename="corral_msgs::msg::dds_::Pose_"):
    sender: str
    seq: int64
    stamp: float64
    pose: array[float64, 3]
    velocity: array[float64, 3]


@dataclass
class CCommand_(IdlStruct, typename="corral_msgs::msg::dds_::Command_"):
    sender: str
    seq: int64
    stamp: float64
    accel: array[float64, 2]
    twist: array[float64, 2]
    stop: bool


def _msgs(sender: str = "R1") -> list[StateMsg | PoseMsg | CommandMsg]:
    return [
        StateMsg(sender, 7, 1.25, np.array([1.0, -2.0, 3.5, 4.0]), np.array([0.1, 0.2, 0.3, 0.4]), True),
        StateMsg(sender, 8, 1.5, np.arange(4.0), -np.arange(4.0), False),
        PoseMsg(sender, 3, 2.0, np.array([1.0, 2.0, 0.5]), np.array([0.3, -0.1, 0.05])),
        CommandMsg(sender, 9, 3.0, np.array([0.5, -0.5]), np.array([0.2, 1.1]), False),
        CommandMsg(sender, 10, 3.1, np.array([0.0, 0.0]), np.array([0.0, 0.0]), True),
    ]


def _same(a: object, b: object) -> bool:
    def eq(x: object, y: object) -> bool:
        if isinstance(x, np.ndarray):
            return np.array_equal(x, y, equal_nan=True)
        return type(x) is type(y) and x == y

    return type(a) is type(b) and all(eq(getattr(a, f), getattr(b, f)) for f in vars(a))


def _oracle(msg: StateMsg | PoseMsg | CommandMsg) -> IdlStruct:
    if isinstance(msg, StateMsg):
        return CState_(msg.sender, msg.seq, msg.stamp, list(msg.z), list(msg.head), msg.relaxed)
    if isinstance(msg, PoseMsg):
        return CPose_(msg.sender, msg.seq, msg.stamp, list(msg.pose), list(msg.velocity))
    return CCommand_(msg.sender, msg.seq, msg.stamp, list(msg.accel), list(msg.twist), msg.stop)


@pytest.mark.parametrize("sender", ["R1", "a", "robot-12", "héllo", "R" * 13])
def test_every_corral_message_round_trips_and_matches_cyclonedds_bytes(sender):
    for msg in _msgs(sender):
        data = wire.encode(msg)
        assert data == _oracle(msg).serialize()  # the same bytes as cyclonedds's own encoder, every alignment
        kind = wire.topic_kind({StateMsg: "c/R/state", PoseMsg: "R/pose", CommandMsg: "R/cmd_vel"}[type(msg)])
        back = wire.decode(kind, data)
        assert _same(back, msg)
        assert _same(wire.decode(kind, data + b"\x00" * 3), msg)  # a DDS writer pads to 4 bytes
        theirs = type(_oracle(msg)).deserialize(data)  # and cyclonedds reads ours
        assert theirs == _oracle(msg)


def test_pose_stamped_and_twist_bytes_are_cyclonedds_bytes_both_ways():
    for th in (0.0, 0.5, -2.0, math.pi, 3.0):
        msg = PoseMsg("R1", 1, 12.345678901, np.array([1.5, -2.5, th]), np.zeros(3))
        data = wire.encode_pose_stamped(msg)
        ref = PoseStamped_(
            Header_(Time_(12, 345678901), "world"),
            Pose_(Point_(1.5, -2.5, 0.0), Quaternion_(0.0, 0.0, math.sin(th / 2), math.cos(th / 2))),
        )
        assert data == ref.serialize()
        ros = wire.decode_pose_stamped(ref.serialize())
        assert ros is not None and ros.frame_id == "world" and ros.position == (1.5, -2.5, 0.0)
        assert ros.stamp == pytest.approx(12.345678901, abs=1e-9)
        assert math.isclose(math.remainder(wire.yaw(ros.orientation) - th, math.tau), 0.0, abs_tol=1e-12)
    # a frame of another length moves the alignment of the pose
    for frame in ("", "map", "odom_frame_1"):
        ref = PoseStamped_(Header_(Time_(-3, 7), frame), Pose_(Point_(1, 2, 3), Quaternion_(0, 0, 0, 1)))
        ros = wire.decode_pose_stamped(ref.serialize())
        assert ros == wire.RosPose(-3 + 7e-9, frame, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
    cmd = CommandMsg("R1", 1, 0.0, np.zeros(2), np.array([0.4, -0.7]))
    assert wire.encode_twist(cmd) == Twist_(Vector3_(0.4, 0, 0), Vector3_(0, 0, -0.7)).serialize()
    assert wire.encode_twist(cmd, holonomic=True) == Twist_(Vector3_(0.4, -0.7, 0), Vector3_(0, 0, 0)).serialize()
    stop = CommandMsg("R1", 2, 0.0, np.ones(2), np.array([0.4, -0.7]), stop=True)
    assert wire.encode_twist(stop) == Twist_(Vector3_(0, 0, 0), Vector3_(0, 0, 0)).serialize()
    tw = wire.decode_twist(Twist_(Vector3_(1, 2, 3), Vector3_(4, 5, 6)).serialize())
    assert tw == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    c = wire.command_from_twist("R1", 4, 9.0, tw)
    assert valid(c) and list(c.twist) == [1.0, 6.0] and list(c.accel) == [0.0, 0.0] and not c.stop
    assert list(wire.command_from_twist("R1", 4, 9.0, tw, holonomic=True).twist) == [1.0, 2.0]
    assert not valid(wire.command_from_twist("R1", 4, 9.0, (1.0, math.nan, 0, 0, 0, 0)))


def test_ros_time_carries_and_refuses():
    assert wire.ros_time(1.9999999999) == (2, 0)
    assert wire.ros_time(-0.5) == (-1, 500_000_000)
    for bad in (math.nan, math.inf, 2.0**31):
        with pytest.raises(ValueError, match="ROS 2 time"):
            wire.ros_time(bad)


def test_velocity_is_estimated_from_successive_ros_poses():
    def ros(t: float, x: float, y: float, th: float) -> wire.RosPose:
        return wire.RosPose(t, "world", (x, y, 0.0), (0.0, 0.0, math.sin(th / 2), math.cos(th / 2)))

    first = wire.pose_from_ros("R1", 1, ros(1.0, 0.0, 0.0, 3.0))
    assert list(first.velocity) == [0.0, 0.0, 0.0]
    second = wire.pose_from_ros("R1", 2, ros(1.5, 1.0, -0.5, -3.0), first)
    # heading 3.0 -> -3.0 is a turn of 2 pi - 6 = +0.283 rad, not -6 rad
    np.testing.assert_allclose(second.velocity, [2.0, -1.0, (2 * math.pi - 6.0) / 0.5], atol=1e-12)
    np.testing.assert_allclose(second.pose, [1.0, -0.5, -3.0], atol=1e-12)
    assert list(wire.pose_from_ros("R1", 3, ros(1.5, 5.0, 5.0, 0.0), second).velocity) == [0.0, 0.0, 0.0]


def test_non_finite_numbers_decode_and_valid_drops_them():
    for msg in _msgs():
        for name in ("z", "head", "pose", "velocity", "accel", "twist"):
            if hasattr(msg, name):
                bad = np.array(getattr(msg, name), dtype=float)
                bad[-1] = np.nan
                m = type(msg)(**{**vars(msg), name: bad})
                back = wire.decode(wire.KINDS[[StateMsg, PoseMsg, CommandMsg].index(type(msg))], wire.encode(m))
                assert back is not None and not valid(back)
        m = type(msg)(**{**vars(msg), "stamp": math.inf})
        back = wire.decode(wire.KINDS[[StateMsg, PoseMsg, CommandMsg].index(type(msg))], wire.encode(m))
        assert back is not None and not valid(back)


def test_malformed_bytes_decode_to_none():
    good = wire.encode(_msgs()[0])
    assert wire.decode("state", good) is not None
    cases = {
        "short": good[:-1],
        "long": good + b"\x00" * 4,
        "nonzero padding": good + b"\x01",
        "empty": b"",
        "big-endian header": b"\x00\x00" + good[2:],
        "XCDR2 header": b"\x00\x07" + good[2:],
        "string longer than the payload": good[:4] + struct.pack("<I", 10_000) + good[8:],
        "no NUL": good[:4] + struct.pack("<I", 2) + b"R1" + good[10:],
        "zero-length string": good[:4] + struct.pack("<I", 0) + good[8:],
        "not UTF-8": good[:8] + b"\xff\xfe\x00" + good[11:],
        "bool 2": good[:-1] + b"\x02",
    }
    for what, data in cases.items():
        assert wire.decode("state", data) is None, what
    assert wire.decode("pose", good) is None  # a state is not a pose
    assert wire.decode("nonsense", good) is None
    ps = wire.encode_pose_stamped(_msgs()[2])
    assert wire.decode_pose_stamped(ps) is not None
    assert wire.decode_pose_stamped(ps[:-8]) is None and wire.decode_pose_stamped(ps + b"\x00" * 8) is None
    assert wire.decode_pose_stamped(b"\x00\x01\x00\x00" + b"\x00" * 8) is None
    tw = wire.encode_twist(_msgs()[3])
    assert wire.decode_twist(tw) is not None and wire.decode_twist(tw[:-1]) is None
    assert wire.decode_twist(b"\x01" + tw[1:]) is None


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=160), st.sampled_from(["state", "pose", "cmd_vel"]))
def test_random_bytes_never_raise(data, kind):
    msg = wire.decode(kind, data)
    assert msg is None or isinstance(valid(msg), bool)
    wire.decode_pose_stamped(data)
    wire.decode_twist(data)
    # and the same with a good header in front, where the decoders look further
    msg = wire.decode(kind, wire.HEADER + data)
    assert msg is None or isinstance(valid(msg), bool)
    wire.decode_pose_stamped(wire.HEADER + data)
    wire.decode_twist(wire.HEADER + data)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 40), st.data())
def test_flipped_bytes_of_a_good_message_never_raise(n, data):
    good = bytearray(wire.encode(_msgs()[n % 5]))
    i = data.draw(st.integers(0, len(good) - 1))
    good[i] ^= data.draw(st.integers(1, 255))
    for kind in wire.KINDS:
        wire.decode(kind, bytes(good))


def test_encode_refuses_what_is_not_a_message_and_wrong_sizes():
    with pytest.raises(TypeError, match="not a corral message"):
        wire.encode("x")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="z must have 4"):
        wire.encode(StateMsg("R1", 1, 0.0, np.zeros(3), np.zeros(4)))


def test_topic_kinds_and_robots():
    assert wire.topic_kind("corral/R1/state") == "state" and wire.topic_robot("lab/a/R1/state") == "R1"
    assert wire.topic_kind("R1/pose") == "pose" and wire.topic_robot("R1/cmd_vel") == "R1"
    for bad in ("R1", "R1/speed", "/pose", "a//R1/state", ""):
        with pytest.raises(ValueError, match="not a corral topic"):
            wire.topic_kind(bad)


def test_check_counts_and_accepts_only_the_topics_robot():
    c = wire.WireCounters()
    good = wire.encode(_msgs("R1")[0])
    assert wire.receive("state", "R1", good, c) is not None
    assert wire.receive("state", "R2", good, c) is None  # R1's state on R2's topic
    assert wire.receive("state", "R1", good[:-2], c) is None
    assert (c.received, c.dropped_malformed, c.dropped_invalid, c.dropped) == (3, 1, 1, 2)
