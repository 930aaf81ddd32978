"""The MCAP log of a run (issue 19, item 1): ``run.mcap`` as ROS 2 messages.

Every message decodes with mcap_ros2's decoder and, where the ROS 2 wheels are
installed, with rclpy's own deserializer (an independent CDR implementation);
its poses and stamps are run.npz's; :func:`corral.records.read_mcap` rebuilds
what :func:`corral.runs.load` reads; interrupted runs leave a readable log, killed
ones no leftovers; ``--no-mcap`` writes none.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from corral import runs
from corral.cli import main
from corral.errors import CorralError
from corral.problem import assemble
from corral.records import McapStream, read_mcap, write_mcap
from corral.records.mcap import command_velocities, stamp
from corral.records.msgdefs import DEFINITIONS, MSG
from corral.scenario import load
from corral.sim.control import RunControl
from corral.sim.engine import simulate

mcap_reader = pytest.importorskip("mcap.reader")
ros2_decoder = pytest.importorskip("mcap_ros2.decoder")


def decoded(path: Path) -> list[tuple[str, str, Any, Any]]:
    """``(topic, schema name, message record, decoded)`` of every message, by mcap_ros2's decoder."""
    with path.open("rb") as fh:
        reader = mcap_reader.make_reader(fh, decoder_factories=[ros2_decoder.DecoderFactory()])
        return [(c.topic, s.name, m, d) for s, c, m, d in reader.iter_decoded_messages()]


def raw(path: Path) -> list[tuple[str, str, Any]]:
    with path.open("rb") as fh:
        reader = mcap_reader.make_reader(fh)
        return [(c.topic, s.name, m) for s, c, m in reader.iter_messages()]


def cli(*argv: str) -> int:
    return main(list(argv))


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mcap") / "run"
    assert cli("run", "rendezvous", "--set", "duration=0.6", "--out", str(out), "--quiet") == 0
    return out


