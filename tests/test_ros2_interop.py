"""ROS 2 interoperability: corral agents drive robots that a real rclpy node simulates, over DDS, no bridge.

The node (``NODE``, written to ``tmp_path``) is plain ROS 2: rclpy with Fast DDS
(the ``interop`` extra: the ``ros-rclpy[fastrtps]`` and ``ros-geometry-msgs``
wheels), ``geometry_msgs/PoseStamped`` on ``/<robot>/pose`` stamped with its ROS
clock (system time), ``geometry_msgs/Twist`` read on ``/<robot>/cmd_vel``. The
agents are ``corral agent ... --transport dds --start EPOCH`` processes
(cyclonedds). They meet on one DDS domain inside a private network namespace
(``unshare --net``, loopback with multicast), so no packet leaves the machine; a
PID namespace as well where the kernel allows one, so that nothing outlives the
run even if the launcher is killed.

What is checked against something corral does not compute for itself:

- the bytes: corral's PoseStamped read by rclpy's own deserializer (Fast CDR)
  carry ``epoch + t`` in the header, and rclpy's bytes read by corral give
  ``stamp - epoch``;
- the run: the node integrates the Twists it receives as kinematic unicycles
  and the head points of the robots it reports at the end are where the
  scenario's formation puts them at that time (the references of
  :func:`corral.view.robot_views`, themselves checked against
  :func:`corral.simulate`'s ``res.ref``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corral import assemble, load, simulate
from corral.runtime import wire
from corral.runtime.messages import PoseMsg
from corral.view import robot_views

SRC = Path(__file__).parents[1] / "src"

#: 3 unicycles on a circle of 0.25 m around one static target, turning at 0.3 rad/s: the
#: reference moves at 0.075 m/s, so a run clock off by 0.1 s shows as 7.5 mm, one off by
#: a second (or the ROS stamps taken as run time) as far more than the tolerance.
SCENARIO = """\
name = "ros-ring"
description = "3 unicycles circle one static target, driven over ROS 2 (tests/test_ros2_interop.py)"
duration = 15.0
dt = 0.01
control_rate = 50.0
dynamics = "unicycle"
log_every = 5

[controller]
law = "continuous"
c = "auto"
mu = 0.05
kappa = 0.01

[robot]
radius = 0.04
head_offset = 0.03
mass = 0.2
inertia = 1.6e-4
max_speed = 0.3
max_angular_speed = 6.0

[[targets]]
id = "T"
position = [0.6, 0.5]

[[subgroups]]
id = "G"
targets = ["T"]
formation = { shape = "circle", radius = 0.25, angular_speed = 0.3 }

[[followers]]
id = "R1"
subgroup = "G"
pose = [0.9, 0.6, 1.57]

[[followers]]
id = "R2"
subgroup = "G"
pose = [0.4, 0.9, 3.14]

[[followers]]
id = "R3"
subgroup = "G"
pose = [0.45, 0.15, -1.57]

[[edges]]
from = "T"
to = "R1"
weight = 1.0

[[edges]]
from = "R1"
to = "R2"
weight = 1.0

[[edges]]
from = "R1"
to = "R3"
weight = 1.0

