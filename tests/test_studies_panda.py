"""Simulations 2 and 3 and Experiment 1 on the Panda reproduce the paper's outcomes.

Headless scripted runs (`run_scene`), judged from their metrics. Each outcome is checked on
the shipped scene (through `reproduce`, which also writes the tables and plots) and on
nearby set-ups, with the scene's safety parameters unchanged, so that no outcome rests on
one tuned case: the boxes moved by a centimetre (Simulations 2, 3), the gripper turned by
15 degrees either way (Experiment 1).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sandbox.scene import load_scene
from sandbox.studies import run_study
from sandbox.studies.boxes import VARIANTS, gripper_radius, run_variants, summarize
from sandbox.studies.exp1 import evaluate, run_cases
from sandbox.studies.report import scene_path

#: Nearby layouts run for 8.5 s instead of 10: the operator's line ends at 7 s and every
#: method that gets through is at the goal by 7.5 s; a trapped CBF stays trapped.
NEARBY_DURATION = "duration_s=8.5"


def moved(scene_file: str, moves: dict[str, tuple[float, float]]) -> list[str]:
    """`--set` overrides moving the named boxes by (dx, dy) [m] from their scene positions."""
    scene = load_scene(scene_path(scene_file))
    positions = {o.name: o.position for o in scene.objects}
    overrides = []
    for name, (dx, dy) in moves.items():
        x, y, z = positions[name]
        overrides.append(f"objects.{name}.position=[{x + dx:.4f}, {y + dy:.4f}, {z:.4f}]")
    return overrides


@pytest.fixture(scope="module")
def sim2(tmp_path_factory):
    out = tmp_path_factory.mktemp("studies")
    return run_study("sim2", out), out / "sim2"


@pytest.fixture(scope="module")
def sim3(tmp_path_factory):
    out = tmp_path_factory.mktemp("studies")
    return run_study("sim3", out), out / "sim3"


@pytest.fixture(scope="module")
def exp1(tmp_path_factory):
    out = tmp_path_factory.mktemp("studies")
    return run_study("exp1", out), out / "exp1"


#: IA-ACBF with the default intention detection and with the paper's events.
IA_ACBF = ("ia-acbf", "ia-acbf-none")


def check_crowded(results: dict[str, dict]) -> None:
    """Simulation 2's outcome: CBF trapped, APF through with a larger error, IA-ACBF (with
    either intention detection) best."""
    cbf, apf = results["cbf"], results["apf"]
    assert not cbf["reached_goal"]  # trapped in the pocket between the overlapping spheres
    assert cbf["final_distance_to_goal_m"] > 0.1
    assert apf["reached_goal"]
    for key in IA_ACBF:
        ia = results[key]
        assert ia["reached_goal"], key
        assert ia["max_path_error_m"] < apf["max_path_error_m"], key
        # against the reference in time, as the paper's CBF figure: the trapped CBF is worst
        assert ia["max_tracking_error_m"] < apf["max_tracking_error_m"], key
        assert ia["max_tracking_error_m"] < cbf["max_tracking_error_m"], key
        assert ia["max_delta_h_m"]["o1"] > 0.0, key  # it got through by shrinking the spheres
    for key in VARIANTS:  # no robot link ever touches a box
        assert results[key]["collisions"] == 0, key
        assert min(results[key]["min_clearance_m"].values()) > 1e-3, key


def check_separated(results: dict[str, dict]) -> None:
    """Simulation 3's outcome: everyone through, IA-ACBF (with either intention detection)
    with the smallest error."""
    for key in VARIANTS:
        assert results[key]["reached_goal"], key
        assert results[key]["collisions"] == 0, key
        assert min(results[key]["min_clearance_m"].values()) > 1e-3, key
    for key in IA_ACBF:
        ia = results[key]["max_path_error_m"]
        assert ia < results["cbf"]["max_path_error_m"], key
        assert ia < results["apf"]["max_path_error_m"], key


def check_files(folder, names) -> None:
    for name in ("results.json", "table.md", *names):
        assert (folder / name).stat().st_size > 0, name


def test_sim2_crowded_boxes_trap_the_cbf_and_ia_acbf_gets_through_best(sim2):
    results, folder = sim2
    check_crowded(results["methods"])
    check_files(folder, ("path_3d.png", "path_xy.png", "error.png", "delta_h.png"))
    written = json.loads((folder / "results.json").read_text())
    for layout in (written, written["paper_layout"]):  # both IA-ACBF detections, on each
        assert list(layout["methods"]) == list(VARIANTS)
    for key in VARIANTS:  # our figures are written, and each outcome is the paper's
        ours = written["methods"][key]
        assert ours["max_tracking_error_m"] == results["methods"][key]["max_tracking_error_m"]
        assert ours["reached_goal"] == ours["paper"]["reached_goal"], key
    assert "safety.intention_filter=none" in written["methods"]["ia-acbf-none"]["overrides"]


@pytest.mark.parametrize(
    "moves",
    [
        {"o1": (0.01, 0.0), "o2": (0.01, 0.0)},  # the line 1 cm nearer o1's centre
        {"o1": (-0.01, 0.0), "o2": (-0.01, 0.0)},  # ... 1 cm further from it
        {"o2": (-0.007, 0.007)},  # o2 1 cm across the diagonal, towards the line
    ],
    ids=["both boxes x+1cm", "both boxes x-1cm", "o2 1cm across the diagonal"],
)
def test_sim2_outcome_holds_for_nearby_layouts(moves):
    overrides = [*moved("sim2_crowded.yaml", moves), NEARBY_DURATION]
    runs = run_variants(scene_path("sim2_crowded.yaml"), overrides)
    check_crowded({key: summarize(run) for key, run in runs.items()})


def test_sim3_separated_boxes_everyone_through_ia_acbf_best(sim3):
    results, folder = sim3
    check_separated(results["methods"])
    check_files(folder, ("path_3d.png", "path_xy.png", "error.png", "delta_h.png"))


@pytest.mark.parametrize("dx", [-0.01, 0.01], ids=["both boxes x-1cm", "both boxes x+1cm"])
def test_sim3_outcome_holds_for_nearby_layouts(dx):
    overrides = [*moved("sim3_separated.yaml", {"o1": (dx, 0.0), "o2": (dx, 0.0)}), NEARBY_DURATION]
    runs = run_variants(scene_path("sim3_separated.yaml"), overrides)
    check_separated({key: summarize(run) for key, run in runs.items()})


def test_reproduce_prints_the_papers_figures_beside_ours(sim2, sim3, exp1):
    # run_study printed while the fixtures ran; table.md holds the same table
    assert "(0.189)" in (sim2[1] / "table.md").read_text()
    sim3_table = (sim3[1] / "table.md").read_text()
    for key in IA_ACBF:  # each IA-ACBF row, on each layout, beside the paper's IA-ACBF
        assert sim3_table.count(f"| {VARIANTS[key].label} |") == 2, key
    assert sim3_table.count("(0.041)") == 4
    table = (exp1[1] / "table.md").read_text()
    assert "(0.0386)" in table and "(0.0134)" in table and "(0.005)" in table


def test_the_scenes_safety_spheres_keep_the_closed_gripper_off_the_boxes():
    # the smallest sphere IA-ACBF may shrink a box's boundary to is r0 - delta_h_max
    needed, _ = gripper_radius([0.08, 0.02, 0.06], clearance=0.002)
    assert needed > 0.06  # the paper's r = 0.06 is too small for the Panda's gripper
    for yaw in (0.0, math.pi / 4, math.pi / 2):  # the paper's 8-cm boxes: the hand overhangs
        assert gripper_radius([0.08, 0.02, 0.08], yaw=yaw, step_deg=5.0)[0] > 0.1, yaw
    for scene_file in ("sim2_crowded.yaml", "sim3_separated.yaml"):
        for o in load_scene(scene_path(scene_file)).objects:
            assert o.boundary_radius - o.adaptation["delta_h_max"] >= needed, (scene_file, o.name)


def check_payload(cases: dict[str, dict]) -> None:
    """Experiment 1's outcome: the proxy framework is robust to the payload; the heavier
    proxy behind the 1-kg barrier is smoother but comes closer to the obstacle."""
    # set 1: under the payload the proxy framework stays closer to the no-payload baseline
    assert cases["1"]["mean_error_m"] == 0.0
    assert cases["3"]["mean_error_m"] < cases["2"]["mean_error_m"]
    # ... and keeps the gripper further off the ball than the direct CBF does
    assert cases["3"]["min_clearance_m"] > cases["2"]["min_clearance_m"] + 2e-3
    for name in ("1", "3", "4", "5"):  # only the direct CBF under the payload may touch
        assert cases[name]["collisions"] == 0, name
    # set 2 (the paper's case 4: case 3's barrier, designed for 1 kg, filters a 5-kg proxy)
    light, heavy = cases["3"], cases["4"]
    assert heavy["proxy_obstacle_distance_m"] < light["proxy_obstacle_distance_m"] - 0.004
    assert heavy["tool_obstacle_distance_m"] < light["tool_obstacle_distance_m"] - 0.004
    assert heavy["proxy_boundary_margin_m"] < -0.003  # it overruns its boundary
    assert heavy["mean_error_m"] > light["mean_error_m"]  # paper: 0.0238 vs 0.0134
    # smoother: the robot's tool point over the run and near the obstacle (paper Fig. 8b),
    # and the proxy's own path near the obstacle
    assert heavy["rms_jerk_mps3"] < 0.8 * light["rms_jerk_mps3"]
    assert heavy["near_obstacle_rms_jerk_mps3"] < 0.8 * light["near_obstacle_rms_jerk_mps3"]
    assert (
        heavy["proxy_near_obstacle_rms_jerk_mps3"]
        < 0.8 * light["proxy_near_obstacle_rms_jerk_mps3"]
    )


def test_exp1_proxy_framework_is_robust_and_the_heavier_proxy_smoother_but_closer(exp1):
    results, folder = exp1
    check_payload(results["cases"])
    check_files(
        folder, ("trajectories.png", "error.png", "obstacle_distance.png", "smoothness.png")
    )


@pytest.mark.parametrize("yaw", [75, 105])
def test_exp1_outcome_holds_for_nearby_gripper_yaws(yaw):
    check_payload(evaluate(run_cases([f"follower.gripper_yaw_deg={yaw}"])))


def test_exp1_heavier_proxy_behind_its_own_barrier_is_smoother_and_held(exp1):
    cases = exp1[0]["cases"]
    light, heavy = cases["3"], cases["5"]
    assert heavy["rms_jerk_mps3"] < 0.9 * light["rms_jerk_mps3"]
    assert heavy["rms_acceleration_mps2"] < light["rms_acceleration_mps2"]
    assert heavy["mean_error_m"] > light["mean_error_m"]
    boundary = 0.06 - 0.03  # boundary radius - ball radius [m]
    for case in (light, heavy):
        assert case["proxy_obstacle_distance_m"] == pytest.approx(boundary, abs=1e-3)
        assert case["proxy_boundary_margin_m"] > -1e-3


def test_the_payloads_force_on_the_hand_is_its_weight_at_rest_and_swings_with_the_sweep():
    """Fig. 6b's disturbance: m g while the arm waits, more and less while it sweeps."""
    from sandbox.studies.exp1 import CASES, disturbance_force

    t, force = disturbance_force(CASES["3"][3])
    weight = 0.5 * 9.81  # the shipped scene's payload: 0.5 kg
    resting = np.linalg.norm(force[(t > 0.2) & (t < 0.5)], axis=1)
    np.testing.assert_allclose(resting, weight, rtol=0.05, atol=1e-9)
    magnitude = np.linalg.norm(force, axis=1)
    assert magnitude.max() > 1.5 * weight and magnitude.min() < 0.7 * weight
    assert np.all(np.isfinite(force)) and force.shape == (len(t), 3)
