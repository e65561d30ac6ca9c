"""Simulation 1: robustness of the virtual proxy (paper Sec. V-A, Table I, Fig. 2).

A 2-D double integrator with a mass error (Delta m = 1 kg on m_bar = 1 kg) and a disturbance
f_ext = 1.5 sin t goes around two circular obstacles:

- case 1: classical CBF on the robot itself, no uncertainty (the baseline trajectory);
- case 2: classical CBF on the robot itself, with the uncertainty;
- case 3: the hierarchical framework: the CBF acts on a virtual proxy (m_p = 1 kg) and the
  robot tracks the proxy with a PD law, with the uncertainty.

Measured: the mean distance from the case-1 trajectory (time-aligned), and the obstacle
penetrations of the robot (and of the proxy).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from sandbox.run.metrics import episodes, point_clearance
from sandbox.run.runner import run_scene
from sandbox.run.session import RunResult
from sandbox.scene import load_scene
from sandbox.studies.report import (
    draw_objects_xy,
    markdown_table,
    save_figure,
    scene_path,
    text_table,
    write_results,
)

CASES = {
    "1": (
        "classical CBF",
        "none",
        ["safety.framework=direct", "follower.mass_error=0", "follower.disturbance.amplitude=0"],
    ),
    "2": ("classical CBF", "dm = 1, f_ext = 1.5 sin t", ["safety.framework=direct"]),
    "3": ("hierarchical (proxy m_p = 1)", "dm = 1, f_ext = 1.5 sin t", []),
}
PAPER = {
    "2": {"mean_error_m": 0.233, "penetrations": 2},
    "3": {"mean_error_m": 0.145, "penetrations": 0},
}


#: The shipped scene it runs.
SCENE = "sim1.yaml"
SCENES = (SCENE,)


def _penetrations(points: np.ndarray, scene) -> tuple[int, float]:
    """Count of penetration episodes over all obstacles and the deepest one [m]."""
    count, depth = 0, 0.0
    for o in scene.objects:
        if o.role != "obstacle":
            continue
        clearance = point_clearance(points, o, planar=True)
        count += episodes(clearance < 0.0)
        depth = max(depth, float(-np.min(clearance, initial=0.0)))
    return count, depth


#: The paper's magnitudes: soft nominal gains (K_p = 10 N/m, D_p = 6.3 N s/m) bring case 2's
#: error to the paper's 0.233 m; case 3 reaches the paper's 0.145 m only with a follower as
#: soft (K_f = 16 N/m, D_f = 8 N s/m, critically damped), which then cuts into an obstacle.
SOFT = ["safety.stiffness=10", "safety.damping=6.3"]
SOFT_FOLLOWER = ["follower.stiffness=16", "follower.damping=8"]
SOFT_CASES = {
    **{
        case: (label, uncertainty, [*SOFT, *sets])
        for case, (label, uncertainty, sets) in CASES.items()
    },
    "3s": (
        "hierarchical, soft follower (K_f = 16)",
        "dm = 1, f_ext = 1.5 sin t",
        [*SOFT, *SOFT_FOLLOWER],
    ),
}


def _cases(cases: dict[str, tuple[str, str, list[str]]]) -> tuple[dict, dict[str, RunResult]]:
    """Run `cases` on the shipped scene; their figures, case 1 the baseline."""
    runs = {
        case: run_scene(load_scene(scene_path(SCENE), overrides))
        for case, (_, _, overrides) in cases.items()
    }
    base = runs["1"].trace.arrays()["p_follower"]
    entries: dict = {}
    for case, run in runs.items():
        arrays = run.trace.arrays()
        robot = arrays["p_follower"]
        count, depth = _penetrations(robot, run.scene)
        entry = {
            "method": cases[case][0],
            "uncertainty": cases[case][1],
            "mean_error_m": float(np.mean(np.linalg.norm(robot - base, axis=1))),
            "robot_penetrations": count,
            "robot_max_depth_m": depth,
            "reached_goal": run.metrics["reached_goal"],
            "metrics": run.metrics,
        }
        if run.scene.safety.framework == "proxy":
            p_count, p_depth = _penetrations(arrays["p_proxy"], run.scene)
            entry["proxy_penetrations"], entry["proxy_max_depth_m"] = p_count, p_depth
        entry["paper"] = PAPER.get(case.rstrip("s"))
        entries[case] = entry
    return entries, runs


def _rows(entries: dict) -> list[list[str]]:
    rows = []
    for case, e in entries.items():
        paper = e["paper"]
        err = (
            "baseline"
            if case == "1"
            else f"{e['mean_error_m']:.4f}" + (f" ({paper['mean_error_m']:.3f})" if paper else "")
        )
        pen = f"{e['robot_penetrations']}, {e['robot_max_depth_m'] * 1e3:.1f} mm" + (
            f" ({paper['penetrations']})" if paper else ""
        )
        proxy = (
            f"{e['proxy_penetrations']}, {e['proxy_max_depth_m'] * 1e3:.1f} mm"
            if "proxy_penetrations" in e
            else "no proxy"
        )
        rows.append(
            [
                case,
                e["method"],
                e["uncertainty"],
                err,
                pen,
                proxy,
                "yes" if e["reached_goal"] else "no",
            ]
        )
    return rows


def reproduce(out: Path) -> dict:
    """Run the three cases, and again with the paper's magnitudes (soft gains), print the
    tables beside the paper's, write results and plots."""
    entries, runs = _cases(CASES)
    soft, _ = _cases(SOFT_CASES)
    results: dict = {"study": "sim1", "cases": entries, "soft_gains": soft}
    header = [
        "case",
        "method",
        "uncertainty",
        "mean error vs case 1 [m] (paper)",
        "robot penetrations, max depth (paper)",
        "proxy penetrations",
        "reached goal",
    ]
    rows, soft_rows = _rows(entries), _rows(soft)
    e2, e3 = entries["2"], entries["3"]
    reduction = 1.0 - e3["mean_error_m"] / e2["mean_error_m"]
    results["error_reduction"] = reduction
    note = (
        f"Proxy framework vs classical CBF under uncertainty: mean error reduced by "
        f"{reduction:.1%} (paper: 37.8%)."
    )
    soft_note = (
        "The paper's magnitudes, nominal K_p = 10 N/m, D_p = 6.3 N s/m (case 1 the "
        "baseline again): case 2's error is the paper's; case 3 reaches the paper's "
        "error only with a follower as soft (3s), which cuts into an obstacle."
    )
    print("Simulation 1: robustness of the virtual proxy (paper Table I, Fig. 2)")
    print(text_table(header, rows))
    print(note)
    print()
    print("With soft nominal gains (the paper's magnitudes)")
    print(text_table(header, soft_rows))
    print(soft_note)
    table_md = (
        "# Simulation 1\n\n"
        + markdown_table(header, rows)
        + "\n\n"
        + note
        + "\n\n## With soft nominal gains\n\n"
        + markdown_table(header, soft_rows)
        + "\n\n"
        + soft_note
    )
    write_results(out, results, table_md)
    _plot(out, runs)
    print(f"wrote {out}/results.json, table.md, trajectories.png, obstacle_distance.png")
    return results


