"""Benchmark of the animations: frames per second of rendering (corral.viz.animate).

    .venv/bin/python benchmarks/bench_animate.py [--quick]

Rows (each measured in this run):
- enclosing, 60 s at 20 fps (1201 frames): the whole ``animate`` call, GIF and
  MP4 (the issue asks for well under a minute);
- transport (6 robots, 2 boxes, 20 s) and a swarm of 10^3 robots (5 s): GIF;
- the drawing alone (the artists updated and blitted, no encoding) on enclosing;
- the baseline, the naive way: a new figure a frame with the still picture's
  drawing (``plot_trajectories`` of the samples so far, rendered on Agg), on a
  few frames; the ratio is the artist-update drawing's speed over it.

``--quick``: 10 s of enclosing instead of 60 (a smoke run).
"""

from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import corral
from corral.viz import animate as anim
from corral.viz.plotting import plot_trajectories


def run(name: str, overrides: list[str]) -> corral.Result:
    return corral.simulate(corral.assemble(corral.load(name, overrides)))


def timed_animate(res: corral.Result, path: Path, **kw: object) -> tuple[int, float]:
    t0 = time.perf_counter()
    info = anim.animate(res, path, **kw)  # type: ignore[arg-type]
    return info.frames, time.perf_counter() - t0


def naive(res: corral.Result, ks: np.ndarray, size: tuple[int, int]) -> float:
    """Seconds a frame the naive way: a new figure, the still picture of the samples so far, rendered."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    t0 = time.perf_counter()
    for k in ks:
        part = replace(res, arrays={name: a[: k + 1] for name, a in res.arrays.items()})
        fig = plot_trajectories(part)
        fig.set_size_inches(size[0] / 100, size[1] / 100)
        fig.set_dpi(100)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
    return (time.perf_counter() - t0) / len(ks)


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    seconds = 10 if quick else 60
    enclosing = run("enclosing", [f"duration={seconds}"])
    transport = run("transport", ["duration=20"])
    swarm = run("swarm", ["swarm.subgroups=100", "swarm.size=10", "duration=5"])
    print(f"{'benchmark':52s} {'frames':>7s} {'wall (s)':>9s} {'frames/s':>9s}")

    def row(label: str, frames: int, wall: float) -> None:
        print(f"{label:52s} {frames:7d} {wall:9.2f} {frames / wall:9.1f}")

    with tempfile.TemporaryDirectory() as d:
        row(f"enclosing {seconds} s at 20 fps, GIF", *timed_animate(enclosing, Path(d) / "e.gif"))
        try:
            import imageio_ffmpeg  # noqa: F401

            row(f"enclosing {seconds} s at 20 fps, MP4", *timed_animate(enclosing, Path(d) / "e.mp4"))
        except ImportError:
            print("enclosing MP4: skipped (no imageio-ffmpeg)")
        row("transport 20 s at 20 fps, GIF", *timed_animate(transport, Path(d) / "t.gif"))
        row(f"swarm of {swarm.M} robots 5 s at 20 fps, GIF", *timed_animate(swarm, Path(d) / "s.gif"))

    arena = anim.RunArena(enclosing)
    ks = anim.frame_samples(enclosing.t, 20, 1.0)
    t0 = time.perf_counter()
    for k in ks:
        arena.update(int(k))
        arena.frame()
    draw = (time.perf_counter() - t0) / len(ks)
    row("enclosing, drawing alone (update + blit)", len(ks), draw * len(ks))
    few = ks[np.linspace(0, len(ks) - 1, 8).round().astype(int)]
    base = naive(enclosing, few, arena.size)
    row("enclosing, naive: a new figure a frame (8 frames)", len(few), base * len(few))
    print(f"artist updates vs a figure a frame: {base / draw:.1f}x faster drawing")


if __name__ == "__main__":
    main()
