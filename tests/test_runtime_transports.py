"""The network transports (issue 17): two Zenoh peers on loopback; DDS in a private network namespace.

Zenoh runs in this process on 127.0.0.1 ports picked free.  The DDS part runs
as a subprocess under ``unshare --net`` (its own loopback, with multicast, so no
packet leaves it): two DdsTransports in two processes, and a plain cyclonedds
reader and writer of ROS 2's types standing in for a ROS 2 node.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from corral.runtime import wire
from corral.runtime.messages import CommandMsg, PoseMsg, StateMsg
from corral.runtime.transport import Transport, command_topic, pose_topic, state_topic

zenoh = pytest.importorskip("zenoh")  # in the test extra; the import-error test below needs none
from corral.runtime.zenoh_transport import MISSING, ZenohTransport, config_json  # noqa: E402


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _until(cond: Callable[[], bool], timeout: float = 5.0) -> bool:
    """Poll ``cond`` (bounded: at most ``timeout`` seconds)."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.002)
    return True


@pytest.fixture
def peers() -> Iterator[tuple[ZenohTransport, ZenohTransport, str]]:
    pa, pb = _port(), _port()
    prefix = f"test{os.getpid()}"
    a = ZenohTransport(prefix, listen=[f"tcp/127.0.0.1:{pa}"])
    try:
        b = ZenohTransport(prefix, listen=[f"tcp/127.0.0.1:{pb}"], connect=[f"tcp/127.0.0.1:{pa}"])
    except BaseException:
        a.close()
        raise
    try:
        yield a, b, f"tcp/127.0.0.1:{pa}"
    finally:
        b.close()
        a.close()


def _same(a: object, b: object) -> bool:
    def eq(x: object, y: object) -> bool:
        return np.array_equal(x, y) if isinstance(x, np.ndarray) else (type(x) is type(y) and x == y)

    return type(a) is type(b) and all(eq(getattr(a, f), getattr(b, f)) for f in vars(a))


MSGS = [
    (state_topic("R1"), StateMsg("R1", 4, 1.5, np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.5, 0, -0.5, 0]), True)),
    (pose_topic("R1"), PoseMsg("R1", 5, 1.6, np.array([1.0, 2.0, 0.3]), np.array([0.1, 0.2, -0.05]))),
    (command_topic("R1"), CommandMsg("R1", 6, 1.7, np.array([0.2, -0.1]), np.array([0.3, 0.4]), False)),
    (command_topic("R1"), CommandMsg("R1", 7, 1.8, np.zeros(2), np.zeros(2), True)),
]


def test_two_zenoh_peers_exchange_every_message_kind(peers):
    a, b, _ = peers
    as_transport: Transport = a  # the protocol (mypy checks it; its methods are all that is used below)
    assert as_transport is a
    got: dict[str, list[object]] = {}
    for topic in {t for t, _ in MSGS}:
        b.subscribe(topic, got.setdefault(topic, []).append)
        assert a.wait_matched(topic)
    for topic, msg in MSGS:
        a.publish(topic, msg)
    assert _until(lambda: sum(map(len, got.values())) == len(MSGS))
    for topic, msg in MSGS:
        assert any(_same(m, msg) for m in got[topic]), topic
    assert a.counters.sent == len(MSGS) and b.counters.delivered == len(MSGS) and b.counters.dropped == 0
    # and back the other way, on the same sessions
    back: list[object] = []
    a.subscribe(state_topic("R2"), back.append)
    assert b.wait_matched(state_topic("R2"))
    b.publish(state_topic("R2"), StateMsg("R2", 1, 0.0, np.zeros(4), np.ones(4)))
    assert _until(lambda: len(back) == 1) and back[0].sender == "R2"  # type: ignore[attr-defined]


