"""The avoidance metrics of a run: gaps, contact events, recovery and the filter's work.

Registered with :func:`~corral.sim.result.register_summary` for scenarios with
``[[obstacles]]`` or a ``[safety]`` method other than ``"none"`` when this
module is imported (``build_loop`` and :func:`corral.runs.load` import it), so
the summaries of every other scenario are unchanged.  The gaps and contact
events come from the engine's contact tracker (:mod:`corral.sim.contacts`,
:attr:`Result.contacts <corral.sim.result.Result.contacts>`), which both
engines run on the plant's state at every plant step, whatever ``log_every``:
a contact shorter than the logging interval is counted.  A Result without it
(built by hand) gets them from the logged samples instead.  The rest is computed
from the logged channels: the robot centres (``pose`` for the unicycle, the
head points ``x`` for the double integrator, whose centre is its head point),
the formation errors, and the filter's ``filter_active`` and ``infeasible``
flags.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .._arrays import Array, Mask
from .metrics import convergence_index
from .result import register_summary

if TYPE_CHECKING:
    from ..obstacles import Obstacle
    from ..scenario import Scenario
    from .result import Result

#: Followers above which robot-robot gaps and contacts come from a k-d tree per
#: sample instead of every pair at once.
DENSE_MAX = 256


def centres(res: Result) -> Array:
    """(T, M, 2) the logged robot centres (the head points without a heading)."""
    pose = res.pose
    return np.asarray(pose[..., :2] if pose is not None else res.x_F[..., [0, 2]])


def robot_gaps(c: Array, radii: Array) -> Array:
    """(T, M, M) surface-to-surface gaps between robot bodies; ``inf`` on the diagonal.

    Parameters
    ----------
    c : (T, M, 2) ndarray
        Centres.
    radii : (M,) ndarray
        Body radii.

    Returns
    -------
    (T, M, M) ndarray
        ``|c_i - c_j| - r_i - r_j``.

    Examples
    --------
    >>> robot_gaps(np.array([[[0.0, 0.0], [1.0, 0.0]]]), np.array([0.1, 0.2]))[0].round(12).tolist()
    [[inf, 0.7], [0.7, inf]]
    """
    d = np.linalg.norm(c[:, :, None, :] - c[:, None, :, :], axis=-1) - radii[:, None] - radii[None, :]
    d[:, np.arange(len(radii)), np.arange(len(radii))] = np.inf
    return np.asarray(d)


def obstacle_gaps(c: Array, radii: Array, obstacles: tuple[Obstacle, ...]) -> Array:
    """(T, M, K) gaps between each robot body and each obstacle (negative: the body is in it)."""
    from ..obstacles import distance

    if not obstacles:
        return np.zeros((*c.shape[:2], 0))
    return np.asarray(np.stack([distance(ob, c) - radii for ob in obstacles], axis=-1))


def contact_events(contact: Mask) -> int:
    """Number of times a pair enters contact: contact at a sample but not at the one before.

    Parameters
    ----------
    contact : (T, ...) bool ndarray
        Whether each pair is in contact at each sample (a contact at the first
        sample counts as one event).

    Examples
    --------
    >>> contact_events(np.array([[False], [True], [True], [False], [True]]))
    2
    """
    if not len(contact):
        return 0
    entered = contact[1:] & ~contact[:-1]
    return int(contact[0].sum() + entered.sum())


def recovery_time(t: Array, max_err: Array, near: Mask, tolerance: float) -> float | None:
    """From leaving the last obstacle's range until the formation error is back below ``tolerance``.

    Parameters
    ----------
    t : (T,) ndarray
        Logged times.
    max_err : (T,) ndarray
        Largest formation error at each sample.
    near : (T,) bool ndarray
        Whether some robot is within sensing range of some obstacle.
    tolerance : float
        The scenario's tolerance (m).

    Returns
    -------
    float or None
        ``t[k] - t[j]`` where ``j`` is the first sample after the last one with a
        robot in range and ``k >= j`` the first from which the error stays below
        ``tolerance``; None when no robot was ever in range, when one still is at
        the end, or when the error does not settle.

    Examples
    --------
    >>> t = np.arange(6.0)
    >>> recovery_time(t, np.array([0, 0, 5, 5, 0, 0.0]), np.array([0, 1, 1, 0, 0, 0], bool), 0.1)
    1.0
    """
    if not near.any() or near[-1]:
        return None
    j = int(len(near) - np.argmax(near[::-1]))
    k = j + int(convergence_index(max_err[j:], tolerance))
    return float(t[k] - t[j]) if k < len(t) else None


def flagged_steps(res: Result, channel: str) -> int:
    """Control steps at which some robot's ``channel`` flag is set (at the logged samples)."""
    flags = res.arrays.get(channel)
    if flags is None or not len(flags):
        return 0
    sc = res.scenario
    any_set = np.asarray(flags).reshape(len(flags), -1).max(axis=1) > 0.5
    control_step = np.floor(np.asarray(res.t) / (sc.dt * sc.hold) + 1e-6).astype(np.int64)  # the update held
    control_step = np.minimum(control_step, (sc.steps - 1) // sc.hold)  # the last sample holds the last update
    return int(np.unique(control_step[any_set]).size)


def avoidance_summary(res: Result) -> dict[str, Any]:
    """The avoidance metrics of a run (summary.json and ``corral sweep`` columns).

    Parameters
    ----------
    res : Result
        A run of a scenario with obstacles or a safety method.

    Returns
    -------
    dict
        ``min_gap``: the smallest surface-to-surface gap between two robot bodies
        over every plant step (m; None with one robot); ``min_obstacle_gap``:
        the smallest gap between a robot body and an obstacle (m; None without
        obstacles); ``collisions``: contact events, a robot pair or a robot and
        an obstacle entering contact (gap below 0) from one plant step to the
        next (these three from ``res.contacts``, the engine's tracker; for a
        Result without it, over the logged samples: :func:`logged_contacts`);
        ``recovery_time`` (:func:`recovery_time`, s, or None);
        ``filter_active_steps`` and ``infeasible_steps``: control steps at which
        some robot's filter changed its input, or found its QP infeasible (0
        without a filter).
    """
    from ..problem import obstacle

    sc: Scenario = res.scenario
    c = centres(res)
    radii = np.array([f.robot.radius for f in sc.followers], dtype=float)
    T = c.shape[0]
    obs = tuple(obstacle(o) for o in sc.obstacles)
    og = obstacle_gaps(c, radii, obs)
    tracked = res.contacts if res.contacts is not None else logged_contacts(c, radii, og)
    near: Mask = np.asarray((og < sc.safety.range).any(axis=(1, 2)) if og.size else np.zeros(T, bool))
    return {
        "min_gap": tracked["min_gap"],
        "min_obstacle_gap": tracked["min_obstacle_gap"],
        "collisions": int(tracked["collisions"]),
        "recovery_time": recovery_time(np.asarray(res.t), np.asarray(res.max_error), near, sc.tolerance),
        "filter_active_steps": flagged_steps(res, "filter_active"),
        "infeasible_steps": flagged_steps(res, "infeasible"),
    }


def logged_contacts(c: Array, radii: Array, og: Array) -> dict[str, Any]:
    """``min_gap``, ``min_obstacle_gap`` and ``collisions`` over the logged samples only.

    Parameters
    ----------
    c : (T, M, 2) ndarray
        The logged centres.
    radii : (M,) ndarray
        Body radii.
    og : (T, M, K) ndarray
        :func:`obstacle_gaps` of ``c``.

    Returns
    -------
    dict
        As :attr:`corral.sim.result.Result.contacts`, with the contacts counted
        from one logged sample to the next (a contact between two samples is
        missed): what :func:`avoidance_summary` reports for a Result without
        the engine's tracker.

    Examples
    --------
    >>> c = np.array([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [0.1, 0.0]]])
    >>> logged_contacts(c, np.array([0.1, 0.1]), np.zeros((2, 2, 0)))
    {'min_gap': -0.1, 'min_obstacle_gap': None, 'collisions': 1}
    """
    T, M = c.shape[:2]
    collisions = 0
    min_gap: float | None = None
    if M >= 2 and T:
        if M <= DENSE_MAX:
            g = robot_gaps(c, radii)
            min_gap = float(g.min())
            iu = np.triu_indices(M, 1)
            collisions += contact_events(g[:, iu[0], iu[1]] < 0)
        else:  # pairs within reach of each other, from a k-d tree per sample
            from scipy.spatial import cKDTree

            best, before = np.inf, set[tuple[int, int]]()
            for k in range(T):
                tree = cKDTree(c[k])
                d, j = tree.query(c[k], k=2)
                best = min(best, float((d[:, 1] - radii - radii[j[:, 1]]).min()))
                pairs = tree.query_pairs(2 * float(radii.max()), output_type="ndarray")
                gap = np.linalg.norm(c[k, pairs[:, 0]] - c[k, pairs[:, 1]], axis=-1) - radii[pairs].sum(-1)
                now = {(int(a), int(b)) for a, b in pairs[gap < 0]}
                collisions += len(now - before)
                best, before = min(best, float(gap.min()) if gap.size else best), now
            min_gap = best
    min_obstacle_gap = float(og.min()) if og.size else None
    collisions += contact_events(og < 0) if og.size else 0
    return {"min_gap": min_gap, "min_obstacle_gap": min_obstacle_gap, "collisions": collisions}


def applies(sc: Scenario) -> bool:
    """Whether a run of ``sc`` gets the avoidance metrics: it has obstacles or a safety method."""
    return bool(sc.obstacles) or sc.safety.method != "none"


def _metrics(res: Result) -> Mapping[str, Any]:
    return avoidance_summary(res)


register_summary("avoidance", applies, _metrics)
