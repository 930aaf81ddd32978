"""The wall-clock runtime: the world and the agents on the clock, as a lab runs them.

Every process keeps the run's clock as ``t = time.time() - start`` with one
``start`` (the epoch the launcher hands every process; processes on one machine
share its clock, across machines the clocks must be synchronised, e.g. by PTP).

- :class:`LiveWorld` is the world's controller stage, called at every plant step
  (``simulate(..., hold=1)``): it paces the simulation to the wall clock,
  publishes the tracked poses at ``[runtime] tracker_rate`` (after
  ``tracker_latency``), and applies each robot's latest command from the step it
  arrived at; a robot whose last command is older than ``stale_timeout +
  stop_after`` is stopped, as a robot's own watchdog would.
- :func:`run_agent` runs one :class:`~corral.runtime.agent.Agent` on the clock:
  at every control instant ``t_k = k T`` it publishes its state and then its
  command, from whatever it has heard by then (the rest is its prediction's job).
- :class:`DelayLine` delays messages on the wall clock (the ``--delay`` and
  ``--jitter`` faults of a wall-clock transport), in one thread.
- :class:`LocalTransport` is a thread-safe in-memory transport, for tests and for
  a wall-clock run in one process.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._arrays import Array
from ..problem import Problem
from ..sim.stages import Observation
from .agent import STOP_TIME, Agent, Tracker, tracked, twist_to_accel
from .messages import CommandMsg, Message, PoseMsg
from .transport import Callback, Counters, Transport, command_topic, pose_topic, state_topic

#: Longest a process sleeps at once (s), so that a stop request is seen.
NAP = 0.05
#: An agent wakes this long after each control instant (s), so that the poses the
#: tracker published at that instant have arrived (loopback delivers in well under 1 ms).
AGENT_WAKE = 0.002
#: At a control instant the world waits at most this share of the control period for
#: the commands computed for that instant before it integrates on (wall clock; it
#: catches up after), so that a command acts from its instant, as a robot applying it on
#: arrival does, and not from the next plant step.
WORLD_WAIT = 0.5


@dataclass
class Clock:
    """The run's clock: ``t = time.time() - start`` (s; ``start`` may be set once it is known)."""

    start: float

    def now(self) -> float:
        """The run's time now (s)."""
        return time.time() - self.start

    def sleep_until(self, t: float, stop: threading.Event | None = None) -> bool:
        """Sleep until run time ``t``; False if ``stop`` was set first."""
        while True:
            left = t - self.now()
            if left <= 0:
                return True
            if stop is not None and stop.wait(min(left, NAP)):
                return False
            if stop is None:
                time.sleep(min(left, NAP))


@dataclass
class LocalTransport:
    """A thread-safe in-memory transport: ``publish`` calls the subscribers at once, in its thread."""

    counters: Counters = field(default_factory=Counters)
    _subs: dict[str, list[Callback]] = field(default_factory=lambda: defaultdict(list))
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def publish(self, topic: str, msg: Message) -> None:
        """Deliver ``msg`` to ``topic``'s subscribers now."""
        with self._lock:
            self.counters.sent += 1
            subs = list(self._subs.get(topic, ()))
        for cb in subs:
            self.counters.delivered += 1
            cb(msg)

    def subscribe(self, topic: str, callback: Callback) -> None:
        """Call ``callback`` for ``topic``'s messages."""
        with self._lock:
            self._subs[topic].append(callback)

    def close(self) -> None:
        """Forget the subscribers."""
        with self._lock:
            self._subs.clear()


