"""The physical barriers (`sandbox/safety/physical.py`): the robot's collision spheres kept off
the objects' true shapes, the table and the workspace, whatever the reference and the yaw do.

Every barrier is judged here from its definition, with numpy over *every* sphere and object
(`barriers` below), not from the kernel's rows: so a row the kernel left out, a wrong
gradient or a yaw turned into an object shows as a barrier below -1 mm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sandbox.follower.hand import collision_model
from sandbox.safety import SafetyConfig, SafetyLayer
from sandbox.safety.physical import (
    BOX,
    INSIDE,
    PLANE,
    SPHERE,
    Limits,
    Obstacle,
    barrier,
    box_sdf,
    consts,
    make_row,
)

TOLERANCE = 1e-3  # [m] SPEC: no physical barrier crossed by more than this
HAND = collision_model()
TABLE_LIMITS = Limits(
    table=0.0,
    low=np.array([0.3, -0.5, 0.0]),
    high=np.array([0.7, 0.5, 0.6]),
    reach_center=np.array([0.0, 0.0, 0.11]),
    reach_radius=0.79,
)


def barriers(layer: SafetyLayer, opening: float, between: dict | None = None) -> float:
    """The smallest physical barrier at the layer's state, from the definitions: every
    collision sphere against every obstacle that is on (the fingers' skipping one centred
    between the pads, and after it left the gap until no finger is within its clearance:
    `between` carries that from the last call), the table, the workspace box and the reach
    sphere [m]."""
    between = {} if between is None else between
    model = np.array(layer._kernel_collision).reshape(-1, 7)
    yaw, p = layer.yaw, layer.position
    rot = np.array(
        [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1]]
    )
    local = model[:, :3] + opening * model[:, 4:]
    centres = p + local @ rot.T
    radii = model[:, 3]
    moving = np.any(model[:, 4:] != 0.0, axis=1)
    clearance = layer.config.clearance
    values = []
    for i, obstacle in enumerate(layer.obstacles):
        if not layer._obstacle_enabled[i]:
            continue
        c = layer.obstacle_centers[i]
        rel = rot.T @ (c - p)
        gx, gz_low, gz_high = layer.collision.gap
        extent = float(obstacle.size) if obstacle.shape == "sphere" else 0.0
        in_gap = (
            abs(rel[0]) <= gx + extent
            and abs(rel[1]) <= opening
            and gz_low - extent <= rel[2] <= gz_high + extent
        )
        d = centres - c
        if obstacle.shape == "sphere":
            dist = np.linalg.norm(d, axis=1) - float(obstacle.size)
        else:
            q = np.abs(d) - 0.5 * np.asarray(obstacle.size)
            dist = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
        h = dist - radii - clearance
        ignored = in_gap or (between.get(obstacle.name, False) and bool(np.any(h[moving] < 0.0)))
        between[obstacle.name] = ignored
        values.extend(h[~moving] if ignored else h)
    limits = layer.limits
    if limits.table is not None:
        values.append(float(np.min(centres[:, 2] - radii)) - limits.table - clearance)
    values.extend((p - limits.low).tolist() + (limits.high - p).tolist())
    if limits.reach_radius is not None:
        values.append(limits.reach_radius - float(np.linalg.norm(p - limits.reach_center)))
    return min(values)


def test_box_distance_is_the_distance_to_the_box():
    rng = np.random.default_rng(3)
    half = np.array([0.04, 0.01, 0.03])
    # the box's surface, sampled densely: the distance outside is to the nearest sample
    grid = [np.linspace(-h, h, 41) for h in half]
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            a, b = (grid[j] for j in range(3) if j != axis)
            u, v = np.meshgrid(a, b)
            face = np.zeros((u.size, 3))
            others = [j for j in range(3) if j != axis]
            face[:, others[0]], face[:, others[1]] = u.ravel(), v.ravel()
            face[:, axis] = sign * half[axis]
            faces.append(face)
    surface = np.concatenate(faces)
    for _ in range(200):
        x = rng.uniform(-0.1, 0.1, 3)
        d, n = box_sdf(*x.tolist(), *half.tolist())
        nearest = float(np.min(np.linalg.norm(surface - x, axis=1)))
        inside = bool(np.all(np.abs(x) <= half))
        assert d == pytest.approx(-nearest if inside else nearest, abs=2e-3)
        # the gradient is the finite difference of the distance, away from edges and faces
        eps = 1e-7
        fd = [(box_sdf(*(x + eps * e).tolist(), *half.tolist())[0] - d) / eps for e in np.eye(3)]
        if abs(np.linalg.norm(n) - 1.0) < 1e-12 and np.allclose(fd, n, atol=1e-4):
            continue
        # else x sits where the gradient jumps (a diagonal inside, an edge's plane)
        q = np.abs(x) - half
        assert np.isclose(np.sort(q)[-1], np.sort(q)[-2], atol=1e-6) or np.any(
            np.isclose(q, 0.0, atol=1e-6)
        )


@settings(max_examples=300, deadline=None)
@given(
    kind=st.sampled_from([SPHERE, BOX, PLANE, INSIDE]),
    e=st.tuples(*[st.floats(-0.3, 0.3)] * 3),
    w=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    direction=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    slack=st.floats(0.0, 50.0),
)
def test_an_input_on_its_row_keeps_the_discrete_barrier_condition(kind, e, w, direction, slack):
    """psi_{k+1} >= lambda psi_k for any input satisfying the row (SPEC section 3, for every
    kind of physical barrier): the row is the condition written for the step the integrator
    takes."""
    dt, alpha1, alpha2, mass = 0.002, 20.0, 20.0, 1.0
    k = consts(dt, alpha1, alpha2, mass)
    size = {
        SPHERE: (0.03, 0.0, 0.0),
        BOX: (0.04, 0.01, 0.03),
        PLANE: (0.0, 0.0, 1.0),
        INSIDE: (0.5, 0.0, 0.0),
    }[kind]
    radius = 0.01 if kind in (SPHERE, BOX) else 0.0
    e = np.array(e)
    w = np.array(w)
    back, f = e - dt * w, e + dt * w
    u_bound = 200.0
    row = make_row(k, kind, size, radius, tuple(back), tuple(e), tuple(f), u_bound)
    a = np.array(row.a)
    d = np.array(direction)
    if np.linalg.norm(d) < 1e-3:
        d = np.array([0.0, 0.0, 1.0])
    # an input on the row plus a non-negative slack along a, within the bound U
    u = a * (row.b + slack) / float(a @ a)
    if np.linalg.norm(u) > u_bound:
        return
    h_k = barrier(kind, size, radius, *e.tolist())
    h_prev = barrier(kind, size, radius, *back.tolist())
    e_next = f + dt * dt * u / mass
    h_next = barrier(kind, size, radius, *e_next.tolist())
    psi_k = (h_k - h_prev) / dt + alpha1 * h_k
    psi_next = (h_next - h_k) / dt + alpha1 * h_next
    assert psi_next >= (1.0 - alpha2 * dt) * psi_k - 1e-6


def test_rows_may_be_left_out_only_where_the_proof_allows():
    """A row's u_drop is the largest input for which the barrier ends the tick with psi >= 0
    and h >= 0 whatever the input's direction: checked at U = u_drop over many directions."""
    rng = np.random.default_rng(7)
    dt, alpha1, mass = 0.002, 20.0, 1.0
    k = consts(dt, alpha1, 20.0, mass)
    checked = 0
    for _ in range(3000):
        e = rng.uniform(-0.4, 0.4, 3)
        w = rng.uniform(-0.5, 0.5, 3)
        back, f = e - dt * w, e + dt * w
        row = make_row(k, SPHERE, (0.02, 0.0, 0.0), 0.01, tuple(back), tuple(e), tuple(f), 1.0)
        if not (0.0 < row.u_drop < 1e4):
            continue
        checked += 1
        for u_dir in rng.normal(size=(8, 3)):
            u = row.u_drop * u_dir / np.linalg.norm(u_dir)
            e_next = f + dt * dt * u / mass
            h_next = barrier(SPHERE, (0.02, 0.0, 0.0), 0.01, *e_next.tolist())
            psi_next = (h_next - row.h) / dt + alpha1 * h_next
            assert h_next >= 0.0 and psi_next >= -1e-9
    assert checked > 500