@pytest.fixture(scope="module")
def transport(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mcap") / "transport"
    assert cli("run", "transport", "--set", "duration=0.3", "--out", str(out), "--quiet") == 0
    return out


# ----------------------------------------------------------------------------- the message definitions

_ROS_TYPES = {"float64": "double", "float32": "float", "bool": "boolean"}


def _rclpy_type(kind: str) -> str:
    base, seq = (kind[:-2], True) if kind.endswith("[]") else (kind, False)
    name = _ROS_TYPES.get(base, base)
    return f"sequence<{name}>" if seq else name


@pytest.mark.parametrize("name", sorted(n for n in MSG if not n.startswith("visualization_msgs")))
def test_the_definitions_have_the_ros2_types_fields(name: str) -> None:
    pkg, base = name.split("/")
    try:
        cls = getattr(importlib.import_module(f"{pkg}.msg"), base)
    except ImportError:
        pytest.skip(f"{pkg} (the ROS 2 wheels) is not installed: nothing independent to compare with")
    ours = {}
    for line in MSG[name].splitlines():
        kind, field, *_ = line.split()
        if "=" in field:  # a constant
            continue
        ours[field] = _rclpy_type(kind)
    assert ours == cls.get_fields_and_field_types()


def test_every_topic_type_has_a_definition_mcap_ros2_parses() -> None:
    from mcap_ros2._dynamic import generate_dynamic

    for name, text in DEFINITIONS.items():
        assert name in generate_dynamic(name, text)


# ----------------------------------------------------------------------------- a corral run's log


def test_every_message_decodes_and_the_poses_and_stamps_are_the_npz_ones(folder: Path) -> None:
    with np.load(folder / "run.npz") as z:
        t, pose, x, ref = z["t"], z["pose"], z["x"], z["ref"]
    msgs = decoded(folder / "run.mcap")
    assert len(msgs) == len(raw(folder / "run.mcap"))  # every message decoded
    robots = [f.id for f in runs.load(folder).scenario.followers]
    targets = [g.id for g in runs.load(folder).scenario.targets]
    counts = Counter(topic for topic, *_ in msgs)
    for r in robots:
        assert counts[f"/{r}/pose"] == counts[f"/{r}/cmd_vel"] == counts[f"/{r}/reference"] == len(t)
    assert counts["/error_norm"] == len(t)
    for i, r in enumerate(robots):
        got = [(m, d) for topic, _s, m, d in msgs if topic == f"/{r}/pose"]
        assert [m.log_time for m, _ in got] == [round(v * 1e9) for v in t]
        assert [m.publish_time for m, _ in got] == [m.log_time for m, _ in got]
        assert [d.header.stamp.sec * 10**9 + d.header.stamp.nanosec for _, d in got] == [stamp(v) for v in t]
        assert {d.header.frame_id for _, d in got} == {"world"}
        xy = np.array([[d.pose.position.x, d.pose.position.y] for _, d in got])
        assert np.array_equal(xy, pose[:, i, :2])
        q = np.array([[d.pose.orientation.z, d.pose.orientation.w] for _, d in got])
        th = 2 * np.arctan2(q[:, 0], q[:, 1])
        assert np.allclose(np.angle(np.exp(1j * (th - pose[:, i, 2]))), 0, atol=1e-12)
        refs = np.array([[d.point.x, d.point.y] for topic, _s, _m, d in msgs if topic == f"/{r}/reference"])
        assert np.array_equal(refs, ref[:, i][:, [0, 2]])
    for j, g in enumerate(targets):
        xy = np.array([[d.pose.position.x, d.pose.position.y] for topic, _s, _m, d in msgs if topic == f"/{g}/pose"])
        assert np.array_equal(xy, x[:, len(robots) + j][:, [0, 2]])
    err = np.array([d.data for topic, _s, _m, d in msgs if topic == "/error_norm"])
    assert np.allclose(err, runs.load(folder).xi_norm, rtol=1e-15, atol=0)


def test_ros2s_own_deserializer_reads_the_geometry_messages(folder: Path) -> None:
    ser = pytest.importorskip("rclpy.serialization", reason="rclpy (the ROS 2 wheels) is not installed")
    gm = pytest.importorskip("geometry_msgs.msg", reason="geometry_msgs (the ROS 2 wheels) is not installed")
    sm = pytest.importorskip("std_msgs.msg", reason="std_msgs (the ROS 2 wheels) is not installed")
    types = {
        "geometry_msgs/msg/PoseStamped": gm.PoseStamped,
        "geometry_msgs/msg/Twist": gm.Twist,
        "geometry_msgs/msg/PointStamped": gm.PointStamped,
        "std_msgs/msg/Float64": sm.Float64,
    }
    # visualization_msgs/MarkerArray: not among the installed wheels; mcap_ros2's decoder reads it above
    seen = Counter()
    for topic, schema, msg, dec in decoded(folder / "run.mcap"):
        if schema not in types:
            continue
        with warnings.catch_warnings():  # rclpy's type support imports lark, which imports the deprecated sre_parse
            warnings.simplefilter("ignore", DeprecationWarning)
            ros = ser.deserialize_message(msg.data, types[schema])
        seen[schema] += 1
        if schema == "geometry_msgs/msg/PoseStamped":
            assert (ros.pose.position.x, ros.pose.orientation.w) == (dec.pose.position.x, dec.pose.orientation.w)
            assert ros.header.stamp.nanosec == dec.header.stamp.nanosec and ros.header.frame_id == "world"
        elif schema == "geometry_msgs/msg/Twist":
            assert (ros.linear.x, ros.angular.z) == (dec.linear.x, dec.angular.z), topic
        elif schema == "geometry_msgs/msg/PointStamped":
            assert (ros.point.x, ros.point.y) == (dec.point.x, dec.point.y)
        else:
            assert ros.data == dec.data
    assert set(seen) == set(types)


def test_cmd_vel_is_the_twist_whose_velocity_loop_gives_the_logged_input(folder: Path) -> None:
    """The runtime's own inverse (``twist_to_accel`` over one control period) takes
    the logged Twist back to the logged head-point acceleration where no limit acts."""
    from corral.runtime.agent import twist_to_accel
    from corral.view import robot_views

    res = runs.load(folder)
    sc = res.scenario
    T = 1.0 / sc.control_rate
    tw = {
        topic: np.array([[d.linear.x, d.angular.z] for tp, _s, _m, d in decoded(folder / "run.mcap") if tp == topic])
        for topic in {f"/{r}/cmd_vel" for r in res.followers}
    }
    bodies = {v.id: v.body for v in robot_views(assemble(sc))}
    checked = 0
    for i, r in enumerate(res.followers):
        b = bodies[r]
        for k in range(len(res.t)):
            v_cmd, w_cmd = tw[f"/{r}/cmd_vel"][k]
            if abs(v_cmd) >= b.max_speed * (1 - 1e-9) or abs(w_cmd) >= b.max_angular_speed * (1 - 1e-9):
                continue  # clipped: the twist no longer gives u back
            px, py, th = res.pose[k, i]
            hvx, hvy = res.x[k, i, 1], res.x[k, i, 3]
            v = hvx * math.cos(th) + hvy * math.sin(th)
            w = (-hvx * math.sin(th) + hvy * math.cos(th)) / b.head_offset
            vel = np.array([v * math.cos(th), v * math.sin(th), w])
            u = twist_to_accel(np.array([px, py, th]), vel, np.array([v_cmd, w_cmd]), b, T)
            assert np.allclose(u, res.u[k, i], atol=1e-9 * (1 + np.abs(res.u[k, i]).max()))
            checked += 1
    assert checked > len(res.t)


def test_read_mcap_rebuilds_the_run_folders_result(folder: Path) -> None:
    back, saved = read_mcap(folder / "run.mcap"), runs.load(folder)
    assert set(back.arrays) == set(saved.arrays)
    for k in saved.arrays:
        assert back.arrays[k].dtype == saved.arrays[k].dtype and np.array_equal(back.arrays[k], saved.arrays[k]), k
    assert back.scenario.to_dict() == saved.scenario.to_dict()
    assert json.dumps(back.summary(), default=str) == json.dumps(saved.summary(), default=str)


def test_the_log_says_what_ran(folder: Path) -> None:
    with (folder / "run.mcap").open("rb") as fh:
        reader = mcap_reader.make_reader(fh)
        attachments = {a.name: a for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        header = reader.get_header()
    assert header.profile == "ros2"
    assert attachments["scenario.toml"].data.decode() == (folder / "scenario.toml").read_text()
    assert meta["corral"]["scenario"] == "rendezvous" and meta["corral"]["dynamics"] == "unicycle"
    assert json.loads(meta["summary"]["json"]) == json.loads((folder / "summary.json").read_text())


def test_a_transport_run_has_box_poses_and_arena_markers(transport: Path) -> None:
    res = runs.load(transport)
    msgs = decoded(transport / "run.mcap")
    for j, b in enumerate(res.scenario.boxes):
        xy = np.array([[d.pose.position.x, d.pose.position.y] for tp, _s, _m, d in msgs if tp == f"/{b.id}/pose"])
        assert np.array_equal(xy, res.arrays["boxes"][:, j, :2])
    arena = [d for tp, _s, _m, d in msgs if tp == "/arena"]
    first = {(m.ns, m.id) for m in arena[0].markers}
    assert ("walls", 0) in first and {("goals", j) for j in range(len(res.scenario.boxes))} <= first
    w, h = res.scenario.world.size
    walls = next(m for m in arena[0].markers if m.ns == "walls")
    assert {(p.x, p.y) for p in walls.points} == {(0, 0), (w, 0), (w, h), (0, h)}
    cubes = [m for d in arena[1:] for m in d.markers if m.ns == "boxes"]
    assert len(cubes) == len(res.t) * len(res.scenario.boxes)
    assert [m.pose.position.x for m in cubes[:: len(res.scenario.boxes)]] == list(res.arrays["boxes"][:, 0, 0])
    back = read_mcap(transport / "run.mcap")
    for k in res.arrays:
        assert np.array_equal(back.arrays[k], res.arrays[k]), k


def test_an_obstacles_run_has_its_obstacles_as_markers(tmp_path: Path) -> None:
    sc = load("obstacles", ["duration=0.05"])
    res = simulate(assemble(sc))
    path = write_mcap(res, tmp_path / "o.mcap")
    arena = [d for tp, _s, _m, d in decoded(path) if tp == "/arena"]
    assert len(arena) == 1  # no boxes: the arena once
    obs = [m for m in arena[0].markers if m.ns == "obstacles"]
    assert len(obs) == len(sc.obstacles) > 0
    for m, ob in zip(obs, sc.obstacles, strict=True):
        if ob.shape == "circle":
            assert (m.type, m.pose.position.x, m.pose.position.y, m.scale.x) == (3, *ob.center, 2 * ob.radius)
        else:
            assert m.type == 4 and len(m.points) >= 2


def test_a_double_integrator_logs_its_head_point_and_planar_velocity(tmp_path: Path) -> None:
    sc = load("rendezvous", ["duration=0.2", "dynamics=double-integrator"])
    res = simulate(assemble(sc))
    assert res.pose is None
    msgs = decoded(write_mcap(res, tmp_path / "d.mcap"))
    r = res.followers[0]
    poses = [d for tp, _s, _m, d in msgs if tp == f"/{r}/pose"]
    assert [(d.pose.position.x, d.pose.position.y) for d in poses] == [(a[0], a[2]) for a in res.x[:, 0]]
    assert {d.pose.orientation.w for d in poses} == {1.0}
    tw = np.array([[d.linear.x, d.linear.y] for tp, _s, _m, d in msgs if tp == f"/{r}/cmd_vel"])
    assert np.allclose(tw, command_velocities(sc, res.x, res.u, None)[:, 0])
    assert read_mcap(tmp_path / "d.mcap").pose is None


# ----------------------------------------------------------------------------- the stream


def test_a_watched_run_is_bit_identical_and_every_sink_sees_every_sample(tmp_path: Path) -> None:
    pb = assemble(load("formation", ["duration=1"]))
    for engine in ("reference", "compiled"):
        plain = simulate(pb, engine=engine)
        seen: list[list[int]] = [[], []]
        control = RunControl(on_block=lambda b, seen=seen: seen[0].append(b.size))
        control.watch(lambda b, seen=seen: seen[1].append(b.size))
        stream = McapStream(tmp_path / f"{engine}.mcap", pb)
        control.watch(stream.on_block)
        res = simulate(pb, engine=engine, control=control)
        stream.finish(res)
        assert seen[0] == seen[1] and sum(seen[0]) == len(res.t) == stream.samples, engine
        for k in plain.arrays:
            assert np.array_equal(plain.arrays[k], res.arrays[k]), (engine, k)
        assert np.array_equal(read_mcap(tmp_path / f"{engine}.mcap").x, plain.x)


def test_the_stream_writes_as_the_run_goes_and_holds_no_samples(tmp_path: Path) -> None:
    pb = assemble(load("formation", ["duration=5"]))
    path = tmp_path / "s.mcap"
    stream = McapStream(path, pb)
    sizes: list[int] = []
    control = RunControl(log_dir=tmp_path)
    control.watch(stream.on_block)
    control.watch(lambda b: sizes.append(os.path.getsize(stream._fh.name)))
    control.watch(lambda b: control.request_stop() if len(sizes) == 40 else None)
    res = simulate(pb, engine="reference", control=control)
    assert len(sizes) >= 4 and 0 < sizes[1] < sizes[2] < sizes[3]  # the file grew while the run went (past its buffer)
    assert not path.exists()  # not there before it is finished
    assert len(res.t) >= 40
    held = [v for v in vars(stream).values() if isinstance(v, (list, tuple, dict)) and len(v) >= 30]
    assert not held  # its topics and schemas, nothing per sample
    stream.finish(res)
    assert path.exists() and not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_run_stopped_from_a_sink_leaves_a_log_readable_to_its_last_sample(tmp_path: Path) -> None:
    pb = assemble(load("formation", ["duration=5"]))
    stream = McapStream(tmp_path / "i.mcap", pb)
    control = RunControl(log_dir=tmp_path)
    control.watch(stream.on_block)
    control.watch(lambda b: control.request_stop())
    res = simulate(pb, engine="reference", control=control)
    assert res.status == "interrupted" and 0 < len(res.t) < 5 * 100
    stream.finish(res)
    back = read_mcap(tmp_path / "i.mcap")
    assert back.status == "interrupted" and np.array_equal(back.t, res.t)
    poses = [m.log_time for tp, _s, m in raw(tmp_path / "i.mcap") if tp == "/R1/pose"]
    assert poses[-1] == stamp(float(res.t[-1])) and len(poses) == len(res.t)


def test_an_unfinished_or_foreign_file_is_one_error_naming_it(tmp_path: Path, folder: Path) -> None:
    data = (folder / "run.mcap").read_bytes()
    cases = {
        "missing.mcap": None,
        "text.mcap": b"not an mcap file at all",
        "cut.mcap": data[: len(data) // 2],
        "npz.mcap": (folder / "run.npz").read_bytes(),
    }
    for name, content in cases.items():
        p = tmp_path / name
        if content is not None:
            p.write_bytes(content)
        with pytest.raises(CorralError) as e:
            read_mcap(p)
        assert str(p) in str(e.value) and "\n" not in str(e.value), name


def test_an_aborted_stream_leaves_nothing(tmp_path: Path) -> None:
    stream = McapStream(tmp_path / "a.mcap", load("rendezvous"))
    stream.abort()
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- run folders and the command line


def test_no_mcap_writes_none_and_removes_an_earlier_runs(tmp_path: Path, folder: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.mcap").write_bytes((folder / "run.mcap").read_bytes())
    assert cli("run", "rendezvous", "--set", "duration=0.1", "--out", str(out), "--quiet", "--no-mcap") == 0
    assert not (out / "run.mcap").exists() and (out / "run.npz").exists()
    assert not [p.name for p in out.iterdir() if p.name.startswith(".corral")]


def test_save_writes_the_log_from_a_result_and_moves_a_stream_in(tmp_path: Path) -> None:
    res = simulate(assemble(load("rendezvous", ["duration=0.2"])))
    out = runs.save(res, tmp_path / "a", pictures=False)
    assert np.array_equal(read_mcap(out / "run.mcap").x, res.x)
    with runs.claim(tmp_path / "b", wait=True) as lock:
        path = runs.stream_file(lock)
        stream = McapStream(path, res.scenario)
        stream.write_samples(res.arrays)
        stream.finish(res)
        runs.save(res, tmp_path / "b", lock=lock, pictures=False, mcap_stream=path)
    assert not path.exists() and (tmp_path / "b" / "run.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert not runs.save(res, tmp_path / "c", pictures=False, mcap=False).joinpath("run.mcap").exists()


def test_a_killed_writers_stream_goes_with_the_next_writer(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    left = [out / ".corral-stream-1-abcd1234.mcap", out / "..corral-stream-1-abcd1234.mcap.k2j3h4g5.tmp"]
    for p in left:
        p.write_bytes(b"partial")
    res = simulate(assemble(load("rendezvous", ["duration=0.1"])))
    runs.save(res, out, pictures=False, mcap=False)
    assert not any(p.exists() for p in left)


def test_a_missing_mcap_package_is_one_line_and_the_rest_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "mcap_ros2.writer", None)  # import fails
    out = tmp_path / "run"
    assert cli("run", "rendezvous", "--set", "duration=0.1", "--out", str(out), "--quiet") == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "MCAP" in ln]
    assert len(err) == 1 and "pip install mcap mcap-ros2-support, or --no-mcap" in err[0], err
    assert (out / "run.npz").exists() and not (out / "run.mcap").exists()
    with pytest.raises(CorralError, match="pip install mcap mcap-ros2-support"):
        read_mcap(out / "run.npz")


def test_launch_inproc_writes_a_log_with_the_npz_poses(tmp_path: Path) -> None:
    out = tmp_path / "launch"
    assert (
        cli("launch", "rendezvous", "--transport", "inproc", "--set", "duration=0.3", "--out", str(out), "--quiet") == 0
    )
    with np.load(out / "run.npz") as z:
        pose = z["pose"]
    xy = np.array(
        [[d.pose.position.x, d.pose.position.y] for tp, _s, _m, d in decoded(out / "run.mcap") if tp == "/R1/pose"]
    )
    assert np.array_equal(xy, pose[:, 0, :2])
    back = read_mcap(out / "run.mcap")
    assert back.network is not None and np.array_equal(back.x, runs.load(out).x)


#: A long run that logs little: the compiled engine logs far faster than mcap_ros2 encodes (~20 us a message).
LONG = ["--set", "log_every=5000"]


@pytest.mark.slow
def test_a_run_stopped_by_sigint_leaves_a_readable_log(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "corral.cli", "run", "enclosing", "--set", "duration=100000", *LONG, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not any(n.name.startswith("..corral-stream-") for n in (out.iterdir() if out.exists() else ())):
            assert time.monotonic() < deadline and p.poll() is None
            time.sleep(0.05)
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    back, saved = read_mcap(out / "run.mcap"), runs.load(out)
    assert back.status == "interrupted" and len(back.t) == len(saved.t)
    assert np.array_equal(back.pose, saved.pose)
    stamps = [m.log_time for tp, _s, m in raw(out / "run.mcap") if tp == "/R1/pose"]
    assert len(stamps) == len(saved.t) and (not stamps or stamps[-1] == stamp(float(saved.t[-1])))
    assert not [n.name for n in out.iterdir() if n.name.startswith((".corral-stream", "..corral-stream"))]


@pytest.mark.slow
def test_a_sigkilled_runs_stream_goes_with_the_next_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "corral.cli", "run", "enclosing", "--set", "duration=100000", *LONG, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while not any(n.name.startswith("..corral-stream-") for n in (out.iterdir() if out.exists() else ())):
            assert time.monotonic() < deadline and p.poll() is None
            time.sleep(0.05)
        p.kill()
        p.wait()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert cli("run", "rendezvous", "--set", "duration=0.1", "--out", str(out), "--quiet") == 0
    assert not [n.name for n in out.iterdir() if "corral-stream" in n.name]
    assert np.array_equal(read_mcap(out / "run.mcap").x, runs.load(out).x)


def test_a_stop_during_a_block_ends_the_messages_soon_and_keeps_every_array(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import corral.records.mcap as m

    monkeypatch.setattr(m, "GRACE", 7)
    res = simulate(assemble(load("rendezvous", ["duration=1"])))
    asked = [False]
    stream = McapStream(tmp_path / "g.mcap", res.scenario, stop=lambda: asked[0])
    half = len(res.t) // 2
    stream.write_samples({k: v[:half] for k, v in res.arrays.items()})
    asked[0] = True  # a Ctrl-C while the next block is written
    stream.write_samples({k: v[half:] for k, v in res.arrays.items()})
    stream.finish(res)
    stamps = [msg.log_time for tp, _s, msg in raw(tmp_path / "g.mcap") if tp == "/R1/pose"]
    assert stamps == [stamp(float(v)) for v in res.t[: half + 7]]
    back = read_mcap(tmp_path / "g.mcap")
    assert np.array_equal(back.x, res.x) and np.array_equal(back.t, res.t)
    with (tmp_path / "g.mcap").open("rb") as fh:
        meta = {r.name: r.metadata for r in mcap_reader.make_reader(fh).iter_metadata()}
    assert float(meta["arrays"]["messages_end"]) == res.t[half + 6]
