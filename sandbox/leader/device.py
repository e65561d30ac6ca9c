"""What every hardware leader shares: an I/O thread, a latest-value buffer, staleness, faults.

The control loop calls `sample(t)` every tick; it reads one attribute the I/O thread last
wrote (a tuple, replaced whole, so a reader never sees half an update) and returns at once.
The I/O thread connects, reads the device, writes the latest feedback force and, when the
device fails, counts the disconnect and keeps trying to reconnect: nothing a device does can
stall or crash the loop.

Device to world: `world = offset + scale * device` (`docs/devices.md`); forces go back on
the same axes (the mapping has no rotation), their size set by the scene's `feedback_scale`.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Sequence

import numpy as np

from sandbox.errors import ConfigError, SandboxError
from sandbox.leader.base import LeaderSample

RETRY_S = 0.2  # wait between two reconnection attempts [s]


class DeviceError(SandboxError):
    """A leader device that cannot be opened when the run starts (a user can act on it)."""


class DeviceLeader(ABC):
    """Base of the leaders backed by a device on an I/O thread.

    Subclasses implement `_connect`, `_poll` (one blocking read, at most a few ms, calling
    `_publish` for every valid sample), `_write_force` and `_disconnect`. `_connect` and
    `_poll` raise `OSError` (or a subclass's error) when the device fails.

    Args:
        start: (3,) world reference held until the first sample arrives [m].
        scale: World metres per device metre.
        offset: (3,) world point of the device origin [m].
        timeout_s: No valid sample for this long makes the leader stale [s].
        yaw_offset: Added to the device's own yaw about z (a serial line's optional field,
            a Haption's orientation) to give the gripper's yaw [rad]: the scene's.
        name: What the device is, for messages and the I/O thread, e.g. `serial port COM3`.
        hint: How to fix a device that does not open, ending the `DeviceError` message.

    Raises:
        ConfigError: When `scale` or `timeout_s` is not positive or `offset` is not 3 numbers.
    """

    #: Counters every device reports, zero until they happen.
    FAULTS: tuple[str, ...] = ("disconnects", "reconnects")

    def __init__(
        self,
        *,
        start: Sequence[float],
        scale: float,
        offset: Sequence[float],
        timeout_s: float,
        name: str,
        hint: str,
        yaw_offset: float = 0.0,
    ) -> None:
        if not scale > 0:
            raise ConfigError(f"{name}: scale must be > 0 (world m per device m), got {scale}")
        if not timeout_s > 0:
            raise ConfigError(f"{name}: timeout_s must be > 0 [s], got {timeout_s}")
        offset_m = np.array(offset, dtype=float)
        if offset_m.shape != (3,):
            raise ConfigError(f"{name}: offset must be 3 numbers [m], got {offset_m.tolist()}")
        self.scale, self.offset = float(scale), offset_m
        self.timeout_s = float(timeout_s)
        self.yaw_offset = float(yaw_offset)  # the scene's gripper yaw a device's is added to
        self.name, self.hint = name, hint
        self._held = LeaderSample(position=np.array(start, dtype=float), stale=True)
        # (world position tuple, gripper closed, monotonic arrival [s], yaw [rad] or None) or
        # None: no sample yet
        self._latest: tuple[tuple[float, float, float], bool, float, float | None] | None = None
        self._force: tuple[int, tuple[float, float, float]] | None = None  # (tick, force [N])
        self._force_tick = 0
        self._counts: Counter[str] = Counter({name: 0 for name in self.FAULTS})
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        """Connect once in the caller's thread, then hand the device to the I/O thread.

        Raises:
            DeviceError: The device cannot be opened now (wrong path, not plugged in).
        """
        try:
            self._connect()
        except OSError as e:
            raise DeviceError(f"{self.name}: cannot open it ({e}); {self.hint}") from e
        self._thread.start()

    # --- the loop side: never blocks ------------------------------------------------------

    def sample(self, t: float) -> LeaderSample:
        """The latest valid sample; stale (and held) after `timeout_s` without one."""
        latest = self._latest
        if latest is None:
            return self._held
        position, closed, arrived, yaw = latest
        age = time.monotonic() - arrived
        return LeaderSample(
            position=np.array(position),
            gripper_closed=closed,
            stale=age > self.timeout_s,
            t=t - age,
            yaw=yaw,
        )

    def send_force(self, force: np.ndarray) -> None:
        """Hand the feedback force [N] (world axes) to the I/O thread; latest value wins."""
        self._force_tick += 1
        self._force = (self._force_tick, (float(force[0]), float(force[1]), float(force[2])))

    def faults(self) -> dict[str, int]:
        """Fault counters by name (a copy)."""
        return dict(self._counts)

    def close(self) -> None:
        """Stop the I/O thread and release the device (idempotent)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._disconnect()

    # --- the I/O thread ---------------------------------------------------------------------

    def _publish(
        self, device: Sequence[float], gripper_closed: bool, yaw: float | None = None
    ) -> None:
        """Store one valid device sample (device frame [m]; the device's yaw about its z
        [rad], None: it gives none) as the latest, in world frame (the yaw added to the
        scene's gripper yaw)."""
        s, o = self.scale, self.offset
        world = (o[0] + s * device[0], o[1] + s * device[1], o[2] + s * device[2])
        turned = None if yaw is None else self.yaw_offset + yaw
        self._latest = (world, gripper_closed, time.monotonic(), turned)

    def _count(self, name: str, n: int = 1) -> None:
        self._counts[name] += n

    def _run(self) -> None:
        connected, sent_tick = True, 0
        while not self._stop.is_set():
            if not connected:
                try:
                    self._connect()
                except OSError:
                    self._stop.wait(RETRY_S)
                    continue
                connected = True
                self._count("reconnects")
            try:
                self._poll()
                force = self._force
                if force is not None and force[0] != sent_tick:
                    sent_tick = force[0]
                    self._write_force(force[1])
            except OSError:
                self._count("disconnects")
                self._disconnect()
                connected = False

    @abstractmethod
    def _connect(self) -> None:
        """Open the device; raise `OSError` if it is not there."""

    @abstractmethod
    def _poll(self) -> None:
        """Read what the device sent (waiting a few ms at most); `_publish` valid samples."""

    @abstractmethod
    def _write_force(self, force: tuple[float, float, float]) -> None:
        """Send one feedback force [N] in the device frame."""

    @abstractmethod
    def _disconnect(self) -> None:
        """Close the device if open (idempotent)."""
