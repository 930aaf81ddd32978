"""A run's animation (corral.viz.animate, corral animate / replay) and the live view (corral run --live)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from corral import assemble, load, simulate
from corral.cli import main
from corral.errors import CorralError
from corral.sim.control import LogBlock, RunControl
from corral.viz import animate as anim
from corral.viz.live import LiveView


@pytest.fixture(scope="module")
def enclosing() -> object:
    return simulate(assemble(load("enclosing", ["duration=1"])), engine="reference")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "enc"
    assert main(["run", "enclosing", "--set", "duration=1", "--out", str(out), "--quiet"]) == 0
    return out


# --------------------------------------------------------------------------- frames


@pytest.mark.parametrize(
    ("duration", "fps", "speed", "n"),
    [(60.0, 20, 1.0, 1201), (3.0, 7, 1.0, 22), (3.0, 10, 2.5, 13), (0.99, 10, 1.0, 10), (0.0, 20, 1.0, 1)],
)
def test_frame_count_is_floor_of_duration_times_fps_over_speed_plus_one(duration, fps, speed, n) -> None:
    assert anim.frame_count(duration, fps, speed) == n


@pytest.mark.parametrize(("fps", "speed"), [(20, 1.0), (7, 1.0), (30, 0.5), (10, 3.0)])
def test_each_frame_shows_the_last_sample_at_or_before_its_time(fps, speed) -> None:
    t = np.round(np.arange(0, 201) * 0.015, 10)  # 3 s logged at 0.015 s
    idx = anim.frame_samples(t, fps, speed)
    assert len(idx) == math.floor(3.0 * fps / speed + 1e-9) + 1
    for i, k in enumerate(idx[:-1]):
        clock = i * speed / fps
        assert t[k] <= clock + 1e-9 and (k == len(t) - 1 or t[k + 1] > clock + 1e-9)
    assert idx[-1] == len(t) - 1  # the final sample always shown


# --------------------------------------------------------------------------- files


def test_gif_has_the_frame_count_size_and_delay(enclosing, tmp_path) -> None:
    info = anim.animate(enclosing, tmp_path / "a.gif", fps=10, size=(200, 160))
    with Image.open(tmp_path / "a.gif") as im:
        assert (im.n_frames, im.size, im.info["duration"], im.info["loop"]) == (11, (200, 160), 100, 0)
    assert (info.frames, info.size, info.format) == (11, (200, 160), "gif")
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]  # no temporary left


def test_gif_frames_are_the_rendered_frames(enclosing, tmp_path) -> None:
    anim.animate(enclosing, tmp_path / "a.gif", fps=10, size=(200, 160))
    arena = anim.RunArena(enclosing, (200, 160))
    ks = anim.frame_samples(enclosing.t, 10, 1.0)
    with Image.open(tmp_path / "a.gif") as im:
        for i in (0, 5, 10):
            arena.update(int(ks[i]))
            im.seek(i)
            diff = np.abs(np.asarray(im.convert("RGB"), int) - arena.frame().astype(int)).max(axis=2)
            assert diff.mean() < 6 and (diff > 40).mean() < 1e-3  # one shared 256-colour palette


# imageio-ffmpeg's reader leaves its pipes to the garbage collector
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_mp4_has_the_frame_count_size_and_rate(enclosing, tmp_path) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    info = anim.animate(enclosing, tmp_path / "a.mp4", fps=20, speed=2.0, size=(202, 150))
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "a.mp4"))
    try:
        meta = next(reader)
        n = sum(1 for _ in reader)
    finally:
        reader.close()
    assert (meta["size"], meta["fps"], n) == ((202, 150), 20.0, 11)
    assert (info.frames, info.size, info.format) == (11, (202, 150), "mp4")


def test_mp4_without_the_video_extra_says_so_in_one_line(enclosing, tmp_path, monkeypatch, capsys, run_dir) -> None:
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(CorralError) as e:
        anim.animate(enclosing, tmp_path / "a.mp4")
    assert str(e.value) == "MP4 needs the video extra: pip install 'corral[video]'; GIF works without it"
    assert main(["animate", str(run_dir), "--format", "mp4", "--out", str(tmp_path / "b.mp4")]) == 2
    err = capsys.readouterr().err
    assert err == f"corral: error: {anim.NO_VIDEO}\n"
    assert list(tmp_path.iterdir()) == []
    anim.animate(enclosing, tmp_path / "a.gif", fps=2)  # GIF still works
    assert (tmp_path / "a.gif").is_file()


# --------------------------------------------------------------------------- what a frame shows


def _pixel(arena: anim.Arena, xy) -> tuple[int, int]:
    """(row, col) of the data point ``xy`` in the frame's buffer (display y goes up, rows go down)."""
    x, y = arena.ax.transData.transform(xy)
    return math.floor(arena.size[1] - y), math.floor(x)


