"""Simulations 2 and 3: a straight reference past two boxes (paper Sec. V-B, Figs. 3-5).

The operator draws a straight line from P0 = (0.4, -0.15, 0.2) to Pg = (0.4, 0.15, 0.2);
two boxes, each inside a spherical safety boundary, stand across it. Each variant of
`VARIANTS` (IA-ACBF with the default intention detection and with the paper's events,
classical CBF, APF, all on the virtual proxy) runs the same scene; `sim2` and `sim3` are the
two layouts and differ only in their scene file and the paper's figures.

What is measured, per variant (all from the follower's tool point, the Panda's
`panda_grasptarget`):

- `max_path_error_m`: the run's path error (`docs/metrics.md`), the largest distance to
  the operator's line (the leader's polyline);
- `max_tracking_error_m`: the largest distance to the operator's reference at the same
  instant. A robot trapped in front of the boxes is close to the line but falls ever further
  behind the reference; the paper's CBF figure in Simulation 2 (0.189 m, "trapped in a local
  minimum") matches this error: our trapped CBF ends about 0.18 m from the goal;
- `reached_goal`, `collisions` (contacts of any robot link with a box) and the smallest
  link-box clearance, from the run's metrics.

The scenes keep the paper's method and line but not all of its geometry: the paper's numbers
describe a point robot, and a Panda with its hand 3.8 cm above the tool point and 2.1 x 5.3 cm
of closed fingers does not fit them. `docs/studies.md` gives the measurements and the
changes; `gripper_radius` measures the radius a box's safety sphere needs to keep the
gripper off it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from sandbox.leader.kinds import ScriptedLeaderSpec
from sandbox.run.runner import run_scene
from sandbox.run.session import RunResult
from sandbox.safety import SafetyConfig
from sandbox.scene import ObjectSpec, Scene, load_scene
from sandbox.studies.report import (
    draw_objects_xy,
    markdown_table,
    save_figure,
    scene_path,
    text_table,
    write_results,
)


@dataclass(frozen=True)
class Variant:
    """One run of a box study.

    Attributes:
        label: Its row of the table and its entries in the plots' legends.
        overrides: `--set` overrides of the study's scene.
        paper: The paper's method whose figures it is printed beside (a key of
            `BoxStudy.paper`).
        color: Its colour in the plots.
        linestyle: The line style of its robot's path in the plots.
    """

    label: str
    overrides: tuple[str, ...]
    paper: str
    color: str
    linestyle: str = "-"


#: The runs of each layout, by key: IA-ACBF with the default intention detection
#: (`docs/safety.md`) and with the paper's events (eqs. 14-17), the classical CBF, the APF.
VARIANTS: dict[str, Variant] = {
    "ia-acbf": Variant(
        f"IA-ACBF ({SafetyConfig().intention_filter})",
        ("safety.method=ia-acbf",),
        "ia-acbf",
        "tab:blue",
    ),
    "ia-acbf-none": Variant(
        "IA-ACBF (paper's events)",
        ("safety.method=ia-acbf", "safety.intention_filter=none"),
        "ia-acbf",
        "tab:purple",
        "-.",
    ),
    "cbf": Variant("classical CBF", ("safety.method=cbf",), "cbf", "tab:red"),
    "apf": Variant("APF", ("safety.method=apf",), "apf", "tab:green"),
}
PLOTS = ("path_3d.png", "path_xy.png", "error.png", "delta_h.png")


@dataclass(frozen=True)
class BoxStudy:
    """One of the two box layouts.

    Attributes:
        name: Study name (`sim2`, `sim3`), also the output folder.
        title: Heading of the printed table.
        scene_file: The shipped scene, a file name in `scenes/`.
        paper: The paper's maximum trajectory error per method [m] (`ia-acbf`, `cbf`,
            `apf`).
        paper_reached: Whether each method completes the task in the paper.
        figure: The paper's figure for this layout.
        notes: Lines printed under the table and written to `table.md`.
        paper_scene_file: The paper's layout as it gives it, for a tool-point robot
            (`robot: point3d`), run beside the Panda's; None: none.
    """

    name: str
    title: str
    scene_file: str
    paper: dict[str, float]
    paper_reached: dict[str, bool]
    figure: str
    notes: tuple[str, ...] = field(default=())
    paper_scene_file: str | None = None


def run_variants(scene_file: str | Path, overrides: Sequence[str] = ()) -> dict[str, RunResult]:
    """Run the scene once per variant of `VARIANTS`, each with `overrides` and its own."""
    return {
        key: run_scene(load_scene(scene_file, [*overrides, *variant.overrides]))
        for key, variant in VARIANTS.items()
    }


def summarize(run: RunResult) -> dict:
    """The figures of one run that the study compares, plus its full metrics."""
    arrays = run.trace.arrays()
    tracking = np.linalg.norm(arrays["p_follower"] - arrays["p_reference"], axis=1)
    metrics = run.metrics
    return {
        "reached_goal": metrics["reached_goal"],
        "max_path_error_m": metrics["max_path_error_m"],
        "mean_path_error_m": metrics["mean_path_error_m"],
        "max_tracking_error_m": float(np.max(tracking, initial=0.0)),
        "final_distance_to_goal_m": _distance_to_goal(run),
        "collisions": metrics["collisions"],
        "min_clearance_m": metrics["min_clearance_m"],
        "max_delta_h_m": metrics["max_delta_h_m"],
        "boundary_violations": metrics["boundary_violations"],
        "qp_failures": metrics["qp_failures"],
        "metrics": metrics,
    }


def _entries(study: BoxStudy, runs: dict[str, RunResult]) -> dict:
    """Each variant's figures beside the paper's for its method."""
    entries = {}
    for key, run in runs.items():
        variant = VARIANTS[key]
        entries[key] = {
            "label": variant.label,
            "overrides": list(variant.overrides),
            **summarize(run),
            "paper": {
                "method": variant.paper,
                "max_error_m": study.paper[variant.paper],
                "reached_goal": study.paper_reached[variant.paper],
            },
        }
    return entries


def _rows(entries: dict) -> list[list]:
    rows = []
    for e in entries.values():
        paper = e["paper"]
        clear = ", ".join(f"{v * 1e3:.1f}" for v in e["min_clearance_m"].values())
        dh = ", ".join(f"{v * 1e3:.1f}" for v in e["max_delta_h_m"].values())
        rows.append(
            [
                e["label"],
                f"{'yes' if e['reached_goal'] else 'no'} ({'yes' if paper['reached_goal'] else 'no'})",
                f"{e['max_path_error_m']:.3f}",
                f"{e['max_tracking_error_m']:.3f} ({paper['max_error_m']:.3f})",
                e["collisions"],
                clear,
                dh,
            ]
        )
    return rows


def reproduce_boxes(study: BoxStudy, out: Path) -> dict:
    """Run the variants on the study's scenes, print the tables, write results and plots.

    Args:
        study: The layout.
        out: Output folder (created).

    Returns:
        The results, as written to `out/results.json`.
    """
    runs = run_variants(scene_path(study.scene_file))
    results: dict = {
        "study": study.name,
        "scene": study.scene_file,
        "geometry": geometry(next(iter(runs.values())).scene),
        "methods": _entries(study, runs),
    }
    header = [
        "method",
        "reached goal (paper)",
        "max path err. [m]",
        "max tracking err. [m] (paper)",
        "collisions",
        "clearance o1, o2 [mm]",
        "max delta h [mm]",
    ]
    rows = _rows(results["methods"])
    paper_rows: list[list] = []
    if study.paper_scene_file is not None:
        paper_runs = run_variants(scene_path(study.paper_scene_file))
        results["paper_layout"] = {
            "scene": study.paper_scene_file,
            "geometry": geometry(next(iter(paper_runs.values())).scene),
            "methods": _entries(study, paper_runs),
        }
        paper_rows = _rows(results["paper_layout"]["methods"])
    notes = [
        "Max path error: distance from the follower's tool point to the operator's line "
        "(docs/metrics.md). Max tracking error: distance to the operator's reference at the "
        "same instant; a trapped robot's grows as the reference moves on, as the paper's "
        "CBF figure in Simulation 2 does.",
        *study.notes,
    ]
    print(f"{study.title} (paper {study.figure}): the Panda, adapted layout ({study.scene_file})")
    print(text_table(header, rows))
    table_md = f"# {study.title}\n\n## The Panda, adapted layout\n\n" + markdown_table(header, rows)
    if paper_rows:
        title = f"The paper's layout, a tool-point robot ({study.paper_scene_file})"
        print(f"\n{title}")
        print(text_table(header, paper_rows))
        table_md += f"\n\n## {title}\n\n" + markdown_table(header, paper_rows)
    for note in notes:
        print(note)
    table_md += "\n\n" + "\n\n".join(notes)
    write_results(out, results, table_md)
    plot(out, study, runs)
    print(f"wrote {out}/results.json, table.md, " + ", ".join(PLOTS))
    return results


def geometry(scene: Scene) -> dict:
    """The layout a run used: boxes, safety spheres, adaptation limits and the line."""
    boxes = {}
    for o in scene.objects:
        assert o.size is not None  # the scene loader requires it of a box
        boxes[o.name] = {
            "center_m": [float(x) for x in o.position],
            "size_m": [float(x) for x in o.size],
            "boundary_radius_m": o.boundary_radius,
            "delta_h_max_m": o.adaptation.get("delta_h_max"),
        }
    leader = scene.leader
    gripper = leader.gripper if isinstance(leader, ScriptedLeaderSpec) else ()
    return {
        "boxes": boxes,
        "line_m": scene.leader.points.tolist(),
        "line_times_s": scene.leader.times.tolist(),
        "gripper": [(e.t, e.action) for e in gripper],
    }


def gripper_radius(
    size: Sequence[float],
    *,
    clearance: float = 0.002,
    yaw: float = 0.0,
    closed: bool = True,
    step_deg: float = 2.5,
) -> tuple[float, float]:
    """How far from a box's centre the Panda's tool point must stay to keep `clearance`.

    An axis-aligned box of `size` is placed with its centre at the tool point's height and
    moved around the robot (which stands still, gripper pointing down, turned by `yaw`); in
    each horizontal direction the smallest tool-to-centre distance at which every robot link
    keeps `clearance` from the box (as `World.clearances` reports it: a link touches at
    about +1 mm) is found by bisection, scanning inwards from 0.12 m in 2-mm steps first.

    Args:
        size: Box extents [m], (3,).
        clearance: Required clearance [m].
        yaw: Gripper yaw about world z [rad] (0: fingers along world y).
        closed: Fingers closed (True) or open.
        step_deg: Angular resolution [deg].

    Returns:
        The largest such distance over all directions [m], and its direction [deg] (from
        the box centre to the tool point, from world x towards y).
    """
    from sandbox.follower.panda import PandaFollower
    from sandbox.sim.bullet import pybullet
    from sandbox.sim.world import World

    box = ObjectSpec(
        name="box",
        shape="box",
        position=np.array([0.0, 0.0, -1.0]),
        size=np.asarray(size, dtype=float),
    )
    with World([box], dt_physics=0.002) as world:
        follower = PandaFollower(world, yaw=yaw)
        follower.set_gripper(closed)
        follower.reset([0.42, 0.0, 0.2])
        tool = follower.tool_point()
        body, cid = world.body_of("box"), world.client_id

        def clear_at(distance: float, direction: np.ndarray) -> bool:
            centre = tool - distance * direction
            pybullet.resetBasePositionAndOrientation(
                body, centre.tolist(), [0, 0, 0, 1], physicsClientId=cid
            )
            return world.clearances(follower.body_id, ["box"], 0.05)["box"] >= clearance

        worst, worst_angle = 0.0, 0.0
        for angle in np.arange(0.0, 360.0, step_deg):
            a = math.radians(angle)
            direction = np.array([math.cos(a), math.sin(a), 0.0])
            outside = 0.12
            while outside > 0.0 and clear_at(outside, direction):
                outside -= 0.002
            low, high = outside, outside + 0.002
            for _ in range(12):
                mid = 0.5 * (low + high)
                low, high = (low, mid) if clear_at(mid, direction) else (mid, high)
            if high > worst:
                worst, worst_angle = high, float(angle)
    return worst, worst_angle


# -- plots ----------------------------------------------------------------------------------


def plot(out: Path, study: BoxStudy, runs: dict[str, RunResult]) -> None:
    """Write the four figures of a box study into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    _plot_3d(out / "path_3d.png", study, runs)
    _plot_xy(out / "path_xy.png", study, runs)
    _plot_error(out / "error.png", study, runs)
    _plot_delta_h(out / "delta_h.png", study, runs)