[[edges]]
from = "R2"
to = "R3"
weight = 1.0
"""

#: The ROS 2 side: a plain rclpy node, knowing nothing of corral.
NODE = r'''
"""Kinematic unicycles for ROS 2 controllers: Twist in on /<robot>/cmd_vel, PoseStamped out on /<robot>/pose."""
import argparse, json, math, time

import rclpy
import rclpy.time
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.qos import QoSProfile

ap = argparse.ArgumentParser()
ap.add_argument("--robots", required=True)   # JSON {id: [x, y, theta]}
ap.add_argument("--targets", required=True)  # JSON {id: [x, y]}
ap.add_argument("--epoch", type=float, required=True)  # its t = 0 (Unix s)
ap.add_argument("--duration", type=float, required=True)
ap.add_argument("--out", required=True)
ap.add_argument("--rate", type=float, default=100.0)      # integration (Hz)
ap.add_argument("--pose-every", type=int, default=2)      # publish every n-th step: 50 Hz
ap.add_argument("--echo", default="")                     # republish this robot's Twists on /<robot>_echo/cmd_vel
a = ap.parse_args()

rclpy.init()
node = rclpy.create_node("unicycle_sim")
qos = QoSProfile(depth=10)
robots = {k: [float(v) for v in p] for k, p in json.loads(a.robots).items()}
targets = {k: [float(v) for v in p] for k, p in json.loads(a.targets).items()}
twist = {k: (0.0, 0.0) for k in robots}
count = {k: 0 for k in robots}
last_twist = {k: None for k in robots}
pubs = {k: node.create_publisher(PoseStamped, f"/{k}/pose", qos) for k in [*robots, *targets]}
echo = node.create_publisher(Twist, f"/{a.echo}_echo/cmd_vel", qos) if a.echo else None


def on_twist(k):
    def cb(m):
        twist[k] = (m.linear.x, m.angular.z)
        count[k] += 1
        last_twist[k] = time.time() - a.epoch
        if echo is not None and k == a.echo:
            echo.publish(m)
    return cb


for k in robots:
    node.create_subscription(Twist, f"/{k}/cmd_vel", on_twist(k), qos)


def pose_msg(stamp, x, y, th):
    m = PoseStamped()
    m.header.stamp = stamp
    m.header.frame_id = "world"
    m.pose.position.x, m.pose.position.y = x, y
    m.pose.orientation.z, m.pose.orientation.w = math.sin(th / 2), math.cos(th / 2)
    return m


step = 1.0 / a.rate
end = a.epoch + a.duration
trace = []
k = 0
last = time.time()
next_tick = last
while True:
    rclpy.spin_once(node, timeout_sec=max(0.0, next_tick - time.time()))
    clock = node.get_clock().now()  # the ROS clock (system time): the robots move to it, and are stamped with it
    now = clock.nanoseconds * 1e-9
    if now < next_tick:
        continue
    if now > end:
        now, clock = end, rclpy.time.Time(nanoseconds=round(end * 1e9))
    stamp = clock.to_msg()
    dt, last = now - last, now
    for r, (x, y, th) in robots.items():  # exact motion on the arc of the latest (v, omega)
        v, w = twist[r]
        if abs(w) > 1e-9:
            x += v / w * (math.sin(th + w * dt) - math.sin(th))
            y -= v / w * (math.cos(th + w * dt) - math.cos(th))
        else:
            x, y = x + v * dt * math.cos(th), y + v * dt * math.sin(th)
        robots[r] = [x, y, math.remainder(th + w * dt, math.tau)]
    if k % a.pose_every == 0:
        for r, p in robots.items():
            pubs[r].publish(pose_msg(stamp, *p))
        for r, p in targets.items():
            pubs[r].publish(pose_msg(stamp, p[0], p[1], 0.0))
    if k % 10 == 0:
        trace.append([now - a.epoch, {r: list(p) for r, p in robots.items()}, dict(twist), dt])
    k += 1
    if now >= end:
        break
    next_tick += step
    if next_tick < now:  # it fell behind (a busy machine): resume at 100 Hz from now, no burst of catch-up steps
        next_tick = now + step
out = {"t": last - a.epoch, "poses": robots, "twists": count, "last_twist": last_twist, "trace": trace, "steps": k}
with open(a.out, "w") as f:
    json.dump(out, f)
node.destroy_node()
rclpy.shutdown()
'''

#: Runs inside the namespaces: the node, one `corral agent` per follower, and a corral DdsTransport
#: that watches the stamps; every child is killed and waited for in a finally (and dies with this
#: process: PR_SET_PDEATHSIG).
LAUNCHER = r"""
import ctypes, json, os, signal, subprocess, sys, time
from pathlib import Path

args = json.loads(sys.argv[1])
here = Path(args["dir"])
CLI = "import sys; from corral.cli import main; sys.exit(main(sys.argv[1:]))"
libc = ctypes.CDLL(None, use_errno=True)


def die_with_parent():
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def start(cmd, name, env=None):
    log = open(here / f"{name}.log", "wb")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env=env, preexec_fn=die_with_parent)


