"""PyBullet without its console chatter.

pybullet prints its build time on stderr when imported and `argv[0]=` on stdout when a
client connects; a command line should print one clean message. Import pybullet from here
(`from sandbox.sim.bullet import pybullet, connect`) before anything else imports it.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def _silenced() -> Iterator[None]:
    """Send the process's stdout and stderr file descriptors to /dev/null for a moment."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


with _silenced():
    import pybullet
    from pybullet_utils.bullet_client import BulletClient


def connect() -> BulletClient:
    """A new PyBullet client in DIRECT mode (no window, no server)."""
    with _silenced():
        return BulletClient(connection_mode=pybullet.DIRECT)


__all__ = ["BulletClient", "connect", "pybullet"]
