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
says for every seed.  Drawn starts are held to the rules of written ones
(:func:`start_conflict`, before anything is simulated): every robot's body (the
disc of its radius) inside the ``[world]``'s arena (clear of its walls), off
every ``[[boxes]]`` box and every obstacle, and, with a world or avoidance asked
for (``[[obstacles]]`` or a ``[safety]`` method), off the other robots' bodies
(touching is allowed).  A seed whose draw breaks one is refused
(:func:`check_starts`), naming the seed, the robot and what it hits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._arrays import Array, Mask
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
    for s in seeds:
        g = rng(s)
        poses.append(base + (2.0 * g.random((M, 3)) - 1.0) * pose_hw)
        offsets.append((2.0 * g.random((T, 2)) - 1.0) * target_hw)
        if any(spec.pose[:2]):  # (a heading alone moves no body)
            check_starts(pb, poses[-1], seed=int(s))
    return Starts(
        np.stack(poses) if poses else np.zeros((0, M, 3)),
        (np.stack(offsets) if offsets else np.zeros((0, T, 2))) if any(spec.target_position) else None,
    )


def validate(pb: Problem, seeds: Sequence[int]) -> None:
    """Refuse the first of ``seeds`` whose draw breaks the rules of a start, before any run.

    What ``corral check`` (the scenario's seed) and ``corral sweep`` (every seed
    of every grid point) call; one seed's draw at a time, so the memory is one
    start's.

    Parameters
    ----------
    pb : Problem
        The problem.
    seeds : sequence of int
        The seeds that would be run.

    Raises
    ------
    ScenarioError
        As :func:`check_starts`, naming the seed.
    """
    if any(pb.scenario.randomize.pose[:2]):
        for s in seeds:
            draw(pb, [s])


def start_conflict(pb: Problem, pose: Array) -> tuple[int, str] | None:
    """The first robot whose start breaks the rules of a start, and what it hits.

    The rules of written starts (the loader's, :mod:`corral.scenario.sections`):
    each robot's body, the disc of its radius around its centre, lies inside the
    ``[world]``'s arena (clear of its walls), off every box and every obstacle,
    and, with a world or avoidance asked for (obstacles or a ``[safety]``
    method), off every other robot's body.  Touching is allowed
    (:data:`corral.scenario.geometry.TOUCH`).

    Parameters
    ----------
    pb : Problem
        The problem (its robots' radii, world, boxes and obstacles).
    pose : (M, 3) array_like
        Centre poses ``[x, y, heading]``, finite.

    Returns
    -------
    (int, str) or None
        The robot's index and the words of what is wrong (``"lies outside the
        world's arena [0, 2] x [0, 1]"``, ``"overlaps box B"``, ...); None when
        every start is fine.

    Examples
    --------
    >>> from corral.problem import assemble
    >>> from corral.scenario import load
    >>> pb = assemble(load("transport"))
    >>> start_conflict(pb, pb.pose0) is None
    True
    >>> pose = pb.pose0.copy()
    >>> pose[1, :2] = [2.5, 0.5]
    >>> start_conflict(pb, pose)
    (1, "lies outside the world's arena [0, 2] x [0, 1]")
    """
    from ..obstacles import distance
    from ..scenario.geometry import TOUCH

    c = np.asarray(pose, dtype=float)[:, :2]
    r = np.asarray(pb.robots.radius, dtype=float)
    world, sc = pb.scenario.world, pb.scenario
    found: list[tuple[int, str]] = []

    def first(bad: Mask, what: Any) -> None:
        """Keep the lowest robot index of ``bad`` (M,), with ``what(i)``."""
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            found.append((i, what(i)))

    if world is not None:
        w, h = world.size
        out = (c[:, 0] < 0.0) | (c[:, 0] > w) | (c[:, 1] < 0.0) | (c[:, 1] > h)
        first(out, lambda i: f"lies outside the world's arena [0, {w:g}] x [0, {h:g}]")
        edges = np.stack(
            [c[:, 0] - r < -TOUCH, c[:, 0] + r > w + TOUCH, c[:, 1] - r < -TOUCH, c[:, 1] + r > h + TOUCH], axis=-1
        )
        names = ("x = 0", f"x = {w:g}", "y = 0", f"y = {h:g}")
        crossed = edges.any(axis=-1) & ~out

        def edge(i: int) -> str:
            e = names[int(np.argmax(edges[i]))]
            return f"overlaps the world's wall {e}" if world.walls else f"lies partly outside the arena (across {e})"

        first(crossed, edge)
    for b in sc.boxes:  # (geometry.point_box_distance, for every robot at once)
        co, si = np.cos(b.heading), np.sin(b.heading)
        dx, dy = c[:, 0] - b.position[0], c[:, 1] - b.position[1]
        qx, qy = np.abs(co * dx + si * dy) - 0.5 * b.size[0], np.abs(-si * dx + co * dy) - 0.5 * b.size[1]
        gap = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0) - r
        first(gap < -TOUCH, lambda i, b=b: f"overlaps box {b.id}")
    for ob, spec in zip(pb.obstacles, sc.obstacles, strict=True):
        first(distance(ob, c) - r < -TOUCH, lambda i, oid=spec.id: f"overlaps obstacle {oid}")
    if len(c) >= 2 and (world is not None or pb.obstacles or pb.safety.method != "none"):
        from scipy.spatial import cKDTree

        pairs = cKDTree(c).query_pairs(2 * float(r.max()), output_type="ndarray")
        if len(pairs):
            gap = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=-1) - r[pairs].sum(-1)
            hit = pairs[gap < -TOUCH]
            if len(hit):
                hit = np.sort(hit, axis=-1)
                j = int(np.argmin(hit[:, 1]))
                i, other = int(hit[j, 1]), int(hit[j, 0])
                found.append((i, f"overlaps robot {pb.network.followers[other]}'s start"))
    return min(found) if found else None


