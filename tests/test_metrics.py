"""What a run measures, against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from sandbox.run.metrics import (
    ADAPTED_M,
    adaptation_times,
    distance_to_polyline,
    episodes,
    point_clearance,
)
from sandbox.scene import ObjectSpec


def test_distance_to_polyline_closed_forms():
    vertices = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    points = np.array([[0.5, 0.2, 0], [1.3, 0.5, 0], [-1.0, 0, 0], [0.5, 0.5, 0.5], [2, 2, 0]])
    expected = [0.2, 0.3, 1.0, np.hypot(0.5, 0.5), np.hypot(1.0, 1.0)]
    assert distance_to_polyline(points, vertices) == pytest.approx(expected)
    assert distance_to_polyline(points[:1], vertices[:1]) == pytest.approx([np.hypot(0.5, 0.2)])


def test_point_clearance_of_spheres_and_boxes():
    ball = ObjectSpec(name="b", shape="sphere", position=np.array([1.0, 0, 0]), radius=0.1)
    pts = np.array([[1.3, 0, 0], [1.0, 0.05, 0], [1.0, 0, 0.4]])
    assert point_clearance(pts, ball) == pytest.approx([0.2, -0.05, 0.3])
    assert point_clearance(pts, ball, planar=True) == pytest.approx([0.2, -0.05, -0.1])
    box = ObjectSpec(name="x", shape="box", position=np.zeros(3), size=np.array([0.2, 0.4, 0.6]))
    pts = np.array([[0.3, 0, 0], [0.3, 0.4, 0], [0.05, 0.0, 0.0], [0.0, 0.0, 0.29]])
    expected = [0.2, np.hypot(0.2, 0.2), -0.05, -0.01]
    assert point_clearance(pts, box) == pytest.approx(expected)


def test_episodes_counts_runs_of_true():
    assert episodes(np.array([], bool)) == 0
    assert episodes(np.array([0, 1, 1, 0, 1, 0, 0, 1], bool)) == 3
    assert episodes(np.array([1, 1, 1], bool)) == 1


def test_adaptation_times_from_the_first_touch_to_a_1_cm_shrink():
    """Boundary 0: touched (h~ <= h_ref) at tick 3, shrunk by 1 cm at tick 7; boundary 1:
    touched but never shrunk; boundary 2: shrunk (by another means) but never touched."""
    t = np.arange(10) * 0.5
    h_ref = 0.0025
    h_tilde = np.full((10, 3), 0.05)
    h_tilde[3:, 0] = h_ref  # inclusive, as Event 2
    h_tilde[5:, 1] = 0.0
    delta_h = np.zeros((10, 3))
    delta_h[6, 0] = ADAPTED_M - 1e-9
    delta_h[7:, 0] = ADAPTED_M
    delta_h[:, 2] = 0.02
    assert adaptation_times(t, h_tilde, delta_h, h_ref) == [pytest.approx(2.0), None, None]
    assert adaptation_times(t[:0], h_tilde[:0], delta_h[:0], h_ref) == [None, None, None]