def _box_faces(o: ObjectSpec) -> list[np.ndarray]:
    c, h = np.asarray(o.position), np.asarray(o.size) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    v = c + corners * h
    faces = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [v[list(f)] for f in faces]


def _plot_3d(path: Path, study: BoxStudy, runs: dict[str, RunResult]) -> None:
    scene = next(iter(runs.values())).scene
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    for o in scene.objects:
        ax.add_collection3d(
            Poly3DCollection(
                _box_faces(o), facecolor=o.color, alpha=0.35, edgecolor="k", linewidth=0.4
            )
        )
    ref = scene.leader.points
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], ":", color="gray", lw=1.5, label="operator's line")
    for key, run in runs.items():
        variant = VARIANTS[key]
        p = run.trace.arrays()["p_follower"]
        label = f"{variant.label} (robot)"
        ax.plot(*p.T, variant.linestyle, color=variant.color, lw=1.6, label=label)
    ax.scatter(*ref[0], color="k", marker="o", s=20)
    ax.scatter(*ref[-1], color="k", marker="*", s=60)
    ax.set_xlim(0.3, 0.52)
    ax.set_ylim(-0.17, 0.17)
    ax.set_zlim(0.14, 0.26)
    ax.set_box_aspect((0.22, 0.34, 0.12))
    ax.view_init(elev=38, azim=-150)
    ax.set_xlabel("x [m]", labelpad=8)
    ax.set_ylabel("y [m]", labelpad=8)
    ax.zaxis.set_rotate_label(False)
    ax.set_zlabel("z [m]", labelpad=6, rotation=90)
    ax.set_title(f"{study.title}: 3-D paths of the tool point")
    ax.legend(fontsize=8, loc="upper left")
    save_figure(fig, path)


