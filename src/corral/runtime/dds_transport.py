"""The DDS transport (cyclonedds) with ROS 2's wire conventions: a ROS 2 node reads and drives it, no bridge.

:class:`DdsTransport` implements :class:`~corral.runtime.transport.Transport`
over Cyclone DDS (``pip install 'corral[ros2]'``, imported only when one is
made).  ROS 2 names its DDS topics ``rt/<ros topic>`` and its types
``<pkg>::msg::dds_::<Name>_``, in plain CDR (:mod:`corral.runtime.wire`); so a
corral topic is one or two DDS topics (:func:`dds_topics`):

- ``<p>/<robot>/state``: ``rt/<p>/<robot>/state`` of type ``corral_msgs/State``,
  read by corral agents (and by a ROS 2 node that has the corral_msgs package);
- ``<robot>/pose``: ``rt/<robot>/pose`` of type ``geometry_msgs/PoseStamped``
  (what ROS 2 nodes read, and what corral reads from a ROS node), and
  ``rt/<prefix>/<robot>/pose`` of type ``corral_msgs/Pose`` (the full pose,
  velocity estimate and sequence number included, between corral processes);
- ``<robot>/cmd_vel``: ``rt/<robot>/cmd_vel`` of type ``geometry_msgs/Twist``
  (what a ROS 2 robot driver reads, and what corral reads from a ROS
  controller), and ``rt/<prefix>/<robot>/cmd_vel`` of type
  ``corral_msgs/Command`` (acceleration and stop flag included).

A corral publisher writes both DDS topics of a pose or a command (the ROS one
with ``frame_id`` ``"world"``, ``linear.x = v``, ``angular.z = omega``), every
writer marked with the user data ``b"corral"``.  A corral subscriber reads both:
the full message as it is, and the ROS one only when a writer that is not
corral's sent it (corral's own ROS copies are counted as ``ignored``): a
PoseStamped becomes a :class:`~corral.runtime.messages.PoseMsg` whose
velocity is the finite difference of the robot's successive ROS poses
(:func:`corral.runtime.wire.pose_from_ros`), a Twist a
:class:`~corral.runtime.messages.CommandMsg` stamped by the transport's clock
at arrival (a Twist has no stamp).

Stamps: corral's messages carry the run's time ``t`` (seconds since the run's
start), ROS 2 headers absolute time (ROS 2's system clock, Unix seconds).  A
transport made with ``epoch`` (the run's start, what ``corral agent --start``
takes) writes ``epoch + t`` in the PoseStamped it sends, reads ``stamp - epoch``
from the ones it receives, and stamps a Twist that arrives with the run's
clock, ``clock() - epoch``; its full messages carry ``t`` as they are.  With
the default ``epoch = 0`` the ROS topics carry run time too (corral processes
alone).  So corral processes talk with full
information, and a ROS 2 node that publishes PoseStamped on ``rt/<robot>/pose``
and subscribes Twist on ``rt/<robot>/cmd_vel`` stands in for the tracker and
the robot.

Samples are written and taken as raw CDR bytes through cyclonedds's C layer
(``ddspy_write``, ``ddspy_take``): its Python IDL encoder is about a hundred
times slower than :mod:`struct` (``benchmarks/bench_wire.py``); the IDL types
are declared only so that discovery announces the right type names and
layouts.  Writers are reliable, keep the last ``depth`` samples and volatile
(ROS 2's default profile); readers are best effort, so they match a ROS
publisher of either reliability (a sensor-data one too).  Every message that
arrives is decoded, checked (:func:`corral.runtime.wire.check`: valid, and
the sender is the topic's robot) and counted in :attr:`DdsTransport.counters`;
a bad one is dropped, never raised.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from .messages import CommandMsg, Message, PoseMsg, valid
from .transport import Callback
from .wire import (
    TYPENAMES,
    WireCounters,
    call_back,
    check,
    check_sent,
    command_from_twist,
    decode_pose_stamped,
    decode_twist,
    encode,
    encode_pose_stamped,
    encode_twist,
    pose_from_ros,
    receive,
    topic_kind,
    topic_robot,
)

#: What to say when cyclonedds is not installed.
MISSING = "the DDS (ROS 2) transport needs cyclonedds: pip install 'corral[ros2]'"
#: The user data on every corral writer: a subscriber skips the ROS copies these send.
USER_DATA = b"corral"


def _cyclonedds() -> dict[str, Any]:
    try:
        from cyclonedds import core, domain, pub, sub, topic, util
        from cyclonedds._clayer import ddspy_take, ddspy_write  # type: ignore[import-not-found]  # compiled, no stub
    except ImportError as exc:  # the optional extra is not installed
        raise ImportError(MISSING) from exc
    return {
        "core": core,
        "domain": domain,
        "pub": pub,
        "sub": sub,
        "topic": topic,
        "util": util,
        "take": ddspy_take,
        "write": ddspy_write,
    }


@functools.cache
def idl_types() -> dict[str, Any]:
    """The IDL types of :data:`corral.runtime.wire.TYPENAMES`, as cyclonedds ``IdlStruct`` classes.

    Built with ``make_idl_struct`` (field types as objects, so this module's
    postponed annotations do not reach cyclonedds).

    Returns
    -------
    dict
        By the keys of ``TYPENAMES``.
    """
    _cyclonedds()
    from cyclonedds.idl import make_idl_struct
    from cyclonedds.idl.types import array, float64, int32, int64, uint32

    def ros(pkg: str, name: str, fields: dict[str, Any]) -> Any:
        return make_idl_struct(f"{name}_", f"{pkg}::msg::dds_::{name}_", fields)

    time_ = ros("builtin_interfaces", "Time", {"sec": int32, "nanosec": uint32})
    header = ros("std_msgs", "Header", {"stamp": time_, "frame_id": str})
    point = ros("geometry_msgs", "Point", {"x": float64, "y": float64, "z": float64})
    quat = ros("geometry_msgs", "Quaternion", {"x": float64, "y": float64, "z": float64, "w": float64})
    pose = ros("geometry_msgs", "Pose", {"position": point, "orientation": quat})
    vec = ros("geometry_msgs", "Vector3", {"x": float64, "y": float64, "z": float64})
    head = {"sender": str, "seq": int64, "stamp": float64}
    out = {
        "pose_stamped": ros("geometry_msgs", "PoseStamped", {"header": header, "pose": pose}),
        "twist": ros("geometry_msgs", "Twist", {"linear": vec, "angular": vec}),
        "state": ros(
            "corral_msgs",
            "State",
            {**head, "z": array[float64, 4], "head": array[float64, 4], "relaxed": bool},  # type: ignore[misc]
        ),
        "pose": ros(
            "corral_msgs",
            "Pose",
            {**head, "pose": array[float64, 3], "velocity": array[float64, 3]},  # type: ignore[misc]
        ),
        "cmd_vel": ros(
            "corral_msgs",
            "Command",
            {**head, "accel": array[float64, 2], "twist": array[float64, 2], "stop": bool},  # type: ignore[misc]
        ),
    }
    for key, t in out.items():
        if t.__idl_typename__ != TYPENAMES[key]:  # pragma: no cover - the one list of type names
            raise RuntimeError(f"{key}: {t.__idl_typename__} is not {TYPENAMES[key]}")
    return out


def dds_topics(topic: str, prefix: str = "corral") -> list[tuple[str, str]]:
    """The DDS topics of a corral topic, and the type each carries (a key of ``TYPENAMES``).

    Parameters
    ----------
    topic : str
        A corral topic (:func:`corral.runtime.wire.topic_kind`).
    prefix : str
        The namespace of corral's full poses and commands.

    Returns
    -------
    list of (str, str)
        corral's full message first, then the ROS 2 one (poses and commands).
    """
    kind, robot = topic_kind(topic), topic_robot(topic)
    if kind == "state":
        return [(f"rt/{topic}", "state")]
    ros = "pose_stamped" if kind == "pose" else "twist"
    return [(f"rt/{prefix}/{robot}/{kind}", kind), (f"rt/{topic}", ros)]


def _pad4(data: bytes) -> bytes:
    return data + b"\x00" * (-len(data) % 4)


class DdsTransport:
    """Publish and subscribe corral's messages over DDS, on ROS 2's topics and types.

    Parameters
    ----------
    domain_id : int
        The DDS domain (ROS 2's ``ROS_DOMAIN_ID``).
    prefix : str
        The namespace of corral's full poses and commands (``rt/<prefix>/<robot>/pose``).
    config : str, optional
        A Cyclone DDS XML configuration for the domain (else ``CYCLONEDDS_URI`` or its defaults).
    holonomic : bool
        A command's ``twist`` is ``[vx, vy]`` (``linear.x, linear.y``), not ``[v, omega]``.
    frame_id : str
        The frame of the PoseStamped it sends.
    clock : callable, optional
        Absolute time (s; default ``time.time``, ROS 2's system clock): a Twist from
        a ROS node is stamped ``clock() - epoch`` at its arrival.
    depth : int
        The history each writer and reader keeps.
    epoch : float
        The run's start (Unix seconds): the stamps of the ROS topics are ``epoch``
        plus the run's time (module docstring).  An attribute, so that a process
        that learns the start only after subscribing can set it then (before any
        ROS message that it uses arrives).

    Attributes
    ----------
    epoch : float
        As above.
    counters : WireCounters
        What was sent, received, delivered, dropped and ignored.

    Raises
    ------
    ImportError
        With the install line, when cyclonedds is missing.
    """

    def __init__(
        self,
        domain_id: int = 0,
        prefix: str = "corral",
        config: str | None = None,
        holonomic: bool = False,
        frame_id: str = "world",
        clock: Callable[[], float] = time.time,
        depth: int = 10,
        epoch: float = 0.0,
    ) -> None:
        if not prefix or prefix.startswith("/") or prefix.endswith("/"):
            raise ValueError(f"DDS topic prefix {prefix!r} must be non-empty, without an outer '/'")
        self._dds = dds = _cyclonedds()
        self._types = idl_types()
        if not math.isfinite(epoch):
            raise ValueError(f"DDS epoch must be finite, got {epoch}")
        self.prefix, self.holonomic, self.frame_id, self.clock = prefix, holonomic, frame_id, clock
        self.epoch = float(epoch)
        self.counters = WireCounters()
        self._domain = dds["domain"].Domain(domain_id, config) if config is not None else None
        self._dp = dds["domain"].DomainParticipant(domain_id)
        Policy, Qos, duration = dds["core"].Policy, dds["core"].Qos, dds["util"].duration
        self._userdata = Policy.Userdata
        self._wqos = Qos(
            Policy.Reliability.Reliable(duration(milliseconds=100)),
            Policy.History.KeepLast(depth),
            Policy.Durability.Volatile,
            Policy.Userdata(USER_DATA),
        )
        self._rqos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(depth), Policy.Durability.Volatile)
        mask = dds["core"]
        self._mask = mask.SampleState.Any | mask.ViewState.Any | mask.InstanceState.Any
        self._topics: dict[str, Any] = {}
        self._writers: dict[str, Any] = {}
        self._readers: list[Any] = []
        self._lock = threading.Lock()
        self._closed = False

    # ------------------------------------------------------------------ entities

    def _topic(self, name: str, key: str) -> Any:
        t = self._topics.get(name)
        if t is None:
            t = self._topics[name] = self._dds["topic"].Topic(self._dp, name, self._types[key])
        return t

    def _writer(self, name: str, key: str) -> Any:
        w = self._writers.get(name)
        if w is None:
            with self._lock:
                w = self._writers.get(name)
                if w is None:
                    w = self._writers[name] = self._dds["pub"].DataWriter(self._dp, self._topic(name, key), self._wqos)
        return w

    # ------------------------------------------------------------------ the interface

    def publish(self, topic: str, msg: Message) -> None:
        """Send ``msg`` on the DDS topics of ``topic`` (:func:`dds_topics`): corral's, and ROS 2's.

        Raises
        ------
        ValueError
            For a topic that is not a corral topic, a message whose kind or
            sender is not the topic's, or a pose whose stamp a ROS 2 time
            cannot hold (nothing is sent then).
        RuntimeError
            After :meth:`close`, or when DDS refuses the write.
        """
        if self._closed:
            raise RuntimeError("publish on a closed DdsTransport")
        check_sent(topic, msg)
        out = []
        for name, key in dds_topics(topic, self.prefix):
            if key == "pose_stamped" and isinstance(msg, PoseMsg):
                data = encode_pose_stamped(msg, self.frame_id, self.epoch)
            elif key == "twist" and isinstance(msg, CommandMsg):
                data = encode_twist(msg, self.holonomic)
            else:
                data = encode(msg)
            out.append((self._writer(name, key), _pad4(data)))
        for writer, data in out:
            ret = self._dds["write"](writer._ref, data)
            if ret < 0:
                raise RuntimeError(f"DDS refused a write on {writer.topic.name} (return code {ret})")
        with self.counters.lock:
            self.counters.sent += 1

    def subscribe(self, topic: str, callback: Callback) -> None:
        """Call ``callback(msg)`` for every valid message of the topic's robot, from corral or a ROS 2 node.

        The callback runs on one of Cyclone DDS's threads; an exception it
        raises is logged and counted (``counters.callback_errors``).
        """
        if self._closed:
            raise RuntimeError("subscribe on a closed DdsTransport")
        robot = topic_robot(topic)
        for name, key in dds_topics(topic, self.prefix):
            handler = self._handler(key, robot, callback)
            listener = self._dds["core"].Listener(on_data_available=handler)
            with self._lock:
                reader = self._dds["sub"].DataReader(self._dp, self._topic(name, key), self._rqos, listener)
                self._readers.append(reader)

    def _handler(self, key: str, robot: str, callback: Callback) -> Callable[[Any], None]:
        take, mask, counters, userdata = self._dds["take"], self._mask, self.counters, self._userdata
        ros = key in ("pose_stamped", "twist")
        corral_writers: dict[int, bool] = {}
        state: dict[str, Any] = {"previous": None, "seq": 0}
        lock = threading.Lock()

        def is_corral(reader: Any, handle: int) -> bool:
            known = corral_writers.get(handle)
            if known is None:
                try:
                    found = reader.get_matched_publication_data(handle)
                    ud = found.qos[userdata] if found is not None and found.qos is not None else None
                    known = ud is not None and ud.data == USER_DATA
                except Exception:  # the writer is gone already: take it as a foreign one
                    known = False
                corral_writers[handle] = known
            return known

        def convert(data: bytes) -> Message | None:
            """A ROS sample made a corral message (None: malformed)."""
            with lock:
                state["seq"] += 1
                if key == "twist":
                    tw = decode_twist(data)
                    return (
                        None
                        if tw is None
                        else command_from_twist(robot, state["seq"], self.clock() - self.epoch, tw, self.holonomic)
                    )
                rp = decode_pose_stamped(data, self.epoch)
                if rp is None:
                    return None
                msg = pose_from_ros(robot, state["seq"], rp, state["previous"])
                if valid(msg):  # only a good pose is the next one's base
                    state["previous"] = msg
                return msg

        def on_data(reader: Any) -> None:
            samples = take(reader._ref, mask, 64)
            if isinstance(samples, int):  # an error code
                return
            for data, info in samples:
                if not info.valid_data:
                    continue  # a dispose or an unregister: no content
                if ros:
                    if is_corral(reader, info.publication_handle):
                        with counters.lock:
                            counters.ignored += 1
                        continue
                    msg = check(convert(data), robot, counters)
                else:
                    msg = receive(key, robot, data, counters)
                if msg is not None:
                    call_back(callback, msg, counters)

        return on_data

    def close(self) -> None:
        """Delete its readers, writers and participant (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            entities = [*self._readers, *self._writers.values(), *self._topics.values(), self._dp]
            if self._domain is not None:
                entities.append(self._domain)
            self._readers.clear()
            self._writers.clear()
            self._topics.clear()
        for e in entities:  # readers first: no listener runs once they are gone
            e.__del__()

    def __enter__(self) -> DdsTransport:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
