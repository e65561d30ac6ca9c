"""Haptic feedback: the force the safety layer takes away from the operator.

The filter replaces the operator's nominal input u_no by the safe input u_p; what it takes
away, u_p - u_no, points out of the boundary the operator pushes into. The device renders

    f = saturate(feedback_scale * (u_p - u_no), feedback_limit)

(saturated by its norm, so the direction is kept), on the world axes (the device-to-world
map has no rotation). Zero in free space and with method `none`; the browser draws the same
force as an arrow at the tool.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def feedback_force(
    u_nominal: Sequence[float], u_safe: Sequence[float], *, scale: float, limit: float
) -> tuple[float, float, float]:
    """The feedback force of one tick.

    Args:
        u_nominal: (3,) nominal input u_no [N].
        u_safe: (3,) safe input u_p [N].
        scale: Device newtons per newton taken by the filter [-]; 0 turns feedback off.
        limit: Largest force sent [N].

    Returns:
        (3,) force [N], norm at most `limit`; zero if the inputs are not finite.
    """
    fx, fy, fz = (scale * (u_safe[i] - u_nominal[i]) for i in range(3))
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not math.isfinite(norm):
        return 0.0, 0.0, 0.0
    if norm > limit:
        k = limit / norm
        fx, fy, fz = k * fx, k * fy, k * fz
    return fx, fy, fz
