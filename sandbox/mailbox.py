"""Latest-value mailboxes between the loop process and the viewer process.

A `Mailbox` is a block of shared memory holding one float vector, written by one process and
read by another without locks (a sequence lock): the writer makes the sequence number odd,
writes, makes it even again; a reader that sees an odd number, or a different number after
copying, copies again. Neither side ever waits for the other: the latest value wins and a
slow reader simply skips values, so a stalled browser tab can never slow the loop.
"""

from __future__ import annotations

import multiprocessing as mp
from typing import Any

import numpy as np


class Mailbox:
    """One float64 vector of at most `capacity` values, shared between processes.

    Args:
        capacity: Largest vector it holds.
        context: The multiprocessing context whose shared memory to use.
    """

    def __init__(self, capacity: int, context: Any = None) -> None:
        ctx = context or mp.get_context()
        self.capacity = capacity
        self._raw = ctx.RawArray("d", capacity + 2)  # [sequence, length, values...]
        self._attach()
        self._seen = 0.0

    def _attach(self) -> None:
        self._view = np.frombuffer(self._raw, dtype=np.float64)

    def __getstate__(self) -> dict:
        return {"capacity": self.capacity, "_raw": self._raw, "_seen": 0.0}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._attach()

    def write(self, values: np.ndarray) -> None:
        """Publish `values` (1-D, at most `capacity` long)."""
        n = len(values)
        if n > self.capacity:
            raise ValueError(f"{n} values do not fit a mailbox of {self.capacity}")
        view = self._view
        sequence = view[0] + 1.0
        view[0] = sequence  # odd: being written
        view[1] = n
        view[2 : 2 + n] = values
        view[0] = sequence + 1.0  # even: complete

    def read(self, *, only_new: bool = True) -> np.ndarray | None:
        """The latest complete vector, or None (nothing written, or nothing new)."""
        view = self._view
        for _ in range(1000):
            sequence = view[0]
            if sequence % 2.0:
                continue
            if sequence == 0.0 or (only_new and sequence == self._seen):
                return None
            n = int(view[1])
            values = view[2 : 2 + n].copy()
            if view[0] == sequence:
                self._seen = sequence
                return values
        return None
