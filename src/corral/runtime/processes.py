"""A wall-clock launch with one OS process per agent, over Zenoh or DDS.

:func:`launch_processes` writes the resolved scenario into a private folder,
starts ``corral agent`` once per follower (each its own Python process, its
own transport session, its faults drawn from ``--seed`` plus its index), waits
until every agent says it has subscribed, hands all of them one start epoch,
and runs the world (:class:`~corral.runtime.live.LiveWorld`) here, on the wall
clock; when the run ends each agent writes its counts and exits, and any agent
still alive is terminated, then killed, by its process id, so that none is left
behind.  The result is the world's, as ``corral run``'s, with ``network``.

:func:`run_agent_process` is what ``corral agent`` runs; :func:`make_transport`
builds the session of a process (Zenoh: a peer listening on its own loopback
port and connecting to the world's; DDS: a participant on the domain).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CorralError
from ..problem import Problem
from .live import Clock, DelayLine, LiveWorld, delayed, latency_ms, run_agent, subscribe_agent
from .transport import Counters, Faults, FaultyTransport, Transport

#: How long the launcher waits for every agent to subscribe (s).
READY_TIMEOUT = 60.0
#: How long after the run's end an agent may take to write its counts and exit (s).
EXIT_GRACE = 10.0
#: The start epoch is this far after every agent is ready (s).
START_AFTER = 0.5
#: The transports that run agents as processes.
KINDS = ("zenoh", "dds")


def free_port() -> int:
    """A TCP port free on the loopback interface now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def make_transport(
    kind: str,
    prefix: str,
    listen: list[str],
    connect: list[str],
    domain: int = 0,
    epoch: float = 0.0,
    zenoh_config: str | None = None,
) -> Any:
    """The transport session of one process.

    Parameters
    ----------
    kind : str
        ``"zenoh"`` or ``"dds"``.
    prefix : str
        ``[runtime] key_prefix``.
    listen, connect : list of str
        Zenoh endpoints (``tcp/127.0.0.1:PORT``); unused by DDS.
    domain : int
        The DDS domain.
    zenoh_config : str, optional
        A zenoh JSON5 configuration file (TLS, access control) for a Zenoh session.
    epoch : float
        The run's start (Unix seconds): DDS stamps its ROS 2 topics in absolute time
        from it (:class:`~corral.runtime.dds_transport.DdsTransport`); unused by Zenoh.

    Returns
    -------
    Transport

    Raises
    ------
    CorralError
        When the transport's package is missing (the message says what to install).
    """
    try:
        if kind == "zenoh":
            from .zenoh_transport import ZenohTransport

            try:
                return ZenohTransport(prefix, listen=listen, connect=connect, config_file=zenoh_config)
            except ValueError as e:
                raise CorralError(str(e)) from None
        if kind == "dds":
            from .dds_transport import DdsTransport

            return DdsTransport(domain_id=domain, prefix=prefix, epoch=epoch)
    except ImportError as e:
        raise CorralError(str(e)) from None
    raise CorralError(f"unknown transport {kind!r}; expected one of {', '.join(KINDS)}")


