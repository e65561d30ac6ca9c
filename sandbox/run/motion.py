"""Moving obstacles: objects moved by a path or by a hand rather than by the physics.

An object with `waypoints` in the scene follows them (`ObjectPath`); in `serve`, an object
dragged by its own gizmo follows the drag (`DragPath`: the gizmo's pose smoothed by a
critically damped second-order filter, its speed capped at `DRAG_SPEED_MAX`). Either way the
object's body is put where the path says on every tick (a kinematic body: PyBullet's
`resetBasePositionAndOrientation` with its velocity) and its boundary gets the centre's
velocity and acceleration as the barrier reads them (`sandbox.safety.barrier`): with the
centre at c_j on tick j,

    c_dot_k = (c_k - c_{k-1}) / dt,    c_ddot_k = (c_{k+1} - 2 c_k + c_{k-1}) / dt^2,

so the barrier's picture of the previous centre (c_k - dt c_dot) and its prediction of the
next one (c_k + dt (c_dot + dt c_ddot)) are both exact for a path known a tick ahead. A drag
is known a tick ahead only until the next gizmo pose arrives; the filter makes what a new pose
changes in the next tick's centre second order in dt (a few micrometres).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sandbox.leader.scripted import interpolate
from sandbox.scene import ObjectSpec

#: Largest speed of a dragged object [m/s]; the barrier is tested up to this speed.
DRAG_SPEED_MAX = 0.3
#: Natural frequency of the drag filter [rad/s]: a released gizmo is reached in ~0.3 s.
DRAG_OMEGA = 15.0

Vec3 = tuple[float, float, float]


class ObjectPath:
    """A centre's path, piecewise-linear in time, held before the first and after the last
    point.

    Args:
        times: (k,) strictly increasing times [s].
        points: (k, 3) centres [m].
        dt: Control period [s]; `at(j)` is the centre at t = j dt.
    """

    def __init__(
        self, times: Sequence[float], points: Sequence[Sequence[float]], dt: float
    ) -> None:
        self._t = [float(t) for t in times]
        self._p = [(float(x), float(y), float(z)) for x, y, z in points]
        self.dt = dt
        self.end = round(self._t[-1] / dt) + 2  # ticks after which the centre stays put

    @classmethod
    def of(cls, spec: ObjectSpec, dt: float) -> ObjectPath:
        times, points = spec.path
        return cls(times.tolist(), points.tolist(), dt)

    def at(self, j: int) -> Vec3:
        """The centre on tick j [m]."""
        return interpolate(self._t, self._p, j * self.dt)


class DragPath:
    """A dragged object's centre: the latest gizmo pose (`target`) through a critically
    damped second-order filter, speed capped at `DRAG_SPEED_MAX`.

    Args:
        start: (3,) the centre when the drag begins [m].
        dt: Control period [s].
    """

    def __init__(self, start: Sequence[float], dt: float) -> None:
        self.dt = dt
        self.target: Vec3 = (float(start[0]), float(start[1]), float(start[2]))
        self._c, self._v = self.target, (0.0, 0.0, 0.0)
        self._next = self._advance(self._c, self._v)

    def step(self) -> tuple[Vec3, Vec3]:
        """Advance one tick: (the new centre, the one after it if the target holds) [m]."""
        self._c, self._v = self._next
        self._next = self._advance(self._c, self._v)
        return self._c, self._next[0]

    @property
    def resting(self) -> bool:
        """At its target and still (to a micrometre and a micrometre per second)."""
        (cx, cy, cz), (tx, ty, tz), (vx, vy, vz) = self._c, self.target, self._v
        return (
            max(abs(cx - tx), abs(cy - ty), abs(cz - tz)) < 1e-6
            and max(abs(vx), abs(vy), abs(vz)) < 1e-6
        )

    def _advance(self, c: Vec3, v: Vec3) -> tuple[Vec3, Vec3]:
        """One semi-implicit Euler step of c'' = w^2 (target - c) - 2 w c'."""
        dt, w, (tx, ty, tz) = self.dt, DRAG_OMEGA, self.target
        k, d = w * w, 2.0 * w
        vx = v[0] + dt * (k * (tx - c[0]) - d * v[0])
        vy = v[1] + dt * (k * (ty - c[1]) - d * v[1])
        vz = v[2] + dt * (k * (tz - c[2]) - d * v[2])
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > DRAG_SPEED_MAX:
            s = DRAG_SPEED_MAX / speed
            vx, vy, vz = vx * s, vy * s, vz * s
        return (c[0] + dt * vx, c[1] + dt * vy, c[2] + dt * vz), (vx, vy, vz)


def finite_differences(previous: Vec3, now: Vec3, after: Vec3, dt: float) -> tuple[Vec3, Vec3]:
    """(c_dot, c_ddot) on a tick from the centres before, on and after it (module docstring)."""
    inv, inv2 = 1.0 / dt, 1.0 / (dt * dt)
    return (
        ((now[0] - previous[0]) * inv, (now[1] - previous[1]) * inv, (now[2] - previous[2]) * inv),
        (
            (after[0] - 2.0 * now[0] + previous[0]) * inv2,
            (after[1] - 2.0 * now[1] + previous[1]) * inv2,
            (after[2] - 2.0 * now[2] + previous[2]) * inv2,
        ),
    )
