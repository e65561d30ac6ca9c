"""Simulation 1 reproduces the paper's qualitative result (Table I, Fig. 2)."""

from __future__ import annotations

import json

from sandbox.studies import run_study


def test_proxy_framework_is_robust_where_the_direct_cbf_is_not(tmp_path, capsys):
    results = run_study("sim1", tmp_path)
    printed = capsys.readouterr().out
    cases = results["cases"]
    # the direct CBF under mass error and disturbance penetrates the obstacles ...
    assert cases["2"]["robot_penetrations"] >= 1
    assert cases["2"]["robot_max_depth_m"] > 1e-3
    # ... the proxy framework's robot does not, nor does its proxy
    assert cases["3"]["robot_penetrations"] == 0
    assert cases["3"]["proxy_penetrations"] == 0
    assert cases["1"]["robot_penetrations"] == 0  # the baseline itself is safe
    # and it stays closer to the baseline trajectory
    assert cases["3"]["mean_error_m"] < cases["2"]["mean_error_m"]
    assert cases["3"]["reached_goal"]
    out = tmp_path / "sim1"
    for name in ("results.json", "table.md", "trajectories.png", "obstacle_distance.png"):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "results.json").read_text())["cases"]["2"]["paper"] == {
        "mean_error_m": 0.233, "penetrations": 2}  # fmt: skip
    assert "0.233" in printed and "0.145" in printed  # the paper's figures beside ours