def _panda_layer(method: str = "ia-acbf", **config) -> SafetyLayer:
    balls = [(0.45, 0.0), (0.45, 0.065), (0.52, -0.05), (0.38, 0.06)]
    obstacles = [
        Obstacle(f"b{i}", "sphere", [x, y, 0.025], 0.025) for i, (x, y) in enumerate(balls)
    ] + [Obstacle("crate", "box", [0.6, 0.25, 0.05], [0.1, 0.1, 0.1])]
    return SafetyLayer(
        SafetyConfig(method=method, **config),
        [],
        [0.45, 0.0, 0.25],
        collision=HAND,
        obstacles=obstacles,
        limits=TABLE_LIMITS,
    )


@pytest.mark.parametrize("method", ["ia-acbf", "cbf", "apf", "none"])
def test_the_hand_stays_off_the_balls_the_table_and_out_of_nothing(method):
    """References into the balls, under the table, out of reach, the hand turning as it
    goes: every barrier of every sphere stays above -1 mm, for every method (the physical
    barriers act after any of them). A reference that wedges the hand between a ball and the
    crate may leave no input that keeps every barrier: then the proxy brakes (counted)."""
    layer = _panda_layer(method)
    layer.set_opening(0.04)
    rng = np.random.default_rng(11)
    worst = math.inf
    ticks = 0
    between: dict = {}
    targets = [
        (0.45, 0.0, -0.2),
        (0.45, 0.065, 0.0),
        (1.2, 0.0, 0.3),
        (0.6, 0.25, 0.02),
        (0.38, 0.06, -0.1),
        (0.0, 0.0, 1.0),
    ]
    for target in targets:
        yaw = rng.uniform(-1.5, 1.5)
        for _ in range(800):
            layer.step(np.array(target) + rng.normal(0.0, 0.001, 3), None, yaw)
            ticks += 1
            worst = min(worst, barriers(layer, 0.04, between))
    assert worst >= -TOLERANCE
    assert layer.qp_failures <= 0.01 * ticks
    assert worst < 0.002  # they did bind