def test_a_frame_shows_each_robot_where_the_log_says(enclosing) -> None:
    res = enclosing
    arena = anim.RunArena(res, (400, 300))
    for label in arena.labels:  # the names' anti-aliased edges take every shade of their colour
        label.set_visible(False)
    k = len(res.t) // 2
    arena.update(k)
    f = arena.frame().astype(int)
    assert f.shape == (300, 400, 3)
    blue = 255 * (0.85 * np.array(to_rgb("tab:blue")) + 0.15 * np.ones(3))  # the disc's face over the white axes
    groups = np.array(res.follower_groups)
    mine = np.flatnonzero(groups == res.subgroups[0])
    r_px = arena.radius_drawn[0] * arena._px_per_m()
    for i in range(res.M):
        x, y, th = res.pose[k, i]
        side = np.array([x, y]) + 0.5 * arena.radius_drawn[i] * np.array([-np.sin(th), np.cos(th)])  # off the tick
        row, col = _pixel(arena, side)
        on_blue = np.abs(f[row, col] - blue).max() < 12
        assert on_blue == (i in mine), (i, f[row, col])
    # and nowhere else: every pixel of that colour lies in a blue robot's disc, and there are about as many
    # as their discs have, less the outline, the heading tick and the head point drawn over them
    match = np.abs(f - blue).max(axis=2) < 12
    rows, cols = np.nonzero(match)
    centres = np.array([_pixel(arena, res.pose[k, i, :2]) for i in mine], dtype=float) + 0.5
    dist = np.hypot(rows[:, None] - centres[None, :, 0], cols[:, None] - centres[None, :, 1]).min(axis=1)
    assert dist.max() <= r_px + 1.5
    assert 0.4 * len(mine) * np.pi * r_px**2 < match.sum() < 1.05 * len(mine) * np.pi * r_px**2


def test_the_time_stamp_is_the_samples_time_and_updates_add_no_artists(enclosing) -> None:
    arena = anim.RunArena(enclosing, (200, 160))
    arena.update(0)
    arena.frame()
    before = (len(arena.ax.get_children()), len(arena.fig.get_children()), list(arena.ax.get_children()))
    for k in (3, 7, len(enclosing.t) - 1):
        arena.update(k)
        arena.frame()
        assert arena.stamp.get_text() == f"t = {enclosing.t[k]:.2f} s"
    assert (len(arena.ax.get_children()), len(arena.fig.get_children())) == before[:2]
    assert arena.ax.get_children() == before[2]  # the same artists, moved
    np.testing.assert_allclose(arena.discs.get_offsets(), enclosing.pose[-1, :, :2])
    np.testing.assert_allclose(arena.heads.get_offsets(), enclosing.x_F[-1][:, [0, 2]])
    np.testing.assert_allclose(arena.refs.get_offsets(), enclosing.ref[-1][:, [0, 2]])
    np.testing.assert_allclose(arena.targets.get_offsets(), enclosing.x_E[-1][:, [0, 2]])


def test_boxes_and_obstacles_are_drawn_where_the_scenario_has_them() -> None:
    res = simulate(assemble(load("transport", ["duration=0.5"])), engine="reference")
    arena = anim.RunArena(res, (240, 160))
    k = len(res.t) - 1
    arena.update(k)
    assert len(arena.boxes) == 2
    for patch, b in zip(arena.boxes, res.arrays["boxes"][k], strict=True):
        np.testing.assert_allclose(patch.get_xy()[:4].mean(axis=0), b[:2], atol=1e-12)
    w, h = res.scenario.world.size
    assert any(getattr(p, "get_width", lambda: None)() == w and p.get_height() == h for p in arena.ax.patches)

    res = simulate(assemble(load("obstacles", ["duration=0.1"])), engine="reference")
    arena = anim.RunArena(res, (240, 160))
    circles = {tuple(np.round(p.center, 9)) for p in arena.ax.patches if hasattr(p, "center")}
    for o in res.scenario.obstacles:
        if o.shape == "circle":
            assert tuple(np.round(o.center, 9)) in circles
    arena.update(0)
    arena.frame()


