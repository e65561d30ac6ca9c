"""The interface of a follower robot, as the control loop and the object handling drive it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class RobotBody:
    """A follower's body in a PyBullet world: what the object handling, the judges, the
    camera's mirror of the world and the page need to know of the robot.

    Attributes:
        body_id: PyBullet body id, in the world's client.
        urdf: The robot's URDF (a mirror client loads the same model).
        joints: Movable joints in PyBullet's DoF order (what a mirror copies).
        hand_link: The link a grasped object is fixed to.
        finger_links: The two links that must both touch an object to grasp it.
        links: Links drawn on the page: the base (-1) then links 0 .. links - 2.
        base_links: The links that stand on the ground (its contacts with them are not
            table contacts).
    """

    body_id: int
    urdf: str
    joints: tuple[int, ...]
    hand_link: int
    finger_links: tuple[int, int]
    links: int
    base_links: tuple[int, ...] = (-1,)


class Follower(Protocol):
    """A robot whose tool point follows the safety layer.

    Each tick the loop gives it one command, then calls `step` once to advance the
    simulation by one control period.
    """

    @property
    def body(self) -> RobotBody | None:
        """Its body in the PyBullet world; None for a robot that has none (a point)."""
        ...

    @property
    def gripper_closed(self) -> bool:
        """The last gripper command (False for a robot without a gripper)."""
        ...

    def set_gripper(self, closed: bool) -> None:
        """Close or open the gripper (a robot without one ignores it)."""
        ...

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
