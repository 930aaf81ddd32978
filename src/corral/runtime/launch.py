"""A launch: the world and every robot's agent, wired over a transport, recorded as a run.

:func:`launch_inproc` runs them in one process in simulated lockstep over the
:class:`~corral.runtime.transport.InProcBus` (deterministic, faster than real
time).  The world is the reference engine's closed loop of ``corral run``
(plants or the rigid-body world, targets, recording, metrics) whose controller
stage is :class:`Lockstep`: at each control instant it publishes every robot's
and target's tracked pose (with the tracker's noise and latency and the
network's faults), lets every agent publish its state and then its command
(:class:`~corral.runtime.agent.Agent`), and applies the latest command of each
robot it has received, held until the next.  The agents filter their own inputs,
so the world adds no ``[safety]`` filter.  With no faults, no noise and no
latency, every agent hears exactly what the simulator's controller computes
from, and the launch equals ``corral run`` of the same scenario to rounding
(tests/test_runtime_launch.py).

The result is a :class:`~corral.sim.result.Result` like ``corral run``'s, with
``network`` (in the summary): ``transport``, ``messages_sent``,
``messages_dropped`` (lost by the faults, plus those the agents refused),
``stale_events``, ``latency_ms`` (p50 and p99 of the delivery delay of every
message an agent used) and ``faults``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .._arrays import Array
from ..problem import Problem
from ..sim.engine import simulate
from ..sim.result import Result
from ..sim.stages import Observation
from .agent import Agent, Tracker, agents_for, twist_to_accel
from .messages import CommandMsg, Message, PoseMsg
from .transport import Faults, FaultyTransport, InProcBus, command_topic, pose_topic, state_topic


@dataclass
class _Tap:
    """Delivers a topic's messages to an agent and records their delivery delay."""

    agent: Agent
    bus: InProcBus
    delays: list[float]

    def __call__(self, msg: Message) -> None:
        if self.agent.receive(msg):
            self.delays.append(self.bus.now - float(getattr(msg, "stamp", self.bus.now)))


@dataclass
class Lockstep:
    """The world's controller stage of an in-process launch (module docstring).

    Parameters
    ----------
    pb : Problem
        The problem.
    agents : sequence of Agent
        One per follower, in file order.
    faults : Faults
        What the network does to every message.
    """

    pb: Problem
    agents: Sequence[Agent]
    faults: Faults = field(default_factory=Faults)
    bus: InProcBus = field(init=False, default_factory=InProcBus)
    law: str = field(init=False, default="")
    delays: list[float] = field(init=False, default_factory=list)
    _net: Any = field(init=False)
    _commands: dict[str, CommandMsg] = field(init=False, default_factory=dict)
    _pending: list[tuple[float, str, PoseMsg]] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        self.law = self.pb.scenario.controller.law
        self._net = self.bus if self.faults.none else FaultyTransport(self.bus, self.faults)
        net = self.pb.network
        self._ids, self._targets = tuple(net.followers), tuple(net.targets)
        offsets = [a.view.body.head_offset for a in self.agents]
        rng = np.random.default_rng(self.faults.seed + 1)  # the tracker's noise
        self._tracker = Tracker(self._ids, self._targets, offsets, self.pb.scenario.runtime, rng)
        prefix = self.pb.scenario.runtime.key_prefix
        for a in self.agents:
            tap = _Tap(a, self.bus, self.delays)
            heard = {a.id, *a.view.targets, *(a.bodies if a.safety is not None else ())}
            for k in heard:
                self.bus.subscribe(pose_topic(k), tap)
            for j in a.listens_to():
                self.bus.subscribe(state_topic(j, prefix), tap)
        for i in self._ids:
            self.bus.subscribe(command_topic(i), self._command)

    def _command(self, msg: Message) -> None:
        if isinstance(msg, CommandMsg):
            old = self._commands.get(msg.sender)
            if old is None or msg.stamp >= old.stamp:
                self._commands[msg.sender] = msg

    def __call__(self, obs: Observation) -> Array:
        """The held commands (1, M, 2) after one lockstep round at ``obs.t``."""
        t = float(obs.t)
        self.bus.advance(t)  # the clock to t: what is published now is stamped and queued from t
        latency = self.pb.scenario.runtime.tracker_latency
        prefix = self.pb.scenario.runtime.key_prefix
        for rid, msg in self._tracker.measure(obs):
            self._pending.append((t + latency, rid, msg))
        due = [p for p in self._pending if p[0] <= t + 1e-12]
        self._pending = [p for p in self._pending if p[0] > t + 1e-12]
        for _, rid, msg in due:  # published once measured and processed, like a camera tracker
            self._net.publish(pose_topic(rid), msg)
        self.bus.advance(t)
        for a in self.agents:
            s = a.state(t)
            if s is not None:
                self._net.publish(state_topic(a.id, prefix), s)
        self.bus.advance(t)
        for a in self.agents:
            c = a.command(t)
            if c is not None:
                self._net.publish(command_topic(a.id), c)
        self.bus.advance(t)
        u = np.zeros((1, len(self._ids), 2))
        twist = self.pb.scenario.runtime.command == "twist"
        for i, rid in enumerate(self._ids):
            cmd = self._commands.get(rid)
            if cmd is None:
                continue
            if twist:  # a velocity-controlled robot: its own loop tracks the Twist
                p = self._tracker.truth[rid]
                a = self.agents[i]
                u[0, i] = twist_to_accel(p[0], p[1], cmd.twist, a.view.body, a.view.period, a.headings)
            else:
                u[0, i] = cmd.accel
        return u

    def network(self) -> dict[str, Any]:
        """The counts of the launch (module docstring)."""
        sent = self.bus.counters.sent + (self._net.counters.dropped if self._net is not self.bus else 0)
        lost = self._net.counters.dropped if self._net is not self.bus else 0
        refused = sum(a.counters.dropped for a in self.agents)
        d = np.asarray(self.delays) * 1e3
        f = self.faults
        return {
            "transport": "inproc",
            "messages_sent": int(sent),
            "messages_dropped": int(lost + refused),
            "stale_events": int(sum(a.counters.stale_events for a in self.agents)),
            "latency_ms": {"p50": float(np.percentile(d, 50)), "p99": float(np.percentile(d, 99))} if len(d) else None,
            "faults": dataclasses.asdict(f),
        }


def launch_inproc(pb: Problem, faults: Faults | None = None, **simulate_options: Any) -> Result:
    """Launch ``pb``'s world and agents in one process, in simulated lockstep (module docstring).

    Parameters
    ----------
    pb : Problem
        The assembled problem (its design must exist: :meth:`~corral.problem.Problem.require`).
    faults : Faults, optional
        Loss, delay and jitter of every message, from one seed (default none).
    **simulate_options
        Passed to :func:`corral.sim.engine.simulate` (e.g. ``control``, ``progress``).

    Returns
    -------
    Result
        As ``corral run``'s, with ``network``.

    Examples
    --------
    >>> import corral
    >>> from corral.runtime.launch import launch_inproc
    >>> res = launch_inproc(corral.assemble(corral.load("enclosing", ["duration=0.5"])))
    >>> res.status, res.network["transport"], res.network["messages_dropped"]
    ('complete', 'inproc', 0)
    """
    pb.require()
    stage = Lockstep(pb, agents_for(pb), faults if faults is not None else Faults())
    res = simulate(pb, controller=stage, engine="reference", safety_filter=False, **simulate_options)
    return replace(res, network=stage.network())