def test_a_subscriber_of_one_robot_sees_none_of_anothers(peers):
    a, b, endpoint = peers
    r1: list[StateMsg] = []
    b.subscribe(state_topic("R1"), r1.append)
    r2: list[StateMsg] = []
    b.subscribe(state_topic("R2"), r2.append)
    assert a.wait_matched(state_topic("R1")) and a.wait_matched(state_topic("R2"))
    for k in range(3):
        a.publish(state_topic("R2"), StateMsg("R2", k, 0.0, np.zeros(4), np.zeros(4)))
    # a rogue peer puts R2's state on R1's key: the subscriber of R1 drops it (only R1 speaks on R1's topic)
    rogue = zenoh.open(zenoh.Config.from_json5(config_json([f"tcp/127.0.0.1:{_port()}"], [endpoint])))
    try:
        pub = rogue.declare_publisher(a.key(state_topic("R1")))
        assert _until(lambda: pub.matching_status.matching)
        pub.put(wire.encode(StateMsg("R2", 9, 0.0, np.zeros(4), np.zeros(4))))
        pub.put(wire.encode(StateMsg("R1", 10, 0.0, np.zeros(4), np.zeros(4))))
        assert _until(lambda: len(r2) == 3 and len(r1) == 1)
        pub.undeclare()
    finally:
        rogue.close()
    assert [m.seq for m in r1] == [10] and [m.seq for m in r2] == [0, 1, 2]
    assert b.counters.dropped_invalid == 1
    with pytest.raises(ValueError, match="R1's topic, not R2's"):
        a.publish(state_topic("R1"), StateMsg("R2", 1, 0.0, np.zeros(4), np.zeros(4)))
    with pytest.raises(ValueError, match="carries StateMsg, not PoseMsg"):
        a.publish(state_topic("R1"), PoseMsg("R1", 1, 0.0, np.zeros(3), np.zeros(3)))
    with pytest.raises(ValueError, match="one exact key"):
        b.subscribe("corral/*/state", r1.append)


def test_malformed_and_non_finite_payloads_are_counted_not_raised(peers):
    a, b, endpoint = peers
    got: list[StateMsg] = []
    calls = {"n": 0}

    def picky(msg: object) -> None:
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("the first callback fails")
        got.append(msg)  # type: ignore[arg-type]

    b.subscribe(state_topic("R1"), picky)
    good = StateMsg("R1", 1, 0.0, np.zeros(4), np.zeros(4))
    raw = zenoh.open(zenoh.Config.from_json5(config_json([f"tcp/127.0.0.1:{_port()}"], [endpoint])))
    try:
        pub = raw.declare_publisher(a.key(state_topic("R1")))
        assert _until(lambda: pub.matching_status.matching)
        junk = [b"", b"garbage", wire.encode(good)[:-3], wire.encode(PoseMsg("R1", 1, 0.0, np.zeros(3), np.zeros(3)))]
        for data in junk:
            pub.put(data)
        nan = StateMsg("R1", 2, 0.0, np.array([0.0, np.nan, 0.0, 0.0]), np.zeros(4))
        pub.put(wire.encode(nan))
        pub.put(wire.encode(StateMsg("R1", 3, np.inf, np.zeros(4), np.zeros(4))))
        pub.put(wire.encode(good))  # raises in the callback: counted
        pub.put(wire.encode(StateMsg("R1", 4, 0.0, np.zeros(4), np.zeros(4))))  # and the next is delivered
        assert _until(lambda: len(got) == 1)
        pub.undeclare()
    finally:
        raw.close()
    c = b.counters
    assert (c.received, c.dropped_malformed, c.dropped_invalid, c.callback_errors, c.delivered) == (8, 4, 2, 1, 1)
    assert got[0].seq == 4


def test_zenoh_configuration_is_a_peer_without_multicast_unless_asked():
    cfg = zenoh.Config.from_json5(config_json(["tcp/127.0.0.1:7000"], ["tcp/127.0.0.1:7001"]))
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7000"]
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7001"]
    on = zenoh.Config.from_json5(config_json(multicast=True))
    assert json.loads(on.get_json("scouting/multicast/enabled")) is True
    for bad in ("", "a/*", "/x", "x/"):
        with pytest.raises(ValueError, match="prefix"):
            ZenohTransport(bad)


def test_a_closed_transport_refuses_and_closes_once():
    t = ZenohTransport("solo", listen=[f"tcp/127.0.0.1:{_port()}"])
    t.close()
    t.close()
    with pytest.raises(RuntimeError, match="closed"):
        t.publish(state_topic("R1"), StateMsg("R1", 1, 0.0, np.zeros(4), np.zeros(4)))


