"""The Zenoh transport: a zenoh peer session, one key expression a topic, corral's CDR on every key.

:class:`ZenohTransport` implements :class:`~corral.runtime.transport.Transport`
over eclipse-zenoh (``pip install 'corral[zenoh]'``, imported only when one is
made).  Its session is a peer that listens on the endpoints it is given
(``tcp/127.0.0.1:PORT``) and connects to the others' (gossip then links the
rest); multicast scouting is off unless asked for, so nothing is sent beyond
the endpoints named.  A topic ``t`` is the key ``<prefix>/t`` (a run's prefix
keeps runs on one network apart); every key carries corral's full message
(:func:`corral.runtime.wire.encode`), whatever its kind.  A subscription is to
one exact key (no wildcards), and a message on it is delivered only if it
decodes, is :func:`~corral.runtime.messages.valid` and was sent by the robot
whose topic it is; the rest are counted in :attr:`ZenohTransport.counters`,
never raised.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Sequence
from types import TracebackType
from typing import Any

from .messages import Message
from .transport import Callback
from .wire import WireCounters, call_back, check_sent, encode, receive, topic_kind, topic_robot

#: What to say when eclipse-zenoh is not installed.
MISSING = "the Zenoh transport needs eclipse-zenoh: pip install 'corral[zenoh]'"


def _zenoh() -> Any:
    try:
        import zenoh
    except ImportError as exc:  # the optional extra is not installed
        raise ImportError(MISSING) from exc
    return zenoh


def config_json(listen: Sequence[str] = (), connect: Sequence[str] = (), multicast: bool = False) -> str:
    """The JSON configuration of a peer session.

    Parameters
    ----------
    listen, connect : sequence of str
        Zenoh endpoints, e.g. ``"tcp/127.0.0.1:7447"``.
    multicast : bool
        Multicast scouting (discovering peers on the LAN); without it the
        session's open waits for no scouting (``scouting.delay`` 0).

    Returns
    -------
    str
    """
    scouting: dict[str, Any] = {"multicast": {"enabled": bool(multicast)}}
    if not multicast:
        scouting["delay"] = 0  # nothing to wait for on open but the connect endpoints (zenoh waits 0.5 s otherwise)
    return json.dumps(
        {
            "mode": "peer",
            "listen": {"endpoints": list(listen)},
            "connect": {"endpoints": list(connect)},
            "scouting": scouting,
            # corral's messages are far under zenoh's 3 KB shared-memory threshold, so its 16 MB pool in
            # /dev/shm buys nothing, and an agent killed (SIGKILL) would leave that segment behind
            "transport": {"shared_memory": {"enabled": False}},
        }
    )


def _check_key(topic: str) -> None:
    topic_kind(topic)
    if any(c in topic for c in "*$?#") or topic != topic.strip():
        raise ValueError(f"{topic!r}: a corral topic is one exact key (no wildcards, '$', '?' or '#')")


class ZenohTransport:
    """Publish and subscribe corral's messages over a zenoh peer session.

    Parameters
    ----------
    prefix : str
        Every key is ``<prefix>/<topic>``.
    listen : sequence of str
        Endpoints this peer listens on (``tcp/127.0.0.1:PORT``).
    connect : sequence of str
        Endpoints of other peers to connect to.
    multicast : bool
        Multicast scouting (off: only the endpoints named).
    config_file : str, optional
        A zenoh JSON5 configuration file (e.g. with ``transport.link.tls`` and
        ``access_control`` for a lab network); the mode, scouting and the endpoints
        given here are put into it.

    Attributes
    ----------
    counters : WireCounters
        What was sent, received, delivered and dropped.

    Raises
    ------
    ImportError
        With the install line, when eclipse-zenoh is missing.
    """

    def __init__(
        self,
        prefix: str = "corral",
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        multicast: bool = False,
        config_file: str | None = None,
    ) -> None:
        if not prefix or any(c in prefix for c in "*$?#") or prefix.startswith("/") or prefix.endswith("/"):
            raise ValueError(f"zenoh key prefix {prefix!r} must be a non-empty key without wildcards or outer '/'")
        zenoh = _zenoh()
        self.prefix = prefix
        self.counters = WireCounters()
        if config_file is None:
            config = zenoh.Config.from_json5(config_json(listen, connect, multicast))
        else:  # the lab's own session configuration (TLS, access control), with corral's endpoints put in
            try:
                config = zenoh.Config.from_file(str(config_file))
            except Exception as e:  # zenoh raises its own error type for a bad file
                raise ValueError(
                    f"zenoh configuration {config_file}: {str(e).splitlines()[0] if str(e) else e}"
                ) from None
            for key, value in json.loads(config_json(listen, connect, multicast)).items():
                if key in ("listen", "connect") and not value["endpoints"]:
                    continue  # the file's own endpoints, when corral was given none
                if key == "transport":  # only shared memory off: the file's TLS and the rest of it kept
                    config.insert_json5("transport/shared_memory/enabled", "false")
                    continue
                config.insert_json5(key, json.dumps(value))
        self._session = zenoh.open(config)
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._lock = threading.Lock()
        self._closed = False

    def key(self, topic: str) -> str:
        """The key expression of a topic."""
        return f"{self.prefix}/{topic}"

    def _publisher(self, topic: str) -> Any:
        pub = self._pubs.get(topic)
        if pub is None:
            _check_key(topic)
            with self._lock:
                pub = self._pubs.get(topic)
                if pub is None:
                    pub = self._pubs[topic] = self._session.declare_publisher(self.key(topic))
        return pub

    def publish(self, topic: str, msg: Message) -> None:
        """Send ``msg`` (corral's CDR) on ``topic``'s key.

        Raises
        ------
        ValueError
            For a topic that is not a corral topic, or a message whose kind or
            sender is not the topic's (it would be dropped by every receiver).
        """
        if self._closed:
            raise RuntimeError("publish on a closed ZenohTransport")
        check_sent(topic, msg)
        self._publisher(topic).put(encode(msg))
        with self.counters.lock:
            self.counters.sent += 1

    def subscribe(self, topic: str, callback: Callback) -> None:
        """Call ``callback(msg)`` for every valid message of the topic's robot on its key.

        The callback runs on one of zenoh's threads; an exception it raises is
        logged and counted (``counters.callback_errors``).
        """
        if self._closed:
            raise RuntimeError("subscribe on a closed ZenohTransport")
        _check_key(topic)
        kind, owner, counters = topic_kind(topic), topic_robot(topic), self.counters

        def on_sample(sample: Any) -> None:
            msg = receive(kind, owner, sample.payload.to_bytes(), counters)
            if msg is not None:
                call_back(callback, msg, counters)

        with self._lock:
            self._subs.append(self._session.declare_subscriber(self.key(topic), on_sample))

    def wait_matched(self, topic: str, timeout: float = 5.0) -> bool:
        """Wait until some subscriber (here or on a peer) listens on ``topic``'s key.

        Zenoh drops what is put before the subscription has reached the
        publisher's session; a launch or a test waits here first.

        Returns
        -------
        bool
            Whether one did within ``timeout`` seconds.
        """
        pub = self._publisher(topic)
        end = time.monotonic() + timeout
        while not pub.matching_status.matching:
            if time.monotonic() > end:
                return False
            time.sleep(0.002)
        return True

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for s in self._subs:
                s.undeclare()
            for p in self._pubs.values():
                p.undeclare()
            self._subs.clear()
            self._pubs.clear()
        self._session.close()

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
