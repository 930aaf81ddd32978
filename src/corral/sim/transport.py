"""Object transportation by caging (the paper's Experiment 2), as stages of the
ordinary loop.  Nothing in the controller knows about boxes:

* the plant is the rigid-body :class:`~corral.sim.world.World` (pymunk) when the
  scenario has a ``[world]``: boxes move only by contact with the robots;
* the virtual targets are the scenario's ordinary ``[[targets]]``; with
  ``transport.hold_back`` they come from :class:`HeldTargets`, whose clock slows
  to a stop while the cage's largest formation error is above
  ``hold_threshold`` and speeds up again once it is back below, so the cage
  never outruns the boxes (beyond the paper);
* :class:`WorldProbe` logs the box poses (``boxes`` (T, nb, 3)) and the contact
  forces on the robots (``contact_force`` (T, M), N, averaged over each step);
* :func:`transport_summary` adds the delivery metrics to ``summary.json`` and
  :func:`transport_notes` the force budget and the effect of hold-back on the
  bound sigma to ``corral check``.

:func:`loop_overrides` is the one hook the engine calls: an empty dict for a
scenario without a world, so such a scenario runs exactly as before.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._arrays import Array, Mask
from ..problem import Problem
from ..targets import ConstantVelocity, TargetSet, Waypoints
from .stages import Observation, Sensed

if TYPE_CHECKING:
    from ..scenario import Scenario
    from .result import Result
    from .world import World

#: Standard gravity (m/s^2); the same value as :data:`corral.sim.world.GRAVITY`.
GRAVITY = 9.81


# ----------------------------------------------------------------------------- the stages


def world_plant(pb: Problem) -> World:
    """The rigid-body world of a scenario with a ``[world]`` (imports pymunk)."""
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
    )


def cage_error(obs: Observation, S: Array) -> Array:
    """(B,) the largest formation error over all followers: the distance of each head
    point from its reference ``h_i + (S x_E)_i`` (the summary's error)."""
    ref = obs.h + np.matmul(S, obs.targets)
    d = obs.heads[..., [0, 2]] - ref[..., [0, 2]]
    return np.asarray(np.sqrt((d * d).sum(axis=-1)).max(axis=-1, initial=0.0))


@dataclass(frozen=True)
class HeldTargets:
    """The targets' closed-form motion run on a virtual clock that waits for the cage.

    State: ``(tau, rate)``, each (B,): the virtual time and the clock's rate in
    [0, 1].  The rate falls by ``dt / ramp`` per step while the largest
    formation error is above ``threshold`` (down to 0: paused) and rises by as
    much while it is not (up to 1: the motion as written); it starts at 0, so
    the targets wait for the cage to form first.  A target's state at virtual
    time tau is its closed-form position with its velocity scaled by the rate,
    so position and velocity stay consistent (the velocity is the derivative of
    the position along the run).  Its acceleration is then
    ``rate^2 a(tau) + rate' v(tau)``, bounded by ``sigma + v_max / ramp``: see
    :func:`held_sigma`.
    """

    targets: TargetSet
    S: Array
    threshold: float
    ramp: float

    @classmethod
    def for_problem(cls, pb: Problem) -> HeldTargets:
        if pb.steady is None:
            raise ValueError("no steady state: L1 is singular")
        tr = pb.scenario.transport
        return cls(pb.targets, pb.steady.S, tr.hold_threshold, tr.hold_ramp)

    def initial(self, batch: int) -> tuple[Array, Array]:
        return np.zeros(batch), np.zeros(batch)

    def states(self, ts: tuple[Array, Array], t: float, sensed: Sensed) -> Array:
        tau, rate = ts
        out = np.stack([self.targets.states(float(v)) for v in tau])
        out[..., [1, 3]] *= rate[:, None, None]
        return out

    def advance(self, ts: tuple[Array, Array], obs: Observation, dt: float) -> tuple[Array, Array]:
        tau, rate = ts
        formed = cage_error(obs, self.S) <= self.threshold
        new = np.clip(rate + np.where(formed, dt, -dt) / self.ramp, 0.0, 1.0)
        return tau + 0.5 * dt * (rate + new), new


@dataclass(frozen=True)
class WorldProbe:
    """Logs what the world reports beyond the robots: ``boxes`` (B, nb, 3) and
    ``contact_force`` (B, M); a channel the plant does not report is left out."""

    def __call__(self, obs: Observation) -> Mapping[str, Array]:
        return {k: obs.extra[k] for k in ("boxes", "contact_force") if k in obs.extra}


def loop_overrides(pb: Problem) -> dict[str, Any]:
    """The stages that replace the defaults of :func:`~corral.sim.engine.build_loop` for
    a scenario with a ``[world]``: ``plant``, ``targets`` (with hold-back and boxes)
    and ``probes``; empty for a scenario without one."""
    sc = pb.scenario
    if sc.world is None:
        return {}
    out: dict[str, Any] = {"plant": world_plant(pb), "probes": (WorldProbe(),)}
    if sc.boxes and sc.transport.hold_back:
        out["targets"] = HeldTargets.for_problem(pb)
    return out


# ----------------------------------------------------------------------------- metrics


def _outside_hull(points: Array, p: Array) -> Mask:
    """(T,) whether p (T, 2) lies outside the convex hull of points (T, n, 2): seen
    from p, the points leave an angular gap wider than pi.  On the hull counts as inside."""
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
    """First logged time after which every waypoint target rests at its last waypoint."""
    ends = [(k, tg.waypoints[-1]) for k, tg in enumerate(sc.targets) if tg.motion == "waypoints"]
    if not ends or not len(t):
        return None
    ok = np.ones(len(t), dtype=bool)
    for k, (x, y) in ends:
        ok &= np.hypot(x_E[:, k, 0] - x, x_E[:, k, 2] - y) <= 1e-9 * (1 + abs(x) + abs(y))
    return _first_stay(t, ok)


def transport_summary(res: Result) -> dict[str, Any]:
    """The delivery metrics of a run with boxes (for ``summary.json``).

    boxes : per box ``id``, ``final_distance`` of its centre from its goal (m) and
    ``delivered`` (within ``transport.deliver_tolerance``); delivery_time : the
    first logged time after which every box stays within the tolerance (None if
    they do not end so); cage_time : the first logged time the cage had formed
    (largest formation error within ``hold_threshold`` with every box centre
    inside the convex hull of the robot centres); box_escaped : False, or the
    ``id`` and ``time`` of the first box whose centre left that hull after the
    cage had formed; max_contact_force : the largest contact force on a robot
    (N, averaged over a plant step, at the logged steps); targets_arrival_time :
    when the waypoint targets reached their goals (later than the written
    motion by the time hold-back held them).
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
    force = res.arrays.get("contact_force")
    return {
        "boxes": entries,
        "delivery_time": delivery,
        "cage_time": cage_time,
        "box_escaped": escaped,
        "max_contact_force": float(force.max()) if force is not None and force.size else None,
        "targets_arrival_time": _arrival_time(sc, t, res.x_E),
    }


# ----------------------------------------------------------------------------- the check report


def max_target_speed(targets: TargetSet) -> float:
    """The largest speed any target reaches (m/s)."""
    v = 0.0
    for m in targets.motions:
        if isinstance(m, Waypoints) and m.waypoints:
            v = max(v, m.speed)
        elif isinstance(m, ConstantVelocity):
            v = max(v, math.hypot(*m.velocity))
    return v


def held_sigma(pb: Problem) -> float:
    """The bound on the held targets' accelerations: ``sigma + v_max / hold_ramp``
    (the clock's rate changes by at most ``1 / hold_ramp`` per second)."""
    return pb.targets.sigma + max_target_speed(pb.targets) / pb.scenario.transport.hold_ramp


def _push_gains(pb: Problem) -> tuple[Array, float, Array]:
    """Per robot, for a lag e of its head point along one axis with its neighbours on
    their references and velocities matched: ``xi = d e`` (d its weighted in-degree),
    and ``|u| = c k_p d e + mu min(1, p d e / kappa)`` with ``k_p`` the position gain of
    ``K`` and ``p`` the matching entry of ``B'P``.  Returns ``(c k_p d, mu, p d / kappa)``."""
    d = pb.require()
    deg = np.diag(pb.network.L1)
    kp = abs(float(d.K[0, 0]))  # the x-position gain of K = -R^-1 B'P
    p = abs(float(d.P[1, 0]))  # the x-position entry of B'P (B' picks the velocity rows of P)
    layer = p * deg / d.kappa if d.law == "continuous" and d.kappa > 0 else np.full_like(deg, np.inf)
    return d.c * kp * deg, d.mu, layer


def push_forces(pb: Problem, lag: float) -> Array:
    """(M,) the force (N) each robot pushes with when its head point lags its reference
    by ``lag`` (m) as in :func:`_push_gains`, clipped to its ``max_force``."""
    g, mu, layer = _push_gains(pb)
    u = g * lag + mu * np.minimum(1.0, layer * lag)
    return np.asarray(np.minimum(pb.robots.mass * u, pb.robots.max_force))


def push_lags(pb: Problem, force: float) -> Array:
    """(M,) the lag (m) at which each robot pushes with ``force`` (N) as in
    :func:`_push_gains` (inf where ``max_force`` is below it)."""
    g, mu, layer = _push_gains(pb)
    a = force / pb.robots.mass
    inside = a / (g + mu * layer)  # within the boundary layer
    outside = np.maximum(a - mu, 0.0) / g
    lag = np.where(layer * inside <= 1.0, inside, outside)
    return np.asarray(np.where(pb.robots.max_force >= force, lag, np.inf))


def transport_notes(pb: Problem) -> list[str]:
    """Lines for ``corral check`` on a scenario with boxes: the world, the force
    budget and what hold-back does to sigma and the Theorem 2 bound."""
    sc = pb.scenario
    if sc.world is None:
        return []
    w = sc.world
    lines = [
        f"world: a {w.size[0]:g} x {w.size[1]:g} m arena {'with' if w.walls else 'without'} walls, "
        f"{len(sc.boxes)} box(es), rigid-body physics (pymunk) with sub-steps of at most {w.substep:g} s, "
        f"contact friction {w.contact_friction:g}; the controller sees the boxes only through the robots' poses"
    ]
    if not sc.boxes:
        return lines
    tr = sc.transport
    need = [b.friction * b.mass * GRAVITY for b in sc.boxes]
    if pb.design is not None:
        f = push_forces(pb, tr.hold_threshold)
        lags = push_lags(pb, max(need))
        can = np.isfinite(lags)
        lines.append(
            f"force budget: the boxes need {_span(need)} N each ({sum(need):.3g} N together) to slide "
            f"(friction x mass x {GRAVITY:g}); a robot lagging its reference by the hold threshold "
            f"({tr.hold_threshold:g} m) pushes {_span(f)} N ({f.sum():.3g} N for the whole cage, "
            "limited by max_force)"
            + (f"; one robot pushes the heaviest box with a lag of {_span(lags[can] * 1e3)} mm" if can.any() else "")
        )
        if f.max() < max(need):
            lines.append(
                f"warning: within the hold threshold no robot alone can push the heaviest box ({max(need):.3g} N): "
                "the cage may stall against it and, with hold-back, wait for ever"
            )
    if not tr.hold_back:
        lines.append("hold-back: off (the targets move as written, whatever the cage does)")
        return lines
    s0, s1 = pb.targets.sigma, held_sigma(pb)
    text = (
        f"hold-back: the targets' clock slows to a stop (over {tr.hold_ramp:g} s) while the largest formation "
        f"error exceeds {tr.hold_threshold:g} m and resumes below it, so sigma is no longer a property of the "
        f"motion alone: the held targets accelerate by up to sigma' = sigma + v_max / hold_ramp = "
        f"{s0:g} + {max_target_speed(pb.targets):g} / {tr.hold_ramp:g} = {s1:.4g} m/s^2"
    )
    d = pb.design
    if d is not None:
        if d.mu > s1:
            text += f"; mu = {d.mu:g} exceeds it"
            if d.theorem2 is not None:
                from ..design import theorem2_bound

                b = theorem2_bound(d.riccati, d.phi, pb.network.target_weights(), s1, d.kappa)
                text += f", and the Theorem 2 bound becomes |xi_F|^2 <= {b:.4g} (from {d.theorem2:.4g})"
        else:
            lines.append(text)
            lines.append(
                f"warning: mu = {d.mu:g} does not exceed the held sigma' = {s1:.4g}: the theorems do not "
                "cover the held targets (raise mu or transport.hold_ramp)"
            )
            return lines
    lines.append(text)
    return lines


def _span(v: Any) -> str:
    """``"a"`` or ``"a to b"`` for the smallest and largest of the values v."""
    lo, hi = float(np.min(v)), float(np.max(v))
    return f"{lo:.3g}" if f"{lo:.3g}" == f"{hi:.3g}" else f"{lo:.3g} to {hi:.3g}"