def _die_with_parent() -> None:  # pragma: no cover - runs in the child, before exec
    """Linux: the agent gets SIGTERM when the launcher dies, however it dies (no orphan agents)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _faulty(inner: Any, faults: Faults) -> tuple[Any, DelayLine | None]:
    if faults.none:
        return inner, None
    line = DelayLine()
    return FaultyTransport(inner, faults, _delay=delayed(line, inner)), line


def _wait_for(path: Path, timeout: float, stop: threading.Event | None = None) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        if path.exists():
            return True
        if stop is not None and stop.wait(0.01):
            return False
        time.sleep(0.01)
    return False


def run_agent_process(
    pb: Problem,
    robot: str,
    kind: str,
    *,
    listen: list[str],
    connect: list[str],
    domain: int,
    faults: Faults,
    start: float | None,
    start_file: Path | None,
    ready_file: Path | None,
    stats: Path | None,
    zenoh_config: str | None = None,
) -> dict[str, Any]:
    """One agent as its own process (``corral agent``); its counts.

    It subscribes, says so (``ready_file``), waits for the start epoch
    (``start``, or the number in ``start_file``), runs on the clock until the
    scenario's duration, and writes its counts to ``stats`` (JSON).
    """
    from .agent import agents_for

    agent = next((a for a in agents_for(pb) if a.id == robot), None)
    if agent is None:
        known = ", ".join(pb.network.followers[:12])
        raise CorralError(f"--robot {robot}: no follower of that id (followers: {known})")
    inner = make_transport(kind, pb.scenario.runtime.key_prefix, listen, connect, domain, start or 0.0, zenoh_config)
    net, line = _faulty(inner, faults)
    stop = threading.Event()
    try:
        lock, ages = threading.Lock(), list[float]()
        clock = Clock(start if start is not None else time.time())  # set below, before the world's first message
        subscribe_agent(agent, net, pb.scenario.runtime.key_prefix, lock, clock, ages)
        if start is None:
            if ready_file is not None:
                ready_file.write_text("ready\n")
            if start_file is None or not _wait_for(start_file, READY_TIMEOUT * 2):
                raise CorralError("no start epoch came (--start or --start-file)")
            start = float(start_file.read_text().strip())
            if hasattr(inner, "epoch"):  # DDS: its ROS 2 stamps from now on
                inner.epoch = start
        clock.start = start
        out = run_agent(agent, net, clock, pb.scenario.duration, pb.scenario.runtime.key_prefix, stop, lock, ages)
    finally:
        stop.set()
        if line is not None:
            line.close()
        inner.close()
    out["faults_dropped"] = int(net.counters.dropped) if net is not inner else 0
    out["robot"] = robot
    if stats is not None:
        tmp = stats.with_suffix(".tmp")
        tmp.write_text(json.dumps(out))
        os.replace(tmp, stats)
    return out


def _agent_command(
    scenario: Path,
    robot: str,
    kind: str,
    listen: str,
    connect: str,
    domain: int,
    faults: Faults,
    folder: Path,
    zenoh_config: str | None = None,
) -> list[str]:
    extra = ["--zenoh-config", str(zenoh_config)] if zenoh_config is not None else []
    return [
        sys.executable,
        "-c",
        "import sys; from corral.cli import main; sys.exit(main(sys.argv[1:]))",
        "agent",
        str(scenario),
        "--robot",
        robot,
        "--transport",
        kind,
        "--listen",
        listen,
        "--connect",
        connect,
        "--domain",
        str(domain),
        "--loss",
        repr(faults.loss),
        "--delay",
        repr(faults.delay),
        "--jitter",
        repr(faults.jitter),
        "--seed",
        str(faults.seed),
        "--ready-file",
        str(folder / f"{robot}.ready"),
        "--start-file",
        str(folder / "start"),
        "--stats",
        str(folder / f"{robot}.json"),
        *extra,
    ]


def launch_processes(
    pb: Problem,
    kind: str,
    faults: Faults | None = None,
    outages: dict[str, tuple[float, float]] | None = None,
    zenoh_config: str | None = None,
    **simulate_options: Any,
) -> Any:
    """Launch ``pb`` with one process per agent over ``kind`` (module docstring).

    Parameters
    ----------
    pb : Problem
        The assembled problem.
    kind : str
        ``"zenoh"`` or ``"dds"``.
    faults : Faults, optional
        Loss, delay and jitter of every message (each process draws from the seed plus its index).
    outages : dict of str to (float, float), optional
        Agents to kill (SIGKILL) at the first run time and start afresh at the
        second (s): the others go on, and the new agent resumes from the live messages.
    zenoh_config : str, optional
        A zenoh JSON5 configuration file every session starts from (TLS, access control).
    **simulate_options
        Passed to :func:`corral.sim.engine.simulate` (``control``, ``progress``).

    Returns
    -------
    Result
        The world's, with ``network``.

    Raises
    ------
    CorralError
        When an agent does not start (its last words are in the message), or the
        transport's package is missing.
    """
    from ..scenario import dump_toml
    from ..sim.engine import simulate

    pb.require()
    f = faults if faults is not None else Faults()
    ids = list(pb.network.followers)
    prefix = pb.scenario.runtime.key_prefix
    domain = (os.getpid() % 200) + 1 if kind == "dds" else 0
    world_port = free_port()
    world_ep = f"tcp/127.0.0.1:{world_port}"
    procs: list[subprocess.Popen[bytes]] = []
    with tempfile.TemporaryDirectory(prefix="corral-launch-") as tmp:
        folder = Path(tmp)
        scenario = folder / "scenario.toml"
        scenario.write_text(dump_toml(pb.scenario))
        inner = make_transport(kind, prefix, [world_ep], [], domain, zenoh_config=zenoh_config)
        net, line = _faulty(inner, replace(f, seed=f.seed + len(ids)))
        try:
            logs = []
            for i, rid in enumerate(ids):
                ep = f"tcp/127.0.0.1:{free_port()}"
                cmd = _agent_command(
                    scenario, rid, kind, ep, world_ep, domain, replace(f, seed=f.seed + i), folder, zenoh_config
                )
                log = (folder / f"{rid}.log").open("wb")
                logs.append(log)
                procs.append(
                    subprocess.Popen(
                        cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent
                    )
                )
            end = time.time() + READY_TIMEOUT
            for rid, p in zip(ids, procs, strict=True):
                while not (folder / f"{rid}.ready").exists():
                    if p.poll() is not None or time.time() > end:
                        words = (folder / f"{rid}.log").read_text(errors="replace").strip().splitlines()[-1:]
                        raise CorralError(f"agent {rid} did not start: {words[0] if words else 'no output'}")
                    time.sleep(0.02)
            start = time.time() + START_AFTER
            if hasattr(inner, "epoch"):
                inner.epoch = start  # ROS 2 stamps are absolute: epoch + run time
            (folder / "start.tmp").write_text(repr(start))
            os.replace(folder / "start.tmp", folder / "start")
            world = LiveWorld(pb, net, Clock(start))
            chaos = _Outages(outages or {}, ids, procs, start, folder, scenario, kind, world_ep, domain, f, logs)
            try:
                res = simulate(
                    pb, controller=world, engine="reference", safety_filter=False, hold=1, **simulate_options
                )
            finally:
                chaos.close()
            stats = []
            for rid, p in zip(ids, procs, strict=True):
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout=EXIT_GRACE)
                path = folder / f"{rid}.json"
                if path.exists():
                    stats.append(json.loads(path.read_text()))
        finally:
            for p in procs:  # none is left behind: terminated, then killed, by its id
                if p.poll() is None:
                    p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            for log in locals().get("logs", []):
                log.close()
            if line is not None:
                line.close()
            inner.close()
    world_counts: Counters = getattr(inner, "counters", Counters())
    lost = int(getattr(net, "counters", Counters()).dropped) if net is not inner else 0
    lost += sum(int(s.get("faults_dropped", 0)) for s in stats)
    sent = int(getattr(world_counts, "sent", 0)) + sum(int(s.get("sent", 0)) for s in stats)
    ages = [a for s in stats for a in s.get("ages_ms", [])]
    network = {
        "transport": kind,
        "messages_sent": sent,
        "messages_dropped": lost + sum(int(s.get("dropped", 0)) for s in stats),
        "stale_events": sum(int(s.get("stale_events", 0)) for s in stats),
        "latency_ms": latency_ms(ages),
        "faults": dataclasses.asdict(f),
        "agents_reporting": len(stats),
        "late_control_steps": sum(int(s.get("late", 0)) for s in stats),
        "watchdog_stops": world.watchdog_stops,
        "restarts": chaos.restarts,
        "command_latency_ms": latency_ms([1e3 * a for a in world.command_ages]),
        "agent_cpu_per_step_us": (
            float(np.median([s["cpu_per_step_us"] for s in stats if s.get("cpu_per_step_us") is not None]))
            if stats
            else None
        ),
    }
    return replace(res, network=network)


class _Outages:
    """Kills agents and starts them afresh on schedule, in a thread (``launch_processes``' ``outages``)."""

    def __init__(
        self,
        outages: dict[str, tuple[float, float]],
        ids: list[str],
        procs: list[subprocess.Popen[bytes]],
        start: float,
        folder: Path,
        scenario: Path,
        kind: str,
        world_ep: str,
        domain: int,
        faults: Faults,
        logs: list[Any],
    ) -> None:
        unknown = sorted(set(outages) - set(ids))
        if unknown:
            raise CorralError(f"outages name robots that are not followers: {', '.join(unknown)}")
        self.restarts = 0
        self._stop = threading.Event()
        self._args = (ids, procs, start, folder, scenario, kind, world_ep, domain, faults, logs)
        self._events = sorted(
            [(start + down, "kill", rid) for rid, (down, _) in outages.items()]
            + [(start + up, "start", rid) for rid, (_, up) in outages.items()]
        )
        self._thread = threading.Thread(target=self._run, name="corral-outages", daemon=True)
        if self._events:
            self._thread.start()

    def _run(self) -> None:
        ids, procs, start, folder, scenario, kind, world_ep, domain, faults, logs = self._args
        for when, what, rid in self._events:
            if self._stop.wait(max(0.0, when - time.time())):
                return
            i = ids.index(rid)
            if what == "kill":
                procs[i].kill()
                procs[i].wait()
                continue
            cmd = _agent_command(scenario, rid, kind, f"tcp/127.0.0.1:{free_port()}", world_ep, domain,
                                 replace(faults, seed=faults.seed + 1000 + i), folder)  # fmt: skip
            cmd += ["--start", repr(start)]
            log = (folder / f"{rid}.restart.log").open("wb")
            logs.append(log)
            procs[i] = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent
            )
            self.restarts += 1
        self._stop.wait()  # alive until the run ends: a child's death signal follows the thread that started it

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)


