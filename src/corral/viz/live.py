"""The live view of a running run: the animation's :class:`~corral.viz.animate.Arena` in a window.

:class:`LiveView` is a log-block sink (``control.watch(view.on_block)``) that
draws copy 0 of each :class:`~corral.sim.control.LogBlock`.  In real time (the
default, ``corral run --live``) it plays the block's samples as the robots
moved, :data:`REDRAW_HZ` frames a run second, holding the run back to the wall
clock (a run that computes faster than real time would otherwise show only its
end: the compiled engine hands a short run over in one block); a stop request
(Ctrl-C) or a closed window ends the holding back and the run finishes at full
speed.  Without real time, it shows each block's newest sample, redrawn at most
:data:`REDRAW_HZ` times a second.  A window closed by the user stops the view,
not the run.  :func:`unavailable` says why there can be no window (no display,
a non-interactive backend).
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from .animate import TRAIL_POINTS, TRAIL_S, Arena, scene_extent

if TYPE_CHECKING:
    from ..scenario import Scenario
    from ..sim.control import LogBlock

#: Most redraws of the window a second.
REDRAW_HZ = 20.0


def unavailable() -> str | None:
    """Why no live window can be shown, or None when one can.

    Returns
    -------
    str or None
        ``"no DISPLAY"`` on Linux (and other X11/Wayland systems) without
        ``$DISPLAY`` or ``$WAYLAND_DISPLAY``; ``"matplotlib backend X is not
        interactive"`` when matplotlib's backend cannot open a window.
    """
    if sys.platform.startswith(("linux", "freebsd", "openbsd")) and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no DISPLAY"
    import matplotlib

    backend = matplotlib.get_backend().lower()
    interactive: set[str]
    try:
        from matplotlib.backends import registry

        reg: Any = registry.backend_registry
        interactive = {b.lower() for b in reg.list_builtin(registry.BackendFilter.INTERACTIVE)}
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        interactive = {b.lower() for b in getattr(rcsetup, "interactive_bk", ())}
    if backend not in interactive and not backend.startswith("module://"):
        return f"matplotlib backend {backend} is not interactive"
    return None


class LiveView:
    """Draw a run's arena while it runs, fed by the streamed log blocks.

    Parameters
    ----------
    scenario : Scenario or Problem
        What runs (a problem's ``scenario`` is taken).
    figure : matplotlib Figure, optional
        Draw here (tests: an Agg figure); by default a pyplot window.
    size : (int, int)
        The window's pixels.
    realtime : bool
        Play each block's samples on the wall clock, :data:`REDRAW_HZ` frames a
        run second (the run waits for the view); otherwise draw only each
        block's newest sample, at most :data:`REDRAW_HZ` times a second.
    should_stop : callable, optional
        Polled between frames in real time (the run's stop request): true
        ends the holding back.

    Attributes
    ----------
    arena : Arena or None
        The drawing, made at the first block (its scene: the first sample, the
        world and obstacles, grown when a robot leaves it).
    redraws : int
        Times the window was redrawn.
    closed : bool
        Whether the window was closed (the view then ignores the blocks).
    """

    def __init__(
        self,
        scenario: Any,
        figure: Any = None,
        size: tuple[int, int] = (720, 640),
        realtime: bool = True,
        should_stop: Any = None,
    ) -> None:
        self.scenario: Scenario = getattr(scenario, "scenario", scenario)
        self.size = size
        self.realtime = realtime
        self._should_stop = should_stop
        self._figure = figure
        self.arena: Arena | None = None
        self.redraws = 0
        self.closed = False
        self._last = -np.inf  # wall time of the last redraw
        self._next = -np.inf  # run time of the next frame (real time)
        self._clock: tuple[float, float] | None = None  # (run time, wall time) at the first frame
        self._trail: deque[Any] = deque(maxlen=TRAIL_POINTS)
        self._trail_t = -np.inf
        self._ext: tuple[float, float, float, float] | None = None

    def _open(self, x: Any, ref: Any, pose: Any) -> Arena:
        pts = [x[:, 0:3:2], ref[:, 0:3:2]] + ([pose[:, :2]] if pose is not None else [])
        self._ext = scene_extent(self.scenario, np.concatenate(pts))
        fig = self._figure
        if fig is None:
            import matplotlib.pyplot as plt

            plt.ion()
            fig = plt.figure(figsize=(self.size[0] / 100, self.size[1] / 100), dpi=100)
            fig.canvas.mpl_connect("close_event", self._on_close)
            plt.show(block=False)
        return Arena(self.scenario, self._ext, self.size, figure=fig, blit=False)

    def _on_close(self, event: Any) -> None:
        self.closed = True

    def _wait(self, seconds: float) -> None:
        """Wait while the window handles its events (a resize, a close)."""
        assert self.arena is not None
        self.arena.fig.canvas.start_event_loop(seconds)

    def _redraw(self) -> None:
        assert self.arena is not None
        self.arena.fig.canvas.draw_idle()
        self.arena.fig.canvas.flush_events()
        self._last = time.monotonic()
        self.redraws += 1

    def on_block(self, block: LogBlock) -> None:
        """Draw copy 0 of ``block`` (a :class:`~corral.sim.control.RunControl` sink).

        Parameters
        ----------
        block : LogBlock
            The samples logged since the previous block.
        """
        if self.closed:
            return
        s = block.samples(0)
        t = s["t"]
        if not len(t):
            return
        try:
            if self.arena is None:
                p0 = s["pose"][0] if "pose" in s else None
                self.arena = self._open(s["x"][0], s["ref"][0], p0)
            if self.realtime:
                self._play(s)
            else:
                self._trails(s, 0, len(t))
                self._show(s, len(t) - 1)
                if time.monotonic() - self._last >= 1.0 / REDRAW_HZ:
                    self._redraw()
        except Exception:  # a window gone under us (closed, the display lost): the run goes on
            self.closed = True

    def _play(self, s: dict[str, Any]) -> None:
        """Show the block's samples a frame every 1/REDRAW_HZ run seconds, each at its time on the wall clock.

        The block's last sample is always drawn (the run's final one among them).
        """
        t = s["t"]
        if self._clock is None:
            self._clock = (float(t[0]), time.monotonic())
        done = 0
        for j in range(len(t)):
            if t[j] < self._next - 1e-9 and j < len(t) - 1:
                continue
            if self.closed or (self._should_stop is not None and self._should_stop()):
                self.realtime = False  # stopped: the run finishes at full speed, the view shows each block's end
                break
            self._trails(s, done, j + 1)
            done = j + 1
            self._show(s, j)
            ahead = self._clock[1] + (float(t[j]) - self._clock[0]) - time.monotonic()
            if ahead > 0:
                self._wait(ahead)
            self._redraw()
            self._next = float(t[j]) + 1.0 / REDRAW_HZ
        self._trails(s, done, len(t))

    def _trails(self, s: dict[str, Any], lo: int, hi: int) -> None:
        """Keep the robots' centres of samples ``lo`` to ``hi - 1``, one every TRAIL_S / TRAIL_POINTS run seconds."""
        t = s["t"]
        pose = s.get("pose")
        step = TRAIL_S / TRAIL_POINTS
        for j in range(lo, hi):
            if t[j] >= self._trail_t + step:
                c = pose[j, :, :2] if pose is not None else s["x"][j, : len(self.scenario.followers), 0:3:2]
                self._trail.append(np.array(c))
                self._trail_t = float(t[j])

    def _show(self, s: dict[str, Any], j: int) -> None:
        assert self.arena is not None
        x, ref = s["x"][j], s["ref"][j]
        pose = s.get("pose")
        boxes = s.get("boxes")
        self._grow(x)
        centres = pose[j, :, :2] if pose is not None else x[: len(self.scenario.followers), 0:3:2]
        trail = np.stack([*self._trail, centres]) if self._trail else centres[None]
        p = None if pose is None else pose[j]
        self.arena.show(float(s["t"][j]), x, ref, p, None if boxes is None else boxes[j], trail)

    def _grow(self, x: Any) -> None:
        """Widen the shown scene when a robot or a target leaves it."""
        assert self.arena is not None and self._ext is not None
        p = x[:, 0:3:2]
        p = p[np.isfinite(p).all(axis=1)]
        if not len(p):
            return
        x0, x1 = self.arena.ax.get_xlim()
        y0, y1 = self.arena.ax.get_ylim()
        if p[:, 0].min() < x0 or p[:, 0].max() > x1 or p[:, 1].min() < y0 or p[:, 1].max() > y1:
            e = self._ext
            self._ext = scene_extent(self.scenario, np.concatenate([p, [[e[0], e[2]], [e[1], e[3]]]]))
            self.arena._limits(self._ext)
