"""The `velocity-damper` safety method: a closed-form safety filter by velocity damping.

The velocity damper of Faverjon and Tournassoud (1987), as in Kanoun et al. (2011), for the
sandbox's proxy, a point mass m driven by the force u_p [N] and integrated every tick of
dt [s] by semi-implicit Euler: v' = v + (dt / m) u_p, p' = p + dt v'.

A scene names it as

    safety:
      method: velocity-damper
      options: {distance: 0.05, gain: 5.0}

For each boundary i that is on: n_i = (p - c_i) / |p - c_i| its outward normal at the
proxy, h_i = |p - c_i| - r_i the proxy's distance outside it [m] (r_i = r0 + margin) and
ḣ_i = n_i · (v - v_ci) the rate at which that distance grows [m/s]. Only the boundaries the
proxy is within `distance` D of (h_i < D) act; the others leave the input alone.

1. Damping of the nominal input: the component of u_no toward boundary i is scaled by
   max(h_i, 0) / D, from 1 at the edge of the zone to 0 on the boundary:

       u ← u - (1 - max(h_i, 0) / D) · min(n_i · u, 0) · n_i

2. The velocity damper: the distance may shrink at most at `gain` k [1/s] times itself,
   ḣ_i ≥ -k h_i. On the next tick's velocity v' that is n_i · u ≥ b_i with

       b_i = (m / dt) · (-k h_i - n_i · (v - v_ci)),

   and u is corrected along n_i by the least force that meets it:
   u ← u + max(b_i - n_i · u, 0) · n_i. Several boundaries are met together by cycling
   through these projections (up to `PASSES` times, until none moves u).

Why it is safe: a sphere is convex, so |p' - c'| ≥ n · (p' - c') = |p - c| + dt ḣ', hence
h' ≥ h (1 - k dt) > 0 while k dt < 1: a proxy outside a boundary stays outside, and one
inside (h < 0) is pushed out at the rate k |h|. At 500 Hz k must be below 500 per second
(checked every tick). Where two boundaries' constraints cannot both be met by a force
(the proxy squeezed between them from opposite sides) the cycling stops after `PASSES` and
the last boundary's constraint holds; `cbf` solves them jointly with a QP.

Compared with the barrier methods: no QP and no tuning of a class-K function, but the
force near a boundary can be large (up to m/dt times a velocity), and the nominal input is
weakened over the whole zone, so the tool lags the operator near boundaries even when it
moves along them.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from sandbox.safety import FilterInput
from sandbox_plugin_example._options import positive, reject_unknown

#: The options `make_velocity_damper` reads.
OPTIONS = ("distance", "gain")

#: The most passes over the boundaries' constraints per tick.
PASSES = 10


class VelocityDamper:
    """The velocity-damper safety filter (module docstring: its equations).

    Args:
        distance: D, the influence distance [m] > 0: boundaries closer than this act.
        gain: k, the damping gain [1/s] > 0: the distance to a boundary shrinks at most at
            k times itself; k dt < 1 is required.
    """

    def __init__(self, distance: float = 0.05, gain: float = 5.0) -> None:
        self.distance = float(distance)
        self.gain = float(gain)

    def filter(self, x: FilterInput) -> np.ndarray:
        """The proxy's input for this tick.

        Args:
            x: The tick: `dt` [s], `mass` [kg], `position`, `velocity`, `nominal` (3,)
                each [m, m/s, N], `centers` (n, 3) [m], `velocities` (n, 3) [m/s], `radii`
                (n,) [m] of the n boundaries that are on.

        Returns:
            (3,) u_p [N].

        Raises:
            ValueError: gain * dt >= 1: the damper could overshoot within one tick.
        """
        u = np.array(x.nominal, dtype=float).reshape(3)
        if len(x.radii) == 0:
            return u
        if self.gain * x.dt >= 1.0:
            raise ValueError(
                f"gain must be below 1/dt = {1.0 / x.dt:g} per second, got {self.gain:g}"
            )
        offset = np.asarray(x.position, dtype=float) - np.asarray(x.centers, dtype=float)
        rho = np.linalg.norm(offset, axis=1)  # (n,) distance to each centre [m]
        up = np.array([0.0, 0.0, 1.0])  # the normal at a centre itself: any unit vector
        normal = np.where(rho[:, None] > 1e-12, offset / np.maximum(rho, 1e-12)[:, None], up)
        h = rho - np.asarray(x.radii, dtype=float)  # (n,) [m]
        near = np.flatnonzero(h < self.distance)
        if len(near) == 0:
            return u
        for i in near:  # 1. the nominal's pull toward each near boundary, scaled down
            inward = min(float(normal[i] @ u), 0.0)
            u -= (1.0 - max(h[i], 0.0) / self.distance) * inward * normal[i]
        relative = np.asarray(x.velocity, dtype=float) - np.asarray(x.velocities, dtype=float)
        h_dot = np.einsum("ij,ij->i", normal, relative)  # (n,) [m/s]
        bound = x.mass / x.dt * (-self.gain * h - h_dot)  # (n,) n_i . u >= bound_i [N]
        for _ in range(PASSES):  # 2. cyclic projections onto n_i . u >= bound_i
            moved = False
            for i in near:
                gap = bound[i] - float(normal[i] @ u)
                if gap > 1e-12 * (1.0 + abs(bound[i])):
                    u += gap * normal[i]
                    moved = True
            if not moved:
                break
        return u


def make_velocity_damper(options: Mapping[str, Any]) -> VelocityDamper:
    """Closed-form safety filter by velocity damping (Faverjon-Tournassoud), per boundary.

    The entry point of the `velocity-damper` method (group `sandbox.methods`); the first
    line of this docstring is what the sandbox shows as the method's description.

    Args:
        options: The scene's `safety.options`:
            `distance` [m] > 0, default 0.05: the influence distance D;
            `gain` [1/s] > 0, default 5: the damping gain k (k dt < 1).

    Returns:
        The method.

    Raises:
        ConfigError: An unknown option, or a value out of range (the message names it).
    """
    reject_unknown(options, OPTIONS)
    return VelocityDamper(
        distance=positive(options, "distance", "of metres", 0.05),
        gain=positive(options, "gain", "per second", 5.0),
    )
