"""Randomised starts: the one place the ``[randomize]`` draws are made.

They are made for ``corral run`` (:func:`~corral.sim.engine.simulate`, the
scenario's own seed) and for batches over seeds
(:func:`~corral.sim.engine.simulate_seeds`), so copy b of a batch over seeds is
exactly the run with ``seed = seeds[b]``.

For one seed the generator is ``numpy.random.default_rng(seed)`` (a negative
seed is taken modulo 2^64), and two draws are made, always, in this order:

1. ``(M, 3)`` uniform numbers in [-1, 1), times ``randomize.pose``, added to the
   followers' initial ``[x, y, heading]`` (file order);
2. ``(T, 2)`` uniform numbers in [-1, 1), times ``randomize.target_position``,
   added to every target's position: its whole motion (waypoints included) is
   shifted by that offset.

A scenario without ``[randomize]`` (every half-width zero) starts where its file
says for every seed.  With avoidance asked for (``[[obstacles]]`` or a
``[safety]`` method), a drawn start whose robot body overlaps an obstacle or
another robot's is refused (:func:`check_apart`), naming the seed and both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._arrays import Array
from ..errors import ScenarioError
from ..problem import Problem


@dataclass(frozen=True)
class Starts:
    """The starts of B copies.

    Attributes
    ----------
    pose0 : (B, M, 3) ndarray
        Centre poses ``[x, y, heading]``.
    target_offsets : (B, T, 2) ndarray or None
        Shifts of the targets' positions (m), or None when the targets are not
        randomised (every copy uses the file's).
    """

    pose0: Array
    target_offsets: Array | None


def rng(seed: int) -> np.random.Generator:
    """The generator of one seed (``default_rng``; negative seeds modulo 2^64)."""
    return np.random.default_rng(int(seed) % 2**64)


def draw(pb: Problem, seeds: Sequence[int]) -> Starts:
    """The randomised starts of ``pb`` for each of ``seeds`` (see the module docstring).

    Parameters
    ----------
    pb : Problem
        The problem; its scenario's ``[randomize]`` gives the half-widths.
    seeds : sequence of int
        One seed per copy.

    Returns
    -------
    Starts
        Copy b is exactly the start of the run with ``seed = seeds[b]``.

    Examples
    --------
    >>> from corral.problem import assemble
    >>> from corral.scenario import load
    >>> pb = assemble(load("rendezvous", ["randomize.pose=[0.1, 0.1, 0.0]"]))
    >>> s = draw(pb, [0, 1, 0])
    >>> s.pose0.shape, s.target_offsets is None
    ((3, 4, 3), True)
    >>> bool((s.pose0[0] == s.pose0[2]).all()), bool((s.pose0[0] != s.pose0[1]).any())
    (True, True)
    """
    spec = pb.scenario.randomize
    base = np.asarray(pb.pose0, dtype=float)
    M, T = base.shape[0], len(pb.network.targets)
    if not spec.active:
        return Starts(np.repeat(base[None], len(seeds), axis=0), None)
    pose_hw, target_hw = np.asarray(spec.pose, dtype=float), np.asarray(spec.target_position, dtype=float)
    poses, offsets = [], []
    avoid = bool(pb.obstacles) or pb.safety.method != "none"
    for s in seeds:
        g = rng(s)
        poses.append(base + (2.0 * g.random((M, 3)) - 1.0) * pose_hw)
        offsets.append((2.0 * g.random((T, 2)) - 1.0) * target_hw)
        if avoid and any(spec.pose[:2]):
            check_apart(pb, poses[-1], s)
    return Starts(
        np.stack(poses) if poses else np.zeros((0, M, 3)),
        (np.stack(offsets) if offsets else np.zeros((0, T, 2))) if any(spec.target_position) else None,
    )


def check_apart(pb: Problem, pose: Array, seed: int) -> None:
    """Refuse a drawn start whose robot body overlaps an obstacle or another robot's body.

    Parameters
    ----------
    pb : Problem
        The problem (its robots' radii, its obstacles).
    pose : (M, 3) ndarray
        The drawn centre poses.
    seed : int
        The seed that drew them (named in the message).

    Raises
    ------
    ScenarioError
        On ``randomize.pose``, naming the seed, the robot and the obstacle or the
        other robot (touching is allowed).
    """
    from ..obstacles import distance
    from ..scenario.geometry import TOUCH

    names, r, c = pb.network.followers, np.asarray(pb.robots.radius), pose[:, :2]
    src = pb.scenario.source
    for ob in pb.obstacles:
        gap = distance(ob, c) - r
        if (gap < -TOUCH).any():
            i = int(np.argmin(gap))
            raise ScenarioError(
                src,
                "randomize.pose",
                f"seed {seed}: robot {names[i]}'s start overlaps obstacle {ob.id}; shrink the pose"
                " half-widths or move the obstacle",
            )
    if len(c) < 2:
        return
    from scipy.spatial import cKDTree

    pairs = cKDTree(c).query_pairs(2 * float(r.max()), output_type="ndarray")
    if len(pairs):
        gap = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=-1) - r[pairs].sum(-1)
        if (gap < -TOUCH).any():
            i, j = sorted(int(k) for k in pairs[int(np.argmin(gap))])
            raise ScenarioError(
                src,
                "randomize.pose",
                f"seed {seed}: robot {names[j]}'s start overlaps robot {names[i]}'s; shrink"
                " the pose half-widths or space the robots out",
            )