def test_physical_barriers_off_give_the_papers_layer():
    layer = _panda_layer(physical_barriers=False)
    for _ in range(600):
        layer.step([0.45, 0.0, -0.2])
    assert layer.position[2] < -0.1  # nothing holds the proxy above the table


def one_ball(center: list, *, start: list) -> SafetyLayer:
    """The Panda hand (fingers' opening 0) above the table with one 25 mm ball `b`, the proxy
    at rest at `start`; the layer's method is cbf."""
    return SafetyLayer(
        SafetyConfig(method="cbf"),
        [],
        start,
        collision=HAND,
        obstacles=[Obstacle("b", "sphere", center, 0.025)],
        limits=TABLE_LIMITS,
    )


def test_a_turn_into_a_ball_stops():
    """The hand beside a ball with the fingers pointing away; a yaw reference that would swing
    a finger into it: the turn stops short, the hand is never inside."""
    layer = one_ball([0.45 + 0.06, 0.0, 0.025], start=[0.45, 0.0, 0.03])
    layer.set_opening(0.04)
    assert barriers(layer, 0.04) > 0.0
    blocked = 0
    for _ in range(1500):
        out = layer.step([0.45, 0.0, 0.03], None, math.pi / 2)
        blocked += bool(out.yaw_blocked)
        assert barriers(layer, 0.04) >= -TOLERANCE
    assert blocked > 0
    assert 0.0 < abs(layer.yaw) < math.pi / 2  # it turned, and stopped


def test_a_ball_between_the_open_pads_can_be_reached():
    """The gap between the pads is free: the hand descends around a ball centred under it
    (its palm stays above it), where a neighbour's spheres would stop it."""
    layer = one_ball([0.45, 0.0, 0.025], start=[0.45, 0.0, 0.15])
    layer.set_opening(0.04)
    for _ in range(1500):
        layer.step([0.45, 0.0, 0.025])
        assert barriers(layer, 0.04) >= -TOLERANCE
    assert layer.position[2] < 0.03  # the tool point at the ball's centre


def test_a_held_ball_joins_the_model_and_stays_above_the_table():
    layer = one_ball([0.45, 0.0, 0.2], start=[0.45, 0.0, 0.2])
    layer.hold("b", [0.0, 0.0, 0.0], 0.025)
    assert layer.held == "b" and not layer._obstacle_enabled[0]
    for _ in range(1500):
        layer.step([0.45, 0.0, -0.1])
    # the ball's bottom stays the clearance above the table
    assert layer.position[2] - 0.025 == pytest.approx(layer.config.clearance, abs=TOLERANCE)


