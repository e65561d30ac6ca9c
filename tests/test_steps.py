"""A step of the reference (a gizmo jump, a device that reconnects, a replay that seeks) never
drives the proxy against the command: through the API, a scripted leader and the page's
gizmo (the loop `serve` runs, fed as the page feeds it).

With the reference's acceleration fed forward (`reference_acceleration: true`), the filtered
second difference of a step is a doublet: the barrier clips its first lobe against a
boundary and lets the second, backwards, through, and the proxy moved against the step by
tens of centimetres. The default feeds forward no acceleration: the PD and the filtered
reference velocity push only along the step.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox.mailbox import Mailbox
from sandbox.paths import DEFAULT_SCENE
from sandbox.run.runner import run_scene
from sandbox.safety import Boundary, SafetyConfig, SafetyLayer
from sandbox.scene import load_scene, scene_from_dict
from sandbox.ui.engine import Engine

AGAINST_TOLERANCE = 0.002  # [m] the largest displacement against the step allowed


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def against(positions: np.ndarray, start: np.ndarray, direction: np.ndarray) -> float:
    """How far the proxy went against the step [m] (>= 0): the largest negative
    displacement from `start` along `direction`."""
    return float(max(0.0, -np.min((np.asarray(positions) - start) @ direction, initial=0.0)))


DIRECTIONS = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: math.hypot(*v) > 0.2)


@settings(max_examples=150, deadline=None)
@given(
    direction=DIRECTIONS,
    length=st.floats(0.1, 0.7),
    method=st.sampled_from(["ia-acbf", "cbf", "none"]),
    sphere=st.sampled_from(["none", "into", "past"]),
)
def test_a_step_never_moves_the_proxy_against_it(direction, length, method, sphere):
    start = np.array([0.45, 0.0, 0.25])
    u = unit(np.array(direction))
    target = start + length * u
    boundaries = []
    if sphere == "into":  # the step ends inside a sphere
        boundaries = [Boundary("b", target, 0.05)]
    elif sphere == "past":  # a sphere beside the path, halfway
        side = unit(np.cross(u, [0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.cross(u, [1, 0, 0]))
        boundaries = [Boundary("b", start + 0.5 * length * u + 0.06 * side, 0.05)]
    layer = SafetyLayer(SafetyConfig(method=method), boundaries, start)
    for _ in range(10):  # at rest on the start first
        layer.step(start)
    positions = [layer.step(target).position for _ in range(750)]
    assert against(np.array(positions), start, u) <= AGAINST_TOLERANCE


def step_scene(start: np.ndarray, target: np.ndarray, ball: np.ndarray) -> dict:
    """The Panda with a floating ball (r = 2 cm, r0 = 5 cm) at `ball`, and a scripted reference
    that holds `start` for 0.5 s and jumps to `target` in one tick."""
    return {
        "version": 1,
        "name": "step",
        "robot": "panda",
        "duration_s": 2.0,
        "leader": {
            "kind": "scripted",
            "waypoints": [
                {"t": 0.0, "p": start.tolist()},
                {"t": 0.5, "p": start.tolist()},
                {"t": 0.502, "p": target.tolist()},
            ],
        },
        "objects": [
            {
                "name": "ball",
                "shape": "sphere",
                "radius": 0.02,
                "position": ball.tolist(),
                "movable": False,
                "boundary_radius": 0.05,
            }
        ],
    }


@settings(max_examples=20, deadline=None)
@given(
    direction=DIRECTIONS,
    length=st.floats(0.1, 0.7),
    sphere=st.sampled_from(["into", "past"]),
    method=st.sampled_from(["ia-acbf", "cbf"]),
)
def test_a_scripted_step_never_moves_the_proxy_against_it(direction, length, sphere, method):
    """The default scene keys (physical barriers on): a step may leave the workspace or end
    under the table; the barriers stop the proxy, never send it back."""
    start = np.array([0.5, 0.0, 0.3])
    u = unit(np.array(direction))
    target = start + length * u
    if sphere == "into":
        ball = np.clip(target, [0.35, -0.4, 0.08], [0.65, 0.4, 0.5])
    else:  # beside the path, halfway, 6 cm off it
        side = unit(np.cross(u, [0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.cross(u, [1, 0, 0]))
        ball = np.clip(start + 0.5 * length * u + 0.06 * side, [0.35, -0.4, 0.08], [0.65, 0.4, 0.5])
    if np.linalg.norm(ball - start) < 0.1:  # the start must be clear of the sphere and hand
        ball = ball + 0.1 * unit(ball - start + 1e-9)
    data = step_scene(start, target, ball)
    data["safety"] = {"method": method}
    run = run_scene(scene_from_dict(data, "test_steps"))
    arrays = run.trace.arrays()
    after = arrays["t"] >= 0.5
    p_step = arrays["p_proxy"][np.argmax(after)]
    assert against(arrays["p_proxy"][after], p_step, u) <= AGAINST_TOLERANCE


@settings(max_examples=15, deadline=None)
@given(
    direction=DIRECTIONS,
    length=st.floats(0.1, 0.7),
    ball=st.integers(0, 3),
    past=st.booleans(),
)
def test_a_gizmo_jump_never_moves_the_proxy_against_it(direction, length, ball, past):
    """The page's gizmo dragged in one step, as `serve` runs it (the loop reads the gizmo's
    mailbox): from where it was held, onto one of the ball task's balls or 7 cm past it."""
    scene = load_scene(DEFAULT_SCENE)
    u = unit(np.array(direction))
    side = unit(np.cross(u, [0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.cross(u, [1, 0, 0]))
    centre = scene.objects[ball].position + (0.07 * side if past else 0.0)
    gizmo, snapshots = Mailbox(4), Mailbox(4096)
    engine = Engine(scene, gizmo, snapshots, generation=1)
    try:
        held = np.clip(centre - length * u, [0.32, -0.45, 0.05], [0.68, 0.45, 0.5])
        gizmo.write(np.array([*held, 0.0]))
        for _ in range(750):  # 1.5 s to get there (or as near as the barriers allow)
            engine.tick(0.0)
        p_step = engine.safety.position
        u = unit(centre - p_step)  # the jump: from where the proxy is onto the ball
        gizmo.write(np.array([*centre, 0.0]))
        positions = []
        for _ in range(750):
            engine.tick(0.0)
            positions.append(engine.safety.position)
    finally:
        engine.close()
    assert against(np.array(positions), p_step, u) <= AGAINST_TOLERANCE


def test_the_feed_forward_of_a_step_is_what_drove_the_proxy_backwards():
    """The measured case: the ball scene's step down onto a sphere, with the reference
    acceleration fed forward, takes the proxy upwards first; without it, never."""
    start, target = np.array([0.45, 0.0, 0.25]), np.array([0.45, 0.0, 0.03])
    rise = {}
    for feedforward in (True, False):
        config = SafetyConfig(reference_acceleration=feedforward)
        layer = SafetyLayer(config, [Boundary("b", [0.45, 0.0, 0.03], 0.05)], start)
        layer.step(start)
        top = start[2]
        for _ in range(500):
            top = max(top, float(layer.step(target).position[2]))
        rise[feedforward] = top - start[2]
    assert rise[True] > 0.02  # against the command: upwards by centimetres
    assert rise[False] <= AGAINST_TOLERANCE
    assert SafetyConfig().reference_acceleration is False  # the default is the safe one
