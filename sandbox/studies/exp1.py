"""Experiment 1: robustness to an unmodelled payload, and the proxy's mass (paper Sec. VI-A).

The operator sweeps the gripper across a red ball (r = 0.03 m, 1.5 cm off the line, so the
barrier steers the robot around one side of it) and back, while a 0.5-kg mass swings from the
hand on a 0.12-m pendulum that no controller knows of (`scenes/exp1_payload.yaml`). Table II's
four cases, all with the fixed-boundary barrier:

- case 1: classical CBF on the robot itself (`direct`), no payload: the baseline trajectory;
- case 2: classical CBF on the robot itself, with the payload;
- case 3: the hierarchical framework, proxy m_p = 1 kg, with the payload;
- case 4: the hierarchical framework, a heavier proxy (m_p = 5 kg) behind case 3's barrier,
  which was designed for 1 kg (`safety.barrier_mass=1`), with the payload: the paper's case;
- case 5 (ours): the heavier proxy behind a barrier written with its own mass.

Measured, from the follower's tool point (`panda_grasptarget`) sampled every tick:

- `mean_error_m`: the time-aligned distance to case 1's tool point, averaged over the run
  (as Simulation 1 does);
- smoothness: `rms_jerk_mps3` (and `rms_acceleration_mps2`), the root mean square over the
  run of the tool point's jerk (acceleration), by central finite differences at the 2-ms tick.
  Smoother = smaller RMS jerk. `near_obstacle_rms_jerk_mps3` is the same over the samples
  within `NEAR_OBSTACLE_M` of the ball's centre (the paper's local view, Fig. 8b), and
  `proxy_near_obstacle_rms_jerk_mps3` that of the proxy's path (proxy cases);
- distance to the obstacle: the smallest distance of the tool point to the ball's surface
  (`tool_obstacle_distance_m`), of the proxy to it (`proxy_obstacle_distance_m`, proxy cases),
  and the smallest clearance of any robot link (`min_clearance_m`, the run's metrics) with
  the number of contacts (`collisions`).

The nominal gains (K_p = 400 N/m, D_p = 40 N s/m) are the same in every case, so the 5-kg
proxy is a slower, less damped filter of the operator's motion than the 1-kg one. The paper
keeps the barrier of case 3 for case 4, and its heavier proxy comes closer to the obstacle:
a barrier written for 1 kg asks for forces that brake 1 kg, and 5 kg brakes five times less
(the paper's remedy: raise the barrier gains with the mass). The barrier row
`n^T u / m_p >= ...` (`docs/safety.md`) with the proxy's own mass (case 5) stops the heavy
proxy at the boundary as surely as the light one (docs/studies.md).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from sandbox.follower.robots import PandaFollowerSpec
from sandbox.run.runner import run_scene
from sandbox.run.session import RunResult
from sandbox.scene import ObjectSpec, load_scene
from sandbox.studies.report import (
    markdown_table,
    save_figure,
    scene_path,
    text_table,
    write_results,
)

SCENE = "exp1_payload.yaml"
SCENES = (SCENE,)  # the shipped scenes it runs
HEAVY_PROXY_MASS = 5.0  # [kg], case 4
#: The obstacle region of the smoothness "near the obstacle": within this of the ball's
#: centre [m] (the paper's local view, Fig. 8b).
NEAR_OBSTACLE_M = 0.1

#: case -> (method, uncertainty, proxy, --set overrides of the scene)
CASES: dict[str, tuple[str, str, str, list[str]]] = {
    "1": (
        "classical CBF, baseline",
        "no payload",
        "-",
        ["safety.framework=direct", "follower.payload=null"],
    ),
    "2": ("classical CBF", "payload", "-", ["safety.framework=direct"]),
    "3": ("proxy framework", "payload", "m_p = 1 kg", []),
    "4": (
        "proxy framework, 1-kg barrier",
        "payload",
        f"m_p = {HEAVY_PROXY_MASS:g} kg",
        [f"safety.proxy_mass={HEAVY_PROXY_MASS}", "safety.barrier_mass=1"],
    ),
    "5": (
        "proxy framework, own-mass barrier",
        "payload",
        f"m_p = {HEAVY_PROXY_MASS:g} kg",
        [f"safety.proxy_mass={HEAVY_PROXY_MASS}"],
    ),
}
PAPER: dict[str, dict[str, float]] = {
    "2": {"mean_error_m": 0.0386},
    "3": {"mean_error_m": 0.0134, "obstacle_distance_m": 0.055},
    "4": {"mean_error_m": 0.0238, "obstacle_distance_m": 0.005},
}
COLORS = {"1": "black", "2": "tab:red", "3": "tab:blue", "4": "tab:orange", "5": "tab:green"}
PLOTS = (
    "trajectories.png",
    "error.png",
    "obstacle_distance.png",
    "smoothness.png",
    "disturbance_force.png",
)


def run_cases(overrides: list[str] | tuple[str, ...] = ()) -> dict[str, RunResult]:
    """Run Table II's four cases on the shipped scene, each with `overrides` added."""
    return {
        case: run_scene(load_scene(scene_path(SCENE), [*sets, *overrides]))
        for case, (_, _, _, sets) in CASES.items()
    }


