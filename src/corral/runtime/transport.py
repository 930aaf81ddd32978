"""The one small interface every transport of a distributed run implements, and the in-process one.

A transport moves :mod:`~corral.runtime.messages` between the world and the
agents (in the way httpx lets a test swap its network transport for a mock):

- ``publish(topic, msg)`` sends a message on a topic;
- ``subscribe(topic, callback)`` calls ``callback(msg)`` for each message that
  arrives on it;
- ``close()`` ends it.

Topics are :func:`state_topic`, :func:`pose_topic` and :func:`command_topic`
of a robot id (ROS 2 names, ``<prefix>`` only on corral's own state topic).

:class:`InProcBus` is the in-memory transport: messages are queued with their
delivery time on a simulated clock and delivered by :meth:`InProcBus.advance`,
so a launch over it runs in deterministic lockstep; :class:`Faults` (loss,
delay, exponential jitter, from one seed) applies to it as to every other
transport through :class:`FaultyTransport`.
"""

from __future__ import annotations

import heapq
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .messages import Message

Callback = Callable[[Message], None]


def state_topic(robot: str, prefix: str = "corral") -> str:
    """Where an agent publishes its state for its out-neighbours.

    Parameters
    ----------
    robot : str
        The follower's id.
    prefix : str
        ``[runtime] key_prefix``.

    Returns
    -------
    str
        ``"<prefix>/<robot>/state"``.
    """
    return f"{prefix}/{robot}/state"


def pose_topic(robot: str) -> str:
    """Where the tracker publishes a robot's (or target's) pose (ROS 2: ``rt/<robot>/pose``)."""
    return f"{robot}/pose"


def command_topic(robot: str) -> str:
    """Where an agent publishes its robot's command (ROS 2: ``rt/<robot>/cmd_vel``)."""
    return f"{robot}/cmd_vel"


class Transport(Protocol):
    """Publish and subscribe by topic."""

    def publish(self, topic: str, msg: Message) -> None:
        """Send ``msg`` on ``topic``."""
        ...

    def subscribe(self, topic: str, callback: Callback) -> None:
        """Call ``callback`` with every message that arrives on ``topic``."""
        ...

    def close(self) -> None:
        """End it (idempotent)."""
        ...


@dataclass(frozen=True)
class Faults:
    """What the network does to each message, drawn from one seed.

    Attributes
    ----------
    loss : float
        Probability that a message is dropped, in [0, 1).
    delay : float
        A fixed delay added to each (s).
    jitter : float
        Mean of an exponential delay added to each (s).
    seed : int
        Seeds the draws.
    """

    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (0.0 <= self.loss < 1.0):
            raise ValueError(f"loss must be in [0, 1), got {self.loss}")
        for name in ("delay", "jitter"):
            x = float(getattr(self, name))
            if not (np.isfinite(x) and x >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0 s, got {x}")

    @property
    def none(self) -> bool:
        """No fault at all."""
        return self.loss == 0.0 and self.delay == 0.0 and self.jitter == 0.0


@dataclass
class Counters:
    """What a transport counted."""

    sent: int = 0
    dropped: int = 0
    delivered: int = 0


@dataclass
class InProcBus:
    """The in-memory transport on a simulated clock (deterministic lockstep).

    ``publish`` queues a message for delivery at ``now + latency`` (the
    latency a :class:`FaultyTransport` chose, 0 without one); :meth:`advance`
    moves the clock and delivers, in time order (ties in the order sent), what is due.
    """

    now: float = 0.0
    counters: Counters = field(default_factory=Counters)
    _subs: dict[str, list[Callback]] = field(default_factory=lambda: defaultdict(list))
    _queue: list[tuple[float, int, str, Message]] = field(default_factory=list)
    _n: int = 0

    def publish(self, topic: str, msg: Message, latency: float = 0.0) -> None:
        """Queue ``msg`` for delivery on ``topic`` at ``now + latency``."""
        self.counters.sent += 1
        self._n += 1
        heapq.heappush(self._queue, (self.now + latency, self._n, topic, msg))

    def subscribe(self, topic: str, callback: Callback) -> None:
        """Deliver ``topic``'s messages to ``callback``."""
        self._subs[topic].append(callback)

    def advance(self, t: float) -> None:
        """Deliver every message due by ``t``, each with the clock at its delivery time, then move it to ``t``."""
        while self._queue and self._queue[0][0] <= t + 1e-12:
            due, _, topic, msg = heapq.heappop(self._queue)
            self.now = max(self.now, due)
            for cb in self._subs.get(topic, ()):
                self.counters.delivered += 1
                cb(msg)
        self.now = max(self.now, t)

    def close(self) -> None:
        """Drop what is queued."""
        self._queue.clear()


@dataclass
class FaultyTransport:
    """Another transport, with :class:`Faults` applied to everything published through it."""

    inner: Transport | InProcBus
    faults: Faults
    counters: Counters = field(default_factory=Counters)
    _rng: np.random.Generator = field(init=False)
    _delay: Callable[[str, Message, float], None] | None = None

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.faults.seed)

    def latency(self) -> float | None:
        """The next message's delay (s), or None when it is lost."""
        f = self.faults
        self.counters.sent += 1
        if f.loss > 0.0 and self._rng.uniform() < f.loss:
            self.counters.dropped += 1
            return None
        return f.delay + (float(self._rng.exponential(f.jitter)) if f.jitter > 0.0 else 0.0)

    def publish(self, topic: str, msg: Message) -> None:
        """Send ``msg`` unless lost, after its drawn delay."""
        lat = self.latency()
        if lat is None:
            return
        if isinstance(self.inner, InProcBus):
            self.inner.publish(topic, msg, lat)
        elif lat == 0.0 or self._delay is None:
            self.inner.publish(topic, msg)
        else:
            self._delay(topic, msg, lat)

    def subscribe(self, topic: str, callback: Callback) -> None:
        """As the inner transport."""
        self.inner.subscribe(topic, callback)

    def close(self) -> None:
        """As the inner transport."""
        self.inner.close()
