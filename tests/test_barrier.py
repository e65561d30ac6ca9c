"""The barrier rows against their definition: the discrete psi recursion, the continuous-time
row of docs/safety.md as dt -> 0, and forward invariance of fixed boundaries."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox.safety import Boundary, SafetyConfig, SafetyLayer, barrier_rows

ALPHA1, ALPHA2, MASS = 20.0, 20.0, 1.3


def rows_for(p, v, c, cd, cdd, r, dt):
    return barrier_rows(p, v, [c], [cd], [cdd], [r], mass=MASS, alpha1=ALPHA1, alpha2=ALPHA2, dt=dt)


def step(p, v, c, cd, cdd, u, dt):
    """The proxy's semi-implicit Euler step and the centre's predicted motion."""
    v1 = v + dt * u / MASS
    p1 = p + dt * v1
    cd1 = cd + dt * cdd
    c1 = c + dt * cd1
    return p1, v1, c1, cd1


def random_state(rng):
    c = rng.uniform(-0.5, 0.5, 3)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    r = rng.uniform(0.03, 0.1)
    p = c + direction * (r + rng.uniform(0.0, 0.05))
    return (
        p,
        rng.normal(scale=0.3, size=3),
        c,
        rng.normal(scale=0.1, size=3),
        rng.normal(scale=0.5, size=3),
        r,
    )


def test_psi_recursion_holds_on_the_row():
    """u exactly on the row makes psi_{k+1} = lambda psi_k (up to the dropped dt^4 term)."""
    rng = np.random.default_rng(1)
    dt = 0.002
    for _ in range(200):
        p, v, c, cd, cdd, r = random_state(rng)
        rows = rows_for(p, v, c, cd, cdd, r, dt)
        a, b = np.array(rows.A[0]), rows.b[0]
        tangent = np.cross(a, rng.normal(size=3))
        u = a * b / (a @ a) + tangent  # on the row, plus any tangential part
        p1, v1, c1, cd1 = step(p, v, c, cd, cdd, u, dt)
        psi1 = rows_for(p1, v1, c1, cd1, cdd, r, dt).psi[0]
        assert psi1 == pytest.approx((1 - ALPHA2 * dt) * rows.psi[0], abs=1e-6)
        assert psi1 >= (1 - ALPHA2 * dt) * rows.psi[0] - 1e-12  # the tangent bound is safe


def test_discrete_psi_is_the_finite_difference_of_h():
    rng = np.random.default_rng(2)
    dt = 0.002
    for _ in range(50):
        p, v, c, cd, _, r = random_state(rng)
        rows = rows_for(p, v, c, cd, np.zeros(3), r, dt)
        h_now = np.linalg.norm(p - c) - r
        h_before = np.linalg.norm((p - dt * v) - (c - dt * cd)) - r
        assert rows.h_tilde[0] == pytest.approx(h_now, abs=1e-15)
        # h's rounding (~1e-16 m) over dt is ~1e-13 m/s: the floor where psi is near zero
        expected = (h_now - h_before) / dt + ALPHA1 * h_now
        assert rows.psi[0] == pytest.approx(expected, rel=1e-9, abs=1e-11)


def spec_bound(p, v, c, cd, cdd, r):
    """The continuous row of docs/safety.md: (n^T/m) u >= this."""
    d = np.linalg.norm(p - c)
    n = (p - c) / d
    w = v - cd
    nw = n @ w
    h = d - r
    return n @ cdd - (w @ w - nw * nw) / d - (ALPHA1 + ALPHA2) * nw - ALPHA1 * ALPHA2 * h


def test_row_tends_to_the_continuous_row_of_the_spec():
    """As dt -> 0 the discrete bound converges to the continuous one, curvature term included, at O(dt)."""
    rng = np.random.default_rng(3)
    for _ in range(30):
        p, v, c, cd, cdd, r = random_state(rng)
        d = np.linalg.norm(p - c)
        n = (p - c) / d
        errors = []
        for dt in (1e-3, 1e-4, 1e-5):
            rows = rows_for(p, v, c, cd, cdd, r, dt)
            a = np.array(rows.A[0])
            assert a * MASS == pytest.approx(n, abs=20 * dt)
            errors.append(abs(rows.b[0] - spec_bound(p, v, c, cd, cdd, r)))
        scale = 1.0 + abs(spec_bound(p, v, c, cd, cdd, r))
        assert errors[2] < 1e-2 * scale
        assert errors[2] < errors[0] / 20 + 1e-6 * scale  # first-order convergence


def test_curvature_lets_the_proxy_circle_a_boundary_at_its_surface():
    """A proxy moving tangentially on the surface may turn with it (centripetal input)."""
    dt, r, speed = 0.002, 0.05, 0.3
    p, v, c = np.array([r, 0, 0.0]), np.array([0, speed, 0.0]), np.zeros(3)
    rows = rows_for(p, v, c, np.zeros(3), np.zeros(3), r, dt)
    centripetal = -MASS * speed**2 / r * np.array([1.0, 0, 0])
    a, b = np.array(rows.A[0]), rows.b[0]
    # Without the curvature term the row would forbid any inward push at the surface.
    assert a @ centripetal >= b - 0.5 * speed**2 / r


def layer_with(boundaries, start, method="cbf"):
    return SafetyLayer(SafetyConfig(method=method), boundaries, start, dt=0.002)


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_boundaries=st.integers(1, 4),
    speed=st.floats(0.2, 2.0),
)
def test_fixed_boundaries_are_never_crossed(seed, n_boundaries, speed):
    """Random references, including ones that dive through boundaries, never leave the proxy
    with h~ < -1e-3 under `cbf` (in fact the discrete row keeps h~ >= 0 up to rounding)."""
    rng = np.random.default_rng(seed)
    centers = rng.uniform([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2], size=(n_boundaries, 3))
    radii = rng.uniform(0.02, 0.08, size=n_boundaries)
    start = rng.uniform(-0.3, 0.3, 3)
    while np.any(np.linalg.norm(centers - start, axis=1) < radii + 1e-3):
        start = rng.uniform(-0.3, 0.3, 3)
    layer = layer_with(
        [
            Boundary(f"b{i}", c, float(r))
            for i, (c, r) in enumerate(zip(centers, radii, strict=False))
        ],
        start,
    )
    # Straight dives at the centres of random boundaries, then random points, at `speed`.
    targets = [
        centers[rng.integers(n_boundaries)] if k % 2 == 0 else rng.uniform(-0.3, 0.3, 3)
        for k in range(6)
    ]
    p_ref = start.copy()
    worst = math.inf
    for target in targets:
        steps = max(1, int(np.linalg.norm(target - p_ref) / (speed * 0.002)))
        for s in np.linspace(0, 1, steps):
            out = layer.step(p_ref + s * (target - p_ref))
            worst = min(worst, float(np.min(out.h_tilde)))
        p_ref = target
        for _ in range(50):  # push there a while
            worst = min(worst, float(np.min(layer.step(p_ref).h_tilde)))
    assert worst >= -1e-3
    assert worst >= -1e-7  # the discrete guarantee is exact up to the solver's tolerance


def test_moving_boundary_pushes_a_resting_proxy_away_without_crossing():
    """A boundary approaching a proxy at rest (with its velocity given) never swallows it."""
    layer = layer_with([Boundary("b", np.array([0.0, 0.0, 0.0]), 0.05)], [0.1, 0.0, 0.0])
    velocity = np.array([[0.2, 0.0, 0.0]])
    worst = math.inf
    for k in range(500):
        center = velocity * (k * 0.002)
        layer.set_boundary_centers(center, velocities=velocity)
        worst = min(worst, float(np.linalg.norm(layer.position - center[0]) - 0.05))
        layer.step([0.1, 0.0, 0.0])
    assert worst >= -1e-7
    assert layer.position[0] > 0.1 + 0.15  # pushed ahead of the boundary
