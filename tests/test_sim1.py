"""Simulation 1 reproduces the paper's qualitative result (Table I, Fig. 2).

Judged on this project's own figures and the relations the study claims between them
(docs/studies.md), never on the paper's numbers, which the study only prints beside ours.
"""

from __future__ import annotations

import json

import numpy as np

from sandbox.run.runner import run_scene
from sandbox.scene import load_scene
from sandbox.studies import run_study
from sandbox.studies.report import scene_path
from sandbox.studies.sim1 import CASES

#: The paper's error reduction of the proxy framework over the direct CBF (Table I).
PAPER_REDUCTION = 0.378


def test_proxy_framework_is_robust_where_the_direct_cbf_is_not(tmp_path, capsys):
    results = run_study("sim1", tmp_path)
    printed = capsys.readouterr().out
    assert printed.startswith("intention detection: not used")  # no IA-ACBF case
    baseline, direct, proxy = (results["cases"][case] for case in ("1", "2", "3"))
    # the baseline itself is safe and gets there
    assert baseline["robot_penetrations"] == 0 and baseline["reached_goal"]
    # the direct CBF under mass error and disturbance enters both obstacles, by millimetres
    # (it brakes with the nominal mass), as the run's own contact count says too
    assert direct["robot_penetrations"] >= 1
    assert direct["robot_max_depth_m"] > 1e-3
    assert direct["metrics"]["collisions"] >= 1
    assert direct["metrics"]["boundary_violations"] > 0
    # ... the proxy framework under the same uncertainty never does, nor does its proxy
    assert proxy["robot_penetrations"] == 0 and proxy["robot_max_depth_m"] == 0.0
    assert proxy["proxy_penetrations"] == 0 and proxy["proxy_max_depth_m"] == 0.0
    assert proxy["metrics"]["collisions"] == 0
    assert proxy["metrics"]["boundary_violations"] == 0
    assert proxy["reached_goal"]
    # and it stays closer to the baseline trajectory: by at least the paper's reduction
    assert 0.0 < proxy["mean_error_m"] < direct["mean_error_m"]
    reduction = 1.0 - proxy["mean_error_m"] / direct["mean_error_m"]
    assert results["error_reduction"] == reduction
    assert reduction > PAPER_REDUCTION
    out = tmp_path / "sim1"
    for name in ("results.json", "table.md", "trajectories.png", "obstacle_distance.png"):
        assert (out / name).stat().st_size > 0
    written = json.loads((out / "results.json").read_text())
    assert written["cases"]["2"]["mean_error_m"] == direct["mean_error_m"]
    assert written["error_reduction"] == reduction
    # our figures, each beside the paper's
    for case in (direct, proxy):
        assert f"{case['mean_error_m']:.4f} ({case['paper']['mean_error_m']:.3f})" in printed
    assert f"reduced by {reduction:.1%}" in printed
    # the paper's magnitudes: soft nominal gains give its case-2 error within 15 % (a loop
    # that soft lets the disturbance push the robot off the line), and case 3 comes near
    # its error only with a follower so soft that it cuts centimetres into an obstacle
    soft = results["soft_gains"]
    paper_direct = soft["2"]["paper"]["mean_error_m"]
    assert abs(soft["2"]["mean_error_m"] - paper_direct) < 0.15 * paper_direct
    assert soft["2"]["robot_penetrations"] >= 1
    assert soft["3"]["mean_error_m"] < 0.1 * soft["2"]["mean_error_m"]  # stiff follower
    assert soft["3s"]["mean_error_m"] > 0.5 * soft["2"]["mean_error_m"]
    assert soft["3s"]["robot_max_depth_m"] > 0.05  # measured 89.5 mm
    assert soft["3s"]["proxy_penetrations"] == 0  # the proxy itself still keeps out
    assert "With soft nominal gains" in printed


def test_the_uncertainty_reaches_the_robot_but_not_the_proxy():
    """Case 3's proxy is filtered by the same barrier as case 1's robot and never feels the
    mass error or the disturbance: the robot tracking it is pushed off the baseline, the proxy
    stays nearer to it (docs/studies.md, Simulation 1)."""
    runs = {
        case: run_scene(load_scene(scene_path("sim1.yaml"), CASES[case][2])).trace.arrays()
        for case in ("1", "3")
    }
    base = runs["1"]["p_follower"]  # (n, 3)
    proxy, robot = runs["3"]["p_proxy"], runs["3"]["p_follower"]

    def mean_distance(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.mean(np.linalg.norm(a - b, axis=1)))

    robot_error = mean_distance(robot, base)
    assert robot_error > 1e-4  # measured 1.6 mm
    assert mean_distance(proxy, base) < 0.5 * robot_error  # measured 0.5 mm
