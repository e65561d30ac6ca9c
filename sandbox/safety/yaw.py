"""The gripper's yaw on the proxy: the same second-order dynamics and nominal PD as its position.

The proxy carries the yaw psi of the gripper about world z [rad] besides its position. Its
reference psi_r comes from the leader (a sample's `yaw`), held while the leader says nothing;
its input follows eq. (10) on the angle, with the position's gains and the reference's
filtered finite differences:

    u_psi = m_p a_r + D_p (w_r - w) + K_p (psi_r - psi),   w <- w + dt u_psi / m_p,
    psi <- psi + dt w,

so the yaw has the time constants of the position (m_p is read as the inertia about z,
[kg m^2]), its rate clipped to `MAX_RATE`. At rest on its reference it costs a comparison a tick. A tick proposes the next
yaw (`propose`), the physical barriers judge the turn (`physical.YAW_GUARD`), and `commit`
takes it or stops the turn; the adaptive boundaries never see the yaw.
"""

from __future__ import annotations

import math

#: [rad/s] the yaw's rate is clipped to this, below the Panda's joint 7 limit (2.61 rad/s):
#: a jump of the reference turns the hand no faster than the arm can, and the turning
#: spheres move no faster than 0.4 m/s.
MAX_RATE = 2.5


class YawProxy:
    """The proxy's yaw and its reference filter, on plain floats.

    Args:
        yaw: Initial yaw, at rest [rad].
        dt: Tick [s].
    """

    def __init__(self, yaw: float, dt: float) -> None:
        self.dt = dt
        self.configure(mass=1.0, stiffness=0.0, damping=0.0, filter_gain=1.0, feedforward=False)
        self.reset(yaw)

    def configure(
        self,
        *,
        mass: float,
        stiffness: float,
        damping: float,
        filter_gain: float,
        feedforward: bool,
    ) -> None:
        """The position's parameters: m_p [kg], K_p [N/m], D_p [N s/m], the reference
        filter's gain per tick [-], and whether the reference acceleration is fed forward."""
        self._mass, self._kp, self._kd = mass, stiffness, damping
        self._gain, self._feedforward = filter_gain, feedforward

    def reset(self, yaw: float) -> None:
        """At rest at `yaw` [rad], with it as the reference."""
        self.yaw = self.reference = float(yaw)
        self.rate = 0.0  # [rad/s]
        self._previous: float | None = None
        self._w_r = self._a_r = 0.0
        self._next: tuple[float, float] | None = None  # (yaw, rate) proposed

    def propose(self, reference: float | None) -> float:
        """The yaw of the next tick towards `reference` [rad] (None: the held one), for
        `commit` to take or refuse."""
        if reference is not None and math.isfinite(reference):
            self.reference = reference
        psi_r = self.reference
        if psi_r == self.yaw and self.rate == 0.0 and self._w_r == 0.0 and self._a_r == 0.0:
            self._previous = psi_r
            self._next = None
            return self.yaw  # at rest on the reference
        dt, g = self.dt, self._gain
        w_r, a_r = self._w_r, self._a_r
        if self._previous is not None:  # filtered finite differences, as the position's
            w_r = self._w_r + g * ((psi_r - self._previous) / dt - self._w_r)
            a_r = a_r + g * ((w_r - self._w_r) / dt - a_r)
        self._previous = psi_r
        self._w_r, self._a_r = w_r, a_r
        feedforward = self._mass * a_r if self._feedforward else 0.0
        u = feedforward + self._kd * (w_r - self.rate) + self._kp * (psi_r - self.yaw)
        rate = self.rate + dt * u / self._mass
        rate = min(max(rate, -MAX_RATE), MAX_RATE)
        self._next = (self.yaw + dt * rate, rate)
        return self._next[0]

    def commit(self, blocked: bool = False) -> float:
        """Take the proposed yaw, or with `blocked` stop the turn where it is (the physical
        barriers refused it). Returns the yaw [rad]."""
        if self._next is None:
            return self.yaw
        if blocked:
            self.rate = 0.0
        else:
            self.yaw, self.rate = self._next
        self._next = None
        psi_r = self.reference
        if (
            abs(psi_r - self.yaw) < 1e-9
            and abs(self.rate) < 1e-9
            and abs(self._w_r) < 1e-9
            and abs(self._a_r) < 1e-9
        ):  # settled: at rest on the reference from now on
            self.yaw, self.rate, self._w_r, self._a_r = psi_r, 0.0, 0.0, 0.0
        return self.yaw
