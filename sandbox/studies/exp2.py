"""Experiment 2: the ball classification task (paper Sec. VI-B, Figs. 9-12).

Two red and two pink balls (r in [0.02, 0.03] m) lie on the table, each half of the
workspace (split at y = 0) holding one of each; the task (`sort_halves`) is done when each
half holds balls of one colour. Every ball has the same conservative safety sphere
r0 = 0.05 m, and the safety layer is never told which ball the operator means to pick.

The operator (`leader.kind: pick_and_place`, `sandbox.leader.planner`: it plans its path from
where the balls are) does what the paper's operator does (Fig. 10), twice: go above a ball, descend into it and
hold the gripper against it (under IA-ACBF its boundary shrinks after about a second), close,
lift, carry it across the split low over a ball of the other colour (the leader crosses that
ball's boundary for under half a second, so it never shrinks: the proxy goes over it), put it
down beyond, open, lift.

The paper's three runs with the same script, on the paper's layer alone, IA-ACBF's twice
(with the default intention detection, `docs/safety.md`, and with the paper's events,
eqs. 14-17):

- `ia-acbf`, `ia-acbf-none` (r0 = 0.05 m): both balls picked and placed, no obstacle contact;
  the object balls' Delta h grows, the obstacles' stays 0;
- `cbf`, r0 = 0.05 m: the fixed sphere keeps the fingers above the ball, nothing is picked,
  the task fails (Fig. 12a);
- `cbf`, r0 = 0.02 m (every ball): the balls can be picked, but the small spheres let the
  carried ball hit the ball it is carried over (Fig. 12b).

A last run, `ia-acbf-physical`, is the shipped scene as it is: IA-ACBF with the default
detection and the physical barriers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sandbox.leader import planner
from sandbox.leader.planner import plan
from sandbox.run.runner import run_scene
from sandbox.run.session import RunResult
from sandbox.safety import SafetyConfig
from sandbox.scene import load_scene
from sandbox.studies.report import (
    markdown_table,
    save_figure,
    scene_path,
    text_table,
    write_results,
)


@dataclass(frozen=True)
class Ball:
    """One ball of a layout: name, colour, centre on the table (x, y) [m], radius [m]."""

    name: str
    color: str
    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class Move:
    """Carry ball `ball` over ball `over` and put it down beyond it."""

    ball: str
    over: str


#: The shipped layout (scenes/ball_classification.yaml): each half starts with one red and
#: one pink ball; red1 goes over pink1 into y > 0, then pink2 over red2 into y < 0.
LAYOUT = (
    Ball("red1", "red", 0.42, -0.15, 0.025),
    Ball("pink1", "hotpink", 0.42, -0.05, 0.028),
    Ball("pink2", "hotpink", 0.58, 0.14, 0.022),
    Ball("red2", "red", 0.58, 0.04, 0.03),
)
MOVES = (Move("red1", "pink1"), Move("pink2", "red2"))


def scene_dict(
    balls: Sequence[Ball] = LAYOUT,
    moves: Sequence[Move] = MOVES,
    *,
    r0: float = 0.05,
    method: str = "ia-acbf",
) -> dict:
    """A ball-classification scene (a dict for `scene_from_dict`) for a layout and its
    moves, with the pick-and-place operator (`sandbox.leader.planner`) and the duration of
    its plan. The moved balls are the `object`s, the balls they are carried over the
    `obstacle`s (judging only)."""
    duration = plan(
        [planner.Ball(b.name, b.x, b.y, b.radius) for b in balls], [(m.ball, m.over) for m in moves]
    ).duration_s
    moved = {m.ball for m in moves}
    return {
        "version": 1,
        "name": "ball-classification",
        "description": "Sort two red and two pink balls into one colour per half.",
        "robot": "panda",
        "rate_hz": 500,
        "duration_s": duration,
        "safety": {"method": method, "framework": "proxy"},
        "leader": {
            "kind": "pick_and_place",
            "moves": [{"ball": m.ball, "over": m.over} for m in moves],
        },
        "objects": [
            {
                "name": b.name,
                "shape": "sphere",
                "radius": b.radius,
                "position": [b.x, b.y, b.radius],
                "color": b.color,
                "role": "object" if b.name in moved else "obstacle",
                "boundary_radius": r0,
                "mass": 0.05,
            }
            for b in balls
        ],
        "task": {"kind": "sort_halves", "axis": "y", "split": 0.0},
    }


SCENE = "ball_classification.yaml"
#: The shipped scenes whose layer `reproduce` states: none, this study says it per case.
SCENES: tuple[str, ...] = ()
SMALL_R0 = 0.02  # [m] the manually shrunk fixed boundary of Fig. 12(b)
PAPERS_LAYER = "safety.physical_barriers=false"
DEFAULT_DETECTION = SafetyConfig().intention_filter  # docs/safety.md
PAPERS_IA_ACBF = "picks both objects, avoids both obstacles; objects' boundaries shrink"

#: run -> (label, --set overrides of the shipped scene, the paper's outcome). The paper's
#: cases run the paper's layer alone, IA-ACBF's with the default intention detection and
#: with the paper's events; the last is the shipped scene as it is, with the physical
#: barriers.
CASES: dict[str, tuple[str, list[str], str]] = {
    "ia-acbf": (
        f"IA-ACBF ({DEFAULT_DETECTION}), r0 = 0.05 m",
        [PAPERS_LAYER],
        PAPERS_IA_ACBF,
    ),
    "ia-acbf-none": (
        "IA-ACBF (paper's events), r0 = 0.05 m",
        [PAPERS_LAYER, "safety.intention_filter=none"],
        PAPERS_IA_ACBF,
    ),
    "cbf-0.05": (
        "classical CBF, r0 = 0.05 m",
        [PAPERS_LAYER, "safety.method=cbf"],
        "cannot pick the object (task fails)",
    ),
    "cbf-0.02": (
        "classical CBF, r0 = 0.02 m",
        [PAPERS_LAYER, "safety.method=cbf"]
        + [f"objects.{b.name}.boundary_radius={SMALL_R0}" for b in LAYOUT],
        "picks, but hits an obstacle",
    ),
    "ia-acbf-physical": (
        f"IA-ACBF ({DEFAULT_DETECTION}) with the physical barriers (the default)",
        [],
        "(ours)",
    ),
}
PLOTS = ("path_3d.png", "detail.png", "confidence_delta_h.png")


def run_cases(overrides: Sequence[str] = ()) -> dict[str, RunResult]:
    """The runs of `CASES` on the shipped scene, each with `overrides` added."""
    return {
        case: run_scene(load_scene(scene_path(SCENE), [*sets, *overrides]))
        for case, (_, sets, _) in CASES.items()
    }


def summarize(result: RunResult) -> dict:
    """Outcome of one run: success, obstacle contacts, Delta h per ball."""
    m = result.metrics
    roles = {o.name: o.role for o in result.scene.objects}
    return {
        "task_success": m["task_success"],
        "collisions": m["collisions"],
        "max_delta_h_m": m["max_delta_h_m"],
        "roles": roles,
        "min_clearance_m": m["min_clearance_m"],
        "boundary_violations": m["boundary_violations"],
        "qp_failures": m["qp_failures"],
    }


def reproduce(out: Path) -> dict:
    """Run the cases, print the table beside the paper's, write results and plots."""
    results = run_cases()
    summary = {case: summarize(r) for case, r in results.items()}
    header = (
        "method",
        "task success",
        "obstacle contacts",
        "max delta h, objects [mm]",
        "max delta h, obstacles [mm]",
        "paper",
    )
    rows = []
    for case, (label, _, paper) in CASES.items():
        s = summary[case]
        dh = s["max_delta_h_m"]
        objects = ", ".join(
            f"{n} {dh[n] * 1e3:.1f}" for n, r in s["roles"].items() if r == "object"
        )
        obstacles = ", ".join(
            f"{n} {dh[n] * 1e3:.1f}" for n, r in s["roles"].items() if r == "obstacle"
        )
        rows.append(
            (
                label,
                "yes" if s["task_success"] else "no",
                s["collisions"],
                objects,
                obstacles,
                paper,
            )
        )
    print("Experiment 2: ball classification (paper Sec. VI-B, Figs. 9-12)")
    print(
        "safety layer: the paper's alone (safety.physical_barriers: false) in the paper's "
        "cases; with the physical barriers in the last (scenes/ball_classification.yaml)"
    )
    print(text_table(header, rows))
    write_results(out, summary, markdown_table(header, rows))
    plot(results, out)
    print(f"wrote {out}/results.json, table.md, " + ", ".join(PLOTS))
    return summary


