"""Artificial potential field baseline: Khatib-style repulsion on the proxy (`docs/safety.md`)."""

from __future__ import annotations

from collections.abc import Sequence

_MIN_DISTANCE = 1e-3  # [m] the repulsion is evaluated no closer than this to the surface


def repulsion(
    h_tilde: Sequence[float],
    normal: Sequence[Sequence[float]],
    *,
    gain: float,
    influence: float,
) -> tuple[float, float, float]:
    """Sum of the repulsive forces of the boundaries (Khatib 1986).

    F_i = eta (1/rho_i - 1/rho0) / rho_i^2 n_i for rho_i <= rho0, else 0, with rho_i the
    distance from the proxy to boundary i's surface (h~_i, clamped to 1 mm so that a proxy
    that got inside is pushed out hard rather than by an infinite force).

    Args:
        h_tilde: n distances to the boundary surfaces [m].
        normal: n unit normals (3,) from each centre to the proxy.
        gain: eta [N m^3].
        influence: rho0 [m].

    Returns:
        (3,) total repulsive force [N].
    """
    fx = fy = fz = 0.0
    for h, (nx, ny, nz) in zip(h_tilde, normal, strict=True):
        if h <= influence:
            rho = max(h, _MIN_DISTANCE)
            magnitude = gain * (1.0 / rho - 1.0 / influence) / (rho * rho)
            fx, fy, fz = fx + magnitude * nx, fy + magnitude * ny, fz + magnitude * nz
    return fx, fy, fz
