"""How a run is stopped and watched: the one run control every engine polls.

Drake stops a simulation through a monitor that returns a status and logs
through sinks wired to output ports; here a :class:`RunControl` carries both.
An engine asks :meth:`RunControl.should_stop` between chunks of steps (the
compiled engine) or between steps (the reference loop) and, when it says yes,
ends every copy still running as ``"interrupted"`` with what it computed.  After
each chunk it hands the samples logged since the last one to
:meth:`RunControl.block` as a :class:`LogBlock`, so a sink (a file writer, a
live view, a network publisher) can consume a run while it goes.  With a
``log_dir`` the recorder keeps the log in files there instead of memory and
drops the written pages after every block, so a long run's log is not held in
memory (:class:`~corral.sim.record.Recorder`).

Nothing here raises: a signal handler, a sweep's stop event or a caller sets the
stop request (:meth:`RunControl.request_stop`, safe from a signal handler and
from another thread), and the engine polls it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._arrays import Array

#: ``progress(k, steps)``: step k of ``steps`` is done.
ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class LogBlock:
    """The samples logged since the previous block, for every copy of a batch.

    Copy ``b``'s new samples are its log slots ``lo[b] <= s < hi[b]`` (empty
    where ``lo[b] == hi[b]``, e.g. for a copy that had already stopped).

    Parameters
    ----------
    lo, hi : (B,) ndarray of int
        First and one-past-last new slot of each copy.
    channels : mapping of str to ndarray
        The recorder's buffers by name, ``"t"`` (B, n) and every channel
        (B, n, ...), indexed by slot.  They are the engine's own buffers: read
        them in the callback, copy what must outlive it.

    Examples
    --------
    Two copies, the first with slots 0 and 1 new, the second with none:

    >>> block = LogBlock(np.array([0, 3]), np.array([2, 3]), {"t": np.arange(8.0).reshape(2, 4)})
    >>> block.batch, block.size
    (2, 2)
    >>> block.samples(0)["t"]
    array([0., 1.])
    >>> block.samples(1)["t"]
    array([], dtype=float64)
    """

    lo: Array
    hi: Array
    channels: Mapping[str, Array]

    @property
    def batch(self) -> int:
        """Number of copies B."""
        return len(self.lo)

    @property
    def size(self) -> int:
        """Number of new samples over all copies."""
        return int(np.sum(np.asarray(self.hi) - np.asarray(self.lo)))

    def samples(self, b: int) -> dict[str, Array]:
        """Copy ``b``'s new samples.

        Parameters
        ----------
        b : int
            The copy.

        Returns
        -------
        dict of str to ndarray
            ``{"t": (n,), name: (n, ...)}``, views of the buffers.
        """
        lo, hi = int(self.lo[b]), int(self.hi[b])
        return {name: buf[b, lo:hi] for name, buf in self.channels.items()}


class RunControl:
    """Stops and watches a run: what every engine polls and feeds.

    Parameters
    ----------
    should_stop : callable, optional
        Polled between chunks; a true answer stops the run (every copy still
        running ends as ``"interrupted"``).  Combined with :meth:`request_stop`.
    on_block : callable, optional
        Called with a :class:`LogBlock` after every chunk (and once at the end)
        with the samples logged since the last call.
    progress : callable, optional
        ``progress(k, steps)``, called as steps are done (a progress bar).
    log_dir : str or os.PathLike, optional
        Keep the run's log in ``.npy`` files of a new folder ``log-*`` inside
        this one instead of memory (the folder must exist).  The engines drop
        the written pages after every block (every chunk of the compiled
        engine, every progress point of the reference loop), so the memory a
        long run holds stays about one chunk's samples; the results' arrays are
        views of the files, bit-identical to a run in memory.  The files are
        left for the caller to delete once the results are gone.

    Examples
    --------
    >>> control = RunControl()
    >>> control.should_stop()
    False
    >>> control.request_stop()
    >>> control.should_stop()
    True

    A run watched by a sink, its log kept in files:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from corral.problem import assemble
    >>> from corral.scenario import load
    >>> from corral.sim.engine import simulate
    >>> seen = []
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     control = RunControl(on_block=lambda block: seen.append(block.size), log_dir=folder)
    ...     res = simulate(assemble(load("formation", ["duration=1"])), control=control)
    ...     print(sum(seen) == len(res.arrays["t"]), sorted(p.name for p in Path(folder).glob("log-*/*.npy")))
    True ['pose.npy', 'ref.npy', 't.npy', 'u.npy', 'x.npy', 'xi.npy']
    """

    def __init__(
        self,
        should_stop: Callable[[], bool] | None = None,
        on_block: Callable[[LogBlock], None] | None = None,
        progress: ProgressFn | None = None,
        log_dir: str | os.PathLike[str] | None = None,
    ) -> None:
        if log_dir is not None and not Path(log_dir).is_dir():
            raise ValueError(f"log_dir {str(log_dir)!r} is not a folder")
        self._poll = should_stop
        self.log_dir = log_dir
        self._on_block = on_block
        self._sinks: list[Callable[[LogBlock], None]] = [] if on_block is None else [on_block]
        self.progress = progress
        # A plain flag, not a threading.Event: setting it takes no lock, so a signal
        # handler interrupted by a second signal (its handler then sets it again) cannot deadlock.
        self._stop = False

    def request_stop(self) -> None:
        """Ask the run to stop at the engine's next poll.

        Safe from a signal handler or another thread: it only sets a flag.
        """
        self._stop = True

    def should_stop(self) -> bool:
        """Whether the run should stop now."""
        if self._stop:
            return True
        if self._poll is not None and self._poll():
            self._stop = True
            return True
        return False

    @property
    def watched(self) -> bool:
        """Whether anything consumes log blocks (engines skip building them otherwise)."""
        return bool(self._sinks)

    def watch(self, fn: Callable[[LogBlock], None]) -> None:
        """Add a block sink ``fn(block)``, called after every chunk and at the end, after the earlier ones.

        Parameters
        ----------
        fn : callable
            ``fn(block: LogBlock) -> None``.
        """
        self._sinks.append(fn)

    def block(self, block: LogBlock) -> None:
        """Hand ``block`` to the ``on_block`` sink, if any and if it is not empty.

        Parameters
        ----------
        block : LogBlock
            The samples logged since the previous block.
        """
        if block.size > 0:
            for fn in self._sinks:
                fn(block)

    def report(self, k: int, steps: int) -> None:
        """Report progress to the ``progress`` callback, if any.

        Parameters
        ----------
        k : int
            Steps done.
        steps : int
            Steps of the run.
        """
        if self.progress is not None:
            self.progress(k, steps)


def as_control(control: RunControl | None, progress: ProgressFn | None) -> RunControl:
    """Make the run control an engine uses.

    Parameters
    ----------
    control : RunControl or None
        The caller's control; ``progress`` is added to it if it has none.
    progress : callable or None
        ``progress(k, steps)``.

    Returns
    -------
    RunControl
        ``control``, or one that only reports ``progress``.
    """
    if control is None:
        return RunControl(progress=progress)
    if progress is not None and control.progress is None:
        control.progress = progress
    return control