def _plot_xy(path: Path, study: BoxStudy, runs: dict[str, RunResult]) -> None:
    scene = next(iter(runs.values())).scene
    fig, ax = plt.subplots(figsize=(6.5, 7.5))
    draw_objects_xy(ax, scene)
    for o in scene.objects:
        dh_max = o.adaptation.get("delta_h_max")
        if o.boundary_radius is not None and dh_max:
            x, y = (float(v) for v in o.position[:2])
            ax.add_patch(
                plt.Circle(
                    (x, y), o.boundary_radius - dh_max, fill=False, ls=":", lw=0.8, color=o.color
                )
            )
    ref = scene.leader.points
    ax.plot(ref[:, 0], ref[:, 1], ":", color="gray", lw=1.5, label="operator's line")
    for key, run in runs.items():
        variant = VARIANTS[key]
        arrays = run.trace.arrays()
        p, q = arrays["p_follower"], arrays["p_proxy"]
        label = f"{variant.label} robot"
        ax.plot(*p[:, :2].T, variant.linestyle, color=variant.color, lw=1.8, label=label)
        ax.plot(
            q[:, 0],
            q[:, 1],
            "--",
            color=variant.color,
            lw=0.8,
            alpha=0.8,
            label=f"{variant.label} proxy",
        )
        ax.plot(p[-1, 0], p[-1, 1], "o", color=variant.color, ms=5)
    ax.plot(*ref[-1, :2], "k*", ms=10, label="goal")
    ax.set_aspect("equal")
    ax.set_xlim(0.28, 0.56)
    ax.set_ylim(-0.17, 0.17)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"{study.title}: x-y projection\n"
        "boxes, safety spheres r0 (dashed) and r0 - delta_h_max (dotted)",
        fontsize=10,
    )
    ax.legend(fontsize=7.5, loc="lower right", ncol=1, framealpha=0.9)
    ax.grid(alpha=0.3)
    save_figure(fig, path)


