"""What a cage can do, before any run.

The check-time analysis of a scenario with a rigid-body world (the paper's
Experiment 2), for ``corral check``:

* the **force budget**: what each box needs to slide (``friction * mass * g``)
  against what a robot pushes with when its head point lags its reference, from
  the designed law (:func:`push_forces`, :func:`push_lags`);
* **hold-back and sigma**: the held targets of :class:`corral.sim.caging.HeldTargets`
  run on a clock whose rate changes by at most ``1 / hold_ramp`` per second, so
  their accelerations are bounded by ``sigma + v_max / hold_ramp``
  (:func:`held_sigma`) instead of the motion's own sigma; the Theorem 2 bound,
  linear in sigma, grows accordingly.

Pure: the problem in, numbers and sentences out (no pymunk, no simulation).  It
sits above :mod:`corral.problem` and below :mod:`corral.report` and
:mod:`corral.sim`, which both use it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._arrays import Array
from .design import theorem2_bound
from .problem import Problem
from .targets import TargetSet, max_speed

#: Standard gravity (m/s^2); the world (:mod:`corral.sim.world`) uses the same value.
GRAVITY = 9.81


def max_target_speed(targets: TargetSet, horizon: float = 0.0) -> float:
    """The largest speed any target reaches (m/s): each motion's :func:`~corral.targets.max_speed`.

    ``horizon`` (s) is how long a motion that does not know its own is sampled.
    """
    return max((max_speed(m, horizon) for m in targets.motions), default=0.0)


def held_sigma(pb: Problem) -> float:
    """The bound on the held targets' accelerations: ``sigma + v_max / hold_ramp`` (m/s^2).

    The held targets' clock changes its rate by at most ``1 / hold_ramp`` per
    second.
    """
    return pb.targets.sigma + max_target_speed(pb.targets, pb.scenario.duration) / pb.scenario.transport.hold_ramp


def _push_gains(pb: Problem) -> tuple[Array, float, Array]:
    """The gains of each robot's push against a lag of its head point.

    For a lag e of its head point along one axis with its neighbours on
    their references and velocities matched: ``xi = d e`` (d its weighted in-degree),
    and ``|u| = c k_p d e + mu min(1, p d e / kappa)`` with ``k_p`` the position gain of
    ``K`` and ``p`` the matching entry of ``B'P``.  Returns ``(c k_p d, mu, p d / kappa)``.
    """
    d = pb.require()
    deg = np.diag(pb.network.L1)
    kp = abs(float(d.K[0, 0]))  # the x-position gain of K = -R^-1 B'P
    p = abs(float(d.P[1, 0]))  # the x-position entry of B'P (B' picks the velocity rows of P)
    layer = p * deg / d.kappa if d.law == "continuous" and d.kappa > 0 else np.full_like(deg, np.inf)
    return d.c * kp * deg, d.mu, layer


def push_forces(pb: Problem, lag: float) -> Array:
    """The force each robot pushes with when its head point lags its reference.

    The lag is along one axis with its neighbours on their references (see
    :func:`push_lags`); the force is clipped to the robot's ``max_force``.

    Parameters
    ----------
    pb : Problem
        A problem with a design.
    lag : float
        The lag (m).

    Returns
    -------
    (M,) ndarray
        Forces (N).

    Raises
    ------
    AssumptionError
        The problem has no design (:meth:`corral.problem.Problem.require`).
    """
    g, mu, layer = _push_gains(pb)
    u = g * lag + mu * np.minimum(1.0, layer * lag)
    return np.asarray(np.minimum(pb.robots.mass * u, pb.robots.max_force))


def push_lags(pb: Problem, force: float) -> Array:
    """The lag at which each robot pushes with ``force``; the inverse of :func:`push_forces`.

    Parameters
    ----------
    pb : Problem
        A problem with a design.
    force : float
        The force (N).

    Returns
    -------
    (M,) ndarray
        Lags (m); inf where ``max_force`` is below ``force``.
    """
    g, mu, layer = _push_gains(pb)
    a = force / pb.robots.mass
    inside = a / (g + mu * layer)  # within the boundary layer
    outside = np.maximum(a - mu, 0.0) / g
    lag = np.where(layer * inside <= 1.0, inside, outside)
    return np.asarray(np.where(pb.robots.max_force >= force, lag, np.inf))


def transport_check(pb: Problem) -> tuple[list[str], list[str]]:
    """The ``(notes, warnings)`` of ``corral check`` on a scenario with a world.

    Notes are one line each on the world, the force budget and what hold-back
    does to sigma and the Theorem 2 bound; warnings say when the cage cannot push
    the heaviest box within the hold threshold or mu does not exceed the held
    sigma.

    Parameters
    ----------
    pb : Problem
        The problem.

    Returns
    -------
    notes, warnings : list of str
        Both empty without a world.
    """
    sc = pb.scenario
    if sc.world is None:
        return [], []
    w = sc.world
    notes = [
        f"world: a {w.size[0]:g} x {w.size[1]:g} m arena {'with' if w.walls else 'without'} walls, "
        f"{len(sc.boxes)} box(es), rigid-body physics (pymunk) with sub-steps of at most {w.substep:g} s, "
        f"contact friction {w.contact_friction:g}; the controller sees the boxes only through the robots' poses"
    ]
    warnings: list[str] = []
    if not sc.boxes:
        return notes, warnings
    tr, d = sc.transport, pb.design
    need = [b.friction * b.mass * GRAVITY for b in sc.boxes]
    if d is not None:
        f = push_forces(pb, tr.hold_threshold)
        lags = push_lags(pb, max(need))
        can = np.isfinite(lags)
        notes.append(
            f"force budget: the boxes need {_span(need)} N each ({sum(need):.3g} N together) to slide "
            f"(friction x mass x {GRAVITY:g}); a robot lagging its reference by the hold threshold "
            f"({tr.hold_threshold:g} m) pushes {_span(f)} N ({f.sum():.3g} N for the whole cage, "
            "limited by max_force)"
            + (f"; one robot pushes the heaviest box with a lag of {_span(lags[can] * 1e3)} mm" if can.any() else "")
        )
        if f.max() < max(need):
            fmax = np.array([fo.robot.max_force or np.inf for fo in sc.followers])
            limited = bool(np.all(f >= fmax * (1 - 1e-9)))  # every robot at its force limit: the limit is at fault
            field, fix = (
                ("robot.max_force", "raise robot.max_force")
                if limited
                else ("controller.Q", "stiffen the cage: raise controller.Q's position weights (transport: 1600)")
            )
            warnings.append(
                f"{field}: within the hold threshold no robot alone can push the heaviest box "
                f"({max(need):.3g} N): the cage may stall against it and, with hold-back, wait for ever; {fix}"
            )
    if not tr.hold_back:
        notes.append("hold-back: off (the targets move as written, whatever the cage does)")
        return notes, warnings
    s0, s1 = pb.targets.sigma, held_sigma(pb)
    text = (
        f"hold-back: the targets' clock slows to a stop (over {tr.hold_ramp:g} s) while the largest formation "
        f"error exceeds {tr.hold_threshold:g} m and resumes below it, so sigma is no longer a property of the "
        f"motion alone: the held targets accelerate by up to sigma' = sigma + v_max / hold_ramp = "
        f"{s0:g} + {max_target_speed(pb.targets, pb.scenario.duration):g} / {tr.hold_ramp:g} = {s1:.4g} m/s^2"
    )
    if d is not None and d.mu > s1:
        text += f"; mu = {d.mu:g} exceeds it"
        if d.theorem2 is not None:
            b = theorem2_bound(d.riccati, d.phi, pb.network.target_weights(), s1, d.kappa)
            text += f", and the Theorem 2 bound becomes |xi_F|^2 <= {b:.4g} (from {d.theorem2:.4g})"
    elif d is not None:
        text += f"; mu = {d.mu:g} does not exceed it"
        warnings.append(
            f"controller.mu = {d.mu:g} does not exceed the held targets' sigma' = {s1:.4g}: the theorems do not "
            "cover them (raise mu or transport.hold_ramp)"
        )
    notes.append(text)
    return notes, warnings


def _span(v: Any) -> str:
    """``"a"`` or ``"a to b"`` for the smallest and largest of the values v."""
    lo, hi = float(np.min(v)), float(np.max(v))
    return f"{lo:.3g}" if f"{lo:.3g}" == f"{hi:.3g}" else f"{lo:.3g} to {hi:.3g}"
