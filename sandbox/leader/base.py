"""The one interface every leader source implements.

A leader is sampled by the control loop once per tick and must answer at once (sample and
hold: a stale or missing sample never stalls the loop). Sources that talk to hardware
(`serial`, `haption`) do their I/O on a thread of their own and keep the latest valid value
(`sandbox.leader.device`); the loop only ever reads that value.

Optional capabilities, each looked up once by the loop:

- `send_force(force)`: the device renders haptic feedback [N]; called at most once a tick,
  it only stores the value for the device's I/O thread.
- `faults()`: the source's fault counters (bad lines, sequence gaps, disconnects, ...).
- `close()`: release the device (stop the I/O thread, close the port).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np


class LeaderSample(NamedTuple):
    """The operator's command at one instant (immutable; a NamedTuple, built every tick,
    costs a quarter of a frozen dataclass).

    Attributes:
        position: (3,) reference p_r in the world frame [m]: an array or a tuple of floats.
        gripper_closed: Gripper command.
        stale: True when the source has not produced a fresh sample for too long; the
            reference is then held.
        t: When the source produced this value, on the clock of the `sample(t)` call [s]
            (earlier than that call for a device sample that arrived before the tick);
            None when the source cannot tell (e.g. no sample yet).
        yaw: The gripper's yaw about world z [rad]; None: keep the current one.
    """

    position: np.ndarray | tuple[float, float, float]
    gripper_closed: bool = False
    stale: bool = False
    t: float | None = None
    yaw: float | None = None


class Leader(Protocol):
    """A source of operator references, sampled by the control loop every tick.

    `sample` must return at once, whatever the device does (sample and hold).
    """

    def sample(self, t: float) -> LeaderSample:
        """The latest reference at loop time t [s]."""
        ...


def close_leader(leader: Leader) -> None:
    """Release a leader's device, if it has one (a no-op for scripted and gizmo leaders)."""
    close = getattr(leader, "close", None)
    if close is not None:
        close()


def leader_faults(leader: Leader) -> dict[str, int]:
    """A leader's fault counters by name (empty for sources that cannot fail)."""
    faults = getattr(leader, "faults", None)
    return dict(faults()) if faults is not None else {}


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float | None:
    """The turn about z [rad] of a rotation given as a quaternion (any norm): the yaw of
    its z-y-x Euler angles, in [-pi, pi]; None when it is not finite or is zero."""
    norm = qx * qx + qy * qy + qz * qz + qw * qw
    if not (math.isfinite(norm) and norm > 0.0):
        return None
    return math.atan2(2.0 * (qw * qz + qx * qy), norm - 2.0 * (qy * qy + qz * qz))
