"""Headless runs: a scene -> leader, safety layer and follower -> control loop -> metrics.

A run with a scripted or replay leader runs as fast as it can on the simulated clock. A run
with a device leader (serial, haption) is paced to the wall clock at `rate_hz`: the device
streams in real time, so `duration_s` of simulated time is `duration_s` of the device's
stream, and the leader's latest sample is read every tick like in `serve`.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sandbox.errors import SandboxError, SceneError
from sandbox.follower.base import Follower
from sandbox.follower.point2d import Point2DFollower
from sandbox.handling import CameraCenters, ObjectHandling
from sandbox.leader.base import Leader, close_leader, leader_faults
from sandbox.leader.scripted import ScriptedLeader
from sandbox.loop import ControlLoop, Trace
from sandbox.metrics import compute_metrics, point_clearance
from sandbox.pacing import Pacer
from sandbox.safety import Boundary, SafetyLayer
from sandbox.scene import Scene

if TYPE_CHECKING:
    from sandbox.world import World

PANDA_SUBSTEPS = 1  # physics steps per control tick (the physics at the 500 Hz control rate)
DEVICE_KINDS = ("serial", "haption")  # leaders that stream in real time


@dataclass
class RunResult:
    """A finished headless run."""

    scene: Scene
    trace: Trace
    metrics: dict
    clearance: dict[str, np.ndarray]  # per object, (k,) robot-object distance per tick [m]


def boundaries_of(scene: Scene) -> list[Boundary]:
    """The safety boundaries of a scene: one per object that has a `boundary_radius`."""
    return [
        Boundary(
            name=o.name, center=o.position, radius=o.boundary_radius, adaptation=dict(o.adaptation)
        )  # fmt: skip
        for o in scene.objects
        if o.boundary_radius is not None
    ]


DEFAULT_START = (0.45, 0.0, 0.3)  # [m] tool point when a scene's leader gives no waypoint


def start_point(scene: Scene) -> np.ndarray:
    """(3,) where a run starts [m]: the leader's first waypoint, else where a replayed
    recording started, else `DEFAULT_START`."""
    points = scene.leader.points
    if len(points):
        return np.array(points[0], dtype=float)
    if scene.leader.kind == "replay":
        from sandbox.recording import recording_start

        return recording_start(scene.leader.file)
    return np.array(DEFAULT_START, dtype=float)


def scripted_leader(scene: Scene) -> ScriptedLeader:
    """The scene's scripted leader: its waypoints and gripper events."""
    leader = scene.leader
    events = [(e.t, e.action == "close") for e in leader.gripper]
    return ScriptedLeader(leader.times, leader.points, events)


def build_leader(scene: Scene, start: np.ndarray) -> Leader:
    """The scene's leader, its device opened (release it with `close_leader`).

    Args:
        scene: The scene; its leader must not be the browser's gizmo.
        start: (3,) the reference a device leader holds until its first sample [m].

    Raises:
        SandboxError: A gizmo leader; a device that cannot be opened (`DeviceError`); a
            missing VirtuoseAPI library; an unreadable recording.
    """
    spec = scene.leader
    if spec.kind == "scripted":
        return scripted_leader(scene)
    if spec.kind == "replay":
        from sandbox.leader.replay import ReplayLeader

        return ReplayLeader(spec.file)
    device_map = {"start": start, "scale": spec.scale, "offset": spec.offset,
                  "timeout_s": spec.timeout_s}  # fmt: skip
    if spec.kind == "serial":
        from sandbox.leader.serial import SerialLeader

        device = SerialLeader(spec.port, baud=spec.baud, **device_map)
    elif spec.kind == "haption":
        from sandbox.leader.haption import HaptionLeader, library_path

        device = HaptionLeader(library=library_path(spec.library), address=spec.address,
                               time_step=scene.dt, gripper_button=spec.gripper_button,
                               **device_map)  # fmt: skip
    else:
        raise SandboxError(
            f"{scene.source}: leader.kind: a headless run needs a leader that runs without the "
            f"browser (scripted, serial, haption or replay), got {spec.kind!r}"
        )
    device.start()
    return device


def check_reach(scene: Scene) -> None:
    """Refuse a Panda scene whose leader leaves the arm's reach (gripper pointing down).

    Raises:
        SceneError: Naming the first waypoint out of reach.
    """
    if scene.robot != "panda":
        return
    from sandbox.follower.panda import reachable

    yaw = math.radians(scene.follower.gripper_yaw_deg)
    for i, point in enumerate(scene.leader.points):
        if not reachable(point, yaw=yaw):
            shown = ", ".join(f"{x:g}" for x in point)
            raise SceneError(
                scene.source, f"leader.waypoints[{i}].p",
                f"[{shown}] is out of the Panda's reach with the gripper pointing down; "
                "reachable points lie within about 0.85 m of the shoulder (0, 0, 0.333) and "
                "0.15 m or more from the base axis, above the ground",
            )  # fmt: skip