def check_starts(pb: Problem, pose: Array, *, seed: int | None = None, where: str | None = None) -> None:
    """Refuse start poses that break the rules of a start (:func:`start_conflict`).

    Parameters
    ----------
    pb : Problem
        The problem.
    pose : (M, 3) array_like
        Centre poses ``[x, y, heading]``, finite.
    seed : int, optional
        The seed that drew them: the message names it and ``randomize.pose``.
    where : str, optional
        Else, what gave them (``"simulate_batch: pose0[2]"``), named instead.

    Raises
    ------
    ScenarioError
        Naming the seed (or ``where``), the robot, its start and what it hits.

    Examples
    --------
    >>> from corral.problem import assemble
    >>> from corral.scenario import load
    >>> pb = assemble(load("transport"))
    >>> pose = pb.pose0.copy()
    >>> pose[0, :2] = [2.1, 0.5]
    >>> try:
    ...     check_starts(pb, pose, seed=3)
    ... except ScenarioError as e:
    ...     print(e.field, "|", e.problem.split(";")[0])
    randomize.pose | seed 3: robot R1's randomised start [2.1, 0.5] lies outside the world's arena [0, 2] x [0, 1]
    """
    hit = start_conflict(pb, pose)
    if hit is None:
        return
    i, what = hit
    name = pb.network.followers[i]
    x, y = (float(v) for v in np.asarray(pose, dtype=float)[i, :2])
    if seed is not None:
        raise ScenarioError(
            pb.scenario.source,
            "randomize.pose",
            f"seed {seed}: robot {name}'s randomised start [{x:.4g}, {y:.4g}] {what}; lower [randomize] pose"
            " (or move the robot's start)",
        )
    raise ScenarioError(where or "pose0", "", f"robot {name}'s start [{x:.4g}, {y:.4g}] {what}")
