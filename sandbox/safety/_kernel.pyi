"""Types of the optional C extension `sandbox.safety._kernel` (`_kernel.c`).

The per-tick state and arithmetic of a `SafetyLayer` (layer.py is the reference). Vectors are
read as 1-D float64 buffers or as any sequence of numbers; results are tuples of floats.
"""

from collections.abc import Iterable
from typing import final

_Vec3 = tuple[float, float, float]

#: A tick's result, in StepResult's order (kernel.RESULT_FIELDS): u_nominal, u_safe,
#: position, velocity (3 each), h_tilde, confidence, delta_h, interaction (n each), then the
#: events e1, e2 (n), e3, e4, rho, and qp_ok, solve_path, physical_margin (inf: no physical
#: row in force), physical_active, yaw_blocked.
_StepTuple = tuple[
    _Vec3,
    _Vec3,
    _Vec3,
    _Vec3,
    tuple[float, ...],
    tuple[float, ...],
    tuple[float, ...],
    tuple[bool, ...],
    bool,
    tuple[bool, ...],
    bool,
    bool,
    float,
    bool,
    str,
    float,
    bool,
    bool,
]

@final
class Kernel:
    """A SafetyLayer's tick with len(r0) boundaries of initial radii r0 [m] and the tick dt
    [s]: centres at the origin and at rest, all enabled, not configured yet; no collision
    spheres, no objects, no limits."""

    def __new__(cls, r0: Iterable[float], dt: float) -> Kernel: ...
    @property
    def position(self) -> _Vec3:
        """(x, y, z) proxy position [m]."""
    @property
    def velocity(self) -> _Vec3:
        """(x, y, z) proxy velocity [m/s]."""
    @property
    def n(self) -> int:
        """Number of boundaries."""
    def configure(self, **config: object) -> None:
        """Set the SafetyConfig values the tick uses, every name of kernel.CONFIG_FIELDS as
        a keyword (method, proxy_mass, physical_barriers, clearance, barrier_mass, ...;
        barrier_mass, u_max: None allowed). Must be called before the first step."""
    def set_params(
        self,
        growth_rate: Iterable[float],
        decay_rate: Iterable[float],
        learning_gain: Iterable[float],
        c1: Iterable[float],
        c2: Iterable[float],
        delta_h_min: Iterable[float],
        delta_h_max: Iterable[float],
        /,
    ) -> None:
        """The adaptation parameters of eqs. (18)-(21), n values each."""
    def set_centers(
        self,
        centers: Iterable[Iterable[float]],
        velocities: Iterable[Iterable[float]],
        accelerations: Iterable[Iterable[float]],
        /,
    ) -> None:
        """Boundary centres [m], velocities [m/s] and accelerations [m/s^2]: n 3-vectors each."""
    def set_enabled(self, flags: Iterable[object], /) -> None:
        """Which boundaries constrain the proxy: n truth values."""
    def set_state(self, position: Iterable[float], velocity: Iterable[float], /) -> None:
        """Overwrite the proxy's position [m] and velocity [m/s]."""
    def reset(self, position: Iterable[float], /) -> None:
        """Put the proxy at rest at position [m] and forget the reference history."""
    def intention(
        self,
    ) -> tuple[
        tuple[bool, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]
    ]:
        """The IntentionState: (growing, c0, t, confidence, delta_h), n values each."""
    def set_intention(
        self,
        growing: Iterable[float],
        c0: Iterable[float],
        t: Iterable[float],
        confidence: Iterable[float],
        delta_h: Iterable[float],
        /,
    ) -> None:
        """Overwrite the IntentionState, n values each."""
    def set_collision(self, spheres: Iterable[Iterable[float]], gap: Iterable[float], /) -> None:
        """The robot's collision spheres, 7 numbers each (physical.CollisionModel), and the
        finger pads' gap (3 numbers)."""
    def set_objects(self, shapes: Iterable[Iterable[float]], /) -> None:
        """The objects' shapes, (kind, sx, sy, sz) each (physical.Obstacle.kernel_shape);
        they start at the origin, at rest, enabled."""
    def set_object_centers(
        self,
        centers: Iterable[Iterable[float]],
        velocities: Iterable[Iterable[float]],
        accelerations: Iterable[Iterable[float]],
        /,
    ) -> None:
        """The objects' centres [m], velocities [m/s] and accelerations [m/s^2]."""
    def set_object_enabled(self, flags: Iterable[object], /) -> None:
        """Which objects are barriers: one truth value each."""
    def set_limits(
        self,
        table: float,
        low: Iterable[float],
        high: Iterable[float],
        reach_center: Iterable[float],
        reach_radius: float,
        /,
    ) -> None:
        """The table's height (-inf: none), the workspace box's corners and the reach sphere
        (radius inf: none) [m] (physical.Limits.kernel_limits)."""
    def set_hand(
        self, yaw_before: float, yaw: float, yaw_after: float, opening: float, rate: float, /
    ) -> None:
        """The yaw at the last tick, now and at the next [rad], the gripper's opening [m] and
        its rate [m/s]."""
    @property
    def object_centers(self) -> tuple[_Vec3, ...]:
        """The objects' centres [m]."""
    @property
    def awaiting_method(self) -> bool:
        """The pending tick waits for the caller's method's input (external)."""
    def step(
        self, p_reference: Iterable[float], p_follower: Iterable[float] | None = None, /
    ) -> _StepTuple | None:
        """One tick of SafetyLayer.step; None when the filter needs OSQP or the braking
        fallback, or the external method's input: read pending() and call finish()."""
    def pending(self) -> tuple[_Vec3, tuple[_Vec3, ...], tuple[float, ...]]:
        """The tick waiting for finish(): (target, A, b), the input to project and the rows
        A u >= b in force (the adaptive, then the physical); while awaiting_method, u_no and
        the adaptive rows in force."""
    def finish(
        self, ux: float, uy: float, uz: float, solve_path: str, qp_ok: bool, /
    ) -> _StepTuple | None:
        """Complete the pending tick with the input u found in Python: the method's (then
        projected on the physical rows), or the projection pending() asked for; None when
        the physical rows need the caller's solver again (pending())."""
