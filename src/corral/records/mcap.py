"""A run's MCAP log, written from its log blocks as the run goes, and read back.

:class:`McapStream` is a block sink (:meth:`corral.sim.control.RunControl.watch`):
every block's new samples (copy 0 of a batch) become ROS 2 messages at once, so a
long run holds no more than the writer's current chunk.  :meth:`McapStream.finish`
adds the summary and closes the file (an interrupted or diverged run too: the
file then ends at its last logged sample).  :func:`write_mcap` writes the same
file from a finished :class:`~corral.sim.result.Result`; :func:`read_mcap`
rebuilds the Result from the file alone.

The topics, in simulation time (log time = publish time = header stamp =
``round(t * 1e9)`` ns; ``frame_id`` ``"world"``), one message per logged sample:

- ``/<robot>/pose`` (``geometry_msgs/msg/PoseStamped``): the centre and heading of
  the ``pose`` channel; a double integrator's head point, identity orientation;
- ``/<robot>/cmd_vel`` (``geometry_msgs/msg/Twist``): the velocity the held input
  integrates into over one control period, what the DDS transport's Twist
  carries (``linear.x = v``, ``angular.z = omega`` of a unicycle within its
  limits; ``linear.x, linear.y`` of a double integrator), from the logged state
  and input (:func:`command_velocities`);
- ``/<target>/pose`` (PoseStamped): a target's position, heading along its velocity;
- ``/<robot>/reference`` (``geometry_msgs/msg/PointStamped``): the formation
  reference ``h_i + (S x_E)_i`` of the ``ref`` channel;
- ``/<box>/pose`` (PoseStamped): each box's centre and heading (with boxes);
- ``/arena`` (``visualization_msgs/msg/MarkerArray``): the world's walls, the
  obstacles and the boxes' goals at the first sample, the boxes (cubes) at every
  sample of a run with boxes;
- ``/error_norm`` (``std_msgs/msg/Float64``): ``|xi_F|``, the group's local error
  norm (:attr:`~corral.sim.result.Result.xi_norm`);

corral's own arrays, every logged channel (``t``, ``x``, ``u``, ``xi``, ``ref``,
``pose``, ``boxes``, ...) as it is, are attachments ``corral/block-NNNNNN.npz``,
one a block (the samples the block brought, numpy's npz, its log time the
block's first sample): what :func:`read_mcap` rebuilds the arrays from, bit for
bit.  They are not messages because mcap_ros2's encoder writes an array a float
at a time (about 2 us each): as ``std_msgs/Float64MultiArray`` messages they
doubled the cost of the log (``benchmarks/README.md``).  The resolved scenario
is the attachment ``scenario.toml`` (written at the end: the run's, its ``c``
resolved); the metadata record ``corral`` holds
corral's version, the scenario's name and the dynamics, ``arrays`` the
channels' shapes and types and ``summary`` the run's summary (JSON), both
written at the end.

The messages are encoded by mcap_ros2 (its dynamic CDR encoder), compressed in
chunks of about :data:`CHUNK_BYTES` (zstd); the file is written to a temporary
sibling and moved to its name when finished (:mod:`corral.io`).
"""

from __future__ import annotations

import contextlib
import io as _io
import json
import math
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import io
from .._arrays import Array
from ..errors import CorralError
from ..model import unicycle_accelerations
from .msgdefs import DEFINITIONS

if TYPE_CHECKING:
    from ..scenario import Scenario
    from ..sim.control import LogBlock
    from ..sim.result import Result

#: What a missing ``mcap`` or ``mcap-ros2-support`` makes of a run's MCAP log.
MISSING = "pip install mcap mcap-ros2-support, or --no-mcap"
#: The frame every message is in.
FRAME = "world"
#: Bytes of messages the writer compresses into a chunk (what it holds in memory).
CHUNK_BYTES = 1 << 20

_POSE = "geometry_msgs/msg/PoseStamped"
_POINT = "geometry_msgs/msg/PointStamped"
_TWIST = "geometry_msgs/msg/Twist"
_MARKERS = "visualization_msgs/msg/MarkerArray"
_FLOAT = "std_msgs/msg/Float64"
_ARRAY = "std_msgs/msg/Float64MultiArray"
_CUBE, _CYLINDER, _LINE_STRIP = 1, 3, 4
#: How often (in samples) the stream polls its ``stop``.
POLL = 64
#: Samples still given messages once ``stop`` says yes (a run's last block after a stop is short: all of it).
GRACE = 2048
#: The attachments holding the logged arrays, a block each: ``corral/block-000000.npz``, ...
BLOCK = "corral/block-{:06d}.npz"


