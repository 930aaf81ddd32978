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


class Recorder:
    """Preallocated logs: channel ``name`` is (n, B, ...), ``t`` is (n,)."""

    def __init__(self, steps: int, every: int, batch: int) -> None:
        self.steps, self.every, self.batch = steps, every, batch
        self.size = steps // every + 1 + (steps % every != 0)
        self.t = np.zeros(self.size)
        self.channels: dict[str, Array] = {}
        self.count = np.zeros(batch, dtype=int)

    def wants(self, k: int) -> bool:
        return k % self.every == 0 or k == self.steps

    def slot(self, k: int) -> int:
        return -(-k // self.every)  # ceil: the final step takes the slot after the last multiple

    def declare(self, values: Mapping[str, Array]) -> None:
        """Create the channels of ``values`` (each (B, ...)) without recording anything."""
        for name, v in values.items():
            if name not in self.channels:
                self.channels[name] = np.zeros((self.size, *np.shape(v)))

    def record(self, k: int, t: float, values: Mapping[str, Array], alive: Mask) -> None:
        """Store ``values`` (each (B, ...)) for step k; copies not ``alive`` are left as they were."""
        i = self.slot(k)
        self.t[i] = t
        self.declare(values)
        for name, v in values.items():
            self.channels[name][i] = v
        self.count[alive] = i + 1

    def arrays(self, b: int) -> dict[str, Array]:
        """Copy b's logs: ``t`` (T,) and every channel (T, ...)."""
        n = int(self.count[b])
        out = {"t": self.t[:n].copy()}
        out |= {name: buf[:n, b].copy() for name, buf in self.channels.items()}
        return out