def plot(results: dict[str, RunResult], out: Path) -> None:
    """Fig. 11-like plots: 3-D paths, detail around each ball, c_t and Delta h per ball."""
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    scene = results["ia-acbf"].scene
    arrays = {case: r.trace.arrays() for case, r in results.items()}
    colors = {
        "ia-acbf": "tab:blue",
        "ia-acbf-none": "tab:cyan",
        "cbf-0.05": "tab:orange",
        "cbf-0.02": "tab:green",
        "ia-acbf-physical": "tab:purple",
    }

    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    a = arrays["ia-acbf"]
    ax.plot(*a["p_reference"].T, color="gray", lw=1, label="leader")
    ax.plot(*a["p_follower"].T, color="tab:blue", lw=1.5, label=f"follower ({CASES['ia-acbf'][0]})")
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    for o in scene.objects:
        assert o.radius is not None  # every object of this study is a sphere
        c, r = o.position, float(o.radius)
        ax.plot_surface(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color=o.color,
            alpha=0.8,
        )
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="Experiment 2: 3-D path")
    ax.legend()
    save_figure(fig, out / PLOTS[0])

    fig, axes = plt.subplots(1, len(scene.objects), figsize=(4 * len(scene.objects), 4))
    for ax, o in zip(np.atleast_1d(axes), scene.objects, strict=True):
        assert o.radius is not None and o.boundary_radius is not None  # guarded spheres
        c = o.position
        for case, a in arrays.items():  # side view: horizontal distance vs height
            horizontal = np.linalg.norm(a["p_follower"][:, :2] - c[:2], axis=1)
            near = horizontal < 0.12
            ax.plot(
                np.where(near, horizontal, np.nan),
                a["p_follower"][:, 2],
                color=colors[case],
                lw=1,
                label=CASES[case][0],
            )
        ax.add_patch(plt.Circle((0.0, c[2]), float(o.radius), color=o.color, alpha=0.6))
        ax.add_patch(
            plt.Circle((0.0, c[2]), float(o.boundary_radius), fill=False, ls="--", color=o.color)
        )
        ax.set(
            xlim=(0, 0.12),
            ylim=(0, 0.16),
            aspect="equal",
            title=f"{o.name} ({o.role})",
            xlabel="horizontal distance to centre [m]",
            ylabel="tool z [m]",
        )
    np.atleast_1d(axes)[0].legend(fontsize=7)
    save_figure(fig, out / PLOTS[1])

    a = arrays["ia-acbf"]
    names = results["ia-acbf"].trace.names
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for i, name in enumerate(names):
        color = next(o.color for o in scene.objects if o.name == name)
        role = next(o.role for o in scene.objects if o.name == name)
        ls = "-" if role == "object" else "--"
        ax1.plot(a["t"], a["confidence"][:, i], color=color, ls=ls, label=f"{name} ({role})")
        ax2.plot(a["t"], a["delta_h"][:, i] * 1e3, color=color, ls=ls)
    ax1.set(
        ylabel="confidence c_t", title=f"{CASES['ia-acbf'][0]}: confidence and boundary adaptation"
    )
    ax2.set(ylabel="delta h [mm]", xlabel="t [s]")
    ax1.legend(fontsize=8)
    save_figure(fig, out / PLOTS[2])
