"""Benchmark of corral's wire formats, and of the Zenoh transport on loopback.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_wire.py [--no-zenoh]

Rows (each the best of several repeats, microseconds per message):
- encode / decode of each message kind with ``corral.runtime.wire`` (CDR packed
  with ``struct``) against cyclonedds's Python IDL encoder on the same types
  (``IdlStruct.serialize`` / ``deserialize``: what ``DataWriter.write`` and
  ``DataReader.take`` run), and their ratio; the bytes are checked equal first;
- ZenohTransport on 127.0.0.1: the round trip of a state between two peers in
  this process (publish, the other echoes it back, wait for the echo), and how
  many states per second one peer publishes and the other decodes, checks and
  delivers (a bounded burst).
"""

from __future__ import annotations

import socket
import statistics
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from corral.runtime import wire
from corral.runtime.dds_transport import idl_types
from corral.runtime.messages import CommandMsg, PoseMsg, StateMsg
from corral.runtime.transport import state_topic


def best_of(fn: Callable[[], object], number: int, repeat: int = 5) -> float:
    """Best time of one call over ``repeat`` runs of ``number`` calls (seconds)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def encoders() -> None:
    t = idl_types()
    z, h = np.array([1.0, -2.0, 3.5, 4.0]), np.array([0.1, 0.2, 0.3, 0.4])
    state = StateMsg("R12", 7, 1.25, z, h, True)
    pose = PoseMsg("R12", 3, 2.0, np.array([1.0, 2.0, 0.5]), np.array([0.3, -0.1, 0.05]))
    cmd = CommandMsg("R12", 9, 3.0, np.array([0.5, -0.5]), np.array([0.2, 1.1]))
    ros_pose = t["pose_stamped"].deserialize(wire.encode_pose_stamped(pose))
    ros_twist = t["twist"].deserialize(wire.encode_twist(cmd))
    rows = [
        # name, corral encode, corral decode, cyclonedds object, its type
        (
            "state (corral_msgs/State)",
            lambda: wire.encode(state),
            "state",
            t["state"]("R12", 7, 1.25, list(z), list(h), True),
            t["state"],
        ),
        (
            "pose (corral_msgs/Pose)",
            lambda: wire.encode(pose),
            "pose",
            t["pose"]("R12", 3, 2.0, [1.0, 2.0, 0.5], [0.3, -0.1, 0.05]),
            t["pose"],
        ),
        (
            "command (corral_msgs/Command)",
            lambda: wire.encode(cmd),
            "cmd_vel",
            t["cmd_vel"]("R12", 9, 3.0, [0.5, -0.5], [0.2, 1.1], False),
            t["cmd_vel"],
        ),
        ("geometry_msgs/PoseStamped", lambda: wire.encode_pose_stamped(pose), "ps", ros_pose, t["pose_stamped"]),
        ("geometry_msgs/Twist", lambda: wire.encode_twist(cmd), "tw", ros_twist, t["twist"]),
    ]
    decoders: dict[str, Callable[[bytes], object]] = {
        "ps": wire.decode_pose_stamped,
        "tw": wire.decode_twist,
    }
    print(
        f"{'message':32s} {'bytes':>5s} {'encode us':>10s} {'cyclonedds':>11s} {'x':>6s}"
        f" {'decode us':>10s} {'cyclonedds':>11s} {'x':>6s}"
    )
    for name, enc, kind, obj, typ in rows:
        data = enc()
        if data != obj.serialize():
            raise SystemExit(f"{name}: corral's bytes differ from cyclonedds's")
        dec = decoders.get(kind) or (lambda b, k=kind: wire.decode(k, b))
        n = 20000
        e_us = best_of(enc, n) * 1e6
        e_ref = best_of(obj.serialize, n // 10) * 1e6
        d_us = best_of(lambda dec=dec, data=data: dec(data), n) * 1e6
        d_ref = best_of(lambda typ=typ, data=data: typ.deserialize(data), n // 10) * 1e6
        print(
            f"{name:32s} {len(data):5d} {e_us:10.2f} {e_ref:11.2f} {e_ref / e_us:6.1f}"
            f" {d_us:10.2f} {d_ref:11.2f} {d_ref / d_us:6.1f}"
        )


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def zenoh_loopback() -> None:
    from corral.runtime.zenoh_transport import ZenohTransport

    pa, pb = _port(), _port()
    a = ZenohTransport("bench", listen=[f"tcp/127.0.0.1:{pa}"])
    b = ZenohTransport("bench", listen=[f"tcp/127.0.0.1:{pb}"], connect=[f"tcp/127.0.0.1:{pa}"])
    try:
        echo = threading.Event()
        b.subscribe(
            state_topic("R1"), lambda m: b.publish(state_topic("R2"), StateMsg("R2", m.seq, m.stamp, m.z, m.head))
        )
        a.subscribe(state_topic("R2"), lambda m: echo.set())
        if not (a.wait_matched(state_topic("R1")) and b.wait_matched(state_topic("R2"))):
            raise SystemExit("the zenoh peers did not match")
        msg = StateMsg("R1", 0, 0.0, np.zeros(4), np.zeros(4))
        rtts = []
        for _ in range(2000):
            echo.clear()
            t0 = time.perf_counter()
            a.publish(state_topic("R1"), msg)
            if not echo.wait(2.0):
                raise SystemExit("an echo was lost")
            rtts.append(time.perf_counter() - t0)
        rtts.sort()
        print(
            f"zenoh round trip (state out and back, 2000): median {statistics.median(rtts) * 1e6:.0f} us,"
            f" 90th percentile {rtts[int(0.9 * len(rtts))] * 1e6:.0f} us"
        )
        # throughput: a burst of states from a to c's subscriber (decode, check, deliver)
        got = [0]
        done = threading.Event()
        n = 50000
        c = ZenohTransport("bench", connect=[f"tcp/127.0.0.1:{pa}"])
        try:

            def count(_: object) -> None:
                got[0] += 1
                if got[0] == n:
                    done.set()

            c.subscribe(state_topic("R3"), count)
            if not a.wait_matched(state_topic("R3")):
                raise SystemExit("no subscriber for the burst")
            t0 = time.perf_counter()
            for k in range(n):
                a.publish(state_topic("R3"), StateMsg("R3", k, 0.0, msg.z, msg.head))
            sent = time.perf_counter() - t0
            done.wait(30.0)
            total = time.perf_counter() - t0
            print(
                f"zenoh burst of {n} states: published {n / sent:,.0f}/s; delivered {got[0]} "
                f"({got[0] / total:,.0f}/s end to end, decode and checks included)"
            )
        finally:
            c.close()
    finally:
        b.close()
        a.close()


def main() -> None:
    encoders()
    if "--no-zenoh" not in sys.argv:
        zenoh_loopback()


if __name__ == "__main__":
    main()
