"""A franky-sim server on a loopback address, started for a test and stopped after it.

franky-sim speaks libfranka's network protocol and runs the arm in MuJoCo at 1 kHz; it binds
the first free 127.x.y.z address and prints it, so concurrent servers never collide.
"""

from __future__ import annotations

import contextlib
import os
import queue
import subprocess
import sys
import threading
from collections.abc import Iterator

START_TIMEOUT_S = 60.0  # generous: the machine may be busy (it starts in about 1 s)


SERVER_NICENESS = -5  # ahead of the machine's other work, as a robot's controller is


def _ahead() -> None:
    """Run the server a little ahead of the rest where allowed: a real arm's 1 kHz clock
    never waits for this machine, and a franky-sim one that does slows the arm down."""
    with contextlib.suppress(OSError):
        os.nice(SERVER_NICENESS)


@contextlib.contextmanager
def franky_sim() -> Iterator[tuple[str, subprocess.Popen]]:
    """Yield (address, process) of a running franky-sim server; stop it on exit."""
    process = subprocess.Popen(
        [sys.executable, "-u", "-m", "franky_sim.run_server", "--simulator", "mujoco"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=_ahead,
    )
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.put(line)

    threading.Thread(target=read, daemon=True).start()
    try:
        address = None
        while address is None:
            line = lines.get(timeout=START_TIMEOUT_S)
            if "Connect to the server using" in line:
                address = line.split("'")[1]
        yield address, process
    finally:
        process.kill()
        process.wait(timeout=10)
