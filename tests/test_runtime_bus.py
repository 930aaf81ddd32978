"""The distributed runtime's messages check and its in-process bus with faults (issue 17)."""

from __future__ import annotations

import numpy as np
import pytest

from corral.runtime.messages import CommandMsg, PoseMsg, StateMsg, valid
from corral.runtime.transport import Faults, FaultyTransport, InProcBus, command_topic, pose_topic, state_topic


def _state(sender: str = "R1", stamp: float = 0.0, z: object = None) -> StateMsg:
    return StateMsg(sender, 1, stamp, np.zeros(4) if z is None else np.asarray(z, float), np.zeros(4))


def test_valid_drops_non_finite_wrong_sized_and_unknown_senders():
    assert valid(_state())
    assert not valid(_state(z=[0, np.nan, 0, 0]))
    assert not valid(_state(z=[0, 0, 0]))
    assert not valid(_state(stamp=np.inf))
    assert not valid(_state("R9"), frozenset({"R1", "R2"}))
    assert valid(_state("R2"), frozenset({"R1", "R2"}))
    assert valid(PoseMsg("R1", 0, 0.0, np.zeros(3), np.zeros(3)))
    assert not valid(PoseMsg("R1", 0, 0.0, np.array([0, 0, np.inf]), np.zeros(3)))
    assert valid(CommandMsg("R1", 0, 0.0, np.zeros(2), np.zeros(2)))
    assert not valid(CommandMsg("R1", 0, 0.0, np.zeros(3), np.zeros(2)))
    assert not valid("not a message")


def test_topics():
    assert state_topic("R1") == "corral/R1/state" and state_topic("R1", "lab/a") == "lab/a/R1/state"
    assert pose_topic("R1") == "R1/pose" and command_topic("R1") == "R1/cmd_vel"


def test_the_bus_delivers_in_time_order_and_only_what_is_due():
    bus, got = InProcBus(), []
    bus.subscribe("a", lambda m: got.append(("a", m.seq)))
    bus.subscribe("b", lambda m: got.append(("b", m.seq)))
    for seq, (topic, lat) in enumerate([("a", 0.03), ("b", 0.01), ("a", 0.01), ("c", 0.0)]):
        bus.publish(topic, StateMsg("R1", seq, 0.0, np.zeros(4), np.zeros(4)), lat)
    bus.advance(0.005)
    assert got == []
    bus.advance(0.02)
    assert got == [("b", 1), ("a", 2)]  # due at 0.01, in the order sent
    bus.advance(0.05)
    assert got == [("b", 1), ("a", 2), ("a", 0)]
    assert bus.counters.sent == 4 and bus.counters.delivered == 3  # nobody listens on "c"


def test_faults_drop_and_delay_as_drawn_from_the_seed():
    n = 20000
    bus = InProcBus()
    arrivals: list[float] = []
    bus.subscribe("x", lambda m: arrivals.append(bus.now - m.stamp))
    net = FaultyTransport(bus, Faults(loss=0.3, delay=0.02, jitter=0.01, seed=5))
    for k in range(n):
        bus.advance(k * 1e-3)
        net.publish("x", _state(stamp=bus.now))
    bus.advance(1e9)
    lost = net.counters.dropped / n
    assert abs(lost - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)  # binomial: within 4 standard deviations
    d = np.array(arrivals)
    assert len(d) == n - net.counters.dropped
    assert d.min() >= 0.02 - 1e-9
    assert abs((d - 0.02).mean() - 0.01) < 4 * 0.01 / np.sqrt(len(d))  # exponential jitter of mean 10 ms
    a, b = (
        FaultyTransport(InProcBus(), Faults(0.3, 0.02, 0.01, 5)),
        FaultyTransport(InProcBus(), Faults(0.3, 0.02, 0.01, 5)),
    )
    first, second = [a.latency() for _ in range(200)], [b.latency() for _ in range(200)]
    assert first == second  # the same seed, the same faults
    other = FaultyTransport(InProcBus(), Faults(0.3, 0.02, 0.01, 6))
    assert [other.latency() for _ in range(200)] != first


@pytest.mark.parametrize(
    ("kw", "words"), [({"loss": 1.0}, "loss"), ({"delay": -1}, "delay"), ({"jitter": np.inf}, "jitter")]
)
def test_bad_faults_are_refused(kw, words):
    with pytest.raises(ValueError, match=words):
        Faults(**kw)
