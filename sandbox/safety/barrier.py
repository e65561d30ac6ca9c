"""Spherical safety boundaries as second-order (exponential) barrier rows.

For boundary i with centre c_i, initial radius r0_i and adaptation Delta h_i (paper eqs. 12-13):

    h_i = ||p - c_i|| - r0_i,    h~_i = h_i + Delta h_i,    psi_i = d h~_i / dt + alpha1 h~_i,

and the condition is dpsi/dt + alpha2 psi >= 0 (the paper's eq. 24 is psi's first order;
`docs/safety.md`). Taken literally in continuous time, the row lets the proxy, which moves
in 2 ms semi-implicit Euler steps

    v+ = v + dt u / m,    p+ = p + dt v+,

slide up to ~1.5 mm into a boundary. So the row is written for the step the integrator really
takes. With e = p - c and w = v - c_dot (relative to the centre, which is predicted to move by
dt (c_dot + dt c_ddot)), and psi in its discrete form

    psi_k = (h~_k - h~_{k-1}) / dt + alpha1 h~_k,   h~_{k-1} = ||e_k - dt w_k|| - r~

(for this integrator p_k - p_{k-1} = dt v_k, so psi is a function of the current state),
the condition is psi_{k+1} >= lambda psi_k with lambda = 1 - alpha2 dt, i.e.

    (1/dt + alpha1) h~_{k+1} - h~_k / dt >= lambda psi_k.

h~_{k+1} = ||e_c + dt^2 u / m|| - r~ with e_c = e_k + dt (w_k - dt c_ddot), the relative
position after a coasting step (the zero-order-hold prediction). The norm is convex, so its
tangent at e_c is a lower bound: h~_{k+1} >= ||e_c|| - r~ + dt^2 n_c . u / m. Enforcing the
condition on that bound gives one linear row per boundary,

    n_c . u / m >= (lambda psi_k + h~_k / dt) / ((1 + alpha1 dt) dt) - (||e_c|| - r~) / dt^2,

and keeps a fixed boundary invariant *exactly* in discrete time, whatever the reference does:
psi_{k+1} >= lambda psi_k >= 0 and h~_{k+1} (1 + alpha1 dt) = h~_k + dt psi_{k+1} >= h~_k >= 0
for a proxy that starts outside at rest (psi_0 = alpha1 h~_0). The only thing given away is
the term ||dt^2 u / m||^2 / (2 ||e_c||) of the tangent bound (~2e-6 m at 100 N); the curvature
of the sphere is kept through e_c, and as dt -> 0 the row becomes the continuous-time row
(n^T / m) u >= n^T c_ddot - (||w||^2 - (n^T w)^2) / d - (alpha1 + alpha2) n^T w
- alpha1 alpha2 h~, with d = ||e|| and n = e / d.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from sandbox.errors import ConfigError
from sandbox.safety.config import ADAPTATION_FIELDS


@dataclass(frozen=True)
class Boundary:
    """One spherical safety boundary.

    Attributes:
        name: Unique name (the object it surrounds).
        center: (3,) initial centre [m].
        radius: Initial radius r0 [m].
        adaptation: Per-boundary overrides of the adaptation parameters, by the names of
            `SafetyConfig` fields in `ADAPTATION_FIELDS` (e.g. `{"delta_h_max": 0.01}`).
    """

    name: str
    center: np.ndarray
    radius: float
    adaptation: dict[str, float | None] = field(default_factory=dict)

    def __post_init__(self) -> None:
        center = np.array(self.center, dtype=float).reshape(-1)
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise ConfigError(f"boundary {self.name!r}: center must be 3 finite numbers")
        if not np.isfinite(self.radius) or self.radius <= 0:
            raise ConfigError(f"boundary {self.name!r}: radius must be > 0, got {self.radius!r}")
        unknown = set(self.adaptation) - set(ADAPTATION_FIELDS)
        if unknown:
            raise ConfigError(
                f"boundary {self.name!r}: unknown adaptation keys {sorted(unknown)}; "
                f"allowed: {', '.join(ADAPTATION_FIELDS)}"
            )
        center.setflags(write=False)
        object.__setattr__(self, "center", center)


class BarrierRows(NamedTuple):
    """Rows `A u >= b` of the barrier QP, with the barrier values they came from.

    Plain Python floats: for a handful of 3-vectors they are several times faster than numpy.

    Attributes:
        A: n rows (a_x, a_y, a_z) = n_i / m [1/kg].
        b: n bounds [m/s^2].
        h_tilde: n adaptive barrier values h~ at the current state [m].
        normal: n unit normals n_c, from the centre to the proxy after a coasting step.
        psi: n values of the discrete psi = dh~/dt + alpha1 h~ at the current state [m/s].
    """

    A: list[tuple[float, float, float]]
    b: list[float]
    h_tilde: list[float]
    normal: list[tuple[float, float, float]]
    psi: list[float]


Vec3 = tuple[float, float, float] | list[float]


def barrier_rows(
    position: Vec3,
    velocity: Vec3,
    centers: Sequence[Vec3],
    center_velocities: Sequence[Vec3],
    center_accelerations: Sequence[Vec3],
    radii: Sequence[float],
    *,
    mass: float,
    alpha1: float,
    alpha2: float,
    dt: float,
) -> BarrierRows:
    """The discrete exponential-CBF row of every boundary (module docstring).

    Args:
        position: (3,) proxy position p [m].
        velocity: (3,) proxy velocity v [m/s].
        centers: n centres c (3,) [m].
        center_velocities: n centre velocities c_dot (3,) [m/s].
        center_accelerations: n centre accelerations c_ddot (3,) [m/s^2].
        radii: n current radii r0 - Delta h [m].
        mass: Proxy mass m_p [kg].
        alpha1: First-order rate [1/s].
        alpha2: Second-order rate [1/s]; alpha2 * dt must be below 1.
        dt: Integration step [s].

    Returns:
        The rows `A u >= b` and the barrier values at the current state.
    """
    px, py, pz = position
    vx, vy, vz = velocity
    lam = 1.0 - alpha2 * dt
    k_psi = 1.0 / ((1.0 + alpha1 * dt) * dt)
    inv_dt, inv_dt2, inv_m = 1.0 / dt, 1.0 / (dt * dt), 1.0 / mass
    A, b, h_tilde, normal, psi = [], [], [], [], []
    for (cx, cy, cz), (cvx, cvy, cvz), (cax, cay, caz), radius in zip(
        centers, center_velocities, center_accelerations, radii, strict=True
    ):
        ex, ey, ez = px - cx, py - cy, pz - cz  # e_k
        wx, wy, wz = vx - cvx, vy - cvy, vz - cvz  # w_k
        h = math.sqrt(ex * ex + ey * ey + ez * ez) - radius
        bx, by, bz = ex - dt * wx, ey - dt * wy, ez - dt * wz  # e_{k-1}
        h_prev = math.sqrt(bx * bx + by * by + bz * bz) - radius
        psi_k = (h - h_prev) * inv_dt + alpha1 * h
        # e_c: after a coasting step, the centre moving by dt (c_dot + dt c_ddot)
        fx = ex + dt * (wx - dt * cax)
        fy = ey + dt * (wy - dt * cay)
        fz = ez + dt * (wz - dt * caz)
        d_c = math.sqrt(fx * fx + fy * fy + fz * fz)
        if d_c > 1e-12:
            nx, ny, nz = fx / d_c, fy / d_c, fz / d_c
        else:  # at the very centre any direction is a (sub)gradient of the distance
            nx, ny, nz = 0.0, 0.0, 1.0
        b.append(k_psi * (lam * psi_k + h * inv_dt) - (d_c - radius) * inv_dt2)
        A.append((nx * inv_m, ny * inv_m, nz * inv_m))
        h_tilde.append(h)
        normal.append((nx, ny, nz))
        psi.append(psi_k)
    return BarrierRows(A, b, h_tilde, normal, psi)
