"""The hand, not the point: grasps on a layout where a neighbour lies 65 mm from the target,
on the line the open fingers reach along, with the real Panda in PyBullet.

The paper's layer keeps the proxy out of the neighbour's boundary and yet an open finger
touches it; the physical barriers keep every sphere of the hand off it, and the
pick-and-place operator, which turns the hand as a person would, sorts such a layout with
no contact.
"""

from __future__ import annotations

import pytest

from sandbox.run.runner import run_scene
from sandbox.scene import scene_from_dict
from sandbox.studies import exp2
from sandbox.studies.exp2 import Ball, Move

NEIGHBOUR_GAP = 0.065  # [m] centre to centre, along world y (the fingers' line at yaw 0)


def naive_grasp(physical: bool) -> dict:
    """A scripted descent into the target at yaw 0, close, lift: the neighbour 65 mm away
    along the fingers' line."""
    target, neighbour = (0.45, 0.0, 0.025), (0.45, NEIGHBOUR_GAP, 0.025)
    return {
        "version": 1,
        "name": "naive-grasp",
        "robot": "panda",
        "duration_s": 6.0,
        "safety": {"method": "ia-acbf", "physical_barriers": physical},
        "leader": {
            "kind": "scripted",
            "waypoints": [
                {"t": 0.0, "p": [0.45, 0.0, 0.15]},
                {"t": 1.5, "p": list(target)},
                {"t": 3.5, "p": list(target)},
                {"t": 5.0, "p": [0.45, 0.0, 0.15]},
            ],
            "gripper": [{"t": 0.0, "action": "open"}, {"t": 3.5, "action": "close"}],
        },
        "objects": [
            {
                "name": "target",
                "shape": "sphere",
                "radius": 0.025,
                "position": list(target),
                "color": "red",
                "role": "object",
                "boundary_radius": 0.05,
            },
            {
                "name": "neighbour",
                "shape": "sphere",
                "radius": 0.025,
                "position": list(neighbour),
                "color": "hotpink",
                "role": "obstacle",
                "boundary_radius": 0.05,
            },
        ],
    }


@pytest.fixture(scope="module")
def grasps():
    return {
        physical: run_scene(scene_from_dict(naive_grasp(physical), "naive-grasp")).metrics
        for physical in (True, False)
    }


def test_the_papers_layer_alone_lets_the_open_finger_touch_the_neighbour(grasps):
    m = grasps[False]
    assert m["collisions"] >= 1
    assert m["min_clearance_m"]["neighbour"] <= 0.0005
    assert m["max_delta_h_m"]["neighbour"] == 0.0  # its caution was never shrunk


def test_the_physical_barriers_keep_the_hand_off_the_neighbour(grasps):
    m = grasps[True]
    assert m["collisions"] == 0
    assert m["min_clearance_m"]["neighbour"] >= 0.002
    assert m["physical_violations"] == 0
    assert m["table_contacts"] == 0
    assert m["max_delta_h_m"]["neighbour"] == 0.0


def hidden_layout() -> dict:
    """The layout with a neighbour beside the first ball along the fingers' line."""
    balls = (
        Ball("red1", "red", 0.44, -0.17, 0.025),
        Ball("pink1", "hotpink", 0.44, -0.17 + NEIGHBOUR_GAP, 0.025),
        Ball("pink2", "hotpink", 0.58, 0.14, 0.025),
        Ball("red2", "red", 0.58, 0.04, 0.025),
    )
    moves = (Move("red1", "pink1"), Move("pink2", "red2"))
    return exp2.scene_dict(balls, moves)


def test_the_operator_turns_the_hand_and_sorts_the_layout():
    result = run_scene(scene_from_dict(hidden_layout(), "hidden"))
    m = result.metrics
    assert m["task_success"] is True
    assert m["collisions"] == 0
    assert m["table_contacts"] == 0
    assert m["physical_violations"] == 0
    yaw = result.trace.arrays()["yaw"]
    assert abs(yaw).max() > 0.5  # it did turn the hand
    for name in ("pink1", "red2"):  # no obstacle's caution shrank
        assert m["max_delta_h_m"][name] == 0.0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_hand_with_2_mm_of_tremor_sorts_the_layout_with_the_defaults(seed):
    """The shipped defaults (no `safety` keys but the method) under 2 mm RMS of tremor: sorted,
    no contact, no obstacle's caution shrunk."""
    data = hidden_layout()
    data["leader"]["operator"] = {"tremor_mm": 2.0, "seed": seed}
    m = run_scene(scene_from_dict(data, "hidden-tremor")).metrics
    assert m["task_success"] is True
    assert m["collisions"] == 0 and m["table_contacts"] == 0
    assert m["physical_violations"] == 0
    assert all(m["max_delta_h_m"][name] <= 1e-3 for name in ("pink1", "red2"))