def disturbance_force(sets: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The force the unmodelled payload exerts on the hand over a run (the paper's Fig. 6b).

    The payload is a point mass m on a rod (a point-to-point constraint) below the tool
    point; the rod pulls the hand with F = m (g - a), a the payload's acceleration (central
    differences of its velocity, read after every tick).

    Args:
        sets: The case's `--set` overrides of the shipped scene (with a payload).

    Returns:
        (k,) tick times [s] and (k, 3) the force on the hand [N].
    """
    from sandbox.follower.panda import PandaFollower
    from sandbox.run.session import Session
    from sandbox.sim.bullet import pybullet

    scene = load_scene(scene_path(SCENE), sets)
    assert isinstance(scene.follower, PandaFollowerSpec)
    payload = scene.follower.payload
    assert payload is not None  # the shipped scene hangs one
    velocities: list[tuple[float, float, float]] = []
    with Session.from_scene(scene, judge=False) as session:
        follower, world = session.follower, session.world
        assert isinstance(follower, PandaFollower) and world is not None
        body, cid = follower.payload_body_id, world.client_id
        session.loop.listeners.append(
            lambda tick: velocities.append(pybullet.getBaseVelocity(body, physicsClientId=cid)[0])
        )
        trace = session.run().trace
    acceleration = np.gradient(np.array(velocities), scene.dt, axis=0)  # (k, 3)
    gravity = np.array([0.0, 0.0, -9.81])
    return trace.arrays()["t"], payload.mass * (gravity - acceleration)


def derivatives(points: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity, acceleration and jerk of a sampled path by central differences, (k, 3) each."""
    velocity = np.gradient(points, dt, axis=0)
    acceleration = np.gradient(velocity, dt, axis=0)
    return velocity, acceleration, np.gradient(acceleration, dt, axis=0)


def surface_distance(points: np.ndarray, obj: ObjectSpec) -> np.ndarray:
    """Distance of points (k, 3) to a sphere obstacle's surface, (k,) [m]."""
    assert obj.radius is not None  # the scene loader requires it of a sphere
    return np.linalg.norm(points - obj.position, axis=1) - float(obj.radius)


def _rms(vectors: np.ndarray) -> float:
    """Root mean square of the norms of (k, 3) vectors."""
    return float(np.sqrt(np.mean(np.sum(vectors**2, axis=1))))


def _near(points: np.ndarray, obj: ObjectSpec) -> np.ndarray:
    """Which of (k, 3) points lie within `NEAR_OBSTACLE_M` of the object's centre, (k,)."""
    return np.linalg.norm(points - obj.position, axis=1) < NEAR_OBSTACLE_M


def evaluate(runs: dict[str, RunResult]) -> dict:
    """The study's figures for every case (case 1 is the baseline)."""
    base = runs["1"].trace.arrays()["p_follower"]
    cases = {}
    for case, run in runs.items():
        arrays = run.trace.arrays()
        tool = arrays["p_follower"]
        _, acceleration, jerk = derivatives(tool, run.scene.dt)
        ball = _obstacle(run)
        entry = {
            "method": CASES[case][0],
            "uncertainty": CASES[case][1],
            "proxy": CASES[case][2],
            "mean_error_m": float(np.mean(np.linalg.norm(tool - base, axis=1))),
            "rms_acceleration_mps2": _rms(acceleration),
            "rms_jerk_mps3": _rms(jerk),
            "near_obstacle_rms_jerk_mps3": _rms(jerk[_near(tool, ball)]),
            "tool_obstacle_distance_m": float(np.min(surface_distance(tool, ball))),
            "min_clearance_m": run.metrics["min_clearance_m"][ball.name],
            "collisions": run.metrics["collisions"],
            "metrics": run.metrics,
            "paper": PAPER.get(case),
        }
        if run.scene.safety.framework == "proxy":
            proxy = arrays["p_proxy"]
            entry["proxy_obstacle_distance_m"] = float(np.min(surface_distance(proxy, ball)))
            proxy_jerk = derivatives(proxy, run.scene.dt)[2]
            entry["proxy_near_obstacle_rms_jerk_mps3"] = _rms(proxy_jerk[_near(proxy, ball)])
            entry["proxy_boundary_margin_m"] = run.metrics["min_boundary_margin_m"]
        cases[case] = entry
    return cases


def reproduce(out: Path) -> dict:
    """Run the four cases, print the table beside the paper's, write results and plots."""
    runs = run_cases()
    cases = evaluate(runs)
    c2, c3, c4 = cases["2"], cases["3"], cases["4"]
    results = {
        "study": "exp1",
        "scene": SCENE,
        "cases": cases,
        "error_reduction_proxy_vs_cbf": 1.0 - c3["mean_error_m"] / c2["mean_error_m"],
        "error_increase_heavy_proxy": c4["mean_error_m"] / c3["mean_error_m"] - 1.0,
        "jerk_reduction_heavy_proxy": 1.0 - c4["rms_jerk_mps3"] / c3["rms_jerk_mps3"],
    }
    header = [
        "case",
        "method",
        "payload",
        "proxy",
        "mean err. vs 1 [m] (paper)",
        "RMS jerk [m/s^3]",
        "RMS acc. [m/s^2]",
        "tool / proxy to ball [m] (paper)",
        "clearance [mm]",
        "contacts",
    ]
    rows = []
    for case, e in cases.items():
        paper = e["paper"] or {}
        err = (
            "baseline"
            if case == "1"
            else f"{e['mean_error_m']:.4f}"
            + (f" ({paper['mean_error_m']:.4f})" if "mean_error_m" in paper else "")
        )
        proxy = e.get("proxy_obstacle_distance_m")
        dist = (
            f"{e['tool_obstacle_distance_m']:.4f} / "
            + (f"{proxy:.4f}" if proxy is not None else "-")
            + (f" ({paper['obstacle_distance_m']:.3f})" if "obstacle_distance_m" in paper else "")
        )
        rows.append(
            [
                case,
                e["method"],
                e["uncertainty"],
                e["proxy"],
                err,
                f"{e['rms_jerk_mps3']:.1f}",
                f"{e['rms_acceleration_mps2']:.2f}",
                dist,
                f"{e['min_clearance_m'] * 1e3:.1f}",
                str(e["collisions"]),
            ]
        )
    notes = [
        f"Set 1, proxy framework vs classical CBF under the payload: mean error reduced by "
        f"{results['error_reduction_proxy_vs_cbf']:.1%} (paper: 65.3%).",
        f"Set 2, heavier proxy: mean error {results['error_increase_heavy_proxy']:+.1%} "
        f"(paper: +77.6%), RMS jerk {-results['jerk_reduction_heavy_proxy']:+.1%} "
        "(paper: smoother); near the obstacle (within "
        f"{NEAR_OBSTACLE_M} m of the ball, the paper's Fig. 8b) the proxy's path RMS jerk "
        f"{c4['proxy_near_obstacle_rms_jerk_mps3']:.1f} vs {c3['proxy_near_obstacle_rms_jerk_mps3']:.1f}"
        f" m/s^3, the tool point's {c4['near_obstacle_rms_jerk_mps3']:.1f} vs "
        f"{c3['near_obstacle_rms_jerk_mps3']:.1f}.",
        f"Distance to the obstacle: the heavier proxy behind the 1-kg barrier comes within "
        f"{c4['proxy_obstacle_distance_m']:.3f} m of the ball (paper: 0.005 m; the light one "
        f"{c3['proxy_obstacle_distance_m']:.3f} m, paper 0.055 m); behind a barrier written with "
        f"its own mass (case 5) it is held at the boundary, "
        f"{cases['5']['proxy_obstacle_distance_m']:.3f} m. See docs/studies.md.",
    ]
    print("Experiment 1: unmodelled payload and proxy mass (paper Table II, Figs. 7-8)")
    print(text_table(header, rows))
    for note in notes:
        print(note)
    table_md = "# Experiment 1\n\n" + markdown_table(header, rows) + "\n\n" + "\n\n".join(notes)
    t, force = disturbance_force(CASES["3"][3])
    magnitude = np.linalg.norm(force, axis=1)
    results["disturbance_force_n"] = {
        "case": "3",
        "max": float(magnitude.max()),
        "rms": float(np.sqrt(np.mean(magnitude**2))),
    }
    write_results(out, results, table_md)
    plot(out, runs)
    _plot_disturbance(out, t, force)
    print(f"wrote {out}/results.json, table.md, " + ", ".join(PLOTS))
    return results


def _plot_disturbance(out: Path, t: np.ndarray, force: np.ndarray) -> None:
    """The payload's force on the hand over case 3's run (the paper's Fig. 6b)."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for j, axis in enumerate("xyz"):
        ax.plot(t, force[:, j], lw=1, label=f"F{axis}")
    ax.plot(t, np.linalg.norm(force, axis=1), color="black", lw=1.2, label="|F|")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force on the hand [N]")
    ax.set_title("Experiment 1: the unmodelled payload's force (case 3; paper Fig. 6b)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=4)
    save_figure(fig, out / "disturbance_force.png")


def _obstacle(run: RunResult) -> ObjectSpec:
    return next(o for o in run.scene.objects if o.role == "obstacle")


def _label(case: str) -> str:
    method, uncertainty, proxy, _ = CASES[case]
    return f"case {case}: {method}, {uncertainty}" + ("" if proxy == "-" else f", {proxy}")


def plot(out: Path, runs: dict[str, RunResult]) -> None:
    """Write the study's figures into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    ball = _obstacle(runs["3"])
    assert ball.radius is not None and ball.boundary_radius is not None  # a guarded sphere
    arrays = {case: run.trace.arrays() for case, run in runs.items()}

    # Trajectories, top view with y across (the sweep direction) and x up.
    fig, ax = plt.subplots(figsize=(10, 4.4))
    cx, cy = float(ball.position[0]), float(ball.position[1])
    ax.add_patch(plt.Circle((cy, cx), float(ball.radius), color=ball.color, alpha=0.6))
    ax.add_patch(
        plt.Circle(
            (cy, cx),
            ball.boundary_radius,
            fill=False,
            ls="--",
            color=ball.color,
            label="safety boundary",
        )
    )
    ref = runs["3"].scene.leader.points
    ax.plot(ref[:, 1], ref[:, 0], ":", color="gray", lw=1.5, label="operator's line")
    for case, a in arrays.items():
        p = a["p_follower"]
        ax.plot(p[:, 1], p[:, 0], color=COLORS[case], lw=1.4, label=_label(case))
    for case in ("3", "4", "5"):
        q = arrays[case]["p_proxy"]
        ax.plot(q[:, 1], q[:, 0], "--", color=COLORS[case], lw=0.8, label=f"case {case} proxy")
    ax.set_aspect("equal")
    ax.set_xlim(-0.23, 0.23)
    ax.set_ylim(0.385, 0.5)
    ax.set_xlabel("y [m]")
    ax.set_ylabel("x [m]")
    ax.set_title("Experiment 1: tool-point trajectories (top view), there and back")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=2)
    ax.grid(alpha=0.3)
    save_figure(fig, out / "trajectories.png")

    # Error against the baseline over time.
    base = arrays["1"]["p_follower"]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    for case in ("2", "3", "4", "5"):
        a = arrays[case]
        error = np.linalg.norm(a["p_follower"] - base, axis=1)
        ax.plot(
            a["t"],
            error * 1e3,
            color=COLORS[case],
            label=f"{_label(case)} (mean {np.mean(error) * 1e3:.1f} mm)",
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance to case 1 [mm]")
    ax.set_title("Experiment 1: time-aligned error against the no-payload baseline")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, out / "error.png")

    # Distance to the obstacle over time.
    fig, ax = plt.subplots(figsize=(9.5, 3.8))
    for case, a in arrays.items():
        ax.plot(
            a["t"],
            surface_distance(a["p_follower"], ball) * 1e3,
            color=COLORS[case],
            lw=1.3,
            label=f"case {case} tool point",
        )
    for case in ("3", "4", "5"):
        a = arrays[case]
        ax.plot(
            a["t"],
            surface_distance(a["p_proxy"], ball) * 1e3,
            "--",
            color=COLORS[case],
            lw=0.9,
            label=f"case {case} proxy",
        )
    ax.axhline(
        (ball.boundary_radius - float(ball.radius)) * 1e3,
        color="gray",
        ls=":",
        label="safety boundary",
    )
    ax.set_ylim(20.0, 60.0)
    ax.set_xlim(0.8, 4.4)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance to the ball's surface [mm]")
    ax.set_title("Experiment 1: distance to the obstacle, while passing it")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    save_figure(fig, out / "obstacle_distance.png")

    # Smoothness: tool-point acceleration of the three proxy cases.
    fig, ax = plt.subplots(figsize=(8, 3.8))
    for case in ("3", "4", "5"):
        a = arrays[case]
        _, acceleration, jerk = derivatives(a["p_follower"], runs[case].scene.dt)
        ax.plot(
            a["t"],
            np.linalg.norm(acceleration, axis=1),
            color=COLORS[case],
            lw=1.0,
            label=f"{_label(case)} (RMS jerk {_rms(jerk):.0f} m/s^3)",
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tool-point acceleration [m/s^2]")
    ax.set_title("Experiment 1: smoothness of the follower, light vs heavy proxy")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, out / "smoothness.png")