def test_a_swarm_of_a_thousand_renders_thinned() -> None:
    res = simulate(assemble(load("swarm", ["swarm.subgroups=100", "swarm.size=10", "duration=0.1"])))
    assert res.M == 1000
    arena = anim.RunArena(res, (320, 320))
    assert arena.trails is None and arena.ticks is None and arena.labels == []
    arena.update(len(res.t) - 1)
    assert arena.frame().shape == (320, 320, 3)
    assert len(arena.discs.get_offsets()) == 1000


# --------------------------------------------------------------------------- the command line


def test_animate_writes_the_run_folders_animation(run_dir, capsys) -> None:
    assert main(["animate", str(run_dir), "--fps", "10", "--size", "160x120"]) == 0
    line = capsys.readouterr().out
    assert line.startswith(f"wrote {run_dir / 'animation.gif'}: 11 frames of 160x120")
    with Image.open(run_dir / "animation.gif") as im:
        assert (im.n_frames, im.size) == (11, (160, 120))


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--fps", "0"], "--fps 0: must be a positive number"),
        (["--fps", "nan"], "--fps nan: must be a positive number"),
        (["--speed", "-1"], "--speed -1: must be a positive number"),
        (["--format", "avi"], "argument --format: invalid choice"),
        (["--out", "x.mp4", "--format", "gif"], "x.mp4: the file ends in .mp4 but --format is gif"),
        (["--out", "x.png"], "x.png: the file must end in .gif or .mp4"),
        (["--size", "100"], "--size 100: must be WIDTHxHEIGHT"),
    ],
)
def test_animate_refuses_bad_arguments_in_one_line(run_dir, capsys, extra, says) -> None:
    before = sorted(p.name for p in run_dir.iterdir())
    assert main(["animate", str(run_dir), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("corral: error: ") and says in err
    assert sorted(p.name for p in run_dir.iterdir()) == before


def test_animate_and_replay_refuse_what_is_not_a_run(tmp_path, capsys) -> None:
    assert main(["animate", str(tmp_path)]) == 2
    assert capsys.readouterr().err == f"corral: error: {tmp_path}: not a run folder (scenario.toml is missing)\n"
    assert main(["animate", str(tmp_path / "none")]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "none.mcap")]) == 2
    assert capsys.readouterr().err == f"corral: error: {tmp_path / 'none.mcap'}: no such MCAP file\n"
    assert list(tmp_path.iterdir()) == []


def test_replay_of_the_mcap_equals_animate_of_the_folder(run_dir, tmp_path) -> None:
    pytest.importorskip("corral.records")
    mcap = run_dir / "run.mcap"
    assert mcap.is_file(), "corral run writes run.mcap into the run folder"
    assert main(["replay", str(mcap), "--fps", "10", "--size", "160x120", "--quiet"]) == 0
    assert main(["animate", str(run_dir), "--fps", "10", "--size", "160x120", "--out", str(tmp_path / "a.gif")]) == 0
    with Image.open(run_dir / "run.gif") as a, Image.open(tmp_path / "a.gif") as b:
        assert a.n_frames == b.n_frames == 11
        for i in range(a.n_frames):
            a.seek(i)
            b.seek(i)
            assert np.array_equal(np.asarray(a.convert("RGB")), np.asarray(b.convert("RGB")))


# --------------------------------------------------------------------------- the live view


