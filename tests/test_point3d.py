"""The paper's Simulations 2-3 as it gives them: a tool-point robot (`robot: point3d`) past
boxes at the paper's centres, on the shipped layouts and on nearby ones (boxes moved by a
few millimetres, the pair turned by a few degrees about its midpoint), with every variant of
the study (`boxes.VARIANTS`: IA-ACBF with the default intention detection and with the
paper's events, the classical CBF, the APF)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox.follower.point import PointFollower
from sandbox.run.runner import run_scene
from sandbox.scene import load_scene
from sandbox.studies.boxes import run_variants
from sandbox.studies.report import scene_path

#: IA-ACBF with the default intention detection and with the paper's events.
IA_ACBF = ("ia-acbf", "ia-acbf-none")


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
    """The metrics of each variant's run, by variant."""
    return {k: run.metrics for k, run in run_variants(scene_path(scene_file), overrides).items()}


@pytest.mark.parametrize("layout", list(layouts("sim2_paper.yaml")))
def test_sim2_paper_layout_cbf_trapped_apf_through_ia_acbf_best(layout):
    m = outcomes("sim2_paper.yaml", layouts("sim2_paper.yaml")[layout])
    assert set(IA_ACBF) <= set(m)  # both intention detections ran
    assert m["cbf"]["reached_goal"] is False  # trapped in the spheres' pocket
    assert m["apf"]["reached_goal"]
    for k in IA_ACBF:
        assert m[k]["reached_goal"], k
        assert m[k]["max_path_error_m"] < m["apf"]["max_path_error_m"], k
        assert max(m[k]["max_delta_h_m"].values()) > 0.01, k  # it got through by adapting
    assert all(m[k]["collisions"] == 0 for k in m)  # the tool point never enters a box


@pytest.mark.parametrize("layout", list(layouts("sim3_paper.yaml")))
def test_sim3_paper_layout_all_through_ia_acbf_smallest_error(layout):
    m = outcomes("sim3_paper.yaml", layouts("sim3_paper.yaml")[layout])
    assert set(IA_ACBF) <= set(m)  # both intention detections ran
    assert all(m[k]["reached_goal"] for k in m)
    for k in IA_ACBF:
        assert m[k]["max_path_error_m"] < min(
            m["cbf"]["max_path_error_m"], m["apf"]["max_path_error_m"]
        ), k
    assert all(m[k]["collisions"] == 0 for k in m)


MOVE = st.floats(-0.003, 0.003)


@settings(max_examples=24, deadline=None)
@given(
    scene_file=st.sampled_from(["sim2_paper.yaml", "sim3_paper.yaml"]),
    detection=st.sampled_from(["lowpass-hysteresis", "none"]),
    moves=st.tuples(MOVE, MOVE, MOVE, MOVE),
    tremor_mm=st.floats(0.0, 1.5),
    seed=st.integers(0, 2**31),
)
def test_the_paper_layouts_keep_2_mm_from_the_boxes_under_tremor(
    scene_file, detection, moves, tremor_mm, seed
):
    """IA-ACBF on the paper's layouts, each box moved by up to 3 mm in x and y, with up to
    1.5 mm RMS of tremor: the tool point reaches the goal and keeps at least 2 mm from
    every box (the boxes' Delta h_max keeps their spheres 3.8 mm outside their section)."""
    scene = load_scene(scene_path(scene_file))
    o1, o2 = (o.position for o in scene.objects)
    overrides = [
        f"objects.o1.position=[{o1[0] + moves[0]}, {o1[1] + moves[1]}, {o1[2]}]",
        f"objects.o2.position=[{o2[0] + moves[2]}, {o2[1] + moves[3]}, {o2[2]}]",
        f"safety.intention_filter={detection}",
        f"leader.operator.tremor_mm={tremor_mm}",
        f"leader.operator.seed={seed}",
    ]
    m = run_scene(load_scene(scene_path(scene_file), overrides)).metrics
    assert m["reached_goal"] is True
    assert min(m["min_clearance_m"].values()) >= 0.002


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
