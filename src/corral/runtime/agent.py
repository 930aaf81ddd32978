"""One follower's controller as its own agent: what it hears, what it computes, what it sends.

An :class:`Agent` is built from its robot's view (:func:`corral.view.robot_view`)
and knows nothing of the team beyond it.  It hears:

- its own tracked pose (a :class:`~corral.runtime.messages.PoseMsg` of its id,
  as a camera system publishes it), from which it computes its head-point state;
- its in-neighbours' :class:`~corral.runtime.messages.StateMsg` (their ``z_j``),
  and, for an informed follower, the tracked poses of the targets it hears;
- with a ``[safety]`` filter, the tracked poses of the other robots (what it
  senses within range) and the relaxed flags in their states.

At each control instant it publishes its own state (:meth:`Agent.state`) and then
computes its command (:meth:`Agent.command`) through the same law code the
simulator runs on one row (:class:`corral.view.RobotController`) and the safety
filter of one robot (:func:`corral.sim.safety_filter.filter_one`): no second
transcription.  Every message carries the time its content was measured; with
``[runtime] predict = true`` each is extrapolated at constant velocity to the
control instant.  Inputs older than ``stale_timeout`` make the agent hold its
last command, and after ``stop_after`` more command a stop (each entry into that
state is one ``stale_events``).  A message that fails
:func:`~corral.runtime.messages.valid` or comes from a sender it does not listen
to is dropped and counted (``dropped``), never raised.

The command carries the head-point acceleration (what ``corral run`` applies) and
the velocity it integrates into over one control period, within the robot's speed
limits (``[v, omega]`` for a unicycle; ``[vx, vy]`` for a double integrator), which
a velocity-controlled robot takes as a ROS 2 Twist.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .._arrays import Array
from ..model import head_state, inverse_input_map
from ..obstacles import Obstacle
from ..problem import Problem
from ..safety import SafetySettings
from ..scenario.spec import RuntimeSpec
from ..sim.safety_filter import Others, filter_one
from ..sim.stages import Observation
from ..view import Body, RobotController, RobotView, robot_views
from .messages import CommandMsg, Message, PoseMsg, StateMsg, valid

#: Time constant of a stop command (s): the head point's velocity decays as exp(-t / STOP_TIME).
STOP_TIME = 0.5


@dataclass
class AgentCounters:
    """What an agent counted.

    Attributes
    ----------
    received : int
        Messages it used.
    dropped : int
        Messages it dropped: malformed, non-finite, or from a sender it does not listen to.
    stale_events : int
        Times it entered the stale state (holding, then stopping) after its inputs
        had once been fresh (the start, before every neighbour has spoken, is not one).
    held_steps, stopped_steps : int
        Control steps it held its last command, or commanded a stop.
    """

    received: int = 0
    dropped: int = 0
    stale_events: int = 0
    held_steps: int = 0
    stopped_steps: int = 0


@dataclass
class Agent:
    """One follower's controller as an agent (module docstring).

    Parameters
    ----------
    view : RobotView
        Its view of the problem.
    runtime : RuntimeSpec
        Prediction and timeouts (``[runtime]``).
    headings : bool
        True for unicycles (its tracked pose's heading places its head point),
        False for double integrators (the centre is the head point).
    safety : SafetySettings, optional
        Its safety filter (None or method ``"none"``: no filter).
    obstacles : sequence of Obstacle
        The obstacles (for the filter).
    bodies : mapping of str to Body
        The other robots' bodies, by id (for the filter: their radii and head offsets).
    """

    view: RobotView
    runtime: RuntimeSpec
    headings: bool = True
    safety: SafetySettings | None = None
    obstacles: Sequence[Obstacle] = ()
    bodies: Mapping[str, Body] = field(default_factory=dict)
    counters: AgentCounters = field(init=False, default_factory=AgentCounters)

    def __post_init__(self) -> None:
        v = self.view
        self._controller = RobotController(v)
        self._neighbours = frozenset(v.neighbours)
        self._targets = frozenset(v.targets)
        self._filtered = self.safety is not None and self.safety.method != "none"
        self._states: dict[str, StateMsg] = {}
        self._poses: dict[str, PoseMsg] = {}
        self._last: CommandMsg | None = None
        self._stale_since: float | None = None
        self._relaxed = False
        self._seq = 0
        self._fresh = 0  # 1 once its inputs have been fresh

    # ------------------------------------------------------------------ hearing

    @property
    def id(self) -> str:
        """Its follower id."""
        return self.view.id

    def listens_to(self) -> frozenset[str]:
        """The senders whose states it accepts (its in-neighbours; every robot with a filter)."""
        return self._neighbours | (frozenset(self.bodies) if self._filtered else frozenset())

    def receive(self, msg: Message) -> bool:
        """Take one message; False (and counted) if it is dropped.

        States from its in-neighbours (any robot's with a filter, for their relaxed
        flag), its own tracked pose and those of the targets it hears (any robot's
        with a filter), each newer than the one it has.
        """
        ok = False
        if isinstance(msg, StateMsg):
            ok = valid(msg, self.listens_to())
            if ok:
                old = self._states.get(msg.sender)
                if old is None or msg.stamp >= old.stamp:
                    self._states[msg.sender] = msg
        elif isinstance(msg, PoseMsg):
            known = {self.id} | self._targets | (set(self.bodies) if self._filtered else set())
            ok = valid(msg, frozenset(known))
            if ok:
                old_pose = self._poses.get(msg.sender)
                if old_pose is None or msg.stamp >= old_pose.stamp:
                    self._poses[msg.sender] = msg
        if ok:
            self.counters.received += 1
        else:
            self.counters.dropped += 1
        return ok

    # ------------------------------------------------------------------ states

    def _predict(self, x: Array, stamp: float, t: float) -> Array:
        """A head-type state ``[x, vx, y, vy]`` extrapolated at constant velocity from ``stamp`` to ``t``."""
        if not self.runtime.predict or t == stamp:
            return x
        dt = t - stamp
        return np.array([x[0] + dt * x[1], x[1], x[2] + dt * x[3], x[3]])

    def _head(self, pose: PoseMsg, offset: float) -> Array:
        """The head-point state of a tracked robot (its centre for a double integrator)."""
        x, y, th = (float(v) for v in pose.pose)
        vx, vy, w = (float(v) for v in pose.velocity)
        if not self.headings:
            return np.array([x, vx, y, vy])
        v = vx * math.cos(th) + vy * math.sin(th)
        return head_state(np.array([x, y, th, v, w]), offset)

    def own_head(self, t: float) -> Array | None:
        """Its own head-point state at ``t`` (from its latest tracked pose), or None before any."""
        p = self._poses.get(self.id)
        if p is None:
            return None
        return self._predict(self._head(p, self.view.body.head_offset), p.stamp, t)

    def state(self, t: float) -> StateMsg | None:
        """What it publishes at ``t``: ``z_i = x_i - h_i(t)``, its head state and its relaxed flag.

        Stamped with its tracked pose's measurement time (``z`` is evaluated there);
        None before its first pose.
        """
        p = self._poses.get(self.id)
        if p is None:
            return None
        head = self._head(p, self.view.body.head_offset)
        self._seq += 1
        return StateMsg(self.id, self._seq, p.stamp, self._controller.publish(p.stamp, head), head, self._relaxed)

    # ------------------------------------------------------------------ commanding

    def _inputs(self, t: float) -> tuple[Array, Array, Array] | float:
        """(own head, neighbours' z, targets' states) at ``t``, or the age (s) of the oldest input if stale."""
        v, timeout = self.view, self.runtime.stale_timeout
        own = self._poses.get(self.id)
        ages = [math.inf if own is None else t - own.stamp]
        zs, xs = [], []
        for j in v.neighbours:
            s = self._states.get(j)
            ages.append(math.inf if s is None else t - s.stamp)
            if s is not None:
                zs.append(self._predict(np.asarray(s.z, dtype=float), s.stamp, t))
        for k in v.targets:
            p = self._poses.get(k)
            ages.append(math.inf if p is None else t - p.stamp)
            if p is not None:
                x, y, _ = (float(a) for a in p.pose)
                vx, vy, _ = (float(a) for a in p.velocity)
                xs.append(self._predict(np.array([x, vx, y, vy]), p.stamp, t))
        oldest = max(ages)
        if oldest > timeout or own is None:
            return oldest
        head = self.own_head(t)
        assert head is not None
        return head, np.array(zs).reshape(-1, 4), np.array(xs).reshape(-1, 4)

    def _filter(self, t: float, head: Array, u: Array) -> Array:
        """The safety filter of this robot alone, from the tracked poses of the others."""
        assert self.safety is not None
        ids = [k for k in self.bodies if k != self.id and k in self._poses]
        heads, centres = np.zeros((len(ids), 4)), np.zeros((len(ids), 2))
        radius, offset, relaxed = np.zeros(len(ids)), np.zeros(len(ids)), np.zeros(len(ids))
        for n, k in enumerate(ids):
            b, p = self.bodies[k], self._poses[k]
            heads[n] = self._predict(self._head(p, b.head_offset), p.stamp, t)
            c = np.asarray(p.pose[:2], dtype=float)
            centres[n] = c + (t - p.stamp) * np.asarray(p.velocity[:2]) if self.runtime.predict else c
            radius[n], offset[n] = b.radius, b.head_offset
            s = self._states.get(k)
            relaxed[n] = float(s.relaxed) if s is not None else 0.0
        own = self._poses[self.id]
        c0 = np.asarray(own.pose[:2], dtype=float)
        centre = c0 + (t - own.stamp) * np.asarray(own.velocity[:2]) if self.runtime.predict else c0
        out = filter_one(
            self.view.body,
            head,
            centre,
            Others(heads, centres, radius, offset, relaxed),
            self.obstacles,
            u,
            self.safety,
            headings=self.headings,
        )
        self._relaxed = out.infeasible
        return np.asarray(out.u, dtype=float)

    def command(self, t: float) -> CommandMsg | None:
        """Its command for the control instant ``t`` (None before it has heard anything to hold).

        Fresh inputs: the law's input (filtered where it has a filter) and the
        velocity it integrates into.  Stale inputs: its last command for up to
        ``stop_after`` past the timeout, then a stop.
        """
        got = self._inputs(t)
        self._seq += 1
        if isinstance(got, float):  # stale
            if self._stale_since is None:
                self._stale_since = t
                self.counters.stale_events += self._fresh  # (not before its inputs were ever fresh: start-up)
            if self._last is not None and t - self._stale_since <= self.runtime.stop_after:
                self.counters.held_steps += 1
                self._last = CommandMsg(self.id, self._seq, t, self._last.accel, self._last.twist, self._last.stop)
                return self._last
            head = self.own_head(t)
            if head is None:
                return None
            self.counters.stopped_steps += 1
            accel = self._clip(-np.array([head[1], head[3]]) / STOP_TIME)
            self._last = CommandMsg(self.id, self._seq, t, accel, np.zeros(2), True)
            return self._last
        self._stale_since = None
        self._fresh = 1
        head, zs, xs = got
        u = self._controller.control(t, head, zs, xs)
        if self._filtered:
            u = self._filter(t, head, u)
        self._last = CommandMsg(self.id, self._seq, t, np.asarray(u, dtype=float), self._twist(t, u), False)
        return self._last

    def _clip(self, u: Array) -> Array:
        b = self.view.body
        a = b.max_force / b.mass if math.isfinite(b.max_force) else math.inf
        return np.clip(u, -a, a)

    def _twist(self, t: float, u: Array) -> Array:
        """The velocity command the acceleration ``u`` integrates into over one control period."""
        b, T = self.view.body, self.view.period
        p = self._poses[self.id]
        if not self.headings:
            vel = np.asarray(p.velocity[:2], dtype=float) + T * np.asarray(u, dtype=float)
            speed = float(np.hypot(*vel))
            return vel * (b.max_speed / speed) if speed > b.max_speed else vel
        x, y, th = (float(a) for a in p.pose)
        vx, vy, w = (float(a) for a in p.velocity)
        v = vx * math.cos(th) + vy * math.sin(th)
        f, tau = inverse_input_map(
            np.array([x, y, th, v, w]), np.asarray(u, dtype=float), b.head_offset, b.mass, b.inertia
        )
        f = float(np.clip(f, -b.max_force, b.max_force))
        tau = float(np.clip(tau, -b.max_torque, b.max_torque))
        v_cmd = float(np.clip(v + T * f / b.mass, -b.max_speed, b.max_speed))
        w_cmd = float(np.clip(w + T * tau / b.inertia, -b.max_angular_speed, b.max_angular_speed))
        return np.array([v_cmd, w_cmd])


def agents_for(pb: Problem) -> list[Agent]:
    """Every follower's agent, each built from its own view (file order)."""
    views = robot_views(pb)
    headings = pb.scenario.dynamics != "double-integrator"
    safety = getattr(pb, "safety", None)
    filtered = safety is not None and safety.method != "none"
    bodies = {v.id: v.body for v in views} if filtered else {}
    obstacles = tuple(getattr(pb, "obstacles", ())) if filtered else ()
    return [Agent(v, pb.scenario.runtime, headings, safety if filtered else None, obstacles, bodies) for v in views]


def twist_to_accel(pose: Array, velocity: Array, twist: Array, body: Body, tau: float, headings: bool = True) -> Array:
    """The head-point acceleration of a velocity-controlled robot given a Twist (the world's ``command = "twist"``).

    The robot's own velocity loop drives its speeds to the command at the rate
    ``1 / tau``: ``v' = (v_cmd - v) / tau``, ``omega' = (omega_cmd - omega) / tau``
    (a unicycle; its force and torque are those, times mass and inertia, which
    the actuator then clips), or ``p'' = (v_cmd - p') / tau`` (a double
    integrator, ``twist = [vx, vy]``); returned as the head-point acceleration
    those give (the input map of gcc-math.md section 2, forwards).

    Parameters
    ----------
    pose : (3,) array_like
        ``[x, y, theta]`` of the centre.
    velocity : (3,) array_like
        ``[vx, vy, omega]`` of the centre.
    twist : (2,) array_like
        ``[v, omega]`` (unicycle) or ``[vx, vy]`` (double integrator).
    body : Body
        Its head offset, mass and inertia.
    tau : float
        The velocity loop's time constant (s).
    headings : bool
        False for a double integrator.

    Returns
    -------
    (2,) ndarray
    """
    tw = np.asarray(twist, dtype=float)
    vel = np.asarray(velocity, dtype=float)
    if not headings:
        return np.asarray((tw - vel[:2]) / tau, dtype=float)
    th = float(np.asarray(pose, dtype=float)[2])
    c, s = math.cos(th), math.sin(th)
    v, w, l = vel[0] * c + vel[1] * s, float(vel[2]), float(body.head_offset)
    a, alpha = (tw[0] - v) / tau, (tw[1] - w) / tau  # F / m and tau / J
    return np.array(
        [c * a - l * s * alpha - v * w * s - l * w * w * c, s * a + l * c * alpha + v * w * c - l * w * w * s]
    )


def tracked(obs: Observation, i: int, offset: float) -> tuple[Array, Array]:
    """Robot ``i``'s centre pose ``[x, y, theta]`` and velocity ``[vx, vy, omega]`` in copy 0 of ``obs``.

    For a unicycle from its pose and head-point velocity (``v`` along the heading,
    ``omega`` from the head point's sideways speed over ``offset``); for a double
    integrator (no headings) its head point, heading 0.
    """
    heads = np.asarray(obs.heads)[0]
    if obs.pose is None:
        return np.array([heads[i, 0], heads[i, 2], 0.0]), np.array([heads[i, 1], heads[i, 3], 0.0])
    x, y, th = (float(v) for v in np.asarray(obs.pose)[0, i])
    c, s = math.cos(th), math.sin(th)
    hvx, hvy = float(heads[i, 1]), float(heads[i, 3])
    v = hvx * c + hvy * s
    w = (-hvx * s + hvy * c) / offset if offset > 0 else 0.0
    return np.array([x, y, th]), np.array([v * c, v * s, w])


@dataclass
class Tracker:
    """The camera system of a world: every robot's and target's pose and velocity, with its noise.

    Parameters
    ----------
    ids, targets : sequence of str
        The followers' and targets' ids (file order).
    offsets : sequence of float
        The followers' head offsets (m).
    runtime : RuntimeSpec
        ``tracker_noise`` and ``tracker_heading_noise``.
    rng : numpy.random.Generator
        Draws the noise.
    """

    ids: Sequence[str]
    targets: Sequence[str]
    offsets: Sequence[float]
    runtime: RuntimeSpec
    rng: np.random.Generator
    #: The true ``(pose, velocity)`` of each follower at the last measurement, by id.
    truth: dict[str, tuple[Array, Array]] = field(init=False, default_factory=dict)
    _seq: int = field(init=False, default=0)

    def measure(self, obs: Observation) -> list[tuple[str, PoseMsg]]:
        """The poses at ``obs.t`` (copy 0), stamped then: followers (noisy) first, then targets."""
        rt, t, out = self.runtime, float(obs.t), []
        for i, rid in enumerate(self.ids):
            pose, vel = tracked(obs, i, float(self.offsets[i]))
            self.truth[rid] = (pose, vel)
            if rt.tracker_noise > 0 or rt.tracker_heading_noise > 0:
                sd = [rt.tracker_noise, rt.tracker_noise, rt.tracker_heading_noise]
                pose = pose + self.rng.normal(0.0, 1.0, 3) * sd
            out.append((rid, self._msg(rid, t, pose, vel)))
        for k, tid in enumerate(self.targets):
            x = np.asarray(obs.targets)[0, k]
            out.append((tid, self._msg(tid, t, np.array([x[0], x[2], 0.0]), np.array([x[1], x[3], 0.0]))))
        return out

    def _msg(self, sender: str, t: float, pose: Array, vel: Array) -> PoseMsg:
        self._seq += 1
        return PoseMsg(sender, self._seq, t, pose, vel)
