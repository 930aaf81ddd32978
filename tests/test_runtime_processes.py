"""The wall-clock runtime: one OS process per agent over Zenoh (loopback) and DDS (a private network namespace).

Every launch here runs on the wall clock (a few seconds each, so in the slow
pass but for the argument checks); each checks that no agent process is left.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corral import assemble, load, simulate
from corral.cli import main

pytest.importorskip("zenoh", reason="the zenoh extra (pip install 'corral[zenoh]') is not installed")


def _shm() -> set[str]:
    """What is in /dev/shm (a transport that left shared memory behind shows here)."""
    try:
        return set(os.listdir("/dev/shm"))
    except OSError:
        return set()


def _agents_alive() -> list[int]:
    """Pids of corral agent processes this test process started (its children) still running.

    Only its own children: other tests (the rclpy interop test in another xdist
    worker) may have agents of their own alive at the same time.
    """
    out = []
    me = os.getpid()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            ppid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == me and b"from corral.cli import main" in b" ".join(cmd) and b"agent" in cmd:
            out.append(int(pid))
    return out


@pytest.mark.slow
@pytest.mark.xdist_group("wall-clock")  # the wall-clock launches run one at a time, on one worker
def test_a_zenoh_launch_of_enclosing_converges_and_tracks_the_centralised_run():
    from corral.runtime.processes import launch_processes

    pb = assemble(load("enclosing", ["duration=12"]))
    before = _shm()
    res = launch_processes(pb, "zenoh")
    assert _shm() <= before  # no shared memory left behind
    ref = simulate(pb)
    s, n = res.summary(), res.network
    assert n is not None and n["transport"] == "zenoh" and n["agents_reporting"] == 6
    assert n["messages_dropped"] == 0 and n["stale_events"] == 0
    assert s["converged"] and s["final_error"] < pb.scenario.tolerance
    e = np.linalg.norm(res.x_F[..., [0, 2]] - res.ref[..., [0, 2]], axis=-1).max(-1)
    e0 = np.linalg.norm(ref.x_F[..., [0, 2]] - ref.ref[..., [0, 2]], axis=-1).max(-1)
    k = np.flatnonzero(e0 > 1e-3)  # while the centralised error is above the wall clock's floor
    assert np.all(e[k] <= 2.0 * e0[k]), float((e[k] / e0[k]).max())
    assert not _agents_alive()


@pytest.mark.slow
@pytest.mark.xdist_group("wall-clock")  # the wall-clock launches run one at a time, on one worker
def test_a_killed_agent_restarts_from_the_live_messages_and_its_neighbours_report_it_gone():
    from corral.runtime.processes import launch_processes

    pb = assemble(load("enclosing", ["duration=20"]))
    res = launch_processes(pb, "zenoh", outages={"R1": (4.0, 6.0)})  # R2, R3 and R4 listen to R1
    n = res.network
    assert n is not None and n["restarts"] == 1 and n["agents_reporting"] == 6
    assert n["stale_events"] >= 3  # each of R1's out-neighbours saw it go
    assert n["watchdog_stops"] > 0  # its robot was stopped while it was gone
    e = np.linalg.norm(res.x_F[..., [0, 2]] - res.ref[..., [0, 2]], axis=-1).max(-1)
    dt = float(res.t[1] - res.t[0])
    assert e[int(8 / dt)] > e[int(4 / dt)]  # the outage shows
    assert res.summary()["final_error"] < pb.scenario.tolerance  # and the formation recovers
    assert not _agents_alive()


#: Exits 9 (printing them) if any process shows an agent's command line; it does not match its own.
LEFT = (
    "import os, sys; m = b'\\0agent\\0' + b'/tmp/corral-' + b'launch'; "
    "left = [p for p in os.listdir('/proc') if p.isdigit() and p != str(os.getpid()) "
    "and m in open('/proc/' + p + '/cmdline', 'rb').read()]; print(left); sys.exit(9 if left else 0)"
)


@pytest.mark.slow
@pytest.mark.xdist_group("wall-clock")  # the wall-clock launches run one at a time, on one worker
def test_a_dds_launch_in_a_private_network_namespace(tmp_path: Path):
    pytest.importorskip("cyclonedds", reason="the ros2 extra (pip install 'corral[ros2]') is not installed")
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("needs unshare and ip (util-linux, iproute2) for a private network namespace")
    probe = subprocess.run(["unshare", "--net", "--pid", "--fork", "--mount-proc", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"unshare --net is not allowed here: {probe.stderr.decode().strip()}")
    out = tmp_path / "run"
    script = (  # in its own PID namespace too, whose /proc shows only its processes: none may outlive the launch
        "ip link set lo up && ip link set lo multicast on && "
        f"{sys.executable} -c 'import sys; from corral.cli import main; sys.exit(main(sys.argv[1:]))' "
        f"launch enclosing --transport dds --set duration=6 --out {out} --quiet && "
        f"{sys.executable} -c {shlex.quote(LEFT)}"
    )
    cmd = ["unshare", "--net", "--pid", "--fork", "--mount-proc", "sh", "-c", script]
    done = subprocess.run(cmd, capture_output=True, timeout=120)
    assert done.returncode != 9, "agent processes outlived the launch: " + done.stdout.decode()
    assert done.returncode == 0, done.stderr.decode()
    s = json.loads((out / "summary.json").read_text())
    assert s["transport"] == "dds" and s["agents_reporting"] == 6 and s["messages_sent"] > 5000
    assert s["final_error"] < 0.05  # 6 s of enclosing: the centralised run is at 0.017 m


def test_an_agent_for_an_unknown_robot_is_one_line_and_exit_2(capsys):
    assert main(["agent", "enclosing", "--robot", "R99"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--robot 'R99': not a follower of enclosing (followers: R1, R2" in err[0], err


def test_an_agent_needs_a_robot(capsys):
    assert main(["agent", "enclosing"]) == 2
    assert "the following arguments are required: --robot" in capsys.readouterr().err


def test_a_missing_extra_is_one_line(monkeypatch, capsys):
    import corral.runtime.processes as proc

    monkeypatch.setattr(proc, "transport_available", lambda kind: "the zenoh transport needs its package: x")
    assert main(["launch", "enclosing", "--transport", "zenoh"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["corral: error: --transport zenoh: the zenoh transport needs its package: x"], err


def test_a_zenoh_session_starts_from_the_labs_configuration_file(tmp_path: Path):
    """--zenoh-config: the lab's file (TLS, access control) with corral's endpoints and scouting put in."""
    from corral.runtime.zenoh_transport import ZenohTransport

    cfg = tmp_path / "lab.json5"
    cfg.write_text('{ id: "c0ffee00c0ffee01", mode: "client", scouting: { multicast: { enabled: true } } }')
    t = ZenohTransport("corral", listen=["tcp/127.0.0.1:0"], config_file=str(cfg))
    try:
        assert str(t._session.info.zid()) == "c0ffee00c0ffee01"  # the file's own key
        # the file said client, which opens only with a router to reach: it opened, so corral's peer mode won
        assert list(t._session.info.routers_zid()) == []
    finally:
        t.close()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ this is not json5")
    with pytest.raises(ValueError, match=r"zenoh configuration .*bad\.json5"):
        ZenohTransport("corral", config_file=str(bad))


def test_a_bad_zenoh_configuration_is_one_line(tmp_path: Path, capsys):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ nope")
    code = main(["agent", "enclosing", "--robot", "R1", "--zenoh-config", str(bad), "--start", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "zenoh configuration" in err[0], err
