"""Ticks paced to the wall clock: `serve`, and headless runs with a device leader.

A device streams samples in real time, so a run that reads one must tick in real time too:
tick k starts at (start + k period) on the wall clock. The wait sleeps until 100 us before
the deadline, then yields until it; a tick that starts more than one period late is counted,
and after a long stall (a suspended process) the schedule restarts instead of catching up.

`serve` keeps a core for its loop where there are two or more (`loop_cpus`): the loop process
pins itself to the last CPU it may use, and the viewer, the camera process (and the browser
`bench serve` starts) to the others; each pins itself (`pin`), and processes spawned after
learn the loop's CPU from `OFF_LOOP_ENV`. No privilege is needed. The scheduler still puts
other programs on the loop's core; pin a browser with `taskset -c 0 chromium` to keep it off.
"""

from __future__ import annotations

import contextlib
import os
import time

from sandbox.errors import ConfigError

SPIN_S = 1e-4  # the last part of a wait, spent yielding instead of sleeping [s]
OFF_LOOP_ENV = "SANDBOX_OFF_LOOP_CPUS"  # the CPUs a process started by the loop keeps to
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


def loop_cpus() -> tuple[int, frozenset[int]] | None:
    """(the loop's CPU, the other CPUs) of the CPUs this process may run on; None with
    fewer than two, or where the OS has no affinity (then nothing is pinned)."""
    getter = getattr(os, "sched_getaffinity", None)
    if getter is None:
        return None
    cpus = getter(0)
    if len(cpus) < 2:
        return None
    loop = max(cpus)
    return loop, frozenset(cpus - {loop})


def pin(cpus: frozenset[int] | set[int]) -> None:
    """Keep the calling thread, and the threads and processes it starts after, to `cpus`
    (a no-op where the OS does not allow it)."""
    with contextlib.suppress(AttributeError, OSError, ValueError):
        os.sched_setaffinity(0, cpus)


def pin_off_loop() -> None:
    """In a process the loop started: keep off the loop's core (`OFF_LOOP_ENV`), if set."""
    value = os.environ.get(OFF_LOOP_ENV, "")
    cpus = {int(c) for c in value.split(",") if c.strip().isdigit()}
    if cpus:
        pin(cpus)