def require() -> None:
    """Check that the MCAP packages import.

    Raises
    ------
    CorralError
        ``MCAP log off: <the import error>; pip install mcap mcap-ros2-support, or --no-mcap``.
    """
    try:
        import mcap.writer  # noqa: F401
        import mcap_ros2.writer  # noqa: F401
    except ImportError as e:
        raise CorralError(f"MCAP log off: {e}; {MISSING}") from None


def stamp(t: float) -> int:
    """The nanoseconds of simulation time ``t`` (s): ``round(t * 1e9)``.

    Parameters
    ----------
    t : float
        Seconds since the run's start.

    Returns
    -------
    int
        Nanoseconds, the messages' log time and header stamp.

    Examples
    --------
    >>> stamp(0.015)
    15000000
    """
    return round(t * 1e9)


def _header(ns: int) -> dict[str, Any]:
    return {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": FRAME}


def _pose(x: float, y: float, th: float) -> dict[str, Any]:
    return {
        "position": {"x": x, "y": y, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(th / 2), "w": math.cos(th / 2)},
    }


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _marker(
    ns: int,
    space: str,
    mid: int,
    kind: int,
    pose: dict[str, Any],
    scale: tuple[float, float, float],
    color: Any,
    points: Any = (),
) -> dict[str, Any]:
    return {
        "header": _header(ns),
        "ns": space,
        "id": mid,
        "type": kind,
        "action": 0,
        "pose": pose,
        "scale": {"x": scale[0], "y": scale[1], "z": scale[2]},
        "color": color,
        "points": [{"x": float(px), "y": float(py), "z": 0.0} for px, py in points],
    }


def arena_markers(sc: Scenario, ns: int = 0) -> list[dict[str, Any]]:
    """The static markers of a scenario: the world's walls, the obstacles, the boxes' goals.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    ns : int
        Their stamp (ns).

    Returns
    -------
    list of dict
        ``visualization_msgs/Marker`` fields, ready to encode.
    """
    out = []
    line = (0.01, 0.0, 0.0)
    if sc.world is not None and sc.world.walls:
        w, h = sc.world.size
        out.append(
            _marker(
                ns,
                "walls",
                0,
                _LINE_STRIP,
                _pose(0, 0, 0),
                line,
                _color(0.3, 0.3, 0.3),
                [(0, 0), (w, 0), (w, h), (0, h), (0, 0)],
            )
        )
    grey = _color(0.5, 0.5, 0.5, 0.8)
    for i, ob in enumerate(sc.obstacles):
        if ob.shape == "circle":
            d = 2 * ob.radius
            out.append(_marker(ns, "obstacles", i, _CYLINDER, _pose(*ob.center, 0.0), (d, d, 0.05), grey))
        else:
            pts = [*ob.vertices, ob.vertices[0]] if ob.shape == "polygon" else list(ob.points)
            out.append(_marker(ns, "obstacles", i, _LINE_STRIP, _pose(0, 0, 0), (0.02, 0, 0), grey, pts))
    for i, b in enumerate(sc.boxes):
        gx, gy = b.goal
        out.append(
            _marker(ns, "goals", i, _CUBE, _pose(gx, gy, b.heading), (*b.size, 0.002), _color(0.2, 0.7, 0.2, 0.4))
        )
    return out


def command_velocities(sc: Scenario, x: Array, u: Array, pose: Array | None) -> Array:
    """The Twist a velocity-controlled robot would be sent: ``(n, M, 2)``.

    What the distributed runtime's command carries (:mod:`corral.runtime.agent`):
    the velocity the held head-point acceleration ``u`` integrates into over one
    control period ``T``, from the logged state.  A unicycle: its forward speed
    ``v`` and turn rate ``omega`` (from the pose's heading and the head point's
    velocity), plus ``T`` times the accelerations ``u`` asks of them (clipped
    to the force and torque limits), clipped to its speed limits; ``[v, omega]``.
    A double integrator: ``[vx, vy] + T u``, scaled down to its top speed.

    Parameters
    ----------
    sc : Scenario
        The robots' bodies and the control rate.
    x : (n, N, 4) ndarray
        The logged linear states (followers first).
    u : (n, M, 2) ndarray
        The logged inputs.
    pose : (n, M, 3) ndarray or None
        The logged poses (None for a double integrator).

    Returns
    -------
    (n, M, 2) ndarray
    """
    M = len(sc.followers)
    T = 1.0 / sc.control_rate
    rob = [f.robot for f in sc.followers]

    def col(name: str, default: float = math.inf) -> Array:
        return np.array([default if getattr(r, name) is None else float(getattr(r, name)) for r in rob])

    vx, vy = x[:, :M, 1], x[:, :M, 3]
    with np.errstate(all="ignore"):
        if pose is None:
            vel = np.stack([vx, vy], axis=-1) + T * u
            speed = np.hypot(vel[..., 0], vel[..., 1])[..., None]
            top = col("max_speed")[None, :, None]
            return np.where(speed > top, vel * (top / np.where(speed > 0, speed, 1.0)), vel)
        th = pose[..., 2]
        c, s = np.cos(th), np.sin(th)
        offset = col("head_offset", 0.0)
        v = vx * c + vy * s
        w = (-vx * s + vy * c) / offset
        acc = unicycle_accelerations(np.stack([pose[..., 0], pose[..., 1], th, v, w], axis=-1), u, offset)
        amax = col("max_force") / col("mass", 1.0)
        alpha_max = col("max_torque") / col("inertia", 1.0)
        a = np.clip(acc[..., 0], -amax, amax)
        alpha = np.clip(acc[..., 1], -alpha_max, alpha_max)
        top, wtop = col("max_speed"), col("max_angular_speed")
        return np.stack([np.clip(v + T * a, -top, top), np.clip(w + T * alpha, -wtop, wtop)], axis=-1)


class McapStream:
    """A run's MCAP log written as the run goes: a block sink.

    Parameters
    ----------
    path : str or Path
        The file; written as a temporary sibling until :meth:`finish` moves it there.
    source : Problem or Scenario
        The run's problem (its ``scenario``) or its resolved scenario.
    copy : int, default 0
        The copy of a batch whose samples are logged.
    stop : callable, optional
        Polled every :data:`POLL` samples (``RunControl.should_stop``): once
        it says yes, at most :data:`GRACE` more samples get messages and the
        rest only their arrays, so a Ctrl-C during a large block is not kept
        waiting for the encoder (about 0.4 ms a sample); :func:`read_mcap`
        still rebuilds the whole run, and the metadata ``arrays`` says where
        the messages end (``messages_end``, the time of the last sample with
        messages).

    Raises
    ------
    CorralError
        When the MCAP packages are missing (:func:`require`).
    OSError
        When the file cannot be made (naming ``path``).

    Examples
    --------
    >>> import tempfile
    >>> from corral.problem import assemble
    >>> from corral.scenario import load
    >>> from corral.sim.control import RunControl
    >>> from corral.sim.engine import simulate
    >>> pb = assemble(load("rendezvous", ["duration=0.5"]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     stream = McapStream(Path(d) / "run.mcap", pb)
    ...     res = simulate(pb, control=RunControl(on_block=stream.on_block))
    ...     _ = stream.finish(res)
    ...     back = read_mcap(Path(d) / "run.mcap")
    >>> stream.samples == len(res.t), np.array_equal(back.x, res.x)
    (True, True)
    """

    def __init__(self, path: str | Path, source: Any, *, copy: int = 0, stop: Callable[[], bool] | None = None) -> None:
        require()
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer

        from .. import __version__

        sc: Scenario = getattr(source, "scenario", source)
        self.path = Path(path)
        self.scenario = sc
        self.copy = copy
        #: Samples written so far.
        self.samples = 0
        self.finished = False
        self._files = contextlib.ExitStack()
        self._fh = self._files.enter_context(io.atomic_open(self.path, "wb"))
        try:
            self._writer = Writer(self._fh, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
            self._schemas = {name: self._writer.register_msgdef(name, text) for name, text in DEFINITIONS.items()}
            self._writer.add_metadata("corral", {"version": __version__, "scenario": sc.name, "dynamics": sc.dynamics})
        except BaseException:
            self.abort()
            raise
        self._robots = tuple(f.id for f in sc.followers)
        self._targets = tuple(t.id for t in sc.targets)
        self._boxes = tuple(b.id for b in sc.boxes)
        self._arena = False
        self._blocks = 0
        self._stop = stop
        #: The time of the last sample with messages (None: none yet).
        self.messages_end: float | None = None
        self._cut = False
        self._grace: int | None = None

    # ------------------------------------------------------------------------------- writing
    def _write(self, topic: str, kind: str, msg: Any, ns: int) -> None:
        self._writer.write_message(topic, self._schemas[kind], msg, log_time=ns, publish_time=ns)

    def on_block(self, block: LogBlock) -> None:
        """Write the block's new samples (of copy :attr:`copy`): the sink of a :class:`~corral.sim.control.RunControl`.

        Parameters
        ----------
        block : LogBlock
            The samples logged since the previous block.
        """
        self.write_samples(block.samples(self.copy))

    def write_samples(self, ch: Mapping[str, Array]) -> None:
        """Write samples given as channels: ``{"t": (n,), name: (n, ...)}``.

        Parameters
        ----------
        ch : mapping of str to ndarray
            The samples, in time order, after those already written.
        """
        if self.finished:
            raise RuntimeError(f"{self.path}: the MCAP log is finished")
        t = np.asarray(ch["t"])
        n = len(t)
        if n == 0:
            return
        sc, M = self.scenario, len(self._robots)
        x, u, ref, xi = ch["x"], ch["u"], ch["ref"], ch["xi"]
        pose = ch.get("pose")
        boxes = ch.get("boxes")
        twist = command_velocities(sc, x, u, pose)
        with np.errstate(over="ignore", invalid="ignore"):
            err = np.sqrt((xi**2).sum(axis=(1, 2)))
        heads = pose if pose is not None else np.stack([x[:, :M, 0], x[:, :M, 2], np.zeros((n, M))], axis=-1)
        xe = x[:, M:]
        theads = np.arctan2(xe[..., 3], xe[..., 1])
        write = self._write
        for k in range(0 if self._cut else n):
            if self._grace is None and k % POLL == 0 and self._stop is not None and self._stop():
                self._grace = GRACE  # asked to stop: a last stretch of messages, then arrays only
            if self._grace is not None:
                if self._grace == 0:
                    self._cut = True
                    break
                self._grace -= 1
            self.messages_end = float(t[k])
            ns = stamp(float(t[k]))
            if not self._arena:
                write("/arena", _MARKERS, {"markers": arena_markers(sc, ns)}, ns)
                self._arena = True
            hdr = _header(ns)
            hk, tk, rk = heads[k].tolist(), twist[k].tolist(), ref[k].tolist()
            for i, rid in enumerate(self._robots):
                write(f"/{rid}/pose", _POSE, {"header": hdr, "pose": _pose(*hk[i])}, ns)
                tw = tk[i]
                lin = (tw[0], 0.0) if pose is not None else (tw[0], tw[1])
                ang = tw[1] if pose is not None else 0.0
                write(
                    f"/{rid}/cmd_vel",
                    _TWIST,
                    {"linear": {"x": lin[0], "y": lin[1], "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": ang}},
                    ns,
                )
                r = rk[i]
                write(f"/{rid}/reference", _POINT, {"header": hdr, "point": {"x": r[0], "y": r[2], "z": 0.0}}, ns)
            xk, thk = xe[k].tolist(), theads[k].tolist()
            for j, tid in enumerate(self._targets):
                write(f"/{tid}/pose", _POSE, {"header": hdr, "pose": _pose(xk[j][0], xk[j][2], thk[j])}, ns)
            if boxes is not None and self._boxes:
                bk = boxes[k].tolist()
                cubes = []
                for j, bid in enumerate(self._boxes):
                    write(f"/{bid}/pose", _POSE, {"header": hdr, "pose": _pose(*bk[j])}, ns)
                    size = sc.boxes[j].size
                    cubes.append(_marker(ns, "boxes", j, _CUBE, _pose(*bk[j]), (*size, 0.05), _color(0.8, 0.5, 0.2)))
                write("/arena", _MARKERS, {"markers": cubes}, ns)
            write("/error_norm", _FLOAT, {"data": float(err[k])}, ns)
        buf = _io.BytesIO()
        block: dict[str, Any] = {name: np.asarray(a) for name, a in ch.items()}
        np.savez(buf, allow_pickle=False, **block)
        first = stamp(float(t[0]))
        self._writer.add_attachment(0, first, BLOCK.format(self._blocks), "application/x-npz", buf.getvalue())
        self._blocks += 1
        self.samples += n

    # ------------------------------------------------------------------------------- ending
    def finish(self, result: Result | None = None) -> Path:
        """Write the summary and the arrays' shapes, and close the file (moved to :attr:`path`).

        Parameters
        ----------
        result : Result, optional
            The run (an interrupted or diverged one too): its summary and its
            channels' shapes become metadata.

        Returns
        -------
        Path
            :attr:`path`.
        """
        from ..scenario import dump_toml

        if self.finished:
            return self.path
        sc = self.scenario if result is None else result.scenario  # its c resolved
        try:
            self._writer.add_attachment(0, 0, "scenario.toml", "application/toml", dump_toml(sc).encode())
            if result is not None:
                shapes = {
                    k: {"shape": list(np.shape(v)[1:]), "dtype": str(np.asarray(v).dtype)}
                    for k, v in result.arrays.items()
                }
                end = {} if self.messages_end is None else {"messages_end": repr(self.messages_end)}
                self._writer.add_metadata("arrays", {"channels": json.dumps(shapes), **end})
                self._writer.add_metadata("summary", {"json": json.dumps(io.clean(result.summary()))})
            self._writer.finish()  # type: ignore[no-untyped-call]
        except BaseException:
            self.abort()
            raise
        self.finished = True
        self._files.close()  # flushed, synced, moved to its name
        return self.path

    def abort(self) -> None:
        """Drop the file being written (its temporary file goes); nothing is left at :attr:`path`."""
        self.finished = True
        self._files.__exit__(RuntimeError, RuntimeError("aborted"), None)

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            if not self.finished:
                self.abort()


def write_mcap(result: Result, path: str | Path) -> Path:
    """Write a finished run's MCAP log (the same file :class:`McapStream` writes as it goes).

    Parameters
    ----------
    result : Result
        The run.
    path : str or Path
        The file (written atomically).

    Returns
    -------
    Path
        ``path``.
    """
    stream = McapStream(path, result.scenario)
    try:
        n = len(result.t)
        step = 1024
        for lo in range(0, n, step):
            stream.write_samples({k: np.asarray(v)[lo : lo + step] for k, v in result.arrays.items()})
    except BaseException:
        stream.abort()
        raise
    return stream.finish(result)


# ----------------------------------------------------------------------------------- reading


def read_mcap(path: str | Path) -> Result:
    """Rebuild a run from its MCAP log alone: the same Result :func:`corral.runs.load` gives.

    Parameters
    ----------
    path : str or Path
        An MCAP file written by :class:`McapStream` or :func:`write_mcap`
        (``run.mcap`` of a run folder).

    Returns
    -------
    Result
        Its scenario (the attachment), its arrays (the block attachments, bit
        for bit) and its summary's measures.

    Raises
    ------
    CorralError
        One line naming the file: missing, not MCAP, truncated or corrupt, or
        not a corral run's log (no scenario, no summary).
    """
    require()
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from ..scenario import loads
    from ..sim import avoidance, caging  # noqa: F401  (register the delivery and avoidance metrics)
    from ..sim.result import from_saved

    p = Path(path)
    if not p.is_file():
        raise CorralError(f"{p}: no such MCAP file")
    try:
        with p.open("rb") as fh:
            reader = make_reader(fh)
            attachments = {a.name: a.data for a in reader.iter_attachments()}
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        if "scenario.toml" not in attachments:
            raise CorralError(f"{p}: has no attachment scenario.toml: not a corral run's MCAP log")
        if "summary" not in meta or "arrays" not in meta:
            raise CorralError(f"{p}: has no summary: the run's log was not finished (its writer was killed?)")
        sc = loads(attachments["scenario.toml"].decode("utf-8"), source=f"{p}:scenario.toml")
        channels = json.loads(meta["arrays"]["channels"])
        summary = json.loads(meta["summary"]["json"])
        missing = [k for k in ("law", "dynamics", "steps", "status", "saturated_steps", "c") if k not in summary]
        if missing:
            raise CorralError(f"{p}: its summary has no {missing[0]!r}: not a corral run's MCAP log")
        parts: dict[str, list[Array]] = {k: [] for k in channels}
        for k in range(len(attachments)):
            data = attachments.get(BLOCK.format(k))
            if data is None:
                break
            with np.load(_io.BytesIO(data), allow_pickle=False) as z:
                for name in parts:
                    parts[name].append(z[name])
        arrays = {
            k: np.concatenate([np.zeros((0, *spec["shape"]), dtype=spec["dtype"]), *parts[k]])
            for k, spec in channels.items()
        }
    except CorralError:
        raise
    except (McapError, OSError, ValueError, KeyError, EOFError, UnicodeDecodeError, TypeError, zipfile.BadZipFile) as e:
        text = str(e).strip().splitlines()
        raise CorralError(f"{p}: not a readable MCAP log ({type(e).__name__}: {text[0] if text else ''})") from None
    if len({len(v) for v in arrays.values()}) > 1:
        raise CorralError(f"{p}: its blocks of arrays have different sample counts: a corrupt log")
    return from_saved(sc, arrays, summary)