def transport_available(kind: str) -> str | None:
    """None if ``kind``'s package imports, else why not (one line)."""
    try:
        if kind == "zenoh":
            import zenoh  # noqa: F401
        elif kind == "dds":
            import cyclonedds  # noqa: F401
    except ImportError:
        extra = "zenoh" if kind == "zenoh" else "ros2"
        return f"the {kind} transport needs its package: pip install 'corral[{extra}]'"
    return None


__all__ = ["KINDS", "Transport", "launch_processes", "make_transport", "run_agent_process", "transport_available"]


def run_world(
    pb: Problem,
    kind: str,
    *,
    listen: list[str],
    connect: list[str],
    domain: int = 0,
    faults: Faults | None = None,
    start: float | None = None,
    zenoh_config: str | None = None,
    **simulate_options: Any,
) -> Any:
    """The world alone on the wall clock (``corral world``): agents run elsewhere.

    It starts at ``start`` (an epoch; default one second from now) and publishes the
    tracked poses, applying the commands it hears; the result is as ``corral run``'s,
    with the world's own counts in ``network``.
    """
    from ..sim.engine import simulate

    pb.require()
    f = faults if faults is not None else Faults()
    start = start if start is not None else time.time() + 1.0
    inner = make_transport(kind, pb.scenario.runtime.key_prefix, listen, connect, domain, start, zenoh_config)
    net, line = _faulty(inner, f)
    try:
        world = LiveWorld(pb, net, Clock(start))
        res = simulate(pb, controller=world, engine="reference", safety_filter=False, hold=1, **simulate_options)
    finally:
        if line is not None:
            line.close()
        inner.close()
    counts = getattr(inner, "counters", Counters())
    network = {
        "transport": kind,
        "messages_sent": int(getattr(counts, "sent", 0)),
        "messages_dropped": int(net.counters.dropped) if net is not inner else 0,
        "stale_events": None,  # counted by the agents, elsewhere
        "latency_ms": None,
        "faults": dataclasses.asdict(f),
        "watchdog_stops": world.watchdog_stops,
    }
    return replace(res, network=network)