def test_missing_extras_say_what_to_install():
    code = textwrap.dedent(
        """
        import sys
        sys.modules["zenoh"] = None  # as if not installed
        sys.modules["cyclonedds"] = None
        from corral.runtime.zenoh_transport import ZenohTransport
        from corral.runtime.dds_transport import DdsTransport
        for make in (ZenohTransport, DdsTransport):
            try:
                make()
            except ImportError as exc:
                print(exc)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60, check=True)
    lines = out.stdout.splitlines()
    assert lines[0] == MISSING and "pip install 'corral[zenoh]'" in lines[0]
    assert "pip install 'corral[ros2]'" in lines[1] and len(lines) == 2


# ------------------------------------------------------------------------------------------------ DDS

DDS_SCRIPT = r'''
# Runs inside a private network namespace: `python dds_run.py main` starts `python dds_run.py peer` beside it.
import json, math, subprocess, sys, time
from dataclasses import dataclass

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from corral.runtime.dds_transport import DdsTransport
from corral.runtime.messages import CommandMsg, PoseMsg, StateMsg
from corral.runtime.transport import command_topic, pose_topic, state_topic


# what a ROS 2 node has (rosidl's IDL of geometry_msgs), written independently of corral (tests/ros_idl.py)
from ros_idl import Time_, Header_, Point_, Quaternion_, Pose_, PoseStamped_, Vector3_, Twist_


ROS_QOS = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10))  # rclpy's default
DEADLINE = 20.0  # s: neither process lives longer, whatever happens


def r1_msgs(k):
    t = 1.0 + 0.1 * k
    return [
        (state_topic("R1"), StateMsg("R1", k, t, np.array([1.0, 2.0, 3.0, k]), np.array([0.5, 0.0, -0.5, 0.0]), True)),
        (pose_topic("R1"), PoseMsg("R1", k, t, np.array([1.0, 2.0, 0.3]), np.array([0.7, -0.2, 0.05]))),
        (command_topic("R1"), CommandMsg("R1", k, t, np.array([0.2, -0.1]), np.array([0.3, 0.4]), k % 2 == 1)),
    ]


def r3_msgs(k):
    t = 50.0 + 0.25 * k
    return [
        (state_topic("R3"), StateMsg("R3", k, t, np.zeros(4), np.ones(4))),
        (pose_topic("R3"), PoseMsg("R3", k, t, np.array([4.0, -1.0, 2.5]), np.array([0.1, 0.1, 0.0]))),
        (command_topic("R3"), CommandMsg("R3", k, t, np.array([0.0, 0.0]), np.array([0.25, -0.5]))),
    ]


def peer():
    """corral's R1 and a ROS-like node's R2 publish; R3's corral messages are read by corral and by plain readers."""
    dp = DomainParticipant(0)
    out = {"state_R3": 0, "pose_stamped_R3": [], "twist_R3": []}
    t = DdsTransport()
    t.subscribe(state_topic("R3"), lambda m: out.__setitem__("state_R3", out["state_R3"] + 1))
    pose_w = DataWriter(dp, Topic(dp, "rt/R2/pose", PoseStamped_), ROS_QOS)
    twist_w = DataWriter(dp, Topic(dp, "rt/R2/cmd_vel", Twist_), ROS_QOS)
    pose_r = DataReader(dp, Topic(dp, "rt/R3/pose", PoseStamped_), ROS_QOS)
    twist_r = DataReader(dp, Topic(dp, "rt/R3/cmd_vel", Twist_), ROS_QOS)
    # what a careless or hostile node sends: cyclonedds refuses bytes that are not of the type at all,
    # so the bad messages that reach corral over DDS are well formed: non-finite, or not the topic's robot's
    from cyclonedds._clayer import ddspy_write
    from corral.runtime.dds_transport import idl_types
    bad_w = DataWriter(dp, Topic(dp, "rt/corral/R1/state", idl_types()["state"]), ROS_QOS)
    out["junk_write"] = ddspy_write(bad_w._ref, b"\x00\x01\x00\x00\x09\x00\x00\x00R1\x00\x00")
    nan_w = DataWriter(dp, Topic(dp, "rt/R4/pose", PoseStamped_), ROS_QOS)
    start = time.monotonic()
    k = 0
    import select
    while time.monotonic() - start < DEADLINE:
        if select.select([sys.stdin], [], [], 0.02)[0]:
            if sys.stdin.readline() in ("", "stop\n"):
                break
        for topic, msg in r1_msgs(k):
            t.publish(topic, msg)
        s = 100.0 + 0.1 * k  # R2 moves at (0.5, -0.25) m/s, turning at 0.1 rad/s
        th = 3.1 + 0.1 * 0.1 * k
        pose_w.write(PoseStamped_(Header_(Time_(int(s), round((s % 1) * 1e9)), "map"),
                                  Pose_(Point_(0.05 * k, -0.025 * k, 0.0),
                                        Quaternion_(0.0, 0.0, math.sin(th / 2), math.cos(th / 2)))))
        twist_w.write(Twist_(Vector3_(0.3, 0.0, 0.0), Vector3_(0.0, 0.0, -0.2)))
        state = idl_types()["state"]
        bad_w.write(state("R1", k, math.nan, [0.0] * 4, [0.0] * 4, False))  # a non-finite stamp
        bad_w.write(state("R2", k, 1.0, [0.0] * 4, [0.0] * 4, False))  # R2's state on R1's topic
        nan_w.write(PoseStamped_(Header_(Time_(1, 0), "map"), Pose_(Point_(math.nan, 0, 0), Quaternion_(0, 0, 0, 1))))
        for s in pose_r.take(16):
            out["pose_stamped_R3"].append([s.header.frame_id, s.header.stamp.sec, s.header.stamp.nanosec,
                                           s.pose.position.x, s.pose.position.y, s.pose.position.z,
                                           s.pose.orientation.x, s.pose.orientation.y, s.pose.orientation.z,
                                           s.pose.orientation.w])
        for s in twist_r.take(16):
            out["twist_R3"].append([s.linear.x, s.linear.y, s.linear.z, s.angular.x, s.angular.y, s.angular.z])
        k += 1
    out["k"] = k
    t.close()
    print(json.dumps(out), flush=True)


def main():
    proc = subprocess.Popen(
        [sys.executable, __file__, "peer"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        got = {}

        def keep(name):
            return lambda m: got.setdefault(name, []).append(
                {f: (v.tolist() if isinstance(v, np.ndarray) else v) for f, v in vars(m).items()})

        t = DdsTransport()
        for robot in ("R1", "R2", "R4"):
            t.subscribe(pose_topic(robot), keep(f"pose_{robot}"))
            t.subscribe(command_topic(robot), keep(f"cmd_{robot}"))
        t.subscribe(state_topic("R1"), keep("state_R1"))
        start, k = time.monotonic(), 0
        while time.monotonic() - start < DEADLINE - 5:
            for topic, msg in r3_msgs(k):
                t.publish(topic, msg)
            k += 1
            time.sleep(0.02)
            if k > 10 and all(len(got.get(n, [])) >= 6 for n in ("pose_R1", "cmd_R1", "state_R1", "pose_R2", "cmd_R2")):
                break
        time.sleep(0.1)
        proc.stdin.write("stop\n")
        proc.stdin.flush()
        peer_out = json.loads(proc.stdout.readline() or "{}")
        counters = {f: getattr(t.counters, f) for f in ("sent", "received", "delivered", "dropped_malformed",
                                                         "dropped_invalid", "ignored", "callback_errors")}
        t.close()
        print(json.dumps({"main": got, "counters": counters, "peer": peer_out}), flush=True)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


if __name__ == "__main__":
    peer() if sys.argv[1:] == ["peer"] else main()
'''

UNSHARE = 'ip link set lo up && ip link set lo multicast on && exec "$0" "$1" main'


def _run_dds(tmp_path: Path) -> dict:
    """Run the DDS script in its own network namespace (loopback with multicast); its JSON, or skip with why."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("DDS tests need unshare and ip (util-linux, iproute2) for a private network namespace")
    probe = subprocess.run(["unshare", "--net", "true"], capture_output=True, text=True, timeout=30)
    if probe.returncode != 0:
        pytest.skip(f"no private network namespace here (unshare --net: {probe.stderr.strip()})")
    script = tmp_path / "dds_run.py"
    script.write_text(DDS_SCRIPT)
    here = Path(__file__).parent
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(here.parent / "src"), str(here)])}
    env.pop("CYCLONEDDS_URI", None)
    # `unshare` execs sh, which execs python: the pid run() waits on (and kills on a timeout) is the script's;
    # the script kills and waits for its peer in a finally, and the peer also ends on its stdin closing
    out = subprocess.run(
        ["unshare", "--net", "sh", "-c", UNSHARE, sys.executable, str(script)],
        capture_output=True,
        text=True,
        env=env,
        timeout=90,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _close(a: object, b: object) -> bool:
    return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=0, atol=1e-9))


@pytest.mark.slow
def test_dds_transports_and_a_ros_like_node_interoperate(tmp_path):
    ns: dict = {}
    exec(compile(DDS_SCRIPT.split("def peer():")[0], "dds_run", "exec"), ns)  # its message helpers, not its DDS
    res = _run_dds(tmp_path)
    main, peer, c = res["main"], res["peer"], res["counters"]
    # corral to corral: every kind in full, exactly what was sent
    for name, index in (("state_R1", 0), ("pose_R1", 1), ("cmd_R1", 2)):
        assert len(main[name]) >= 6, name
        for m in main[name]:
            sent = ns["r1_msgs"](m["seq"])[index][1]
            assert m["sender"] == "R1"
            assert all(_close(m[f], getattr(sent, f)) for f in m if f != "sender"), (name, m)
    # ... and none of the ROS copies of R1's poses and commands: each came once, with corral's velocity
    assert sorted(m["seq"] for m in main["pose_R1"]) == sorted({m["seq"] for m in main["pose_R1"]})
    assert c["ignored"] >= len(main["pose_R1"])
    # a ROS node's PoseStamped on rt/R2/pose: poses as sent, the velocity from successive ones (across +-pi too)
    poses = main["pose_R2"]
    assert len(poses) >= 6 and [p["seq"] for p in poses] == list(range(1, len(poses) + 1))
    for i, p in enumerate(poses):
        k = round((p["stamp"] - 100.0) / 0.1)
        th = 3.1 + 0.01 * k
        assert _close(p["pose"][:2], [0.05 * k, -0.025 * k]) and _close(np.cos(p["pose"][2] - th), 1.0)
        assert -np.pi < p["pose"][2] <= np.pi
        assert _close(p["velocity"], [0.0, 0.0, 0.0] if i == 0 else [0.5, -0.25, 0.1])
    assert any(p["pose"][2] < 0 for p in poses[1:]) and poses[0]["pose"][2] > 3  # it did cross pi
    # a ROS node's Twist on rt/R2/cmd_vel: linear.x and angular.z
    for m in main["cmd_R2"]:
        assert m["twist"] == [0.3, -0.2] and m["accel"] == [0.0, 0.0] and m["stop"] is False
    # bad messages: refused by cyclonedds when not of the type, else dropped and counted by corral
    assert peer["junk_write"] < 0
    assert "pose_R4" not in main and c["dropped_invalid"] >= 3 and c["callback_errors"] == 0
    assert c["received"] == c["delivered"] + c["dropped_invalid"] + c["dropped_malformed"]
    # corral to a ROS node: what a plain reader of rt/R3/pose and rt/R3/cmd_vel with rosidl's types gets
    assert peer["state_R3"] >= 1 and len(peer["pose_stamped_R3"]) >= 1 and len(peer["twist_R3"]) >= 1
    for frame, sec, nsec, *numbers in peer["pose_stamped_R3"]:
        assert frame == "world" and 0 <= nsec < 10**9 and (sec + nsec * 1e-9 - 50.0) % 0.25 < 1e-6
        assert _close(numbers, [4.0, -1.0, 0.0, 0.0, 0.0, np.sin(1.25), np.cos(1.25)])
    for tw in peer["twist_R3"]:
        assert tw == [0.25, 0.0, 0.0, 0.0, 0.0, -0.5]


def test_dds_topics_follow_ros_2_names():
    from corral.runtime.dds_transport import dds_topics

    assert dds_topics(state_topic("R1")) == [("rt/corral/R1/state", "state")]
    assert dds_topics(state_topic("R1", "lab/a")) == [("rt/lab/a/R1/state", "state")]
    assert dds_topics(pose_topic("R1")) == [("rt/corral/R1/pose", "pose"), ("rt/R1/pose", "pose_stamped")]
    assert dds_topics(command_topic("T2"), "run7") == [("rt/run7/T2/cmd_vel", "cmd_vel"), ("rt/T2/cmd_vel", "twist")]
    with pytest.raises(ValueError, match="not a corral topic"):
        dds_topics("R1/odom")


def test_the_types_dds_announces_are_the_bytes_corral_sends():
    # no DomainParticipant: the IDL classes alone, whose layout discovery announces, against wire's struct packing
    from corral.runtime.dds_transport import idl_types

    t = idl_types()
    assert {k: v.__idl_typename__ for k, v in t.items()} == wire.TYPENAMES
    s = StateMsg("robot7", 3, 0.5, np.array([1.0, 2, 3, 4]), np.array([5.0, 6, 7, 8]), True)
    assert t["state"]("robot7", 3, 0.5, [1.0, 2, 3, 4], [5.0, 6, 7, 8], True).serialize() == wire.encode(s)
    p = PoseMsg("R1", 2, 1.0, np.array([1.0, 2, 3]), np.array([4.0, 5, 6]))
    assert t["pose"]("R1", 2, 1.0, [1.0, 2, 3], [4.0, 5, 6]).serialize() == wire.encode(p)
    c = CommandMsg("R12", 2, 1.0, np.array([1.0, 2]), np.array([3.0, 4]), True)
    assert t["cmd_vel"]("R12", 2, 1.0, [1.0, 2], [3.0, 4], True).serialize() == wire.encode(c)
    tw = t["twist"].deserialize(wire.encode_twist(CommandMsg("R1", 1, 0, np.zeros(2), np.array([0.5, 0.25]))))
    assert (tw.linear.x, tw.angular.z) == (0.5, 0.25)
    ps = t["pose_stamped"].deserialize(wire.encode_pose_stamped(p))
    assert ps.header.frame_id == "world" and (ps.header.stamp.sec, ps.pose.position.y) == (1, 2.0)