procs = []
monitor = None
try:
    import numpy as np
    from corral.runtime.dds_transport import DdsTransport

    epoch = time.time() + args["lead"]
    env = {**os.environ, "ROS_DOMAIN_ID": str(args["domain"]), "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    procs.append(start([sys.executable, str(here / "node.py"), "--robots", json.dumps(args["robots"]),
                        "--targets", json.dumps(args["targets"]), "--epoch", repr(epoch),
                        "--duration", repr(args["duration"]), "--out", str(here / "node.json"),
                        "--echo", args["echo"]], "node", env))
    for r in args["robots"]:
        procs.append(start([sys.executable, "-c", CLI,
                            "agent", str(here / "scenario.toml"), "--robot", r, "--transport", "dds",
                            "--domain", str(args["domain"]), "--start", repr(epoch), "--quiet",
                            "--stats", str(here / f"{r}.json")], r))
    # corral as a ROS 2 observer: the node's poses and the Twists it echoes, in run time
    monitor = DdsTransport(domain_id=args["domain"], epoch=epoch)
    seen = {"pose": [], "cmd": []}
    watch = args["echo"]
    monitor.subscribe(f"{watch}/pose", lambda m: seen["pose"].append([time.time() - epoch, float(m.stamp)]))
    monitor.subscribe(f"{watch}_echo/cmd_vel",
                      lambda m: seen["cmd"].append([time.time() - epoch, float(m.stamp), list(map(float, m.twist))]))
    deadline = epoch + args["duration"] + 20.0
    for p in procs:
        p.wait(timeout=max(1.0, deadline - time.time()))
    monitor.close()
    monitor_out = {"pose": seen["pose"][::25], "cmd": seen["cmd"][::25],
                   "n_pose": len(seen["pose"]), "n_cmd": len(seen["cmd"]),
                   "counters": {k: v for k, v in vars(monitor.counters).items() if isinstance(v, int)}}
    (here / "monitor.json").write_text(json.dumps(monitor_out))
    print(json.dumps({"codes": [p.returncode for p in procs], "epoch": epoch}), flush=True)
finally:
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        p.wait()
    if monitor is not None:
        monitor.close()
"""

DOMAIN = 42  # any domain: nothing else is in the namespace; not 0, so that --domain and ROS_DOMAIN_ID are used
#: The robot whose poses and echoed Twists corral's own observer watches.
WATCHED = "R1"
#: Between the launch and the run's t = 0 (s): the agents (about 1.3 s to import and subscribe
#: on an idle core) and the node come up in that time.
LEAD = 2.5


def _rclpy_missing() -> str | None:
    """None if rclpy and geometry_msgs import (in a child: nothing of ROS in this process), else why not."""
    code = "import rclpy, rclpy.serialization; from geometry_msgs.msg import PoseStamped, Twist"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    if out.returncode == 0:
        return None
    last = (out.stderr.strip().splitlines() or ["no output"])[-1]
    return f"the ROS 2 wheels do not import (pip install 'corral[interop]'): {last}"


def _skip_without_rclpy() -> None:
    why = _rclpy_missing()
    if why is not None:
        print(why)
        pytest.skip(why)


def _namespace_command() -> list[str]:
    """The unshare prefix: a network namespace, and a PID one where allowed; or skip, printing why."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        why = "needs unshare and ip (util-linux, iproute2) for a private network namespace"
        print(why)
        pytest.skip(why)
    probe = subprocess.run(["unshare", "--net", "true"], capture_output=True, text=True, timeout=30)
    if probe.returncode != 0:
        why = f"no private network namespace here (unshare --net: {probe.stderr.strip()})"
        print(why)
        pytest.skip(why)
    pid = ["unshare", "--net", "--pid", "--fork", "--kill-child"]
    if subprocess.run([*pid, "true"], capture_output=True, timeout=30).returncode == 0:
        return pid
    return ["unshare", "--net"]


def _alive_under(folder: Path) -> list[int]:
    """Pids of processes whose command line names ``folder`` (the node, the agents, the launcher)."""
    out = []
    for pid in os.listdir("/proc"):
        if pid.isdigit() and int(pid) != os.getpid():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if str(folder).encode() in cmd:
                out.append(int(pid))
    return out