class _Contacts:
    """Per-tick clearance and contact of the Panda with every object (true geometry).

    An object held in the gripper (`handling.held`) is left out of the clearances while held
    (nan), and its own contacts count as the robot's: a held ball touching an obstacle is a
    collision (CONTRACT section 3).
    """

    MAX_DISTANCE = 0.1  # [m] clearances beyond this are recorded as this (a lower bound)

    def __init__(self, world, body_id: int, names: tuple[str, ...], steps: int,
                 handling: ObjectHandling | None = None) -> None:  # fmt: skip
        self.world, self.body_id, self.names = world, body_id, names
        self.handling = handling
        self.clearance = {name: np.full(steps, np.nan) for name in names}
        self.contact = {name: np.zeros(steps, dtype=bool) for name in names}

    def __call__(self, k: int) -> None:
        held = self.handling.held if self.handling is not None else None
        names = self.names if held is None else tuple(n for n in self.names if n != held)
        clearances = self.world.clearances(self.body_id, names, self.MAX_DISTANCE)
        touching = self.world.contacts(self.body_id, names)
        if held is not None:
            touching |= self.world.object_contacts(held, names)
        for name in names:
            self.clearance[name][k] = clearances[name]
            self.contact[name][k] = name in touching


#: A movable object whose centre ends outside the table is dropped: beyond this distance
#: past the objects' start area (their bounding box in x-y) or below the ground [m].
TABLE_MARGIN = 0.25


def judge_sort_halves(scene: Scene, positions: dict[str, np.ndarray]) -> bool:
    """The `sort_halves` task (CONTRACT section 1): at the end, the movable objects on each
    side of the split share one colour and none was dropped off the table.

    "Off the table": a centre below z = 0 (fell through or off the ground plane) or more
    than `TABLE_MARGIN` in x or y outside the box spanned by the objects' start positions.

    Args:
        scene: The scene; its task is `sort_halves`.
        positions: Final centre of every movable object, (3,) [m].

    Returns:
        Whether the task succeeded.
    """
    task = scene.task
    assert task is not None and task.kind == "sort_halves"
    axis = "xy".index(task.axis)
    movable = [o for o in scene.objects if o.movable]
    if not movable:
        return True
    start = np.array([o.position for o in movable])  # (m, 3)
    low, high = start[:, :2].min(axis=0) - TABLE_MARGIN, start[:, :2].max(axis=0) + TABLE_MARGIN
    sides: dict[bool, set[tuple]] = {False: set(), True: set()}
    for o in movable:
        p = np.asarray(positions[o.name], dtype=float)
        if p[2] < 0.0 or np.any(p[:2] < low) or np.any(p[:2] > high):
            return False
        sides[bool(p[axis] > task.split)].add(tuple(np.round(o.color, 6)))
    return all(len(colours) <= 1 for colours in sides.values())


def _camera_centers(scene: Scene, world: World, robot_body_id: int) -> CameraCenters:
    """Boundary centres from a synchronous camera pipeline at the camera's rate."""
    from sandbox.perception import Perception

    every = round(scene.rate_hz / scene.perception.camera.rate_hz)
    return CameraCenters(Perception.from_scene(scene), world, robot_body_id, dt=scene.dt,
                         every=every)  # fmt: skip


def build_follower(scene: Scene) -> tuple[Follower, World | None]:
    """The scene's robot (and, for the Panda, the PyBullet world it lives in).

    Raises:
        SceneError: A Panda scene whose leader leaves the arm's reach.
    """
    if scene.robot == "panda":
        check_reach(scene)
        from sandbox.follower.panda import PandaFollower
        from sandbox.world import World

        world = World(scene.objects, dt_physics=scene.dt / PANDA_SUBSTEPS)
        follower = PandaFollower(world, rate_hz=scene.rate_hz, substeps=PANDA_SUBSTEPS,
                                 payload=scene.follower.payload,
                                 yaw=math.radians(scene.follower.gripper_yaw_deg))  # fmt: skip
        return follower, world
    spec = scene.follower
    disturbance = spec.disturbance
    follower = Point2DFollower(
        dt=scene.dt,
        mass_error=spec.mass_error,
        amplitude=disturbance.amplitude if disturbance else 0.0,
        omega=disturbance.omega if disturbance else 1.0,
    )
    return follower, None


