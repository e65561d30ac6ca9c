"""Types of the optional C extension `sandbox.safety._kernel` (`_kernel.c`).

The per-tick state and arithmetic of a `SafetyLayer` (layer.py is the reference). Vectors are
read as 1-D float64 buffers or as any sequence of numbers; results are tuples of floats.
"""

from collections.abc import Iterable
from typing import final

_Vec3 = tuple[float, float, float]

#: A tick's result, in StepResult's order: u_nominal, u_safe, position, velocity (3 each),
#: h_tilde, confidence, delta_h, interaction (n each), then the events e1, e2 (n), e3, e4,
#: rho, and qp_ok, solve_path.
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
]

@final
class Kernel:
    """A SafetyLayer's tick with len(radii) boundaries of initial radii r0 [m]: centres at
    the origin and at rest, all enabled, not configured yet."""

    def __new__(cls, radii: Iterable[float]) -> Kernel: ...
    @property
    def position(self) -> _Vec3:
        """(x, y, z) proxy position [m]."""
    @property
    def velocity(self) -> _Vec3:
        """(x, y, z) proxy velocity [m/s]."""
    @property
    def n(self) -> int:
        """Number of boundaries."""
    def configure(
        self,
        *,
        dt: float,
        proxy_mass: float,
        barrier_mass: float,
        stiffness: float,
        damping: float,
        reference_acceleration: bool,
        alpha1: float,
        alpha2: float,
        filter_gain: float,
        method: str,
        u_max: float | None,
        fast_path: bool,
        p_ref: float,
        h_ref: float,
        u_ref1: float,
        u_ref2: float,
        apf_gain: float,
        apf_influence: float,
    ) -> None:
        """Set the scalars of SafetyConfig (and the tick dt and the reference filter's gain).

        method: ia-acbf, cbf, apf or none; u_max: None for no box. Must be called before the
        first step.
        """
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
    def step(
        self, p_reference: Iterable[float], p_follower: Iterable[float] | None = None, /
    ) -> _StepTuple | None:
        """One tick of SafetyLayer.step; None when the filter needs OSQP or the braking
        fallback: read pending() and call finish()."""
    def pending(self) -> tuple[_Vec3, tuple[_Vec3, ...], tuple[float, ...]]:
        """The tick waiting for finish(): (u_nominal, A, b), the rows A u >= b of every
        boundary."""
    def finish(
        self, ux: float, uy: float, uz: float, solve_path: str, qp_ok: bool, /
    ) -> _StepTuple:
        """Complete the pending tick with the safe input u found in Python."""
