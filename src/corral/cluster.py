"""A sweep on a dask.distributed cluster: ``corral sweep --cluster ADDRESS|local``.

:func:`connect` gives a :class:`Cluster`: a client of the scheduler at
``ADDRESS`` (``tcp://host:8786``), or of a ``LocalCluster`` of worker processes
on this machine that it starts (``local``) and closes at the end.  Its
:meth:`Cluster.executor` is the ``concurrent.futures`` executor that
:func:`corral.sweep.run` maps the batches over, and its :class:`Watch` says which
failures are the cluster's (a worker that died running a batch, the scheduler
gone, no worker left): those batches are lost, the others' rows are kept.

Failures are one line each: a scheduler that cannot be reached is a
:class:`~corral.errors.CorralError` (``cannot reach the dask scheduler at
ADDRESS: ...``) raised before anything runs.  dask's own log lines are
silenced (corral says what went wrong), and no dashboard is started.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from concurrent.futures import CancelledError, Executor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from .errors import CorralError

#: Seconds to reach a scheduler.
CONNECT_TIMEOUT_S = 10.0
#: Seconds a cluster may have no worker (or no scheduler) before its pending runs are lost.
GONE_AFTER_S = 30.0
#: Seconds between two looks at the cluster's workers.
LOOK_EVERY_S = 1.0
#: Workers of ``--cluster local`` without ``--workers``.
LOCAL_WORKERS = 2
_LOGGERS = ("distributed", "tornado", "asyncio", "bokeh")


def _one_line(e: BaseException | str, limit: int = 300) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


@dataclass
class Watch:
    """Which failures of a batch are the cluster's, and whether it can run anything more.

    Called with a batch's exception it gives the reason when the batch was lost
    with the cluster (or None: the batch failed by itself); :meth:`gone` gives one
    when the cluster has had no worker, or no scheduler, for :data:`GONE_AFTER_S`.

    Parameters
    ----------
    client : distributed.Client
        The cluster's client.
    address : str
        What ``--cluster`` said, for messages.
    """

    client: Any
    address: str
    _since: float | None = field(default=None, repr=False)
    _looked: float = field(default=0.0, repr=False)

    def __call__(self, e: BaseException) -> str | None:
        """The reason a batch that raised ``e`` was lost with the cluster, or None."""
        from distributed import KilledWorker
        from distributed.comm.core import CommClosedError

        if isinstance(e, KilledWorker):
            worker = getattr(getattr(e, "last_worker", None), "address", None)
            return f"the worker{f' {worker}' if worker else ''} died while running it"
        if isinstance(e, CancelledError):
            if getattr(self.client, "status", "running") != "running":
                return f"the connection to the dask scheduler at {self.address} was lost"
            reason = getattr(e, "reason", None)
            return f"cancelled by the cluster ({_one_line(reason)})" if reason else "cancelled by the cluster"
        if isinstance(e, CommClosedError | OSError | TimeoutError):
            return f"the connection to the dask scheduler at {self.address} failed: {_one_line(e)}"
        return None

    def gone(self) -> str | None:
        """Why the cluster can run nothing more (no worker or no scheduler for a while), or None."""
        now = time.monotonic()
        if now - self._looked < LOOK_EVERY_S:
            return None
        self._looked = now
        try:
            ok = self.client.status == "running" and bool(self.client.nthreads())
        except Exception:  # the scheduler is unreachable
            ok = False
        if ok:
            self._since = None
            return None
        self._since = self._since if self._since is not None else now
        if now - self._since < GONE_AFTER_S:
            return None
        return f"the dask cluster at {self.address} has had no worker (or no scheduler) for {GONE_AFTER_S:g} s"


@dataclass
class Cluster:
    """A connected cluster: its client, the executor of a sweep, and its :class:`Watch`.

    Attributes
    ----------
    client : distributed.Client
        The client.
    address : str
        What ``--cluster`` said.
    watch : Watch
        Which failures are the cluster's.
    """

    client: Any
    address: str
    watch: Watch

    def executor(self) -> Executor:
        """The ``concurrent.futures`` executor of the cluster (``client.get_executor()``)."""
        ex: Executor = self.client.get_executor()
        return ex

    @property
    def workers(self) -> int:
        """Worker threads of the cluster now (at least 1: a sweep's batches are cut for them)."""
        try:
            return max(1, int(sum(self.client.nthreads().values())))
        except Exception:
            return 1


def quiet_dask() -> None:
    """Silence dask's log lines on stderr (corral says in one line what went wrong)."""
    named = [n for n in logging.root.manager.loggerDict if n.split(".")[0] in _LOGGERS]
    for name in {*_LOGGERS, *named}:  # dask's configuration gives some children levels of their own
        logging.getLogger(name).setLevel(logging.CRITICAL)


@contextmanager
def connect(address: str, workers: int | None = None) -> Iterator[Cluster]:
    """Connect to the scheduler at ``address``, or start a local cluster (``"local"``).

    Parameters
    ----------
    address : str
        ``"local"``: a ``LocalCluster`` of ``workers`` (default
        :data:`LOCAL_WORKERS`) worker processes of one thread each on the
        loopback, no dashboard, closed at the end; else the scheduler's address
        (``tcp://host:8786``).
    workers : int, optional
        The local cluster's processes.

    Yields
    ------
    Cluster
        Closed (and a local cluster shut down) when the block ends.

    Raises
    ------
    CorralError
        ``cannot reach the dask scheduler at ADDRESS: ...`` (within
        :data:`CONNECT_TIMEOUT_S`), or dask.distributed is not installed.
    """
    try:
        import dask
        import distributed
    except ImportError:
        raise CorralError("--cluster needs dask.distributed (pip install 'corral[dask]')") from None
    quiet_dask()
    local: Any = None
    with dask.config.set({"distributed.comm.timeouts.connect": f"{CONNECT_TIMEOUT_S}s"}):
        if address == "local":
            try:
                local = distributed.LocalCluster(  # type: ignore[no-untyped-call]
                    n_workers=workers or LOCAL_WORKERS,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                )
            except Exception as e:
                raise CorralError(f"--cluster local: cannot start a local dask cluster: {_one_line(e)}") from None
            target: Any = local
        else:
            reachable(address)
            target = address
        try:
            client: Any = distributed.Client(  # type: ignore[no-untyped-call]
                target, timeout=CONNECT_TIMEOUT_S, set_as_default=False
            )
        except Exception as e:
            if local is not None:
                local.close()
            raise CorralError(f"cannot reach the dask scheduler at {address}: {_one_line(e)}") from None
    try:
        yield Cluster(client, address, Watch(client, address))
    finally:
        try:
            client.close()
        finally:
            if local is not None:
                local.close()


def reachable(address: str) -> None:
    """Refuse at once a scheduler's address that is malformed or where nothing listens (TCP).

    Parameters
    ----------
    address : str
        ``tcp://host:port`` (``host:port``, ``tls://...``); ``"local"`` and other
        transports pass (the client says).

    Raises
    ------
    CorralError
        ``cannot reach the dask scheduler at ADDRESS: ...``.
    """
    if address == "local":
        return
    import socket

    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in ("tcp", "tls"):
        return  # other transports (ucx, inproc): the client says
    host, colon, port = rest.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CorralError(f"cannot reach the dask scheduler at {address}: not an address like tcp://HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise CorralError(f"cannot reach the dask scheduler at {address}: {e.strerror or _one_line(e)}") from None