class DelayLine:
    """Runs callables at wall-clock times, in order, in one daemon thread."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._cv = threading.Condition()
        self._n = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="corral-delay", daemon=True)
        self._thread.start()

    def at(self, when: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` at ``time.time() >= when``."""
        with self._cv:
            self._n += 1
            heapq.heappush(self._heap, (when, self._n, fn))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._heap or self._heap[0][0] > time.time()):
                    wait = None if not self._heap else max(0.0, self._heap[0][0] - time.time())
                    self._cv.wait(wait if wait is None else min(wait, NAP))
                if self._closed:
                    return
                _, _, fn = heapq.heappop(self._heap)
            fn()

    def close(self) -> None:
        """Stop; what is still queued is dropped."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout=1.0)


def delayed(delay_line: DelayLine, inner: Transport) -> Callable[[str, Message, float], None]:
    """The ``_delay`` hook of :class:`~corral.runtime.transport.FaultyTransport` on the wall clock."""

    def send(topic: str, msg: Message, latency: float) -> None:
        delay_line.at(time.time() + latency, lambda: inner.publish(topic, msg))

    return send


def subscribe_agent(
    agent: Agent, transport: Transport, prefix: str, lock: threading.Lock, clock: Clock, ages: list[float]
) -> None:
    """Subscribe ``agent`` to the topics it hears, its callbacks under ``lock``.

    The age of each message it uses (on ``clock``) goes to ``ages``.
    """

    def take(msg: Message) -> None:
        with lock:
            if agent.receive(msg):
                ages.append(clock.now() - float(getattr(msg, "stamp", 0.0)))

    heard = {agent.id, *agent.view.targets, *(agent.bodies if agent.safety is not None else ())}
    for k in sorted(heard):
        transport.subscribe(pose_topic(k), take)
    for j in sorted(agent.listens_to()):
        transport.subscribe(state_topic(j, prefix), take)


def run_agent(
    agent: Agent,
    transport: Transport,
    clock: Clock,
    duration: float,
    prefix: str = "corral",
    stop: threading.Event | None = None,
    lock: threading.Lock | None = None,
    ages: list[float] | None = None,
) -> dict[str, Any]:
    """Run one agent on the clock until ``duration`` (or ``stop``); its counters.

    Parameters
    ----------
    agent : Agent
        The agent (not yet subscribed).
    transport : Transport
        Where it hears and publishes.
    clock : Clock
        The run's clock.
    duration : float
        The run's length (s): its last control instant is at or before it.
    prefix : str
        ``[runtime] key_prefix``.
    stop : threading.Event, optional
        Ends it early.
    lock : threading.Lock, optional
        Guards the agent against its transport's callback threads (default its own).
    ages : list of float, optional
        Given: the agent is already subscribed (:func:`subscribe_agent` with this
        ``lock`` and list); None: it is subscribed here.

    Returns
    -------
    dict
        ``received``, ``dropped``, ``stale_events``, ``held_steps``, ``stopped_steps``,
        ``commands`` (sent), ``late`` (control instants it woke up after the next one),
        ``sent`` (messages it published), ``ages_ms`` (the age of every message it
        used when it arrived, ms) and ``cpu_per_step_us`` (its CPU time per control
        step: reading, the law, the filter and publishing; µs).
    """
    lock = lock if lock is not None else threading.Lock()
    if ages is None:
        ages = []
        subscribe_agent(agent, transport, prefix, lock, clock, ages)
    T = agent.view.period
    k, sent, late, steps, cpu = 0, 0, 0, 0, 0.0
    while k * T <= duration + 1e-9:
        t = k * T
        if not clock.sleep_until(t + AGENT_WAKE, stop):
            break
        c0 = time.thread_time()
        with lock:
            s = agent.state(t)
            c = agent.command(t)
        if s is not None:
            transport.publish(state_topic(agent.id, prefix), s)
        if c is not None:
            transport.publish(command_topic(agent.id), c)
            sent += 1
        cpu += time.thread_time() - c0
        steps += 1
        k += 1
        behind = math.floor(clock.now() / T) - k  # control instants already past
        if behind > 0:
            late += behind
            k += behind
    n = agent.counters
    with lock:
        used = [1e3 * a for a in ages]
    return {
        "cpu_per_step_us": 1e6 * cpu / steps if steps else None,
        "sent": sent + (k - late),
        "ages_ms": used,
        "received": n.received,
        "dropped": n.dropped,
        "stale_events": n.stale_events,
        "held_steps": n.held_steps,
        "stopped_steps": n.stopped_steps,
        "commands": sent,
        "late": late,
    }


@dataclass
class LiveWorld:
    """The world's controller stage on the wall clock (module docstring).

    Parameters
    ----------
    pb : Problem
        The problem.
    transport : Transport
        Where it publishes poses and hears commands.
    clock : Clock
        The run's clock.
    stop : threading.Event, optional
        Set to end the pacing early (the run then goes on unpaced to its end).
    """

    pb: Problem
    transport: Transport
    clock: Clock
    stop: threading.Event | None = None
    law: str = field(init=False, default="")
    _commands: dict[str, CommandMsg] = field(init=False, default_factory=dict)
    _arrived: dict[str, float] = field(init=False, default_factory=dict)
    _lock: threading.Lock = field(init=False, default_factory=threading.Lock)
    _pending: list[tuple[float, int, str, PoseMsg]] = field(init=False, default_factory=list)
    _step: int = field(init=False, default=0)
    watchdog_stops: int = field(init=False, default=0)
    #: How late each command arrived after the control instant it was computed for (s).
    command_ages: list[float] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        sc = self.pb.scenario
        self.law = sc.controller.law
        self._ids, self._targets = tuple(self.pb.network.followers), tuple(self.pb.network.targets)
        self._every = max(1, round(1.0 / (sc.runtime.tracker_rate * sc.dt)))
        self._offsets = np.asarray(self.pb.robots.head_offset, dtype=float) * np.ones(len(self._ids))
        from ..view import robot_views

        self._bodies = [v.body for v in robot_views(self.pb)]
        self._period = 1.0 / sc.control_rate
        self._hold = sc.hold
        self._tracker = Tracker(
            self._ids, self._targets, [float(x) for x in self._offsets], sc.runtime, np.random.default_rng(sc.seed + 7)
        )
        for i in self._ids:
            self.transport.subscribe(command_topic(i), self._command)

    def _command(self, msg: Message) -> None:
        if isinstance(msg, CommandMsg) and msg.sender in self._ids:
            accel = np.asarray(msg.accel, dtype=float)
            if accel.shape != (2,) or not np.all(np.isfinite(accel)):
                return
            with self._lock:
                old = self._commands.get(msg.sender)
                if old is None or msg.stamp >= old.stamp:
                    self._commands[msg.sender] = msg
                    self._arrived[msg.sender] = now = self.clock.now()
                    self.command_ages.append(now - float(msg.stamp))

    def _await(self, t: float) -> None:
        """Wait (up to :data:`WORLD_WAIT` of a period) until every robot's command is for ``t`` or later."""
        if self.stop is not None and self.stop.is_set():
            return
        end = self.clock.start + t + WORLD_WAIT * self._period
        while time.time() < end:
            with self._lock:
                if all((c := self._commands.get(r)) is not None and c.stamp >= t - 1e-9 for r in self._ids):
                    return
            time.sleep(2e-4)

    def __call__(self, obs: Observation) -> Array:
        """The latest commands (1, M, 2) at ``obs.t``, after pacing and publishing the tracked poses."""
        t = float(obs.t)
        if self.stop is None or not self.stop.is_set():
            self.clock.sleep_until(t, self.stop)
        rt = self.pb.scenario.runtime
        if self._step % self._every == 0:
            for rid, msg in self._tracker.measure(obs):  # (seq orders equal times: messages are not comparable)
                heapq.heappush(self._pending, (t + rt.tracker_latency, msg.seq, rid, msg))
        self._step += 1
        while self._pending and self._pending[0][0] <= t + 1e-12:
            _, _, rid, msg = heapq.heappop(self._pending)
            self.transport.publish(pose_topic(rid), msg)
        if (self._step - 1) % self._hold == 0:  # a control instant: the commands for it, if they come soon
            self._await(t)
        u = np.zeros((1, len(self._ids), 2))
        heads = np.asarray(obs.heads)[0]
        limit = rt.stale_timeout + rt.stop_after
        now = self.clock.now()
        twist = rt.command == "twist"
        with self._lock:
            for i, rid in enumerate(self._ids):
                cmd = self._commands.get(rid)
                if cmd is None:
                    continue
                if now - self._arrived[rid] > limit:  # the robot's own watchdog: its controller is gone
                    u[0, i] = -np.array([heads[i, 1], heads[i, 3]]) / STOP_TIME
                    self.watchdog_stops += 1
                elif twist:  # a velocity-controlled robot: its own loop tracks the Twist
                    pose, vel = tracked(obs, i, float(self._offsets[i]))
                    body = self._bodies[i]
                    u[0, i] = twist_to_accel(pose, vel, cmd.twist, body, self._period, obs.pose is not None)
                else:
                    u[0, i] = cmd.accel
        return u


