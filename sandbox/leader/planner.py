"""A scripted operator that plans from where the balls are: `leader.kind: pick_and_place`.

For each move (a ball, and the ball to carry it over) it does what the paper's operator does
in Experiment 2 (Fig. 10): go above the ball, descend into it and hold the gripper against it
(under IA-ACBF its boundary shrinks after about a second), close, lift, carry it low over the
other ball (its boundary is crossed for under half a second, so it never shrinks: the proxy
goes over it) and put it down `PLACE_BEYOND` past it, on the line from the ball through it,
open, lift. It grasps each ball at its centre and puts it down as low, as a person at a
device would, who does not know where the hand's edges are: the safety layer's physical
barriers keep the hand off the other balls and the table. Like a person, it turns the hand
before a grasp so that the fingers open away from the other balls (`grasp_yaw`), and keeps
that yaw until the ball is put down. The path is planned from the objects' positions in the
scene as loaded, so a layout moved by `--set` or a sweep's jitter gets an operator that aims
at it, as a person looking at the table would.

`plan` gives the waypoints and gripper events a `ScriptedLeader` follows; the times are
rounded to 1 ms and the points to 0.1 mm, as a scene file writes them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Tool-point heights and timing of the operator.
TRAVEL_Z = 0.15  # [m] height of the moves between balls
PASS_ABOVE = 0.01  # [m] the carried ball passes this far above the top of the ball it crosses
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

#: How the operator turns the hand: the open fingers reach `FINGER_REACH` from the tool
#: point along their opening line, which for yaw psi is (sin psi, -cos psi) (the Panda's:
#: world y at yaw 0); the yaw is kept while that line keeps `KEEP_CLEARANCE` from every
#: other ball, else turned to the best of `YAW_CANDIDATES` in [-90, 90) degrees.
FINGER_REACH = 0.075  # [m]
KEEP_CLEARANCE = 0.03  # [m]
YAW_CANDIDATES = 36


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
        waypoints: [{t [s], p [m]}, with yaw_deg [deg] where the hand turns] as in a
            scene file.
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


def finger_clearance(x: float, y: float, yaw: float, others: Sequence[Ball]) -> float:
    """The smallest distance from the open fingers' line at (x, y), turned by `yaw` [rad],
    to the surface of one of `others` [m] (inf: none)."""
    ux, uy = math.sin(yaw), -math.cos(yaw)
    clearance = math.inf
    for other in others:
        rx, ry = other.x - x, other.y - y
        t = min(max(rx * ux + ry * uy, -FINGER_REACH), FINGER_REACH)
        clearance = min(clearance, math.hypot(rx - t * ux, ry - t * uy) - other.radius)
    return clearance


def grasp_yaw(ball: Ball, others: Sequence[Ball], current: float) -> float:
    """The yaw [rad] the operator grasps `ball` with: `current` while the open fingers keep
    `KEEP_CLEARANCE` from every other ball there, else the candidate that keeps them
    farthest (the smallest turn of equals)."""
    if finger_clearance(ball.x, ball.y, current, others) >= KEEP_CLEARANCE:
        return current
    candidates = [math.pi * (k / YAW_CANDIDATES - 0.5) for k in range(YAW_CANDIDATES)]
    return max(
        candidates,
        key=lambda yaw: (
            round(finger_clearance(ball.x, ball.y, yaw, others), 6),
            -abs(yaw - current),
        ),
    )


def plan(
    balls: Sequence[Ball],
    moves: Sequence[tuple[str, str]],
    start: Sequence[float] = START,
    yaw: float = 0.0,
) -> Plan:
    """The operator's script for a layout (module docstring).

    Args:
        balls: The balls, by name.
        moves: (ball, over) pairs: carry `ball` over `over`, in order.
        start: (3,) the tool point at t = 0 [m].
        yaw: The gripper's yaw at t = 0 [rad].

    Returns:
        Its waypoints, gripper events and duration.
    """
    by_name = {b.name: b for b in balls}  # where each ball is as the moves go on
    points: list = [{"t": 0.0, "p": [float(x) for x in start], "yaw_deg": math.degrees(yaw)}]
    gripper: list = []
    t = 0.0
    for ball_name, over_name in moves:
        ball, over = by_name[ball_name], by_name[over_name]
        others = [b for name, b in by_name.items() if name != ball_name]
        z_grasp = ball.radius
        yaw = grasp_yaw(ball, others, yaw)
        t = _go(points, t, (ball.x, ball.y, TRAVEL_Z), TRAVEL_SPEED)
        points[-1]["yaw_deg"] = round(math.degrees(yaw), 3)  # turned on the way there
        t = _go(points, t, (ball.x, ball.y, z_grasp), (TRAVEL_Z - z_grasp) / DESCEND_S)
        t = _add(points, t + HOLD_S)
        gripper.append({"t": round(t, 3), "action": "close"})
        t = _add(points, t + CLOSE_S)
        t = _go(points, t, (ball.x, ball.y, TRAVEL_Z), (TRAVEL_Z - z_grasp) / LIFT_S)
        a, b = np.array([ball.x, ball.y]), np.array([over.x, over.y])
        direction = (b - a) / np.linalg.norm(b - a)
        z_pass = 2.0 * over.radius + ball.radius + PASS_ABOVE  # held at its centre
        lead_in = b - LEAD_IN * direction
        t = _go(points, t, (*lead_in, z_pass), TRAVEL_SPEED)
        target = place_point(ball, over)
        t = _go(points, t, (*target, z_pass), PASS_SPEED)
        # the held ball hangs z_grasp - radius below the tool point; it is set down 2 mm high
        t = _go(points, t, (*target, z_grasp + 0.002), TRAVEL_SPEED / 2)
        t = _add(points, t + SETTLE_S)
        gripper.append({"t": round(t, 3), "action": "open"})
        t = _add(points, t + OPEN_S)
        t = _go(points, t, (*target, TRAVEL_Z), TRAVEL_SPEED)
        by_name[ball_name] = Ball(ball.name, float(target[0]), float(target[1]), ball.radius)
    t = _add(points, t + 1.0)
    return Plan(points, gripper, round(t + 0.5, 1))
