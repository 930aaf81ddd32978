"""The recorder: named channels logged every ``every``-th step and at the last.

A channel is created on first use from the shape of what a stage hands in, so a
new stage (a safety filter's nominal input, a world's box poses) logs by name
without touching the recorder, the result or the run-folder format.  Every
channel has a leading batch axis; each copy keeps its own count of valid
samples (a copy that diverged stops being recorded).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .._arrays import Array, Mask

#: float64 entries in a 4 KiB page.
_PAGE = 4096 // 8


def _buffer(shape: tuple[int, ...]) -> Array:
    """A log buffer, not initialised (a copy's samples past its count are never read,
    :meth:`Recorder.arrays`), whose pages are touched now, one write a page: fresh
    memory faults on its first write, which would otherwise land inside the
    simulation's clock (halving a swarm's measured rate), and a full zero fill
    would cost a pass over the whole log.  ``np.empty`` also lets a batch of the
    size of the last one reuse its freed memory (no faults at all)."""
    a = np.empty(shape)
    a.reshape(-1)[::_PAGE] = 0.0
    return a


class Recorder:
    """Preallocated logs: channel ``name`` is (B, n, ...), ``t`` is (B, n): copy-major,
    so each copy's log is one contiguous block (written in order by the compiled
    engine, which runs a copy at a time, and read whole by its result)."""

    def __init__(self, steps: int, every: int, batch: int) -> None:
        self.steps, self.every, self.batch = steps, every, batch
        self.size = steps // every + 1 + (steps % every != 0)
        self.channels: dict[str, Array] = {"t": _buffer((batch, self.size))}
        self.count = np.zeros(batch, dtype=int)

    def wants(self, k: int) -> bool:
        return k % self.every == 0 or k == self.steps

    def slot(self, k: int) -> int:
        return -(-k // self.every)  # ceil: the final step takes the slot after the last multiple

    def declare(self, values: Mapping[str, Array]) -> None:
        """Create the channels of ``values`` (each (B, ...)) without recording anything."""
        for name, v in values.items():
            if name not in self.channels:
                shape = np.shape(v)
                self.channels[name] = _buffer((shape[0], self.size, *shape[1:]))

    def record(self, k: int, t: float, values: Mapping[str, Array], copies: Mask) -> None:
        """Store ``values`` (each (B, ...)) for step k in the ``copies`` selected; the
        others are left as they were (a stopped copy keeps its last samples)."""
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
        """Whether copy b's last sample is step k."""
        return bool(self.count[b] == self.slot(k) + 1 and self.wants(k))

    def arrays(self, b: int) -> dict[str, Array]:
        """Copy b's logs: ``t`` (T,) and every channel (T, ...); views, not copies,
        so a run's memory is its log once."""
        n = int(self.count[b])
        return {name: buf[b, :n] for name, buf in self.channels.items()}
