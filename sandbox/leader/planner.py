"""A scripted operator that plans from where the balls are: `leader.kind: pick_and_place`.

For each move (a ball, and the ball to carry it over) it does what the paper's operator does
in Experiment 2 (Fig. 10): go above the ball, descend into it and hold the gripper against it
(under IA-ACBF its boundary shrinks after about a second), close, lift, carry it low over the
other ball (its boundary is crossed for under half a second, so it never shrinks: the proxy
goes over it) and put it down `PLACE_BEYOND` past it, on the line from the ball through it,
open, lift. The grasp and the put-down go no lower than keeps the open hand `HAND_CLEARANCE`
above every other ball (`grasp_height`): a person watching the hand does not push it into the
neighbouring ball. The path is planned from the objects' positions in the scene as loaded, so a
layout moved by `--set` or a sweep's jitter gets an operator that aims at it, as a person
looking at the table would.

`plan` gives the waypoints and gripper events a `ScriptedLeader` follows; the times are
rounded to 1 ms and the points to 0.1 mm, as a scene file writes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Tool-point heights and timing of the operator.
TRAVEL_Z = 0.15  # [m] height of the moves between balls
PASS_ABOVE = 0.04  # [m] the carry passes this far above the centre of the ball it crosses
LEAD_IN = 0.09  # [m] the carry starts its low pass this far before that ball (horizontally)
PLACE_BEYOND = 0.11  # [m] the ball is put down this far beyond the crossed ball
TRAVEL_SPEED = 0.15  # [m/s] moves between balls
PASS_SPEED = 0.3  # [m/s] the low pass over a ball
DESCEND_S = 0.6  # [s] from travel height into the ball
HOLD_S = 2.6  # [s] holding against the ball before closing (IA-ACBF shrinks it meanwhile)
CLOSE_S = 0.6  # [s] the fingers closing
LIFT_S = 0.8  # [s]
SETTLE_S = 0.4  # [s] after putting down, before opening
OPEN_S = 0.5  # [s] the fingers opening
START = (0.45, 0.0, 0.25)  # [m] the tool point at t = 0 unless the scene gives a waypoint

#: The hand the operator keeps clear of the other balls: the Panda hand's collision box about
#: the tool point (gripper pointing down, fingers along world y), measured in PyBullet.
HAND_HALF_X = 0.036  # [m]
HAND_HALF_Y = 0.105  # [m]
HAND_ABOVE_TOOL = 0.038  # [m] the hand's underside above the tool point
HAND_CLEARANCE = 0.003  # [m]


@dataclass(frozen=True)
class Ball:
    """A ball on the table as the operator sees it: centre (x, y) [m] and radius [m]."""

    name: str
    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class Plan:
    """The operator's script.

    Attributes:
        waypoints: [{t [s], p [m]}] as in a scene file.
        gripper: [{t [s], action}] as in a scene file.
        duration_s: When the script is done (a second after its last move) [s].
    """

    waypoints: list[dict]
    gripper: list[dict]
    duration_s: float


def _go(points: list, t: float, p: Sequence[float], speed: float) -> float:
    """Append a waypoint reached at `speed` from the last one; returns its time."""
    t += max(float(np.linalg.norm(np.subtract(p, points[-1]["p"]))) / speed, 0.05)
    points.append({"t": round(t, 3), "p": [round(float(x), 4) for x in p]})
    return t


def _add(points: list, t: float) -> float:
    points.append({"t": round(t, 3), "p": list(points[-1]["p"])})
    return t


def place_point(ball: Ball, over: Ball) -> np.ndarray:
    """(2,) where a move puts `ball` down: `PLACE_BEYOND` past `over`, on the line from
    `ball` through `over` [m]."""
    a, b = np.array([ball.x, ball.y]), np.array([over.x, over.y])
    direction = (b - a) / np.linalg.norm(b - a)
    return b + PLACE_BEYOND * direction


def grasp_height(x: float, y: float, z: float, others: Sequence[Ball]) -> float:
    """The tool-point height for a grasp or put-down at (x, y): `z`, or higher where the open
    hand over (x, y) would come closer than `HAND_CLEARANCE` to one of `others` [m].

    The hand is the box `HAND_HALF_X` x `HAND_HALF_Y` about the tool point, its underside
    `HAND_ABOVE_TOOL` above it; a ball (resting on the table, centre at its radius) reaches
    up to `radius + sqrt(radius^2 - d^2)` at horizontal distance d from its centre.
    """
    for other in others:
        dx = max(abs(other.x - x) - HAND_HALF_X, 0.0)
        dy = max(abs(other.y - y) - HAND_HALF_Y, 0.0)
        d2 = dx * dx + dy * dy
        if d2 < other.radius**2:
            top = other.radius + (other.radius**2 - d2) ** 0.5
            z = max(z, top + HAND_CLEARANCE - HAND_ABOVE_TOOL)
    return z


def plan(
    balls: Sequence[Ball], moves: Sequence[tuple[str, str]], start: Sequence[float] = START
) -> Plan:
    """The operator's script for a layout (module docstring).

    Args:
        balls: The balls, by name.
        moves: (ball, over) pairs: carry `ball` over `over`, in order.
        start: (3,) the tool point at t = 0 [m].

    Returns:
        Its waypoints, gripper events and duration.
    """
    by_name = {b.name: b for b in balls}  # where each ball is as the moves go on
    points: list = [{"t": 0.0, "p": [float(x) for x in start]}]
    gripper: list = []
    t = 0.0
    for ball_name, over_name in moves:
        ball, over = by_name[ball_name], by_name[over_name]
        others = [b for name, b in by_name.items() if name != ball_name]
        z_grasp = grasp_height(ball.x, ball.y, ball.radius, others)
        t = _go(points, t, (ball.x, ball.y, TRAVEL_Z), TRAVEL_SPEED)
        t = _go(points, t, (ball.x, ball.y, z_grasp), (TRAVEL_Z - z_grasp) / DESCEND_S)
        t = _add(points, t + HOLD_S)
        gripper.append({"t": round(t, 3), "action": "close"})
        t = _add(points, t + CLOSE_S)
        t = _go(points, t, (ball.x, ball.y, TRAVEL_Z), (TRAVEL_Z - z_grasp) / LIFT_S)
        a, b = np.array([ball.x, ball.y]), np.array([over.x, over.y])
        direction = (b - a) / np.linalg.norm(b - a)
        z_pass = over.radius + PASS_ABOVE
        lead_in = b - LEAD_IN * direction
        t = _go(points, t, (*lead_in, z_pass), TRAVEL_SPEED)
        target = place_point(ball, over)
        t = _go(points, t, (*target, z_pass), PASS_SPEED)
        # the held ball hangs z_grasp - radius below the tool point; it is set down 2 mm high
        z_place = grasp_height(float(target[0]), float(target[1]), z_grasp + 0.002, others)
        t = _go(points, t, (*target, z_place), TRAVEL_SPEED / 2)
        t = _add(points, t + SETTLE_S)
        gripper.append({"t": round(t, 3), "action": "open"})
        t = _add(points, t + OPEN_S)
        t = _go(points, t, (*target, TRAVEL_Z), TRAVEL_SPEED)
        by_name[ball_name] = Ball(ball.name, float(target[0]), float(target[1]), ball.radius)
    t = _add(points, t + 1.0)
    return Plan(points, gripper, round(t + 0.5, 1))