def merge_counts(world: Counters, agents: Sequence[dict[str, Any]], dropped_by_faults: int) -> dict[str, Any]:
    """The ``network`` counts of a wall-clock launch from its parts."""
    return {
        "messages_sent": int(world.sent + sum(int(a.get("sent", 0)) for a in agents)),
        "messages_dropped": int(dropped_by_faults + sum(int(a.get("dropped", 0)) for a in agents)),
        "stale_events": int(sum(int(a.get("stale_events", 0)) for a in agents)),
    }


def latency_ms(ages: Sequence[float]) -> dict[str, float] | None:
    """p50 and p99 of message ages (ms), or None without any."""
    if not len(ages):
        return None
    a = np.asarray(ages, dtype=float)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99))}


def launch_threads(pb: Problem, faults: Any = None, start_in: float = 0.3, **simulate_options: Any) -> Any:
    """A wall-clock launch in one process: the world here, every agent in its own thread.

    Over a :class:`LocalTransport` with ``faults`` (a
    :class:`~corral.runtime.transport.Faults`) on the wall clock; for tests of the
    wall-clock runtime without a middleware.  Returns the world's Result with
    ``network`` (``transport = "threads"``).
    """
    from dataclasses import replace as _replace

    from ..sim.engine import simulate
    from .agent import agents_for
    from .transport import Faults, FaultyTransport

    pb.require()
    f = faults if faults is not None else Faults()
    bus = LocalTransport()
    line = DelayLine()
    net: Any = bus
    if not f.none:
        net = FaultyTransport(bus, f, _delay=delayed(line, bus))
    clock = Clock(time.time() + start_in)
    stop = threading.Event()
    prefix = pb.scenario.runtime.key_prefix
    agents = agents_for(pb)
    results: list[dict[str, Any]] = [{} for _ in agents]

    def work(i: int) -> None:
        results[i] = run_agent(agents[i], net, clock, pb.scenario.duration, prefix, stop)

    threads = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(len(agents))]
    world = LiveWorld(pb, net, clock, stop)
    for th in threads:
        th.start()
    try:
        res = simulate(pb, controller=world, engine="reference", safety_filter=False, hold=1, **simulate_options)
    finally:
        stop.set()
        for th in threads:
            th.join(timeout=5.0)
        line.close()
    lost = net.counters.dropped if net is not bus else 0
    counts = merge_counts(Counters(), results, lost)
    counts["messages_sent"] = int(net.counters.sent)
    ages = [a for r in results for a in r.get("ages_ms", [])]
    network = {"transport": "threads", **counts, "latency_ms": latency_ms(ages),
               "faults": dataclasses.asdict(f),
               "late_control_steps": int(sum(r.get("late", 0) for r in results)),
               "watchdog_stops": world.watchdog_stops}  # fmt: skip
    return _replace(res, network=network)
