"""Pictures of a run (matplotlib, Agg-safe).  Knows results, not engines.

:func:`plot_trajectories` and :func:`plot_error` take a
:class:`~corral.sim.result.Result` (a fresh one or one :func:`corral.runs.load`
read back) and return a figure; the run folder's ``trajectories.png`` and
``error.png`` are their writers in :mod:`corral.runs`.  A Result does not draw
itself: the simulator stays below the pictures.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..scenario import Scenario
    from ..sim.result import Result


#: Largest team whose robots are named in the pictures (a swarm's would hide the plot).
MAX_LABELLED = 24
#: Most vertices a drawn line gets.  A long run logs 10^5 samples a robot or more,
#: which matplotlib copies several times over while it draws (a 3-minute run logged
#: at 1 kHz took 136 MB for its two pictures, as much as the log itself); a picture
#: a thousand pixels wide shows no more than this.
MAX_POINTS = 5000
#: Most vertices a picture gets over all its lines (a swarm's paths share them).
MAX_VERTICES = 2_000_000
#: Subgroup colours (they repeat beyond eight subgroups, without a legend entry).
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def per_line(lines: int) -> int:
    """Vertices each of ``lines`` lines gets: :data:`MAX_POINTS`, fewer for many lines.

    Parameters
    ----------
    lines : int
        How many lines the picture draws.

    Returns
    -------
    int
        :data:`MAX_VERTICES` shared among them, at most :data:`MAX_POINTS` and
        at least 4.

    Examples
    --------
    >>> per_line(5), per_line(10_000)
    (5000, 200)
    """
    return max(4, min(MAX_POINTS, MAX_VERTICES // max(1, lines)))


def thinned(n: int, limit: int = MAX_POINTS) -> Any:
    """Indices of n samples thinned evenly to at most ``limit``, the first and last kept.

    For paths in the plane: the robots move little between two kept samples.

    Parameters
    ----------
    n : int
        The number of samples.
    limit : int
        The most indices to keep.

    Returns
    -------
    (P,) ndarray of int
        Increasing indices, P <= ``limit`` (all n of them when n <= ``limit``).

    Examples
    --------
    >>> thinned(10, 4)
    array([0, 3, 6, 9])
    """
    if n <= limit:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, limit).round().astype(np.intp))


def envelope(y: Any, limit: int = MAX_POINTS) -> Any:
    """Indices of time series thinned so that the drawn lines keep their envelopes.

    For each series: the first and last sample and, in each of
    ``(limit - 2) // 2`` equal runs of samples, its smallest and its largest, in
    time order, so that the drawn line has the series' envelope (a spike one
    sample long is still drawn).  Indices repeat where a run's smallest sample is
    its largest.

    Parameters
    ----------
    y : (n, ...) ndarray
        The time series, a series a column.
    limit : int
        The most indices to keep a series.

    Returns
    -------
    (P, ...) ndarray of int
        Indices into ``y``'s first axis, a column per series (P <= ``limit``;
        every index when n <= ``limit``); ``np.take_along_axis(y, idx, axis=0)``
        gives the values.

    Examples
    --------
    >>> y = np.array([0.0, 1.0, 0.0, 5.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    >>> envelope(y, 6)  # two runs of five: each keeps its low and its high
    array([0, 0, 3, 5, 6, 9])
    >>> y[envelope(y, 6)]  # the spike at 5 is kept
    array([0., 0., 5., 0., 2., 0.])
    """
    n = len(y)
    if n <= limit:
        return np.broadcast_to(np.arange(n).reshape((n,) + (1,) * (y.ndim - 1)), y.shape).copy()
    buckets = max(1, (limit - 2) // 2)
    k = -(-n // buckets)
    tail = np.broadcast_to(y[-1:], (buckets * k - n, *y.shape[1:]))
    padded = np.concatenate([y, tail]).reshape(buckets, k, *y.shape[1:])
    base = (np.arange(buckets) * k).reshape((buckets,) + (1,) * (y.ndim - 1))
    lo, hi = base + padded.argmin(axis=1), base + padded.argmax(axis=1)
    pairs = np.stack([np.minimum(lo, hi), np.maximum(lo, hi)], axis=1).reshape(2 * buckets, *y.shape[1:])
    ends = np.zeros((1, *y.shape[1:]), dtype=np.intp)
    return np.minimum(np.concatenate([ends, pairs, ends + n - 1]), n - 1)


def _axes(ax: Any, size: tuple[float, float]) -> tuple[Figure, Any]:
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.add_subplot()


def plot_trajectories(res: Result, ax: Any = None) -> Figure:
    """X-Y paths of the robots and the targets (as the paper's Fig. 3a).

    Head points (centres for the unicycle), start o, end diamond, targets as red
    stars; a run in a world adds the arena, the robots' bodies and the boxes;
    ``[[obstacles]]`` are drawn grey (walls as thick segments).
    Each kind of mark is one artist for the whole team (a swarm of 10^4 draws in
    seconds); long runs are thinned (:func:`thinned`, :func:`per_line`).

    Parameters
    ----------
    res : Result
        The run, with at least one sample.
    ax : matplotlib Axes, optional
        Where to draw; by default a new figure (not attached to pyplot).

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (``ax``'s, if given).

    Examples
    --------
    >>> from corral import assemble, load, simulate
    >>> res = simulate(assemble(load("rendezvous", ["duration=0.2"])), engine="reference")
    >>> fig = plot_trajectories(res)
    >>> fig.axes[0].get_title()
    'rendezvous: trajectories (unicycle, continuous law)'
    """
    from matplotlib.collections import LineCollection

    fig, ax = _axes(ax, (7.0, 5.0))
    groups = list(res.subgroups)
    colour_of, cols = colours(res.scenario)
    keep = thinned(len(res.t), per_line(res.M + len(res.targets)))
    paths = res.pose[keep, :, :2] if res.pose is not None else res.x_F[keep][:, :, [0, 2]]  # (P, M, 2)
    # marks shrink with the team beyond MAX_LABELLED robots (a swarm's would cover its paths)
    size = min(1.0, MAX_LABELLED / max(1, res.M + len(res.targets)))
    lw = 1.0 if res.M <= MAX_LABELLED else 0.5
    ax.add_collection(LineCollection(list(np.swapaxes(paths, 0, 1)), colors=cols, lw=lw, alpha=0.9))
    ax.scatter(paths[0, :, 0], paths[0, :, 1], s=49 * size, marker="o", facecolors="none", edgecolors=cols, zorder=3)
    ax.scatter(paths[-1, :, 0], paths[-1, :, 1], s=36 * size, marker="D", c=cols, zorder=3)
    if res.M <= MAX_LABELLED:
        for i, fid in enumerate(res.followers):
            ax.annotate(fid, paths[-1, i], textcoords="offset points", xytext=(4, 4), fontsize=8, color=cols[i])
    xe = res.x_E[keep][:, :, 0:3:2]  # (P, T, 2)
    ax.add_collection(LineCollection(list(np.swapaxes(xe, 0, 1)), colors="red", lw=lw, linestyles=":"))
    ax.scatter(xe[-1, :, 0], xe[-1, :, 1], s=144 * size, marker="*", c="red", zorder=3)
    if len(res.targets) <= MAX_LABELLED:
        for k, tid in enumerate(res.targets):
            ax.annotate(tid, xe[-1, k], textcoords="offset points", xytext=(5, -10), fontsize=8, color="red")
    if res.scenario.world is not None:
        _draw_world(res, ax, cols)
    if res.scenario.obstacles:
        draw_obstacles(res.scenario, ax)
    for g in groups if len(groups) <= len(COLOURS) else ():  # beyond, colours repeat: no legend entry
        ax.plot([], [], color=colour_of[g], label=f"subgroup {g}")
    ax.plot([], [], "o", mfc="none", color="k", label="start")
    ax.plot([], [], "D", color="k", label="end")
    ax.plot([], [], "*", color="red", label="target")
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{res.scenario.name}: trajectories ({res.dynamics}, {res.law} law)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def colours(scenario: Scenario) -> tuple[dict[str, str], list[str]]:
    """The subgroups' colours (:data:`COLOURS`, repeating) and each follower's.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.

    Returns
    -------
    colour_of : dict of str to str
        Each subgroup's colour, by id.
    per_follower : list of str
        Each follower's colour (its subgroup's), file order.
    """
    colour_of = {g.id: COLOURS[i % len(COLOURS)] for i, g in enumerate(scenario.subgroups)}
    return colour_of, [colour_of[f.subgroup] for f in scenario.followers]


def draw_obstacles(scenario: Scenario, ax: Any) -> None:
    """Draw the ``[[obstacles]]``: circles and polygons filled grey, walls as thick segments, each named.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    ax : matplotlib Axes
        Where to draw.
    """
    from matplotlib.patches import Circle, Polygon

    style = {"fc": "0.75", "ec": "0.3", "lw": 1.0, "zorder": 2}
    for o in scenario.obstacles:
        if o.shape == "circle":
            ax.add_patch(Circle(o.center, o.radius, **style))
            where = o.center
        elif o.shape == "polygon":
            ax.add_patch(Polygon(np.array(o.vertices), closed=True, **style))
            where = tuple(np.mean(o.vertices, axis=0))
        else:
            (x0, y0), (x1, y1) = o.points
            ax.plot([x0, x1], [y0, y1], "-", color="0.3", lw=3.0, solid_capstyle="round", zorder=2)
            where = ((x0 + x1) / 2, (y0 + y1) / 2)
        if len(scenario.obstacles) <= MAX_LABELLED:
            ax.annotate(o.id, where, ha="center", va="center", fontsize=7, color="0.15", zorder=4)
    ax.fill([], [], fc="0.75", ec="0.3", label="obstacle")


def box_outline(pose: Any, size: Any) -> Any:
    """(5, 2) closed outline of a box of ``size`` at ``pose`` (x, y, heading).

    Parameters
    ----------
    pose : (3,) array_like
        The box's centre and heading (m, m, rad).
    size : (2,) array_like
        Its width and height (m).

    Returns
    -------
    (5, 2) ndarray
        The corners, the first repeated at the end.
    """
    x, y, th = pose
    hw, hh = 0.5 * size[0], 0.5 * size[1]
    corners = np.array([[hw, hh], [-hw, hh], [-hw, -hh], [hw, -hh], [hw, hh]])
    c, s = np.cos(th), np.sin(th)
    return corners @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def draw_arena(scenario: Scenario, ax: Any) -> None:
    """Draw the world's arena (thick where it has walls); nothing without a world.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    ax : matplotlib Axes
        Where to draw.
    """
    from matplotlib.patches import Rectangle

    if scenario.world is None:
        return
    w, h = scenario.world.size
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=2.5 if scenario.world.walls else 0.8, ec="0.4"))


def _draw_world(res: Result, ax: Any, colours: list[str]) -> None:
    """The arena, the robots' bodies at the end, and each box.

    Each box: its outline at the start (dashed) and at the end (filled), the
    path of its centre and its goal (x, with the delivery tolerance as a circle).
    """
    from matplotlib.patches import Circle

    sc = res.scenario
    draw_arena(sc, ax)
    if res.pose is not None:
        for i, f in enumerate(sc.followers):
            x, y = res.pose[-1, i, :2]
            ax.add_patch(Circle((x, y), f.robot.radius, fill=False, ec=colours[i], lw=1.0))
    boxes = res.arrays.get("boxes")
    if boxes is None or not len(boxes):
        return
    tol = sc.transport.deliver_tolerance
    for j, b in enumerate(sc.boxes):
        start, end = box_outline(boxes[0, j], b.size), box_outline(boxes[-1, j], b.size)
        ax.plot(start[:, 0], start[:, 1], "--", color="saddlebrown", lw=1.0)
        ax.fill(end[:, 0], end[:, 1], color="peru", alpha=0.5, ec="saddlebrown", lw=1.2)
        path = boxes[thinned(len(boxes)), j]
        ax.plot(path[:, 0], path[:, 1], "-", color="saddlebrown", lw=0.8, alpha=0.8)
        ax.plot(*b.goal, "x", color="k", ms=7)
        ax.add_patch(Circle(b.goal, tol, fill=False, ls=":", ec="k", lw=0.8))
        ax.annotate(b.id, end[:4].mean(axis=0), ha="center", va="center", fontsize=7, color="saddlebrown")
    ax.plot([], [], "--", color="saddlebrown", label="box at start")
    ax.fill([], [], color="peru", alpha=0.5, ec="saddlebrown", label="box at end")
    ax.plot([], [], "x", color="k", label=f"goal (+-{tol:g} m)")


def plot_error(res: Result, ax: Any = None) -> Figure:
    """|xi_i(t)| of every follower against time, log scale (the paper's Fig. 3b).

    One artist for the team, each follower's line its envelope
    (:func:`envelope`); a diverged run is drawn without warnings.

    Parameters
    ----------
    res : Result
        The run, with at least one sample.
    ax : matplotlib Axes, optional
        Where to draw; by default a new figure (not attached to pyplot).

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (``ax``'s, if given).

    Examples
    --------
    >>> from corral import assemble, load, simulate
    >>> res = simulate(assemble(load("rendezvous", ["duration=0.2"])), engine="reference")
    >>> ax = plot_error(res).axes[0]
    >>> ax.get_yscale(), len(ax.collections[0].get_paths())  # one line per follower
    ('log', 4)
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    fig, ax = _axes(ax, (7.0, 4.0))
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run is drawn, not warned about
        norms = np.maximum(np.sqrt(np.einsum("tmk,tmk->tm", res.xi, res.xi)), 1e-12)  # no (T, M, 4) temporary
    keep = envelope(norms, per_line(res.M))  # (P, M)
    lines = np.stack([res.t[keep], np.take_along_axis(norms, keep, axis=0)], axis=-1)  # (P, M, 2)
    cols = [f"C{i % 10}" for i in range(res.M)]
    ax.add_collection(
        LineCollection(list(np.swapaxes(lines, 0, 1)), colors=cols, lw=1.0 if res.M <= MAX_LABELLED else 0.5)
    )
    ax.set_yscale("log")
    ax.autoscale_view()
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|xi_i| (local tracking error)")
    ax.set_title(f"{res.scenario.name}: group formation tracking error")
    ax.grid(True, which="both", alpha=0.3)
    if res.M <= MAX_LABELLED:
        handles = [Line2D([], [], color=c, lw=1.0, label=f) for c, f in zip(cols, res.followers, strict=True)]
        ax.legend(handles=handles, loc="best", fontsize=8, ncol=2)
    return fig
