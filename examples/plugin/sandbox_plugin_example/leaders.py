"""The `circle` leader kind: a reference that goes around a horizontal circle.

A scene names it as

    leader:
      kind: circle
      start: [0.45, 0.0, 0.25]          # the tool point at t = 0 [m] (optional)
      options: {center: [0.45, 0.0, 0.25], radius: 0.1, period: 4.0, lead_in_s: 1.0}

The reference p_r(t) [m], world frame, with c = `center`, r = `radius`, T = `period`,
L = `lead_in_s`, ω = 2π / T and q0 = c + r (1, 0, 0) the circle's point on its +x side:

- 0 <= t < L, the lead-in: p_r = start + s(t / L) (q0 - start), s(u) = 3u² - 2u³ (it leaves
  `start` and reaches q0 at rest);
- t >= L, with τ = t - L: p_r = c + r (cos φ, sin φ, 0), counter-clockwise seen from above,
  φ = ω τ² / (2L) while τ < L (the angular speed rises linearly from 0 to ω), then
  φ = ω (τ - L/2). With L = 0 the reference is on the circle from t = 0, at full speed.

The gripper stays open (`gripper_closed` False) and its yaw is left as it is (`yaw` None).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from sandbox import ConfigError, LeaderSample
from sandbox_plugin_example._options import non_negative, point, positive, reject_unknown

#: The options `make_circle` reads.
OPTIONS = ("center", "radius", "period", "lead_in_s")


class CircleLeader:
    """A reference around a horizontal circle, after an eased lead-in from `start`.

    Args:
        center: (3,) the circle's centre [m]; the circle lies in the plane z = center[2].
        radius: The circle's radius [m], > 0.
        period: The time of one turn at full speed [s], > 0.
        start: (3,) where the reference is at t = 0 [m]; None: on the circle (q0).
        lead_in_s: The time to go from `start` to the circle, and again to come up to full
            angular speed [s], >= 0.
    """

    def __init__(
        self,
        center: np.ndarray,
        radius: float,
        period: float,
        start: np.ndarray | None = None,
        lead_in_s: float = 1.0,
    ) -> None:
        self.center = np.asarray(center, dtype=float).reshape(3)
        self.radius = float(radius)
        self.period = float(period)
        self.lead_in_s = float(lead_in_s)
        self.omega = 2.0 * math.pi / self.period  # full angular speed [rad/s]
        self.first = self.center + np.array([self.radius, 0.0, 0.0])  # q0 [m]
        self.start = self.first.copy() if start is None else np.asarray(start, float).reshape(3)

    def position(self, t: float) -> np.ndarray:
        """The reference at time t.

        Args:
            t: Time since the start of the run [s].

        Returns:
            (3,) p_r(t) [m], world frame.
        """
        lead = self.lead_in_s
        if t < lead:  # the lead-in, eased at both ends
            u = max(t, 0.0) / lead
            return self.start + (3.0 * u * u - 2.0 * u * u * u) * (self.first - self.start)
        tau = t - lead
        phi = self.omega * tau * tau / (2.0 * lead) if tau < lead else self.omega * (tau - lead / 2)
        return self.center + self.radius * np.array([math.cos(phi), math.sin(phi), 0.0])

    def sample(self, t: float) -> LeaderSample:
        """What the control loop reads every tick (it must return at once).

        Args:
            t: Loop time [s].

        Returns:
            The reference at t, never stale; the gripper open.
        """
        return LeaderSample(position=self.position(t), gripper_closed=False, stale=False, t=t)

    def close(self) -> None:
        """Nothing to release (a device leader would stop its I/O thread here)."""


def make_circle(options: Mapping[str, Any], start: np.ndarray) -> CircleLeader:
    """A reference around a horizontal circle (`center`, `radius` [m], `period` [s]).

    The entry point of the `circle` leader kind (group `sandbox.leaders`).

    Args:
        options: The scene's `leader.options`:
            `center` [x, y, z] [m], required: the circle's centre;
            `radius` [m] > 0, required;
            `period` [s] > 0, default 4: one turn at full speed;
            `lead_in_s` [s] >= 0, default 1: from `start` to the circle, then up to speed.
        start: (3,) the tool point at t = 0 [m] (the scene's `leader.start`, else the
            sandbox's default for the robot).

    Returns:
        The leader.

    Raises:
        ConfigError: An unknown option, or a value out of range (the message names it).
    """
    reject_unknown(options, OPTIONS)
    center = point(options, "center")
    radius = positive(options, "radius", "of metres", None)
    period = positive(options, "period", "of seconds", 4.0)
    lead_in_s = non_negative(options, "lead_in_s", "seconds", 1.0)
    first = np.asarray(start, dtype=float).reshape(-1)
    if first.shape != (3,) or not np.all(np.isfinite(first)):
        raise ConfigError(f"start must be a point [x, y, z] in metres, got {start!r}")
    return CircleLeader(center, radius, period, start=first, lead_in_s=lead_in_s)
