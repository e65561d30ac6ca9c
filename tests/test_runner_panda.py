"""Headless Panda runs through the shared control loop (real PyBullet)."""

from __future__ import annotations

import json

import numpy as np
from test_cli import sandbox, write

from sandbox.run.runner import run_scene
from sandbox.run.session import build_follower
from sandbox.scene import scene_from_dict

FREE = {
    "version": 1,
    "name": "free-line",
    "robot": "panda",
    "duration_s": 2.5,
    "safety": {"method": "ia-acbf"},
    "leader": {
        "waypoints": [{"t": 0.0, "p": [0.45, -0.1, 0.25]}, {"t": 2.0, "p": [0.45, 0.1, 0.25]}]
    },
    "objects": [
        {
            "name": "ball",
            "shape": "sphere",
            "radius": 0.03,
            "color": "red",
            "position": [0.6, 0.2, 0.03],
            "boundary_radius": 0.05,
        }
    ],
    "task": {"kind": "reach_goal", "goal": [0.45, 0.1, 0.25], "tolerance": 0.01},
}


def test_free_space_run_tracks_the_reference_and_writes_contract_metrics(tmp_path):
    result = run_scene(scene_from_dict(FREE, "inline"), out_dir=tmp_path)
    m = result.metrics
    assert m["robot"] == "panda" and m["steps"] == 1250
    assert m["reached_goal"] is True
    assert m["max_path_error_m"] < 0.005  # 0.1 m/s in free space
    assert m["collisions"] == 0 and m["qp_failures"] == 0
    assert 0.05 < m["min_clearance_m"]["ball"] <= 0.1  # recorded as at most the query range
    assert (tmp_path / "metrics.json").exists() and (tmp_path / "trace.npz").exists()
    trace = np.load(tmp_path / "trace.npz")
    assert trace["p_follower"].shape == (1250, 3)


def test_direct_framework_drives_the_panda_itself():
    scene = scene_from_dict({**FREE, "safety": {"method": "cbf", "framework": "direct"}}, "inline")
    result = run_scene(scene)
    arrays = result.trace.arrays()
    assert result.metrics["reached_goal"] is True
    # in the direct framework the layer's state is the robot's own tool point
    assert np.allclose(arrays["p_proxy"][:-1], arrays["p_follower"][1:], atol=2e-3)


def test_scene_gripper_yaw_turns_the_robots_hand():
    scene = scene_from_dict({**FREE, "follower": {"gripper_yaw_deg": 90}}, "inline")
    follower, world = build_follower(scene)
    with world:
        follower.reset(scene.leader.points[0])
        orientation = world.client.getLinkState(follower.body_id, 11)[5]
        rotation = np.array(world.client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        np.testing.assert_allclose(rotation[:, 1], [1.0, 0.0, 0.0], atol=1e-4)  # fingers along x
    assert run_scene(scene).metrics["max_path_error_m"] < 0.005


FAR = (
    "version: 1\nname: far\nrobot: panda\nduration_s: 2.0\nleader:\n  waypoints:\n"
    "    - {t: 0.0, p: [0.45, 0.0, 0.25]}\n    - {t: 1.0, p: [1.5, 0.0, 0.2]}\n"
)


def test_unreachable_waypoints_are_refused_by_check_and_run_without_physical_barriers(tmp_path):
    path = write(tmp_path, FAR + "safety: {physical_barriers: false}\n")
    message = (
        f"error: {path}: leader.waypoints[1].p: [1.5, 0, 0.2] is out of the Panda's reach "
        "with the gripper pointing down; reachable points lie within about 0.85 m of the "
        "shoulder (0, 0, 0.333) and 0.15 m or more from the base axis, above the ground "
        "(with safety.physical_barriers: true the proxy stays in the workspace instead)\n"
    )
    for command in ("check", "run"):
        result = sandbox(command, str(path))
        assert result.returncode == 2
        assert result.stderr == message


def test_with_physical_barriers_a_reference_out_of_reach_holds_the_proxy_in_the_workspace(
    tmp_path,
):
    path = write(tmp_path, FAR)
    assert sandbox("check", str(path)).returncode == 0
    out = tmp_path / "out"
    assert sandbox("run", str(path), "--out", str(out)).returncode == 0
    trace = np.load(out / "trace.npz")
    assert trace["p_proxy"][:, 0].max() <= 0.7 + 1e-3  # the workspace box's face
    assert trace["p_follower"][:, 0].max() <= 0.7 + 0.01  # and the arm followed it there
    assert json.loads((out / "metrics.json").read_text())["physical_violations"] == 0