def _plot_error(path: Path, study: BoxStudy, runs: dict[str, RunResult]) -> None:
    from sandbox.run.metrics import distance_to_polyline

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    paper_colors: dict[str, str] = {}  # the paper's method -> the colour of its first variant
    for key, run in runs.items():
        variant = VARIANTS[key]
        arrays = run.trace.arrays()
        p = arrays["p_follower"]
        to_line = distance_to_polyline(p, run.scene.leader.points)
        tracking = np.linalg.norm(p - arrays["p_reference"], axis=1)
        style = {"ls": variant.linestyle, "color": variant.color, "label": variant.label}
        top.plot(arrays["t"], to_line * 1e3, **style)
        bottom.plot(arrays["t"], tracking * 1e3, **style)
        paper_colors.setdefault(variant.paper, variant.color)
    for method, color in paper_colors.items():
        bottom.axhline(study.paper[method] * 1e3, color=color, ls=":", lw=0.9)
    top.set_ylabel("distance to the line [mm]")
    top.set_title(f"{study.title}: trajectory errors of the tool point")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    bottom.set_ylabel("distance to the reference\nat the same time [mm]")
    bottom.set_xlabel("t [s]")
    bottom.grid(alpha=0.3)
    bottom.text(
        0.01,
        0.95,
        "dotted: the paper's maximum error per method",
        transform=bottom.transAxes,
        fontsize=8,
        va="top",
    )
    save_figure(fig, path)