def _ros(code: str) -> dict:
    """Run rclpy code in a child (no ROS in the test process): the JSON it prints."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------- the stamps


def test_ros_time_adds_the_epoch_in_whole_seconds_apart():
    epoch = 1_797_600_000.123456789  # the float holds it to about 0.24 us
    sec, ns = wire.ros_time(0.5, epoch)
    assert sec == 1_797_600_000 and abs(ns - 623_456_789) <= 240
    assert wire.ros_time(0.75, 1_797_600_000.25) == (1_797_600_001, 0)  # a carry into the seconds
    assert wire.ros_time(-0.5, 10.25) == (9, 750_000_000)  # before the run's start: 0.5 s before it
    # the inverse, to a nanosecond for run times (a float of sec + nanosec near 1.8e9 keeps about 240 ns)
    for t in (0.0, 1e-9, 0.02, 12.345678901, -3.0):
        back = wire.from_ros_time(*wire.ros_time(t, epoch), epoch)
        assert abs(back - t) <= 1.5e-9, (t, back)
    with pytest.raises(ValueError):
        wire.ros_time(0.0, math.nan)
    with pytest.raises(ValueError):
        wire.ros_time(0.0, 2.0**31)  # past int32 seconds (2038)


def test_rclpy_reads_corral_stamps_as_absolute_and_corral_reads_rclpys_as_run_time():
    _skip_without_rclpy()
    epoch, t = 1_797_600_000.25, 3.5
    ours = wire.encode_pose_stamped(PoseMsg("R1", 1, t, np.array([1.0, -2.0, 0.5]), np.zeros(3)), "world", epoch)
    code = f"""
import json, math
from rclpy.serialization import deserialize_message, serialize_message
from geometry_msgs.msg import PoseStamped
m = deserialize_message({ours!r}, PoseStamped)
theirs = PoseStamped()
theirs.header.stamp.sec, theirs.header.stamp.nanosec = 1797600004, 5
theirs.header.frame_id = "map"
theirs.pose.position.x, theirs.pose.orientation.z, theirs.pose.orientation.w = 4.0, math.sin(0.3), math.cos(0.3)
print(json.dumps({{"sec": m.header.stamp.sec, "ns": m.header.stamp.nanosec, "frame": m.header.frame_id,
                  "xy": [m.pose.position.x, m.pose.position.y], "qz": m.pose.orientation.z,
                  "theirs": serialize_message(theirs).hex()}}))
"""
    got = _ros(code)
    assert (got["sec"], got["ns"], got["frame"]) == (1_797_600_003, 750_000_000, "world")  # epoch + t
    assert got["xy"] == [1.0, -2.0] and got["qz"] == pytest.approx(math.sin(0.25), abs=1e-15)
    ros = wire.decode_pose_stamped(bytes.fromhex(got["theirs"]), epoch)
    assert ros is not None and ros.frame_id == "map" and ros.position[0] == 4.0
    assert ros.stamp == pytest.approx(3.75 + 5e-9, abs=1e-12)  # stamp - epoch: run time, ns kept
    assert wire.yaw(ros.orientation) == pytest.approx(0.6, abs=1e-12)


# ---------------------------------------------------------------------------------------- the run


def _references(pb, t: float) -> np.ndarray:
    """Where the formation puts each follower's head point at ``t`` (static targets): h_i(t) + sum_k S_ik x_k."""
    targets = np.array([[tg.position[0], tg.position[1]] for tg in pb.scenario.targets])
    out = []
    for v in robot_views(pb):
        h = v.formation.h(t)
        out.append(h[[0, 2]] + v.reference_weights @ targets[v.reference_index])
    return np.array(out)


def _heads(poses: dict, ids: list[str], offset: float) -> np.ndarray:
    return np.array([[poses[r][0] + offset * math.cos(poses[r][2]), poses[r][1] + offset * math.sin(poses[r][2])]
                     for r in ids])  # fmt: skip


