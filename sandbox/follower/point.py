"""Point robots: the double integrator of the paper's Simulation 1, eqs. (22)-(23).

    x_ddot = u / m + f_ext,    m = m_bar + Delta m,    m_bar = 1 kg,

in the x-y plane (`point2d`: z stays 0), or in space (`point3d`: the tool point of the
paper's Simulations 2-3, which its figures describe). Every controller knows only the
nominal mass m_bar; the mass error and the disturbance f_ext = amplitude sin(omega t) (on x
and y) are the uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

NOMINAL_MASS = 1.0  # m_bar [kg]


class PointFollower:
    """Double integrator with mass error and a sinusoidal disturbance.

    In the proxy framework it tracks the proxy with a PD law on the nominal model,
    u = K_f (p_p - x) + D_f (v_p - x_dot); in the direct framework it is given the safe
    acceleration a and applies u = m_bar a.

    Args:
        dt: Control period [s].
        mass_error: Delta m [kg]; the true mass is 1 + mass_error.
        amplitude: Disturbance amplitude; eq. (22) adds f_ext to the acceleration [m/s^2].
        omega: Disturbance angular frequency [rad/s].
        stiffness: K_f [N/m]. A tracking controller is stiffer than the operator's
            coupling to the proxy: 2500 N/m is 50 rad/s on the nominal mass.
        damping: D_f [N s/m]; 100 is critical damping on the nominal mass.
        substeps: Integration substeps per control period (the plant is simulated finer
            than it is controlled; the input is held).
        planar: In the x-y plane (z held at 0); False: in space.
    """

    def __init__(
        self,
        *,
        dt: float,
        mass_error: float = 0.0,
        amplitude: float = 0.0,
        omega: float = 1.0,
        stiffness: float = 2500.0,
        damping: float = 100.0,
        substeps: int = 4,
        planar: bool = True,
    ) -> None:
        self.dt = dt
        self.mass = NOMINAL_MASS + mass_error
        self.amplitude, self.omega = amplitude, omega
        self.stiffness, self.damping = stiffness, damping
        self.substeps = substeps
        self.planar = planar
        self.t = 0.0
        self._force = np.zeros(3)
        self.reset(np.zeros(3))

    body = None  # a point: no body in a world, nothing to grasp with
    gripper_closed = False

    def set_gripper(self, closed: bool) -> None:
        """No gripper: ignored."""

    def reset(self, tool_point: np.ndarray) -> None:
        self._p = np.array(tool_point, dtype=float)
        if self.planar:
            self._p[2] = 0.0
        self._v = np.zeros(3)
        self._force = np.zeros(3)
        self.t = 0.0

    def command(self, p_target: Sequence[float], v_target: Sequence[float]) -> None:
        self._force = self.stiffness * (np.asarray(p_target) - self._p) + self.damping * (
            np.asarray(v_target) - self._v
        )
        if self.planar:
            self._force[2] = 0.0

    def command_acceleration(self, a_tool: np.ndarray) -> None:
        self._force = NOMINAL_MASS * np.asarray(a_tool, dtype=float)
        if self.planar:
            self._force[2] = 0.0

    def disturbance(self, t: float) -> float:
        """f_ext(t) on each of x and y; eq. (22) adds it to the acceleration [m/s^2]."""
        return self.amplitude * math.sin(self.omega * t)

    def step(self) -> None:
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            f = self.disturbance(self.t)
            accel = self._force / self.mass + np.array([f, f, 0.0])
            self._v = self._v + h * accel
            self._p = self._p + h * self._v
            self.t += h

    def tool_point(self) -> np.ndarray:
        return self._p.copy()

    def tool_velocity(self) -> np.ndarray:
        return self._v.copy()
