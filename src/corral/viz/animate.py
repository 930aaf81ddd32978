"""A run's animation: GIF (Pillow) or MP4 (imageio-ffmpeg, the ``corral[video]`` extra).

:class:`Arena` draws a scenario's scene once on a figure (the arena and
``[[obstacles]]``, the boxes' goals, then the moving parts: robots as discs of
their radius with a heading tick, their head points, short trails, the
targets, the formation references, the boxes, a time stamp) and
:meth:`Arena.show` moves those artists to one sample: no artist is made per
frame.  :func:`animate` renders a :class:`~corral.sim.result.Result` (a fresh
one, :func:`corral.runs.load`'s or :func:`corral.records.read_mcap`'s) frame by
frame: the static scene is drawn once and kept as the background, each frame
restores it and draws only the moving artists (blitting on the Agg canvas).

Frames are sampled on a clock: frame ``i`` shows the last logged sample at or
before ``t0 + i * speed / fps`` and the last frame shows the run's final
sample, so a run of ``duration`` seconds has :func:`frame_count`
``floor(duration * fps / speed) + 1`` frames.

Colours and thinning are the still pictures' (:mod:`corral.viz.plotting`):
a subgroup's colour, names up to :data:`~corral.viz.plotting.MAX_LABELLED`
robots, smaller marks for larger teams, and beyond :data:`LARGE_TEAM` robots
neither trails, heading ticks nor head points.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import CorralError
from .plotting import MAX_LABELLED, box_outline, colours, draw_arena, draw_obstacles, thinned

if TYPE_CHECKING:
    from ..scenario import Scenario
    from ..sim.result import Result

#: The formats :func:`animate` writes.
FORMATS = ("gif", "mp4")
#: Default frame size in pixels (width, height); the height follows the scene's aspect unless given.
SIZE = (640, 640)
#: Beyond this many robots: no trails, no heading ticks (as the still pictures thin).
LARGE_TEAM = 300
#: How long a trail is (s of the run behind each robot).
TRAIL_S = 2.0
#: Most samples a trail keeps (a finely logged run's trails are thinned to this).
TRAIL_POINTS = 40
#: The smallest disc drawn (pixels of radius): a robot much smaller than its arena stays visible.
MIN_RADIUS_PX = 3.0
#: The message when the MP4 writer is missing.
NO_VIDEO = "MP4 needs the video extra: pip install 'corral[video]'; GIF works without it"
DPI = 100


@dataclass(frozen=True)
class AnimationInfo:
    """What :func:`animate` wrote.

    Attributes
    ----------
    path : Path
        The file written.
    format : str
        ``"gif"`` or ``"mp4"``.
    frames : int
        Number of frames.
    size : (int, int)
        Frame width and height (pixels).
    fps : float
        Frames per second of the file.
    speed : float
        Run seconds per second of the file.
    seconds : float
        Wall-clock time the rendering and writing took (s).
    """

    path: Path
    format: str
    frames: int
    size: tuple[int, int]
    fps: float
    speed: float
    seconds: float


def frame_count(duration: float, fps: float, speed: float) -> int:
    """Frames of an animation of ``duration`` run seconds: ``floor(duration * fps / speed) + 1``.

    Parameters
    ----------
    duration : float
        The logged time span ``t[-1] - t[0]`` (s).
    fps : float
        Frames per second of the file.
    speed : float
        Run seconds per second of the file.

    Returns
    -------
    int
        The number of frames (1 for a run of one sample); a product within
        1e-9 of an integer counts as that integer.

    Examples
    --------
    >>> frame_count(60.0, 20, 1.0), frame_count(1.0, 20, 2.0), frame_count(0.99, 10, 1.0)
    (1201, 11, 10)
    """
    return math.floor(max(0.0, duration) * fps / speed + 1e-9) + 1


def frame_samples(t: Any, fps: float, speed: float) -> Any:
    """The logged sample each frame shows.

    Frame ``i`` shows the last sample at or before ``t[0] + i * speed / fps``;
    the last frame shows the final sample.

    Parameters
    ----------
    t : (T,) ndarray
        The logged times (increasing).
    fps, speed : float
        As :func:`frame_count`.

    Returns
    -------
    (F,) ndarray of int
        Indices into ``t``, F = :func:`frame_count` of ``t[-1] - t[0]``.

    Examples
    --------
    >>> frame_samples(np.array([0.0, 0.3, 0.6, 0.9, 1.0]), 2, 1.0)
    array([0, 1, 4])
    """
    t = np.asarray(t, dtype=float)
    n = frame_count(float(t[-1] - t[0]), fps, speed)
    times = t[0] + np.arange(n) * (speed / fps)
    idx = np.searchsorted(t, times + 1e-9 * max(1.0, abs(float(t[-1]))), side="right") - 1
    idx = np.clip(idx, 0, len(t) - 1)
    idx[-1] = len(t) - 1
    return idx


def extent(result: Result) -> tuple[float, float, float, float]:
    """The run's scene: everything drawn over the whole run, with a margin.

    Parameters
    ----------
    result : Result
        The run.

    Returns
    -------
    (float, float, float, float)
        ``xmin, xmax, ymin, ymax`` (m).
    """
    keep = thinned(len(result.t), 2000)
    pts = [result.x[keep][:, :, 0:3:2].reshape(-1, 2), result.ref[keep][:, :, 0:3:2].reshape(-1, 2)]
    if result.pose is not None:
        pts.append(result.pose[keep][:, :, :2].reshape(-1, 2))
    boxes = result.arrays.get("boxes")
    if boxes is not None and boxes.size:
        pts.append(boxes[keep][:, :, :2].reshape(-1, 2))
    return scene_extent(result.scenario, np.concatenate(pts))


def scene_extent(scenario: Scenario, points: Any) -> tuple[float, float, float, float]:
    """The box around ``points``, the world and the obstacles, with a margin.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (its world and obstacles).
    points : (P, 2) ndarray
        Positions to include; non-finite ones are left out.

    Returns
    -------
    (float, float, float, float)
        ``xmin, xmax, ymin, ymax`` (m).
    """
    pts = [np.asarray(points, dtype=float).reshape(-1, 2)]
    if scenario.world is not None:
        w, h = scenario.world.size
        pts.append(np.array([[0.0, 0.0], [w, h]]))
    for o in scenario.obstacles:
        if o.shape == "circle":
            pts.append(np.array(o.center) + o.radius * np.array([[-1.0, -1.0], [1.0, 1.0]]))
        elif o.shape == "polygon":
            pts.append(np.array(o.vertices, dtype=float))
        else:
            pts.append(np.array(o.points, dtype=float))
    for b in scenario.boxes:
        pts.append(np.array([b.goal], dtype=float))
    p = np.concatenate(pts)
    p = p[np.isfinite(p).all(axis=1)]
    if not len(p):
        return (-1.0, 1.0, -1.0, 1.0)
    lo, hi = p.min(axis=0), p.max(axis=0)
    radius = max((f.robot.radius for f in scenario.followers), default=0.0)
    span = max(float((hi - lo).max()), 1e-3)
    pad = 0.05 * span + 2 * radius
    return (float(lo[0] - pad), float(hi[0] + pad), float(lo[1] - pad), float(hi[1] + pad))


def frame_size(ext: tuple[float, float, float, float], size: tuple[int, int] | None) -> tuple[int, int]:
    """The frame's pixels: ``size``, or :data:`SIZE`'s width and the scene's aspect (even numbers).

    Parameters
    ----------
    ext : (float, float, float, float)
        The scene (:func:`extent`).
    size : (int, int) or None
        Width and height asked for.

    Returns
    -------
    (int, int)
        Width and height, each even (the MP4 encoder needs it), at least 16.
    """
    if size is None:
        w = SIZE[0]
        aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-9)
        h = w * min(2.0, max(0.5, aspect))
        size = (w, round(h))
    return (max(16, int(size[0]) // 2 * 2), max(16, int(size[1]) // 2 * 2))


class Arena:
    """A scenario's scene drawn once on a figure, its moving artists updated per sample.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario: the robots' radii and subgroups, the world, the
        obstacles, the boxes.
    ext : (float, float, float, float)
        The scene shown, ``xmin, xmax, ymin, ymax`` (m); widened to the
        frame's aspect (equal axes).
    size : (int, int)
        Frame width and height (pixels).
    figure : matplotlib Figure, optional
        Draw on this one (a live window); by default a new Agg figure.
    blit : bool
        Mark the moving artists animated (drawn by :meth:`frame` over the kept
        background, not by ``canvas.draw``).

    Attributes
    ----------
    fig, ax
        The figure and its axes.
    moving : list
        The artists :meth:`show` updates.
    """

    def __init__(
        self,
        scenario: Scenario,
        ext: tuple[float, float, float, float],
        size: tuple[int, int] = SIZE,
        figure: Any = None,
        blit: bool = True,
    ) -> None:
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Circle, Polygon

        self.scenario = scenario
        self.size = size
        self.blit = blit
        if figure is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            figure = Figure(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI)
            FigureCanvasAgg(figure)
        self.fig = fig = figure
        w_px, h_px = fig.get_figwidth() * fig.dpi, fig.get_figheight() * fig.dpi
        left, bottom, right, top = 48 / w_px, 36 / h_px, 12 / w_px, 22 / h_px  # room for the ticks and labels
        ax = self.ax = fig.add_axes((left, bottom, 1 - left - right, 1 - bottom - top))
        self._limits(ext)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(scenario.name, fontsize=9)
        ax.grid(True, alpha=0.3)

        draw_arena(scenario, ax)
        if scenario.obstacles:
            draw_obstacles(scenario, ax)
        tol = scenario.transport.deliver_tolerance if scenario.boxes else 0.0
        for b in scenario.boxes:
            ax.plot(*b.goal, "x", color="k", ms=7)
            ax.add_patch(Circle(b.goal, tol, fill=False, ls=":", ec="k", lw=0.8))

        self.M = M = len(scenario.followers)
        self.large = M > LARGE_TEAM
        _, cols = colours(scenario)
        self.colours = cols
        radius = np.array([f.robot.radius for f in scenario.followers], dtype=float)
        px_per_m = self._px_per_m()
        r_px = np.maximum(radius * px_per_m, MIN_RADIUS_PX if M <= LARGE_TEAM else 1.0)
        self.radius_drawn = r_px / px_per_m  # (M,) m: the discs as drawn
        far = np.full((max(M, 1), 2), np.nan)
        moving: list[Any] = []
        self.boxes = [
            ax.add_patch(Polygon(box_outline((0.0, 0.0, 0.0), b.size), closed=True, fc="peru", alpha=0.6,
                                 ec="saddlebrown", lw=1.2, zorder=3))
            for b in scenario.boxes
        ]  # fmt: skip
        moving += self.boxes
        self.trails = None
        if not self.large:
            self.trails = LineCollection([], colors=cols, lw=1.0, alpha=0.6, zorder=3)
            ax.add_collection(self.trails)
            moving.append(self.trails)
        # marks shrink with the team beyond MAX_LABELLED, as the still pictures' (a swarm's would hide it)
        shrink = min(1.0, MAX_LABELLED / max(1, M + len(scenario.targets)))
        self.refs = ax.scatter(far[:M, 0], far[:M, 1], s=max(3.0, 30 * shrink), marker="+", c=cols,
                               lw=0.8 if M <= MAX_LABELLED else 0.4, zorder=3)  # fmt: skip
        self.targets = ax.scatter(far[:1, 0], far[:1, 1], s=max(12.0, 120 * shrink), marker="*", c="red", zorder=5)
        # a disc of the robot's radius: a marker of that many points across (area s = diameter^2)
        diameter_pt = 2 * r_px * 72.0 / DPI
        self.discs = ax.scatter(far[:M, 0], far[:M, 1], s=diameter_pt**2, c=cols, alpha=0.85,
                                edgecolors="k", linewidths=0.3 if self.large else 0.6, zorder=4)  # fmt: skip
        moving += [self.refs, self.targets, self.discs]
        self.ticks = None
        if not self.large:
            self.ticks = LineCollection([], colors="k", lw=1.0, zorder=5)
            ax.add_collection(self.ticks)
            moving.append(self.ticks)
        heads_size = 4 if M <= MAX_LABELLED else (1 if not self.large else 0)  # a swarm's would cover its discs
        self.heads = ax.scatter(far[:M, 0], far[:M, 1], s=heads_size, c="k", zorder=6)
        moving.append(self.heads)
        self.labels = []
        if M <= MAX_LABELLED:
            for i, f in enumerate(scenario.followers):
                self.labels.append(
                    ax.annotate(f.id, (np.nan, np.nan), textcoords="offset points", xytext=(5, 5), fontsize=7,
                                color=cols[i], zorder=6, annotation_clip=False)
                )  # fmt: skip
        moving += self.labels
        self.stamp = ax.text(0.02, 0.97, "", transform=ax.transAxes, ha="left", va="top", fontsize=9, zorder=7,
                             bbox={"fc": "white", "ec": "0.6", "alpha": 0.8, "boxstyle": "round,pad=0.2"})  # fmt: skip
        moving.append(self.stamp)
        self.moving = moving
        for a in moving:
            a.set_animated(blit)
        self._background: Any = None

    def _limits(self, ext: tuple[float, float, float, float]) -> None:
        """Show ``ext``, widened to the axes' pixel aspect (equal scales on x and y)."""
        x0, x1, y0, y1 = ext
        bbox = self.ax.get_position()
        w_px = bbox.width * self.fig.get_figwidth()
        h_px = bbox.height * self.fig.get_figheight()
        sx, sy = max(x1 - x0, 1e-9), max(y1 - y0, 1e-9)
        if sx / sy > w_px / h_px:
            grow = sx * h_px / w_px - sy
            y0, y1 = y0 - grow / 2, y1 + grow / 2
        else:
            grow = sy * w_px / h_px - sx
            x0, x1 = x0 - grow / 2, x1 + grow / 2
        self.ax.set_xlim(x0, x1)
        self.ax.set_ylim(y0, y1)
        self._background = None

    def _px_per_m(self) -> float:
        bbox = self.ax.get_position()
        x0, x1 = self.ax.get_xlim()
        return float(bbox.width * self.fig.get_figwidth() * self.fig.dpi / (x1 - x0))

    def show(self, t: float, x: Any, ref: Any, pose: Any = None, boxes: Any = None, trail: Any = None) -> None:
        """Move the artists to one sample.

        Parameters
        ----------
        t : float
            The sample's time (s), shown as ``t = 1.23 s``.
        x : (N, 4) ndarray
            Linear states ``[px, vx, py, vy]``, the M followers (head points) then the targets.
        ref : (M, 4) ndarray
            The followers' references (their head points' reference positions are drawn).
        pose : (M, 3) ndarray, optional
            Robot centres and headings; without them the discs sit on the head points.
        boxes : (B, 3) ndarray, optional
            The boxes' centres and headings.
        trail : (L, M, 2) ndarray, optional
            The robots' recent centres, oldest first, ending at this sample.
        """
        M = self.M
        heads = x[:M, 0:3:2]
        centres = pose[:, :2] if pose is not None else heads
        self.discs.set_offsets(centres)
        self.heads.set_offsets(heads if pose is not None else np.full_like(heads, np.nan))
        self.refs.set_offsets(ref[:, 0:3:2])
        self.targets.set_offsets(x[M:, 0:3:2])
        if self.ticks is not None and pose is not None:  # a double integrator has no heading
            th = pose[:, 2]
            tip = centres + self.radius_drawn[:, None] * np.stack([np.cos(th), np.sin(th)], axis=-1)
            self.ticks.set_segments(list(np.stack([centres, tip], axis=1)))
        if self.trails is not None:
            self.trails.set_segments([] if trail is None else list(np.swapaxes(trail, 0, 1)))
        if boxes is not None:
            for patch, b, spec in zip(self.boxes, boxes, self.scenario.boxes, strict=False):
                patch.set_xy(box_outline(b, spec.size))
        for label, c in zip(self.labels, centres, strict=False):  # no labels for a large team
            label.xy = (float(c[0]), float(c[1]))
        self.stamp.set_text(f"t = {t:.2f} s")

    def frame(self) -> Any:
        """Render the figure as it is now.

        Returns
        -------
        (H, W, 3) ndarray of uint8
            The frame's pixels, top row first.
        """
        canvas = self.fig.canvas
        if not self.blit:
            canvas.draw()
        else:
            if self._background is None:
                canvas.draw()  # the static scene, without the animated artists
                self._background = canvas.copy_from_bbox(self.fig.bbox)
            else:
                canvas.restore_region(self._background)
            for a in self.moving:
                self.ax.draw_artist(a)
        return np.array(canvas.buffer_rgba())[:, :, :3]


