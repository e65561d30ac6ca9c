"""A step of the reference (a gizmo jump, a device that reconnects, a replay that seeks) never
drives the proxy against the command.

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

from sandbox.safety import Boundary, SafetyConfig, SafetyLayer

AGAINST_TOLERANCE = 0.002  # [m] the largest displacement against the step allowed


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@settings(max_examples=150, deadline=None)
@given(
    direction=st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: math.hypot(*v) > 0.2),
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
    against = 0.0
    for _ in range(750):
        out = layer.step(target)
        against = min(against, float((out.position - start) @ u))
    assert against >= -AGAINST_TOLERANCE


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
