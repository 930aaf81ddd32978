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
