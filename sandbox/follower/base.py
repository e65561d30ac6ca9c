"""The interface of a follower robot, as the control loop drives it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np


class Follower(Protocol):
    """A robot whose tool point follows the safety layer.

    Each tick the loop gives it one command, then calls `step` once to advance the
    simulation by one control period.
    """

    def reset(self, tool_point: np.ndarray) -> None:
        """Put the robot at rest with its tool point at `tool_point` (3,) [m]."""
        ...

    def command(self, p_target: Sequence[float], v_target: Sequence[float]) -> None:
        """Track a tool-point target (the proxy framework): (3,) [m], (3,) [m/s]; the loop
        passes tuples of floats."""
        ...

    def command_acceleration(self, a_tool: np.ndarray) -> None:
        """Drive the tool point with a desired acceleration (3,) [m/s^2] through the nominal
        model (the direct framework)."""
        ...

    def step(self) -> None:
        """Advance one control period."""
        ...

    def tool_point(self) -> np.ndarray:
        """(3,) tool point p_f [m]."""
        ...

    def tool_velocity(self) -> np.ndarray:
        """(3,) tool-point velocity [m/s]."""
        ...