def _plot_delta_h(path: Path, study: BoxStudy, runs: dict[str, RunResult]) -> None:
    """Delta h and the confidence of each box under each IA-ACBF variant."""
    adapting = {key: run for key, run in runs.items() if run.scene.safety.method == "ia-acbf"}
    scene = next(iter(adapting.values())).scene
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    styles = ("-", "--")  # per box
    for key, run in adapting.items():
        variant = VARIANTS[key]
        arrays = run.trace.arrays()
        for i, name in enumerate(run.trace.names):
            style = {"ls": styles[i % len(styles)], "color": variant.color}
            label = f"{variant.label}, {name}"
            top.plot(arrays["t"], arrays["delta_h"][:, i] * 1e3, label=label, **style)
            bottom.plot(arrays["t"], arrays["confidence"][:, i], label=label, **style)
    dh_max = scene.objects[0].adaptation.get("delta_h_max")
    if dh_max is not None:
        top.axhline(dh_max * 1e3, color="gray", ls=":", lw=1, label="delta_h_max")
    cfg = scene.safety
    for level, text in ((cfg.c1, "c1"), (cfg.c2, "c2")):
        bottom.axhline(level, color="gray", ls=":", lw=0.8)
        bottom.text(scene.duration_s, level, f" {text}", va="center", fontsize=8)
    top.set_ylabel("delta h [mm]")
    top.set_title(f"{study.title}: IA-ACBF boundary adaptation (shrink = delta h > 0)")
    top.legend(fontsize=7.5, loc="upper left")
    top.grid(alpha=0.3)
    bottom.set_ylabel("confidence c_t")
    bottom.set_ylim(-0.05, 1.05)
    bottom.set_xlabel("t [s]")
    bottom.legend(fontsize=7.5, loc="upper left")
    bottom.grid(alpha=0.3)
    save_figure(fig, path)


def _distance_to_goal(run: RunResult) -> float | None:
    task = run.scene.task
    if task is None or task.kind != "reach_goal":
        return None
    p = run.trace.arrays()["p_follower"]
    return float(np.linalg.norm(p[-1] - np.asarray(task.goal))) if len(p) else None
