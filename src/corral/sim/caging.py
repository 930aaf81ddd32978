"""Object transportation by caging (the paper's Experiment 2), as stages of the ordinary loop.

Nothing in the controller knows about boxes:

* the plant is the rigid-body :class:`~corral.sim.world.World` (pymunk) when the
  scenario has a ``[world]``: boxes move only by contact with the robots;
* the virtual targets are the scenario's ordinary ``[[targets]]``; with
  ``transport.hold_back`` they come from :class:`HeldTargets`, whose clock slows
  to a stop while the cage's largest formation error is above
  ``hold_threshold`` and speeds up again once it is back below, so the cage
  never outruns the boxes (beyond the paper);
* :class:`WorldProbe` logs the box poses (``boxes`` (T, nb, 3)) and the contact
  forces on the robots (``contact_force`` (T, M), N, averaged over each step);
* :func:`delivery_summary` adds the delivery metrics to ``summary.json``: this
  module registers it with :func:`~corral.sim.result.register_summary` for
  scenarios with ``[[boxes]]`` when it is imported, which the loop builder
  (``build_loop``, imported by both engines) and :func:`corral.runs.load` do,
  so :class:`~corral.sim.result.Result` itself knows nothing of boxes
  (:func:`corral.cage.transport_check` says, for ``corral check``, what the cage
  can push and what hold-back does to sigma).

:func:`loop_overrides` is the one hook the engine calls: an empty dict for a
scenario without a world, so such a scenario runs exactly as before.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._arrays import Array, Mask
from .result import register_summary
from .stages import Observation, Sensed

if TYPE_CHECKING:  # annotations only: loading a run folder registers the summary without the maths
    from ..problem import Problem
    from ..scenario import Scenario
    from ..targets import TargetSet
    from .result import Result
    from .world import World

# ----------------------------------------------------------------------------- the stages


def world_plant(pb: Problem) -> World:
    """The rigid-body world of a scenario with a ``[world]`` (imports pymunk).

    Parameters
    ----------
    pb : Problem
        The assembled scenario: its ``[world]``, ``[[boxes]]`` and robots.

    Returns
    -------
    World
        The plant, with the scenario's arena, walls, sub-step and contact friction.

    Raises
    ------
    ValueError
        When the scenario has no ``[world]``.
    """
    from .world import Box, World

    sc = pb.scenario
    w = sc.world
    if w is None:
        raise ValueError(f"scenario {sc.name} has no [world]")
    boxes = tuple(Box(b.id, b.size, b.position, b.heading, b.mass, b.friction) for b in sc.boxes)
    return World(
        pb.robots,
        boxes,
        size=w.size,
        walls=w.walls,
        substep=w.substep,
        contact_friction=w.contact_friction,
        obstacles=pb.obstacles,
    )


def cage_error(obs: Observation, S: Array) -> Array:
    """The largest formation error over all followers, per copy (the summary's error).

    Parameters
    ----------
    obs : Observation
        The latest observation: its head points (B, M, 4), formation ``h`` (M, 4)
        and target states (B, T, 4).
    S : (M, T) ndarray
        The steady state ``S = -L1^-1 L2``.

    Returns
    -------
    (B,) ndarray
        The largest distance (m) of a head point from its reference
        ``h_i + (S x_E)_i`` (positions only); 0 with no followers.
    """
    ref = obs.h + np.matmul(S, obs.targets)
    d = obs.heads[..., ::2] - ref[..., ::2]  # the position entries
    return np.asarray(np.sqrt((d * d).sum(axis=-1)).max(axis=-1, initial=0.0))


@dataclass(frozen=True)
class HeldTargets:
    """The targets' closed-form motion run on a virtual clock that waits for the cage.

    A :class:`~corral.sim.stages.TargetSource`.  Its state is ``(tau, rate)``,
    each (B,): the virtual time and the clock's rate in [0, 1].  The rate falls
    by ``dt / ramp`` per step while the largest formation error is above
    ``threshold`` (down to 0: paused) and rises by as much while it is not (up
    to 1: the motion as written); it starts at 0, so the targets wait for the
    cage to form first.  A target's state at virtual
    time tau is its closed-form position with its velocity scaled by the rate,
    so position and velocity stay consistent (the velocity is the derivative of
    the position along the run).  Its acceleration is then
    ``rate^2 a(tau) + rate' v(tau)``, bounded by ``sigma + v_max / ramp``: see
    :func:`corral.cage.held_sigma`.

    Attributes
    ----------
    targets : TargetSet
        The targets' closed-form motions (as written in the scenario).
    S : (M, T) ndarray
        The steady state, for the formation error (:func:`cage_error`).
    threshold : float
        The largest formation error (m) at which the clock still speeds up
        (``transport.hold_threshold``).
    ramp : float
        The time (s) the rate takes to go from 0 to 1 (``transport.hold_ramp``).

    Examples
    --------
    >>> from corral import assemble, load
    >>> held = HeldTargets.for_problem(assemble(load("transport")))
    >>> held.threshold, held.ramp
    (0.03, 1.0)
    >>> ts = held.initial(1)  # the clock starts paused
    >>> ts
    (array([0.]), array([0.]))
    >>> bool(held.states(ts, 0.0, None)[..., 1::2].any())  # so the targets stand still
    False
    """

    targets: TargetSet
    S: Array
    threshold: float
    ramp: float

    @classmethod
    def for_problem(cls, pb: Problem) -> HeldTargets:
        """The held targets of a problem, with its ``[transport]`` threshold and ramp.

        Parameters
        ----------
        pb : Problem
            The assembled scenario.

        Returns
        -------
        HeldTargets

        Raises
        ------
        ValueError
            When the problem has no steady state (L1 is singular).
        """
        if pb.steady is None:
            raise ValueError("no steady state: L1 is singular")
        tr = pb.scenario.transport
        return cls(pb.targets, pb.steady.S, tr.hold_threshold, tr.hold_ramp)

    def initial(self, batch: int) -> tuple[Array, Array]:
        """The clock at the start: virtual time 0, rate 0 (paused until the cage forms).

        Parameters
        ----------
        batch : int
            The number of copies B.

        Returns
        -------
        tau, rate : (B,) ndarray
            Zeros.
        """
        return np.zeros(batch), np.zeros(batch)

    def states(self, ts: tuple[Array, Array], t: float, sensed: Sensed) -> Array:
        """The target states at the virtual times, their velocities scaled by the rates.

        Parameters
        ----------
        ts : (tau, rate)
            The clock's state, each (B,).
        t : float
            The simulated time (s; not read: the clock's ``tau`` is used).
        sensed : Sensed
            What the plant reports (not read).

        Returns
        -------
        (B, T, 4) ndarray
            ``[x, vx, y, vy]`` of every target.
        """
        tau, rate = ts
        out = np.stack([self.targets.states(v) for v in tau.tolist()])
        out[..., 1::2] *= rate[:, None, None]  # the velocity entries
        return out

    def advance(self, ts: tuple[Array, Array], obs: Observation, dt: float) -> tuple[Array, Array]:
        """The clock after a step of dt: the rate ramps down or up, the virtual time follows.

        Parameters
        ----------
        ts : (tau, rate)
            The clock's state, each (B,).
        obs : Observation
            The latest observation; the rate falls where :func:`cage_error` is
            above ``threshold``, else rises (by ``dt / ramp``, within [0, 1]).
        dt : float
            The step (s).

        Returns
        -------
        tau, rate : (B,) ndarray
            The new clock; ``tau`` advances by ``dt`` times the mean of the old
            and new rates.
        """
        tau, rate = ts
        step = np.where(cage_error(obs, self.S) <= self.threshold, dt / self.ramp, -dt / self.ramp)
        new = np.minimum(np.maximum(rate + step, 0.0), 1.0)
        return tau + 0.5 * dt * (rate + new), new


@dataclass(frozen=True)
class WorldProbe:
    """Logs what the world reports beyond the robots (a probe of the loop).

    Called with an :class:`~corral.sim.stages.Observation`, it gives the
    channels ``boxes`` (B, nb, 3), ``contact_force`` (B, M) and
    ``contact_force_peak`` (B, M), the largest contact force of each robot over
    every plant step so far; a channel the plant does not report is left out.
    """

    def __call__(self, obs: Observation) -> Mapping[str, Array]:
        """The world's channels at a logged step.

        Parameters
        ----------
        obs : Observation
            The observation; its ``extra`` holds what the world reports.

        Returns
        -------
        dict of str to ndarray
            Those of ``boxes``, ``contact_force`` and ``contact_force_peak``
            that ``obs.extra`` holds.
        """
        return {k: obs.extra[k] for k in ("boxes", "contact_force", "contact_force_peak") if k in obs.extra}


def loop_overrides(pb: Problem) -> dict[str, Any]:
    """The stages that replace the loop's defaults for a scenario with a ``[world]``.

    The one hook the loop builder (``build_loop``) calls.

    Parameters
    ----------
    pb : Problem
        The assembled scenario.

    Returns
    -------
    dict
        ``plant`` (:func:`world_plant`), ``probes`` (a :class:`WorldProbe`) and,
        with boxes and ``transport.hold_back``, ``targets``
        (:class:`HeldTargets`); empty for a scenario without a world, so it runs
        exactly as before.

    Raises
    ------
    ValueError
        When the scenario holds its targets back but has no steady state.

    Examples
    --------
    >>> from corral import assemble, load
    >>> loop_overrides(assemble(load("rendezvous")))
    {}
    >>> sorted(loop_overrides(assemble(load("transport"))))
    ['plant', 'probes', 'targets']
    """
    sc = pb.scenario
    if sc.world is None:
        return {}
    out: dict[str, Any] = {"plant": world_plant(pb), "probes": (WorldProbe(),)}
    if sc.boxes and sc.transport.hold_back:
        out["targets"] = HeldTargets.for_problem(pb)
    return out


# ----------------------------------------------------------------------------- metrics


def _outside_hull(points: Array, p: Array) -> Mask:
    """(T,) whether p (T, 2) lies outside the convex hull of points (T, n, 2).

    Seen from p, the points leave an angular gap wider than pi.  On the hull
    counts as inside.
    """
    d = points - p[:, None, :]
    ang = np.sort(np.arctan2(d[..., 1], d[..., 0]), axis=-1)
    gaps = np.diff(ang, axis=-1, append=ang[:, :1] + 2 * np.pi)
    return np.asarray(gaps.max(axis=-1) > np.pi + 1e-9)


def _first_stay(t: Array, ok: Mask) -> float | None:
    """First logged time after which ``ok`` holds at every sample; None if it ends false."""
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return float(t[0])
    k = int(bad[-1]) + 1
    return float(t[k]) if k < len(t) else None


def _arrival_time(sc: Scenario, t: Array, x_E: Array) -> float | None:
    """First logged time after which every waypoint target (and open spline) rests at its last waypoint."""
    rests = [tg.motion == "waypoints" or (tg.motion == "spline" and not tg.closed) for tg in sc.targets]
    ends = [(k, tg.waypoints[-1]) for k, tg in enumerate(sc.targets) if rests[k]]
    if not ends or not len(t):
        return None
    ok = np.ones(len(t), dtype=bool)
    for k, (x, y) in ends:
        ok &= np.hypot(x_E[:, k, 0] - x, x_E[:, k, 2] - y) <= 1e-9 * (1 + abs(x) + abs(y))
    return _first_stay(t, ok)


def delivery_summary(res: Result) -> dict[str, Any]:
    """The delivery metrics of a run with boxes (for ``summary.json``).

    Registered with :func:`~corral.sim.result.register_summary` for scenarios
    with ``[[boxes]]``; it reads the logged ``boxes``, ``pose`` and contact
    forces.

    Parameters
    ----------
    res : Result
        A run of a scenario with boxes (a fresh one or one read back).

    Returns
    -------
    dict
        ``boxes``: per box ``id``, ``final_distance`` of its centre from its goal
        (m) and ``delivered`` (within ``transport.deliver_tolerance``);
        ``delivery_time``: the first logged time after which every box stays
        within the tolerance (None if they do not end so); ``cage_time``: the
        first logged time the cage had formed (largest formation error within
        ``hold_threshold`` with every box centre inside the convex hull of the
        robot centres); ``box_escaped``: False, or the ``id`` and ``time`` of the
        first box whose centre left that hull after the cage had formed;
        ``max_contact_force``: the largest contact force on a robot (N, averaged
        over a plant step; over every step, from ``contact_force_peak``, or over
        the logged steps for logs without it); ``targets_arrival_time``: when the
        waypoint targets reached their goals (later than the written motion by
        the time hold-back held them).  Without logged boxes or samples every
        entry is None (``box_escaped`` False, no box delivered).
    """
    sc = res.scenario
    tr = sc.transport
    t = res.t
    boxes = res.arrays.get("boxes")
    goals = np.array([b.goal for b in sc.boxes], dtype=float).reshape(-1, 2)
    if boxes is None or not len(t):
        return {
            "boxes": [{"id": b.id, "final_distance": None, "delivered": False} for b in sc.boxes],
            "delivery_time": None,
            "cage_time": None,
            "box_escaped": False,
            "max_contact_force": None,
            "targets_arrival_time": None,
        }
    dist = np.hypot(*(boxes[:, :, :2] - goals[None]).transpose(2, 0, 1))
    final = dist[-1]
    entries = [
        {"id": b.id, "final_distance": float(final[j]), "delivered": bool(final[j] <= tr.deliver_tolerance)}
        for j, b in enumerate(sc.boxes)
    ]
    delivery = _first_stay(t, (dist <= tr.deliver_tolerance).all(axis=1))
    escaped: Any = False
    cage_time = None
    pose = res.pose
    if pose is not None and res.M >= 3:
        outside = np.stack([_outside_hull(pose[:, :, :2], boxes[:, j, :2]) for j in range(len(sc.boxes))], axis=1)
        formed = (res.max_error <= tr.hold_threshold) & ~outside.any(axis=1)
        if formed.any():
            k0 = int(np.argmax(formed))
            cage_time = float(t[k0])
            rows = np.flatnonzero(outside[k0:].any(axis=1))
            if rows.size:
                k = k0 + int(rows[0])
                escaped = {"id": sc.boxes[int(np.argmax(outside[k]))].id, "time": float(t[k])}
    peak = res.arrays.get("contact_force_peak")
    force = peak[-1:] if peak is not None and len(peak) else res.arrays.get("contact_force")
    return {
        "boxes": entries,
        "delivery_time": delivery,
        "cage_time": cage_time,
        "box_escaped": escaped,
        "max_contact_force": float(force.max()) if force is not None and force.size else None,
        "targets_arrival_time": _arrival_time(sc, t, res.x_E),
    }


def _has_boxes(sc: Scenario) -> bool:
    return bool(sc.boxes)


register_summary("caging", _has_boxes, delivery_summary)
