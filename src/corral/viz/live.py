"""The live view of a running run: the animation's :class:`~corral.viz.animate.Arena` in a window.

:class:`LiveView` is a log-block sink (``control.watch(view.on_block)``): each
:class:`~corral.sim.control.LogBlock` moves the arena's artists to the newest
sample of copy 0, and the window is redrawn at most :data:`REDRAW_HZ` times a
second (blocks that come faster only update the artists and the trails).  A
window closed by the user stops the view, not the run.  :func:`unavailable`
says why there can be no window (no display, a non-interactive backend).
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from .animate import TRAIL_POINTS, Arena, scene_extent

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

    def __init__(self, scenario: Any, figure: Any = None, size: tuple[int, int] = (720, 640)) -> None:
        self.scenario: Scenario = getattr(scenario, "scenario", scenario)
        self.size = size
        self._figure = figure
        self.arena: Arena | None = None
        self.redraws = 0
        self.closed = False
        self._last = -np.inf
        self._trail: deque[Any] = deque(maxlen=TRAIL_POINTS)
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

    def on_block(self, block: LogBlock) -> None:
        """Show the newest sample of copy 0 of ``block`` (a :class:`~corral.sim.control.RunControl` sink).

        Parameters
        ----------
        block : LogBlock
            The samples logged since the previous block.
        """
        if self.closed:
            return
        s = block.samples(0)
        if not len(s["t"]):
            return
        pose = s.get("pose")
        centres = pose[:, :, :2] if pose is not None else s["x"][:, : len(self.scenario.followers), 0:3:2]
        for c in centres[-TRAIL_POINTS:]:
            self._trail.append(np.array(c))
        x, ref = s["x"][-1], s["ref"][-1]
        p = None if pose is None else pose[-1]
        boxes = s.get("boxes")
        try:
            if self.arena is None:
                self.arena = self._open(x, ref, p)
            self._grow(x)
            self.arena.show(float(s["t"][-1]), x, ref, p, None if boxes is None else boxes[-1], np.stack(self._trail))
            now = time.monotonic()
            if now - self._last >= 1.0 / REDRAW_HZ:
                self._last = now
                self.arena.fig.canvas.draw_idle()
                self.arena.fig.canvas.flush_events()
                self.redraws += 1
        except Exception:  # a window gone under us (closed, the display lost): the run goes on
            self.closed = True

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