def _plot(out: Path, runs: dict[str, RunResult]) -> None:
    scene = runs["3"].scene
    colors = {"1": "black", "2": "tab:red", "3": "tab:blue"}
    fig, ax = plt.subplots(figsize=(6, 5.5))
    draw_objects_xy(ax, scene, boundaries=False)
    ref = scene.leader.points
    ax.plot(ref[:, 0], ref[:, 1], ":", color="gray", label="reference")
    for case, run in runs.items():
        p = run.trace.arrays()["p_follower"]
        ax.plot(p[:, 0], p[:, 1], color=colors[case], label=f"case {case}: {CASES[case][0]}")
    p = runs["3"].trace.arrays()["p_proxy"]
    ax.plot(p[:, 0], p[:, 1], "--", color="tab:cyan", lw=1, label="case 3: proxy")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Simulation 1: trajectories")
    ax.legend(fontsize=8, loc="lower right")
    save_figure(fig, out / "trajectories.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for case, run in runs.items():
        arrays = run.trace.arrays()
        obstacles = [o for o in run.scene.objects if o.role == "obstacle"]
        d = np.min(
            [point_clearance(arrays["p_follower"], o, planar=True) for o in obstacles], axis=0
        )
        ax.plot(arrays["t"], d, color=colors[case], label=f"case {case} robot")
    arrays = runs["3"].trace.arrays()
    obstacles = [o for o in runs["3"].scene.objects if o.role == "obstacle"]
    d = np.min([point_clearance(arrays["p_proxy"], o, planar=True) for o in obstacles], axis=0)
    ax.plot(arrays["t"], d, "--", color="tab:cyan", lw=1, label="case 3 proxy")
    ax.axhline(0.0, color="gray", lw=0.8)
    ax.set_ylim(-0.05, 0.3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance to nearest obstacle [m]")
    ax.set_title("Obstacle distance (below 0: penetration)")
    ax.legend(fontsize=8)
    save_figure(fig, out / "obstacle_distance.png")
