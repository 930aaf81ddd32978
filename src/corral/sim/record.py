"""The recorder: named channels logged every ``every``-th step and at the last.

A channel is created on first use from the shape of what a stage hands in, so a
new stage (a safety filter's nominal input, a world's box poses) logs by name
without touching the recorder, the result or the run-folder format.  Every
channel has a leading batch axis; each copy keeps its own count of valid
samples (a copy that diverged stops being recorded).

The buffers live in anonymous memory (the default) or, given a ``log_dir``, in
``.npy`` files of a fresh folder inside it, mapped with
:func:`numpy.lib.format.open_memmap`: the engines write them by slot all the
same, and :meth:`Recorder.release` (called by both engines after every block)
writes the dirty pages to the file and drops them from the process, so a long
run's log is not held in memory.
"""

from __future__ import annotations

import mmap
import os
import re
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.lib.format import open_memmap

from .._arrays import Array, Mask
from .control import LogBlock, RunControl

#: float64 entries in a 4 KiB page.
_PAGE = 4096 // 8
#: the most bytes of file-backed log an engine writes between two releases
#: (:meth:`Recorder.block_steps`): what a run's log holds in memory at most
BLOCK_BYTES = 16 << 20
#: the channel names a file name may be made of as they are
_SAFE_NAME = re.compile(r"[A-Za-z0-9_.-]+")


def _buffer(shape: tuple[int, ...]) -> Array:
    """Make an in-memory log buffer, not initialised, its pages touched now.

    A copy's samples past its count are never read (:meth:`Recorder.arrays`).
    Fresh memory faults on its first write, which would otherwise land inside
    the simulation's clock (halving a swarm's measured rate), and a full zero
    fill would cost a pass over the whole log, so one write a page touches it.
    ``np.empty`` also lets a batch of the size of the last one reuse its freed
    memory (no faults at all).

    Parameters
    ----------
    shape : tuple of int
        The buffer's shape, (B, n, ...).

    Returns
    -------
    ndarray
        A float64 array of ``shape``.
    """
    a = np.empty(shape)
    a.reshape(-1)[::_PAGE] = 0.0
    return a