def run_scene(
    scene: Scene,
    *,
    out_dir: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    record: str | Path | None = None,
) -> RunResult:
    """Run a scene headless with its leader (scripted, replay, serial or haption).

    Scripted and replay runs go as fast as possible; device runs are paced to the wall
    clock (module docstring).

    Args:
        scene: The scene (overrides already applied).
        out_dir: If given, write `metrics.json` and `trace.npz` there.
        progress: Called as progress(done, total) after every tick.
        record: If given, record every tick to this MCAP file (`sandbox.recording`).

    Returns:
        The trace and the metrics.
    """
    start = start_point(scene)
    leader = build_leader(scene, start)
    recorder = world = camera = None
    try:
        safety = SafetyLayer(scene.safety, boundaries_of(scene), start, dt=scene.dt)
        steps = int(round(scene.duration_s * scene.rate_hz))
        follower, world = build_follower(scene)
        judge = handling = on_tick = None
        if world is not None:
            names = tuple(o.name for o in scene.objects)
            if scene.perception.source == "camera" and safety.names:
                camera = _camera_centers(scene, world, follower.body_id)
            handling = ObjectHandling(scene, world, follower, safety, centers_source=camera)
            judge = _Contacts(world, follower.body_id, names, steps, handling)

            def on_tick(k: int) -> None:
                handling(k)
                judge(k)

        follower.reset(start)
        if record is not None:
            from sandbox.recording import Recorder

            recorder = Recorder(record, scene, start, safety.names)
        loop = ControlLoop(safety=safety, follower=follower, leader=leader, dt=scene.dt,
                           on_tick=on_tick, feedback_scale=scene.leader.feedback_scale,
                           feedback_limit=scene.leader.feedback_limit,
                           recorder=recorder)  # fmt: skip
        pacer = Pacer(scene.dt) if scene.leader.kind in DEVICE_KINDS else None
        wall0 = time.perf_counter()
        trace = loop.run(steps, progress, pace=pacer.wait if pacer is not None else None)
        wall = time.perf_counter() - wall0
        final_positions = None
        if world is not None:
            movable = [o.name for o in scene.objects if o.movable]
            final_positions = dict(zip(movable, map(np.array, world.object_positions(movable)),
                                       strict=True))  # fmt: skip
    finally:
        close_leader(leader)
        if recorder is not None:
            recorder.close()
        if camera is not None:
            camera.close()
        if world is not None:
            world.close()
    if judge is not None:
        clearance, contact = judge.clearance, judge.contact
    else:
        p_f = trace.arrays()["p_follower"]
        clearance = {o.name: point_clearance(p_f, o, planar=True) for o in scene.objects}
        contact = {name: c < 0.0 for name, c in clearance.items()}
    task_success = None
    if scene.task is not None and scene.task.kind == "sort_halves":
        if final_positions is None:  # point2d: nothing moves
            final_positions = {o.name: o.position for o in scene.objects if o.movable}
        task_success = judge_sort_halves(scene, final_positions)
    metrics = compute_metrics(scene, trace, clearance=clearance, contact=contact,
                              wall_time_s=wall, task_success=task_success, leader_faults=leader_faults(leader),
                              late_ticks=pacer.late_ticks if pacer is not None else None)  # fmt: skip
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        trace.save(out / "trace.npz")
    return RunResult(scene=scene, trace=trace, metrics=metrics, clearance=clearance)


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
    clear = ", ".join(f"{k} {v * 1e3:.1f} mm" for k, v in metrics["min_clearance_m"].items()
                      if v is not None)  # fmt: skip
    if clear:
        lines.append(f"  min clearance: {clear}")
    lines.append(
        f"  obstacle collisions: {metrics['collisions']}, boundary violations: "
        f"{metrics['boundary_violations']} ticks, solver fallbacks: {metrics['qp_failures']}"
    )
    margin = metrics["min_boundary_margin_m"]
    if margin is not None:
        dh = ", ".join(f"{k} {v * 1e3:.1f} mm" for k, v in metrics["max_delta_h_m"].items())
        lines.append(f"  min boundary margin {margin * 1e3:.2f} mm; max delta h: {dh}")
    leader = metrics["leader"]
    counters = {k: v for k, v in leader.items() if k != "kind" and v}
    if counters:
        lines.append(f"  leader {leader['kind']}: "
                     + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in counters.items()))  # fmt: skip
    if metrics["late_ticks"] is not None:
        lines.append(f"  paced to the wall clock: {metrics['late_ticks']} late ticks")
    timing = metrics["timing"]
    lines.append(
        f"  tick {timing['tick_us']['median']:.0f} us median / {timing['tick_us']['p99']:.0f} "
        f"us p99; safety step {timing['safety_us']['median']:.0f} / "
        f"{timing['safety_us']['p99']:.0f} us"
    )
    return "\n".join(lines)
