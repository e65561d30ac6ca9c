"""The one interface every leader source implements."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class LeaderSample:
    """The operator's command at one instant.

    Attributes:
        position: (3,) reference p_r in the world frame [m].
        gripper_closed: Gripper command.
        stale: True when the source has not produced a fresh sample for too long; the
            reference is then held.
    """

    position: np.ndarray
    gripper_closed: bool = False
    stale: bool = False


class Leader(Protocol):
    """A source of operator references, sampled by the control loop every tick.

    `sample` must return at once, whatever the device does (sample and hold).
    """

    def sample(self, t: float) -> LeaderSample:
        """The latest reference at simulated time t [s]."""
        ...
