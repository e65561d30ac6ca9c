"""The paper's Simulations 2-3 as it gives them: a tool-point robot (`robot: point3d`) past
boxes at the paper's centres, on the shipped layouts and on nearby ones (boxes moved by a
few millimetres, the pair turned by a few degrees about its midpoint)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sandbox.follower.point import PointFollower
from sandbox.run.runner import run_scene
from sandbox.scene import load_scene
from sandbox.studies.report import scene_path


def layouts(scene_file: str) -> dict[str, list[str]]:
    """--set overrides of the box centres: the paper's, moved, turned."""
    scene = load_scene(scene_path(scene_file))
    centres = np.array([o.position for o in scene.objects])  # (2, 3)
    mid = centres.mean(axis=0)

    def sets(points: np.ndarray) -> list[str]:
        return [
            f"objects.o{i + 1}.position=[{p[0]!r},{p[1]!r},{p[2]!r}]"
            for i, p in enumerate(points.tolist())
        ]

    def turned(deg: float) -> np.ndarray:
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        d = centres - mid
        return mid + np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)

    return {
        "paper": [],
        "moved +x 5 mm": sets(centres + [0.005, 0.0, 0.0]),
        "moved -y 5 mm": sets(centres + [0.0, -0.005, 0.0]),
        "turned +3 deg": sets(turned(3.0)),
        "turned -3 deg": sets(turned(-3.0)),
    }


def outcomes(scene_file: str, overrides: list[str]) -> dict[str, dict]:
    return {
        m: run_scene(load_scene(scene_path(scene_file), [*overrides, f"safety.method={m}"])).metrics
        for m in ("ia-acbf", "cbf", "apf")
    }


@pytest.mark.parametrize("layout", list(layouts("sim2_paper.yaml")))
def test_sim2_paper_layout_cbf_trapped_apf_through_ia_acbf_best(layout):
    m = outcomes("sim2_paper.yaml", layouts("sim2_paper.yaml")[layout])
    assert m["cbf"]["reached_goal"] is False  # trapped in the spheres' pocket
    assert m["apf"]["reached_goal"] and m["ia-acbf"]["reached_goal"]
    assert m["ia-acbf"]["max_path_error_m"] < m["apf"]["max_path_error_m"]
    assert all(m[k]["collisions"] == 0 for k in m)  # the tool point never enters a box
    assert max(m["ia-acbf"]["max_delta_h_m"].values()) > 0.01  # it got through by adapting


@pytest.mark.parametrize("layout", list(layouts("sim3_paper.yaml")))
def test_sim3_paper_layout_all_through_ia_acbf_smallest_error(layout):
    m = outcomes("sim3_paper.yaml", layouts("sim3_paper.yaml")[layout])
    assert all(m[k]["reached_goal"] for k in m)
    assert m["ia-acbf"]["max_path_error_m"] < min(
        m["cbf"]["max_path_error_m"], m["apf"]["max_path_error_m"]
    )
    assert all(m[k]["collisions"] == 0 for k in m)


def test_the_point3d_robot_tracks_in_space_and_point2d_stays_in_its_plane():
    """The same PD on a 3-D target: point3d follows z, point2d keeps z = 0."""
    target, rest = (0.1, 0.2, 0.3), (0.0, 0.0, 0.0)
    for planar, z in ((False, 0.3), (True, 0.0)):
        follower = PointFollower(dt=0.002, planar=planar)
        follower.reset(np.zeros(3))
        for _ in range(1000):  # 2 s at 50 rad/s, critically damped: settled
            follower.command(target, rest)
            follower.step()
        np.testing.assert_allclose(follower.tool_point(), [0.1, 0.2, z], rtol=0, atol=1e-6)