def test_live_without_a_display_says_so_and_writes_the_same_run(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    args = ["run", "formation", "--set", "duration=1"]
    assert main([*args, "--out", str(tmp_path / "live"), "--live"]) == 0
    err = capsys.readouterr().err
    assert "corral: note: --live needs a display (no DISPLAY); running without the live view\n" in err
    assert main([*args, "--out", str(tmp_path / "plain")]) == 0
    a, b = np.load(tmp_path / "live" / "run.npz"), np.load(tmp_path / "plain" / "run.npz")
    assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    sa = json.loads((tmp_path / "live" / "summary.json").read_text())
    sb = json.loads((tmp_path / "plain" / "summary.json").read_text())
    assert {k: v for k, v in sa.items() if k != "wall_time_s"} == {k: v for k, v in sb.items() if k != "wall_time_s"}


def test_live_with_a_non_interactive_backend_says_so(monkeypatch) -> None:
    from corral.viz import live

    monkeypatch.setenv("DISPLAY", ":0")
    assert live.unavailable() == "matplotlib backend agg is not interactive"  # the tests' backend


def _agg_figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure()
    FigureCanvasAgg(fig)
    return fig


def test_live_view_follows_the_blocks_and_redraws_at_most_twenty_times_a_second(monkeypatch) -> None:
    from corral.viz import live

    clock = iter(np.arange(0.0, 1000.0, 0.01))  # each redraw check a hundredth of a second later
    monkeypatch.setattr(live.time, "monotonic", lambda: float(next(clock)))
    pb = assemble(load("transport", ["duration=0.5"]))
    view = LiveView(pb, figure=_agg_figure(), size=(200, 150), realtime=False)
    blocks: list[int] = []
    control = RunControl()
    control.watch(lambda b: blocks.append(b.size))
    control.watch(view.on_block)
    res = simulate(pb, control=control, engine="reference")
    assert sum(blocks) == len(res.t) and len(blocks) >= 4
    assert view.arena is not None and view.arena.stamp.get_text() == f"t = {res.t[-1]:.2f} s"
    np.testing.assert_allclose(view.arena.discs.get_offsets(), res.pose[-1, :, :2])
    np.testing.assert_allclose(view.arena.boxes[0].get_xy()[:4].mean(axis=0), res.arrays["boxes"][-1, 0, :2])
    assert 1 <= view.redraws <= math.ceil(len(blocks) / 5)  # one redraw per 0.05 s of the clock at most


class _Clock:
    """A wall clock that only the view's waits move."""

    def __init__(self) -> None:
        self.now = 0.0
        self.waits: list[float] = []

    def wait(self, seconds: float) -> None:
        self.waits.append(seconds)
        self.now += seconds


def test_live_view_in_real_time_plays_a_block_at_twenty_frames_a_run_second(monkeypatch) -> None:
    from corral.viz import live

    clock = _Clock()
    monkeypatch.setattr(live.time, "monotonic", lambda: clock.now)
    monkeypatch.setattr(LiveView, "_wait", lambda view, seconds: clock.wait(seconds))
    pb = assemble(load("enclosing", ["duration=1"]))  # logged every 0.05 s; compiled: one block
    view = LiveView(pb, figure=_agg_figure(), size=(200, 150))
    control = RunControl()
    control.watch(view.on_block)
    res = simulate(pb, control=control)
    assert view.redraws == len(res.t) == 21  # a frame every 0.05 run seconds
    assert clock.now == pytest.approx(res.t[-1] - res.t[0])  # held back to the wall clock: 1 s for 1 s
    assert view.arena.stamp.get_text() == "t = 1.00 s"


def test_a_stop_request_ends_the_live_views_holding_back(monkeypatch) -> None:
    from corral.viz import live

    clock = _Clock()
    monkeypatch.setattr(live.time, "monotonic", lambda: clock.now)
    monkeypatch.setattr(LiveView, "_wait", lambda view, seconds: clock.wait(seconds))
    pb = assemble(load("enclosing", ["duration=1"]))
    view = LiveView(pb, figure=_agg_figure(), size=(200, 150), should_stop=lambda: view.redraws >= 5)
    control = RunControl()
    control.watch(view.on_block)
    res = simulate(pb, control=control)
    assert res.status == "complete" and view.redraws == 5 and clock.now == pytest.approx(0.2)


def test_a_closed_live_window_stops_the_view_not_the_run() -> None:
    view = LiveView(load("formation", ["duration=1"]))
    view.closed = True  # as the window's close event sets it
    block = LogBlock(np.array([0]), np.array([1]), {"t": np.zeros((1, 1))})
    view.on_block(block)
    assert view.arena is None


def test_a_signal_while_rendering_stops_it_and_leaves_no_file(run_dir, tmp_path, monkeypatch, capsys) -> None:
    import signal

    real = anim._rendered

    def rendered(arena, ks, progress):
        for i, f in enumerate(real(arena, ks, progress)):
            if i == 3:
                signal.raise_signal(signal.SIGINT)  # Ctrl-C during the rendering
            yield f

    monkeypatch.setattr(anim, "_rendered", rendered)
    assert main(["animate", str(run_dir), "--fps", "10", "--size", "160x120", "--out", str(tmp_path / "a.gif")]) == 130
    assert capsys.readouterr().err == "corral: error: interrupted\n"
    assert list(tmp_path.iterdir()) == []


def test_frames_faster_than_the_log_are_all_in_the_gif(enclosing, tmp_path) -> None:
    """At 50 fps a 20 Hz log shows each sample two or three times: every frame is still stored."""
    info = anim.animate(enclosing, tmp_path / "a.gif", fps=50, size=(120, 90))
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == info.frames == 51
        assert im.info["duration"] == 20