class Recorder:
    """Preallocated logs, one (B, n, ...) buffer a channel and ``t`` (B, n).

    Copy-major, so each copy's log is one contiguous block (written in order by
    the compiled engine, which runs a copy at a time, and read whole by its
    result).

    Parameters
    ----------
    steps : int
        Steps of the run; step ``steps`` is always logged.
    every : int
        Log every ``every``-th step.
    batch : int
        Number of copies B.
    log_dir : str or os.PathLike, optional
        Keep the buffers in files: each channel is ``NAME.npy`` in a new folder
        ``log-*`` made inside ``log_dir`` (one a recorder, so runs sharing a
        ``log_dir`` never overwrite each other's files).  The files are sparse
        (never zero-filled, nor touched ahead: a page is written when a sample
        lands on it) and hold the whole buffers, slots past a copy's count
        included.  The folder and its files are left for the caller (they back
        the arrays of the run's results; delete them when those are gone).

    Attributes
    ----------
    channels : dict of str to ndarray
        The buffers by name (plain ndarrays, file-backed views with a
        ``log_dir``).
    count : (B,) ndarray of int
        Each copy's number of valid samples.
    folder : Path or None
        The folder holding the files, or None in memory.
    """

    def __init__(self, steps: int, every: int, batch: int, log_dir: str | os.PathLike[str] | None = None) -> None:
        self.steps, self.every, self.batch = steps, every, batch
        self.size = steps // every + 1 + (steps % every != 0)
        self.folder = None if log_dir is None else Path(tempfile.mkdtemp(prefix="log-", dir=log_dir))
        self._maps: list[np.memmap] = []
        self.channels: dict[str, Array] = {"t": self._new("t", (batch, self.size))}
        self.count = np.zeros(batch, dtype=int)

    def _new(self, name: str, shape: tuple[int, ...]) -> Array:
        """Make the buffer of channel ``name``: in memory, or a file of :attr:`folder`."""
        if self.folder is None:
            return _buffer(shape)
        if not _SAFE_NAME.fullmatch(name) or name.startswith("."):
            raise ValueError(f"log channel name {name!r} cannot name a file (letters, digits, _ . - only)")
        mm = open_memmap(self.folder / f"{name}.npy", mode="w+", dtype=np.float64, shape=shape)
        self._maps.append(mm)
        return np.asarray(mm)  # an ndarray view of the map: the kernels see the type they always do

    def wants(self, k: int) -> bool:
        """Whether step ``k`` is logged."""
        return k % self.every == 0 or k == self.steps

    def slot(self, k: int) -> int:
        """The log slot of step ``k`` (a logged step)."""
        return -(-k // self.every)  # ceil: the final step takes the slot after the last multiple

    def declare(self, values: Mapping[str, Array]) -> None:
        """Create the channels of ``values`` without recording anything.

        Parameters
        ----------
        values : mapping of str to ndarray
            Each (B, ...): a channel's samples of one step, for every copy.
        """
        for name, v in values.items():
            if name not in self.channels:
                shape = np.shape(v)
                self.channels[name] = self._new(name, (shape[0], self.size, *shape[1:]))

    def record(self, k: int, t: float, values: Mapping[str, Array], copies: Mask) -> None:
        """Store the samples of step ``k`` for the copies selected.

        The other copies are left as they were (a stopped copy keeps its last
        samples).

        Parameters
        ----------
        k : int
            The step (a logged one).
        t : float
            Its time.
        values : mapping of str to ndarray
            Each (B, ...): every channel's samples.
        copies : (B,) ndarray of bool
            The copies to record.
        """
        i = self.slot(k)
        self.declare(values)
        every = bool(copies.all())
        for name, v in (("t", np.full(self.batch, t)), *values.items()):
            if every:
                self.channels[name][:, i] = v
            else:
                self.channels[name][copies, i] = np.asarray(v)[copies]
        self.count[copies] = i + 1

    def logged(self, b: int, k: int) -> bool:
        """Whether copy ``b``'s last sample is step ``k``."""
        return bool(self.count[b] == self.slot(k) + 1 and self.wants(k))

    def arrays(self, b: int) -> dict[str, Array]:
        """Copy ``b``'s logs: ``t`` (T,) and every channel (T, ...).

        Views, not copies, so a run's memory is its log once (file-backed
        with a ``log_dir``).
        """
        n = int(self.count[b])
        return {name: buf[b, :n] for name, buf in self.channels.items()}

    def block_steps(self) -> int:
        """The most steps an engine runs between two :meth:`release` calls.

        In memory, no limit (``sys.maxsize``); in files, as many steps as log
        about :data:`BLOCK_BYTES` over the declared channels, at least one
        logging period.

        Returns
        -------
        int
            A number of steps, positive.
        """
        if self.folder is None:
            return sys.maxsize
        per_slot = sum(buf[:, 0].nbytes for buf in self.channels.values())
        return max(1, BLOCK_BYTES // max(1, per_slot)) * self.every

    def release(self) -> None:
        """Write the file-backed buffers' dirty pages and drop them from memory.

        Does nothing in memory.  The pages are still the file's: a later read
        of a sample faults it back in from the page cache or the disk.
        """
        for mm in self._maps:
            mm.flush()
            raw = getattr(mm, "_mmap", None)  # numpy keeps the mmap.mmap it maps
            if raw is not None and hasattr(mmap, "MADV_DONTNEED"):
                raw.madvise(mmap.MADV_DONTNEED)


class BlockFeed:
    """Hands a recorder's new samples to a run control's sink, a block at a time.

    Both engines call it after every chunk of steps and once at the end: it builds
    a :class:`~corral.sim.control.LogBlock` of the slots each copy logged since the
    last call (only when the control is watched) and then releases the written
    pages of a log kept in files (:meth:`Recorder.release`).

    Parameters
    ----------
    control : RunControl
        The run's control.
    recorder : Recorder
        The run's recorder.
    """

    def __init__(self, control: RunControl, recorder: Recorder) -> None:
        self.control, self.recorder = control, recorder
        self.sent = np.zeros(recorder.batch, dtype=int)  # each copy's first slot not yet handed out

    def __call__(self) -> None:
        """Hand the samples logged since the last call to the sink; release the pages."""
        rec = self.recorder
        if self.control.watched:
            hi = rec.count.copy()
            self.control.block(LogBlock(self.sent, hi, rec.channels))
            self.sent = hi
        rec.release()  # a log in files: its written pages leave memory
