"""Headless runs: a scene -> `Session` -> its duration run -> metrics, and their summary.

A run with a scripted or replay leader runs as fast as it can on the simulated clock. A run
with a device leader (serial, haption) is paced to the wall clock at `rate_hz`: the device
streams in real time, so `duration_s` of simulated time is `duration_s` of the device's
stream, and the leader's latest sample is read every tick like in `serve`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sandbox.run.session import RunResult, Session
from sandbox.scene import Scene


def run_scene(
    scene: Scene,
    *,
    out_dir: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    record: str | Path | None = None,
) -> RunResult:
    """Run a scene headless with its leader (scripted, replay, serial or haption).

    Args:
        scene: The scene (overrides already applied).
        out_dir: If given, write `metrics.json` and `trace.npz` there.
        progress: Called as progress(done, total) after every tick.
        record: If given, record every tick to this MCAP file (`sandbox.run.recording.recorder`).

    Returns:
        The trace and the metrics.
    """
    with Session.from_scene(scene, record=record) as session:
        return session.run(progress=progress, out_dir=out_dir)


def summary(metrics: dict) -> str:
    """A one-screen summary of a run's metrics."""
    lines = [
        f"scene {metrics['scene']}  robot {metrics['robot']}  method {metrics['method']}  "
        f"framework {metrics['framework']}",
        f"  {metrics['steps']} ticks, {metrics['duration_s']:.2f} s simulated in "
        f"{metrics['wall_time_s']:.2f} s",
        f"  path error: max {metrics['max_path_error_m'] * 1e3:.1f} mm, "
        f"mean {metrics['mean_path_error_m'] * 1e3:.1f} mm",
    ]
    if metrics["reached_goal"] is not None:
        lines.append(f"  reached goal: {'yes' if metrics['reached_goal'] else 'no'}")
    if metrics["task_success"] is not None:
        lines.append(f"  task success: {'yes' if metrics['task_success'] else 'no'}")
    clear = ", ".join(
        f"{k} {v * 1e3:.1f} mm" for k, v in metrics["min_clearance_m"].items() if v is not None
    )
    if clear:
        lines.append(f"  min clearance: {clear}")
    collisions = metrics["collisions"]
    lines.append(
        f"  obstacle collisions: {'not judged' if collisions is None else collisions}, "
        f"boundary violations: "
        f"{metrics['boundary_violations']} ticks, solver fallbacks: {metrics['qp_failures']}"
    )
    margin = metrics["min_boundary_margin_m"]
    if margin is not None:
        dh = ", ".join(f"{k} {v * 1e3:.1f} mm" for k, v in metrics["max_delta_h_m"].items())
        lines.append(f"  min boundary margin {margin * 1e3:.2f} mm; max delta h: {dh}")
    leader = metrics["leader"]
    counters = {k: v for k, v in leader.items() if k != "kind" and v}
    if counters:
        lines.append(
            f"  leader {leader['kind']}: "
            + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in counters.items())
        )
    if metrics["late_ticks"] is not None:
        lines.append(f"  paced to the wall clock: {metrics['late_ticks']} late ticks")
    timing = metrics["timing"]
    lines.append(
        f"  tick {timing['tick_us']['median']:.0f} us median / {timing['tick_us']['p99']:.0f} "
        f"us p99; safety step {timing['safety_us']['median']:.0f} / "
        f"{timing['safety_us']['p99']:.0f} us"
    )
    return "\n".join(lines)
