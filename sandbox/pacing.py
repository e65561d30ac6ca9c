"""Ticks paced to the wall clock: `serve`, and headless runs with a device leader.

A device streams samples in real time, so a run that reads one must tick in real time too:
tick k starts at (start + k period) on the wall clock. The wait sleeps until 100 us before
the deadline, then yields until it; a tick that starts more than one period late is counted,
and after a long stall (a suspended process) the schedule restarts instead of catching up.
"""

from __future__ import annotations

import time

from sandbox.errors import ConfigError

SPIN_S = 1e-4  # the last part of a wait, spent yielding instead of sleeping [s]
LONG_STALL_S = 0.1  # later than this, do not try to catch up [s]


class Pacer:
    """Waits for the deadline of each tick.

    Args:
        period: Tick period [s].

    Raises:
        ConfigError: When `period` is not positive.
    """

    def __init__(self, period: float) -> None:
        if not period > 0:
            raise ConfigError(f"Pacer: period must be > 0 [s], got {period}")
        self.period = period
        self.deadline: float | None = None  # perf_counter time of the next tick [s]
        self.late_ticks = 0

    def wait(self) -> float:
        """Sleep until the next tick is due; returns its start (`time.perf_counter`) [s]."""
        if self.deadline is None:
            self.deadline = time.perf_counter()
        delay = self.deadline - time.perf_counter()
        if delay > 2 * SPIN_S:
            time.sleep(delay - SPIN_S)
        while time.perf_counter() < self.deadline:
            time.sleep(0)
        start = time.perf_counter()
        if start - self.deadline > self.period:
            self.late_ticks += 1
            if start - self.deadline > LONG_STALL_S:
                self.deadline = start
        self.deadline += self.period
        return start
