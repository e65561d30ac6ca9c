"""Scripted leader: a piecewise-linear trajectory in time (studies, tests)."""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import numpy as np

from sandbox.errors import ConfigError
from sandbox.leader.base import LeaderSample


class ScriptedLeader:
    """Piecewise-linear reference through waypoints, held before the first and after the last.

    Args:
        times: (k,) strictly increasing waypoint times [s].
        points: (k, 3) waypoints [m].
        gripper: (t [s], closed) events; the gripper holds the state of the last event
            at or before the sample time (open before the first).
        yaws: (k,) the gripper's yaw at the waypoints [rad], interpolated like the points;
            None: the samples say nothing of the yaw.

    Raises:
        ConfigError: When the points are not 3-D, times and points differ in number or are
            none, or the times do not strictly increase.
    """

    def __init__(
        self,
        times: np.ndarray | Sequence[float],
        points: np.ndarray | Sequence[Sequence[float]],
        gripper: Sequence[tuple[float, bool]] = (),
        yaws: np.ndarray | Sequence[float] | None = None,
    ) -> None:
        self.times = np.asarray(times, dtype=float).reshape(-1)
        points = np.asarray(points, dtype=float)
        if points.ndim not in (1, 2) or points.shape[-1:] != (3,):
            raise ConfigError(f"waypoints must be (k, 3) points [m], got shape {points.shape}")
        self.points = points.reshape(-1, 3)
        if len(self.times) == 0 or len(self.times) != len(self.points):
            raise ConfigError(
                f"a scripted leader needs as many times as waypoints, at least one; got "
                f"{len(self.times)} times and {len(self.points)} waypoints"
            )
        backwards = np.flatnonzero(np.diff(self.times) <= 0)
        if len(backwards):
            i = backwards[0]
            raise ConfigError(
                f"waypoint times must be strictly increasing, got {self.times[i + 1]} after "
                f"{self.times[i]} (waypoint {i + 1})"
            )
        self._gripper = sorted(gripper)
        self._t = self.times.tolist()
        self._p = [tuple(p) for p in self.points.tolist()]
        self._yaw: list[tuple[float, float, float]] | None = None
        if yaws is not None:
            yaws = np.asarray(yaws, dtype=float).reshape(-1)
            if len(yaws) != len(self.times) or not np.all(np.isfinite(yaws)):
                raise ConfigError(f"yaws must be {len(self.times)} finite angles [rad], got {yaws}")
            self._yaw = [(y, 0.0, 0.0) for y in yaws.tolist()]  # interpolated as points

    def position(self, t: float) -> np.ndarray:
        """(3,) reference at time t [m]."""
        return np.array(self.position_tuple(t))

    def position_tuple(self, t: float) -> tuple[float, float, float]:
        """The reference at time t as plain floats [m]."""
        return interpolate(self._t, self._p, t)

    def gripper_closed(self, t: float) -> bool:
        closed = False
        for t_event, state in self._gripper:
            if t_event > t:
                break
            closed = state
        return closed

    def yaw(self, t: float) -> float | None:
        """The gripper's yaw at time t [rad], None without yaws."""
        return None if self._yaw is None else interpolate(self._t, self._yaw, t)[0]

    def sample(self, t: float) -> LeaderSample:
        # a tuple of floats, as the loop reads it (an array would be built and read back)
        position = interpolate(self._t, self._p, t)
        return LeaderSample(position, self.gripper_closed(t), False, t, self.yaw(t))


def interpolate(
    times: Sequence[float], points: Sequence[tuple[float, float, float]], t: float
) -> tuple[float, float, float]:
    """The piecewise-linear path through `points` at `times` (strictly increasing) at time
    t, held before the first and after the last; plain floats, cheap enough for the tick."""
    if t <= times[0]:
        return points[0]
    if t >= times[-1]:
        return points[-1]
    i = bisect.bisect_right(times, t) - 1
    s = (t - times[i]) / (times[i + 1] - times[i])
    (ax, ay, az), (bx, by, bz) = points[i], points[i + 1]
    return ax + s * (bx - ax), ay + s * (by - ay), az + s * (bz - az)