def test_the_fingers_follow_the_opening():
    """A neighbour 55 mm from the tool point along the fingers' line: with the gripper closed
    the hand may come down beside it, opened the fingers reach it and hold the hand up."""

    def lowest(opening: float) -> float:
        layer = one_ball([0.45, 0.055, 0.025], start=[0.45, 0.0, 0.15])
        layer.set_opening(opening)
        for _ in range(1500):
            layer.step([0.45, 0.0, 0.03])
            assert barriers(layer, opening) >= -TOLERANCE
        return float(layer.position[2])

    assert lowest(0.0) < 0.035
    assert lowest(0.04) > 0.05


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    method=st.sampled_from(["ia-acbf", "cbf", "none"]),
)
def test_random_references_and_yaw_never_cross_a_physical_barrier(seed, method):
    """(Without `u_max`: a bounded input cannot always stop the proxy in time, whatever the
    barrier asks, `docs/safety.md`.)"""
    rng = np.random.default_rng(seed)
    layer = _panda_layer(method)
    opening = float(rng.choice([0.0, 0.02, 0.04]))
    layer.set_opening(opening)
    between: dict = {}
    for _ in range(6):
        target = rng.uniform([0.0, -0.8, -0.3], [1.0, 0.8, 0.8])
        yaw = float(rng.uniform(-2.0, 2.0))
        for _ in range(int(rng.integers(20, 120))):
            layer.step(target, None, yaw)
            assert barriers(layer, opening, between) >= -TOLERANCE


FUZZ_TICKS = 1_000_000
FINGER_SPEED = 0.1  # [m/s] how fast the fuzz's gripper opens and closes


@pytest.mark.needs_kernel("safety")
def test_a_million_ticks_of_random_references_and_yaw():
    """10^6 ticks through the API: references into the table, out of reach and through the
    balls and the crate, held for a random while, with random yaw and openings. No physical
    barrier in force goes below -1 mm on any tick, nothing is non-finite, and every 1000th
    tick the hand's spheres, the table and the workspace are judged from their definitions
    (the fingers' only where the kernel's pads rule cannot apply: an object in the gap)."""
    layer = _panda_layer("ia-acbf")
    rng = np.random.default_rng(2026)
    low, high = np.array([-0.2, -0.9, -0.4]), np.array([1.3, 0.9, 1.0])
    worst, fallbacks, ticks = math.inf, 0, 0
    opening, opening_to = 0.0, 0.0
    while ticks < FUZZ_TICKS:
        target = rng.uniform(low, high)
        yaw = float(rng.uniform(-3.0, 3.0))
        if rng.random() < 0.2:  # the gripper opens or closes, at the fingers' speed
            opening_to = float(rng.choice([0.0, 0.02, 0.04]))
        for _ in range(int(rng.integers(20, 400))):
            if opening != opening_to:
                rate = math.copysign(FINGER_SPEED, opening_to - opening)
                opening = min(max(opening + layer.dt * rate, 0.0), 0.04)
                if abs(opening - opening_to) < layer.dt * FINGER_SPEED:
                    opening, rate = opening_to, 0.0
                layer.set_opening(opening, rate)
            reference = target + rng.normal(0.0, 0.002, 3)
            out = layer.step(reference, None, yaw)
            ticks += 1
            margin = out.raw("physical_margin")
            worst = min(worst, margin)
            position, velocity = out.proxy_state()
            assert all(map(math.isfinite, (*position, *velocity, *out.raw("u_safe"))))
            if ticks % 1000 == 0:
                assert hand_and_limits(layer) >= -TOLERANCE
    fallbacks = layer.qp_failures
    assert worst >= -TOLERANCE
    assert fallbacks <= 0.01 * FUZZ_TICKS  # the hand wedged between the objects: braked


def hand_and_limits(layer: SafetyLayer) -> float:
    """The smallest barrier of the hand's own spheres (not the fingers') against every
    obstacle, and of the table and the workspace, from their definitions [m]."""
    model = np.array(layer._kernel_collision).reshape(-1, 7)
    fixed = model[~np.any(model[:, 4:] != 0.0, axis=1)]
    c, s = math.cos(layer.yaw), math.sin(layer.yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centres = layer.position + fixed[:, :3] @ rot.T
    clearance = layer.config.clearance
    values = [float(np.min(centres[:, 2] - fixed[:, 3])) - clearance]  # the table at 0
    for i, obstacle in enumerate(layer.obstacles):
        d = centres - layer.obstacle_centers[i]
        if obstacle.shape == "sphere":
            dist = np.linalg.norm(d, axis=1) - float(obstacle.size)
        else:
            q = np.abs(d) - 0.5 * np.asarray(obstacle.size)
            dist = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
        values.append(float(np.min(dist - fixed[:, 3] - clearance)))
    p, limits = layer.position, layer.limits
    values.extend((p - limits.low).tolist() + (limits.high - p).tolist())
    values.append(limits.reach_radius - float(np.linalg.norm(p - limits.reach_center)))
    return min(values)