class RunArena(Arena):
    """An :class:`Arena` over a whole :class:`~corral.sim.result.Result`: :meth:`update` shows sample k.

    Parameters
    ----------
    result : Result
        The run, with at least one sample.
    size : (int, int), optional
        Frame width and height (pixels); default :func:`frame_size`.
    """

    def __init__(self, result: Result, size: tuple[int, int] | None = None) -> None:
        ext = extent(result)
        super().__init__(result.scenario, ext, frame_size(ext, size))
        self.result = result
        t = result.t
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        span = max(1, round(TRAIL_S / max(dt, 1e-12)))
        self._span = span  # samples behind each robot
        self._stride = max(1, span // TRAIL_POINTS)
        self._boxes = result.arrays.get("boxes")
        self._centres = result.pose[:, :, :2] if result.pose is not None else result.x_F[:, :, 0:3:2]

    def update(self, k: int) -> None:
        """Move the artists to logged sample ``k``.

        Parameters
        ----------
        k : int
            The sample (an index into ``result.t``).
        """
        r = self.result
        trail = None
        if self.trails is not None:
            lo = max(0, k - self._span)
            idx = np.unique(np.r_[np.arange(lo, k + 1, self._stride), k])
            trail = self._centres[idx]
        boxes = self._boxes[k] if self._boxes is not None and self._boxes.size else None
        self.show(float(r.t[k]), r.x[k], r.ref[k], None if r.pose is None else r.pose[k], boxes, trail)


def _format(path: Path | None, fmt: str | None) -> str:
    if fmt is not None and fmt not in FORMATS:
        raise CorralError(f"--format {fmt!r}: not one of {', '.join(FORMATS)}")
    suffix = path.suffix.lower().lstrip(".") if path is not None else ""
    if fmt is None:
        if path is None or not suffix:
            return "gif"
        if suffix not in FORMATS:
            raise CorralError(f"{path}: the file must end in .gif or .mp4 (or give --format)")
        return suffix
    if path is not None and suffix and suffix != fmt:
        raise CorralError(f"{path}: the file ends in .{suffix} but --format is {fmt}")
    return fmt


def output_format(path: str | Path | None, fmt: str | None = None) -> str:
    """The format of an animation written to ``path``: ``fmt``, or the file's suffix.

    Parameters
    ----------
    path : str or Path or None
        The file (its suffix .gif or .mp4), or None.
    fmt : str, optional
        ``"gif"`` or ``"mp4"``.

    Returns
    -------
    str
        ``"gif"`` (the default) or ``"mp4"``.

    Raises
    ------
    CorralError
        An unknown format, or a suffix that contradicts ``fmt``.
    """
    return _format(None if path is None else Path(path), fmt)


def _video() -> Any:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise CorralError(NO_VIDEO) from None
    return imageio_ffmpeg


def _check(fps: float, speed: float) -> None:
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise CorralError(f"--fps {fps}: must be a positive number of frames per second")
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise CorralError(f"--speed {speed}: must be a positive number (run seconds per second of animation)")


def frames(result: Result, fps: float = 20, speed: float = 1.0, size: tuple[int, int] | None = None) -> Any:
    """The animation's frames, one at a time.

    Parameters
    ----------
    result : Result
        The run, with at least one sample.
    fps, speed : float
        As :func:`animate`.
    size : (int, int), optional
        As :func:`animate`.

    Yields
    ------
    (H, W, 3) ndarray of uint8
        Each frame (a fresh array).
    """
    _check(fps, speed)
    if not len(result.t):
        raise CorralError("the run logged no sample: nothing to animate")
    arena = RunArena(result, size)
    for k in frame_samples(result.t, fps, speed):
        arena.update(int(k))
        yield arena.frame()


def animate(
    result: Result,
    path: str | Path,
    *,
    fmt: str | None = None,
    fps: float = 20,
    speed: float = 1.0,
    size: tuple[int, int] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> AnimationInfo:
    """Write a run's animation to ``path`` (atomically: a temporary file, then renamed).

    Parameters
    ----------
    result : Result
        The run (fresh, :func:`corral.runs.load`'s or ``corral.records.read_mcap``'s).
    path : str or Path
        The file to write.
    fmt : str, optional
        ``"gif"`` (Pillow) or ``"mp4"`` (imageio-ffmpeg, the ``corral[video]``
        extra); default from the suffix of ``path``, else GIF.
    fps : float
        Frames per second of the file.
    speed : float
        Run seconds per second of the file (2: twice as fast as the run).
    size : (int, int), optional
        Frame width and height in pixels (made even); default 640 wide and
        the scene's aspect.
    progress : callable, optional
        ``progress(i, frames)`` after each frame.

    Returns
    -------
    AnimationInfo
        The file, its format, frame count and size, and the time it took.

    Raises
    ------
    CorralError
        ``fps`` or ``speed`` not positive, an unknown format or one the suffix
        contradicts, MP4 without imageio-ffmpeg (:data:`NO_VIDEO`), a run with
        no sample.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from corral import assemble, load, simulate
    >>> res = simulate(assemble(load("rendezvous", ["duration=0.2"])), engine="reference")
    >>> with tempfile.TemporaryDirectory() as d:
    ...     info = animate(res, Path(d) / "run.gif", fps=10, size=(160, 120))
    >>> info.format, info.frames, info.size
    ('gif', 3, (160, 120))
    """
    start = time.perf_counter()
    path = Path(path)
    fmt = _format(path, fmt)
    _check(fps, speed)
    video = _video() if fmt == "mp4" else None
    if not len(result.t):
        raise CorralError("the run logged no sample: nothing to animate")
    arena = RunArena(result, size)
    ks = frame_samples(result.t, fps, speed)
    w, h = arena.size
    write = _write_mp4 if video is not None else _write_gif
    write(path, arena, ks, fps, progress)
    return AnimationInfo(path, fmt, len(ks), (w, h), float(fps), float(speed), time.perf_counter() - start)


def _rendered(arena: RunArena, ks: Any, progress: Callable[[int, int], None] | None) -> Any:
    for i, k in enumerate(ks):
        arena.update(int(k))
        yield arena.frame()
        if progress is not None:
            progress(i + 1, len(ks))


def _write_gif(path: Path, arena: RunArena, ks: Any, fps: float, progress: Any) -> None:
    """Stream the frames into a GIF: one palette for all, each frame the box that changed.

    The palette (median cut, 256 colours) is taken from six frames spread over
    the run, so every frame is mapped to the same colours (a frame of its own
    palette costs 8x the time); a frame is stored as the rectangle where it
    differs from the previous one, and written as it is rendered (a long run's
    frames are not held in memory).
    """
    from PIL import GifImagePlugin, Image

    from ..io import atomic_open

    probe = []
    for k in ks[np.linspace(0, len(ks) - 1, min(6, len(ks))).round().astype(int)]:
        arena.update(int(k))
        probe.append(arena.frame())
    palette = Image.fromarray(np.concatenate(probe)).quantize(
        256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
    )
    ms = max(10, round(1000 / fps))  # GIF delays are in hundredths of a second
    with atomic_open(path, "wb") as fh:
        previous = None
        for f in _rendered(arena, ks, progress):
            q = Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
            idx = np.asarray(q)
            if previous is None:
                header, _ = GifImagePlugin.getheader(q, None, {"loop": 0, "duration": ms, "optimize": False})
                fh.write(b"".join(header))
                box = (0, 0, idx.shape[1], idx.shape[0])
            else:
                diff = idx != previous
                rows, cols = np.flatnonzero(diff.any(axis=1)), np.flatnonzero(diff.any(axis=0))
                # an unchanged frame keeps one pixel, so that every frame is in the file
                box = (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1) if len(rows) else (0, 0, 1, 1)
            part = q if box == (0, 0, idx.shape[1], idx.shape[0]) else q.crop(box)
            fh.write(b"".join(GifImagePlugin.getdata(part, offset=box[:2], duration=ms, disposal=1)))
            previous = idx
        fh.write(b";")


def _write_mp4(path: Path, arena: RunArena, ks: Any, fps: float, progress: Any) -> None:
    """Stream the frames into an H.264 MP4 through imageio-ffmpeg's bundled ffmpeg (temporary file, renamed)."""
    from ..io import atomic_path

    video = _video()
    with atomic_path(path, suffix=".mp4") as tmp:
        gen = video.write_frames(tmp, arena.size, fps=fps, macro_block_size=2, quality=7, ffmpeg_log_level="error")
        gen.send(None)
        try:
            for f in _rendered(arena, ks, progress):
                gen.send(np.ascontiguousarray(f))
        finally:
            gen.close()