@pytest.mark.slow
@pytest.mark.xdist_group("wall-clock")  # the wall-clock launches run one at a time, on one worker
def test_a_real_rclpy_node_s_robots_reach_formation_under_corral_agents_over_dds(tmp_path: Path):
    pytest.importorskip("cyclonedds", reason="the ros2 extra (pip install 'corral[ros2]') is not installed")
    _skip_without_rclpy()
    prefix = _namespace_command()
    (tmp_path / "scenario.toml").write_text(SCENARIO)
    (tmp_path / "node.py").write_text(NODE)
    (tmp_path / "launcher.py").write_text(LAUNCHER)
    pb = assemble(load(str(tmp_path / "scenario.toml")))
    ids = list(pb.network.followers)
    offset = pb.scenario.robot.head_offset
    # the references corral's simulator records, against which _references is checked
    ref = simulate(pb)
    assert np.allclose(_references(pb, float(ref.t[-1])), ref.ref[-1][:, [0, 2]], rtol=0, atol=1e-9)
    robots = {f.id: list(f.pose) for f in pb.scenario.followers}
    args = {
        "dir": str(tmp_path),
        "robots": robots,
        "targets": {tg.id: list(tg.position) for tg in pb.scenario.targets},
        "duration": pb.scenario.duration,
        "domain": DOMAIN,
        "lead": LEAD,
        "echo": WATCHED,
    }
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    env.pop("CYCLONEDDS_URI", None)
    env.pop("ROS_LOCALHOST_ONLY", None)
    script = 'ip link set lo up && ip link set lo multicast on && exec "$0" "$1" "$2"'
    cmd = [*prefix, "sh", "-c", script, sys.executable, str(tmp_path / "launcher.py"), json.dumps(args)]
    # the pid run() kills on a timeout is unshare's (with a PID namespace: everything in it dies with it) or,
    # without one, the launcher's, whose children die with it (PR_SET_PDEATHSIG)
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=pb.scenario.duration + 60)
    logs = "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}" for p in sorted(tmp_path.glob("*.log")))
    assert done.returncode == 0, done.stderr[-3000:] + logs
    assert not _alive_under(tmp_path)  # nothing it started outlived it
    codes = json.loads(done.stdout.strip().splitlines()[-1])["codes"]
    assert codes == [0] * (1 + len(ids)), logs

    node = json.loads((tmp_path / "node.json").read_text())
    t_end = float(node["t"])
    assert t_end == pytest.approx(pb.scenario.duration, abs=0.02)
    # every agent drove its robot: Twists all along (50 Hz from t = 0), the last one near the end
    for r in ids:
        assert node["twists"][r] >= 0.8 * 50 * pb.scenario.duration, (r, node["twists"])
        assert node["last_twist"][r] > t_end - 0.5, (r, node["last_twist"])
    stats = {r: json.loads((tmp_path / f"{r}.json").read_text()) for r in ids}
    for r, s in stats.items():
        assert s["dropped"] == 0 and s["received"] > 0 and s["commands"] > 0.8 * 50 * pb.scenario.duration, (r, s)

    # the robots moved into the formation: far from it at the start, within TOL of it at the end
    start_err = np.linalg.norm(_heads(robots, ids, offset) - _references(pb, 0.0), axis=1)
    assert start_err.min() > 0.1, start_err
    heads = _heads(node["poses"], ids, offset)
    err = np.linalg.norm(heads - _references(pb, t_end), axis=1)
    # TOL: the centralised run of this scenario ends 3e-5 m from its references, and this one ended within
    # 0.8 mm (worst over its last 3 s: 1.2 mm) in 6 runs on a loaded machine (load average 5 to 6 on 2 cores);
    # 0.02 m leaves a margin of 15 for a busier one, and is still less than what it must catch: a formation
    # of centres instead of head points is head_offset = 0.03 m off, a run clock off by a second 0.075 m
    # (the reference turns at 0.3 rad/s on 0.25 m), ROS stamps taken as run time never converge at all
    tol = 0.02
    assert err.max() < tol, (err, heads.tolist())
    # ... and at the end it stays so: over the last 3 s, every 0.1 s
    late = [(t, p) for t, p, *_ in node["trace"] if t > t_end - 3.0]
    assert len(late) >= 25
    worst = max(np.linalg.norm(_heads(p, ids, offset) - _references(pb, t), axis=1).max() for t, p in late)
    assert worst < tol, worst
    print(f"final head errors {np.round(err * 1e3, 2).tolist()} mm; worst over the last 3 s {worst * 1e3:.2f} mm; "
          f"start {np.round(start_err, 3).tolist()} m")  # fmt: skip

    # corral as a ROS 2 subscriber, with the run's epoch: the node's system-time stamps read as run
    # time (a pose is a few ms old when it arrives), and a Twist from a ROS node stamped on arrival
    mon = json.loads((tmp_path / "monitor.json").read_text())
    assert mon["n_pose"] > 25 * pb.scenario.duration and mon["n_cmd"] > 25 * pb.scenario.duration, mon
    ages = np.array([arrived - stamp for arrived, stamp in mon["pose"]])
    assert np.all((ages >= -1e-3) & (ages < 0.1)), ages
    for arrived, stamp, twist in mon["cmd"]:
        assert 0.0 <= arrived - stamp < 0.01 and -1.0 < stamp < pb.scenario.duration + 1.0
        assert all(math.isfinite(v) for v in twist)
    assert mon["counters"]["dropped_malformed"] == 0 and mon["counters"]["dropped_invalid"] == 0
