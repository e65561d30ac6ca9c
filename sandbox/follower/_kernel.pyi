"""Types of the optional C extension `sandbox.follower._kernel` (`_kernel.c`).

Transcriptions of `sandbox.follower.kernel.py_stable_pd` and `PyChain` on plain doubles;
vectors are read as any sequence of numbers (at most 16 joints).
"""

from collections.abc import Collection, Iterable
from typing import final

_Vec3 = tuple[float, float, float]
_Mat3 = tuple[float, float, float, float, float, float, float, float, float]  # row-major

def stable_pd(
    mass: Iterable[Iterable[float]],
    kp: Collection[float],
    kd: Iterable[float],
    q_target: Iterable[float],
    q: Iterable[float],
    qd_target: Iterable[float],
    qd: Iterable[float],
    bias: Iterable[float],
    limit: Iterable[float],
    dt: float,
    /,
) -> list[float]:
    """Joint torques of the step-stable PD, clipped to limit (n = len(kp))."""

def rate(q: Iterable[float], q_prev: Iterable[float], per_second: float, /) -> list[float]:
    """(q[i] - q_prev[i]) * per_second for each of q's values (at most 16)."""

@final
class Chain:
    """Kinematics of a serial chain of revolute joints: see PyChain."""

    def __init__(
        self,
        joints: Iterable[tuple[Iterable[float], Iterable[float], Iterable[float]]],
        tool: tuple[Iterable[float], Iterable[float]],
    ) -> None: ...
    @property
    def n(self) -> int:
        """Number of revolute joints."""
    def fk(self, q: Iterable[float], /) -> tuple[_Vec3, _Mat3]:
        """Tool position [m] and rotation (row-major 3x3) at q."""
    def jacobian(self, q: Iterable[float], /) -> list[list[float]]:
        """Geometric Jacobian of the tool point, 6 rows of n."""
    def tool_state(self, q: Iterable[float], qd: Iterable[float], /) -> tuple[_Vec3, _Vec3]:
        """Tool position [m] and linear velocity J_v qd [m/s]."""
    def ik_step(
        self,
        q: Iterable[float],
        target: Iterable[float],
        rotation: Iterable[float],
        damping: float,
        lower: Iterable[float],
        upper: Iterable[float],
        rest: Iterable[float],
        posture_gain: float,
        max_step: Iterable[float],
        /,
    ) -> list[float]:
        """One damped-least-squares step from q towards the tool pose: the n new joint angles,
        clipped to [lower, upper]."""
