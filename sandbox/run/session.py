"""A scene built into everything its run needs: the one place runs are put together.

`Session.from_scene(scene)` builds, in this order, the leader (a device opened), the safety
layer with the scene's boundaries, the follower (and for the Panda its PyBullet world), the
perception pipeline and object handling of a Panda scene, the judges, an optional recorder,
and the `ControlLoop` that ties them together. Every entry point builds through it: `run`
and the studies (`Session.run`, through `sandbox.run.runner.run_scene`), `serve`'s loop process
(`sandbox.ui.engine.Engine`), `bench tick`, and the tests. A session is a context manager:
leaving it releases the device, finishes the recording, stops the camera and disconnects
PyBullet.

The clock: scripted and replay runs go as fast as they can on the simulated clock; a run
whose leader is a device (serial, haption) is paced to the wall clock at `rate_hz`, since the
device streams in real time; so is every run of a real arm (`robot: franka`), whatever the
clock asked; `serve` is always paced.

A real arm has no PyBullet world: its boundaries come from the scene's objects (virtual
obstacles), and the judges that need the robot's true geometry (link-object clearance,
contacts) report null instead of inventing it; the tool point's clearance is reported as
`tool_clearance_m`. A headless run ends early when the arm stops or is lost (`ArmError`, exit
status 1), its trace and metrics written up to that tick.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from sandbox.errors import SandboxError, SceneError
from sandbox.follower.base import Follower
from sandbox.leader.base import Leader, close_leader, leader_faults
from sandbox.leader.scripted import ScriptedLeader
from sandbox.pacing import Pacer
from sandbox.run.handling import CameraCenters, ObjectHandling
from sandbox.run.judges import ContactJudge, judge_sort_halves
from sandbox.run.loop import ControlLoop, Listener
from sandbox.run.metrics import compute_metrics, point_clearance
from sandbox.run.tick import Trace
from sandbox.safety import Boundary, SafetyLayer
from sandbox.scene import (
    DeviceLeaderSpec,
    FrankaFollowerSpec,
    HaptionLeaderSpec,
    PandaFollowerSpec,
    PickPlaceLeaderSpec,
    Point2DFollowerSpec,
    ReplayLeaderSpec,
    Scene,
    ScriptedLeaderSpec,
    SerialLeaderSpec,
)
from sandbox.scene.model import PLANAR_ROBOTS

if TYPE_CHECKING:
    from sandbox.follower.franka import FrankaFollower
    from sandbox.leader.haption import HaptionLeader
    from sandbox.leader.serial import SerialLeader
    from sandbox.mailbox import Mailbox
    from sandbox.run.recording.recorder import Recorder
    from sandbox.sim.world import World

PANDA_SUBSTEPS = 1  # physics steps per control tick (the physics at the 500 Hz control rate)
DEFAULT_START = (0.45, 0.0, 0.3)  # [m] tool point when a scene's leader gives no waypoint

#: A session's clock: `auto` paces device leaders to the wall and runs the rest as fast as
#: possible; `simulated` never waits; `wall` paces every tick.
Clock = Literal["auto", "simulated", "wall"]


@dataclass
class RunResult:
    """A finished headless run."""

    scene: Scene
    trace: Trace
    metrics: dict
    clearance: dict[str, np.ndarray]  # per object, (k,) robot-object distance per tick [m]


def boundaries_of(scene: Scene) -> list[Boundary]:
    """The safety boundaries of a scene: one per object that has a `boundary_radius`.

    Raises:
        SceneError: A zone without a `boundary_radius` (a zone is its safety boundary).
    """
    for i, o in enumerate(scene.objects):
        if o.shape == "zone" and o.boundary_radius is None:
            raise SceneError(
                scene.source,
                f"objects[{i}].boundary_radius",
                "required for shape 'zone': a zone is its safety boundary",
            )
    return [
        Boundary(
            name=o.name, center=o.position, radius=o.boundary_radius, adaptation=dict(o.adaptation)
        )
        for o in scene.objects
        if o.boundary_radius is not None
    ]


def arm_halted(arm: FrankaFollower, *, auto_recover: bool) -> bool:
    """Whether a headless run of a real arm ends here: the arm is lost, or stopped (a reflex)
    and the scene does not ask to recover (then recovery is asked, and the run goes on)."""
    if arm.status == "lost":
        return True
    if arm.status == "stopped":
        if not auto_recover:
            return True
        arm.recover()
    return False


def start_point(scene: Scene) -> np.ndarray:
    """(3,) where a run starts [m]: the leader's first waypoint, else where a replayed
    recording started, else `DEFAULT_START`."""
    leader = scene.leader
    if len(leader.points):
        return np.array(leader.points[0], dtype=float)
    if isinstance(leader, PickPlaceLeaderSpec):
        from sandbox.leader.planner import START

        return np.array(START, dtype=float)
    if isinstance(leader, ReplayLeaderSpec):
        from sandbox.run.recording.recorder import recording_start

        return recording_start(leader.file)
    return np.array(DEFAULT_START, dtype=float)


def check_scene(scene: Scene) -> None:
    """What a scene file cannot say for itself, checked before a run (`check`, `serve`):
    every zone has its boundary, a Panda's leader stays within reach, a Franka's workspace
    box is a box.

    Raises:
        SceneError: Naming the key.
    """
    boundaries_of(scene)
    check_reach(scene)
    check_workspace(scene)


def check_workspace(scene: Scene) -> None:
    """Refuse a Franka workspace whose low corner is not below its high corner on every axis.

    Raises:
        SceneError: Naming `follower.workspace_high`.
    """
    spec = scene.follower
    if isinstance(spec, FrankaFollowerSpec) and not np.all(
        spec.workspace_low < spec.workspace_high
    ):
        raise SceneError(
            scene.source,
            "follower.workspace_high",
            f"{spec.workspace_high.tolist()} must exceed workspace_low "
            f"{spec.workspace_low.tolist()} on every axis",
        )


def check_reach(scene: Scene) -> None:
    """Refuse a Panda scene whose leader leaves the arm's reach (gripper pointing down).

    Raises:
        SceneError: Naming the first waypoint out of reach.
    """
    if not isinstance(scene.follower, PandaFollowerSpec):
        return
    from sandbox.follower.panda import reachable

    yaw = math.radians(scene.follower.gripper_yaw_deg)
    planned = isinstance(scene.leader, PickPlaceLeaderSpec)
    points = scripted_path(scene)[1] if planned else scene.leader.points
    for i, point in enumerate(points):
        if not reachable(point, yaw=yaw):
            shown = ", ".join(f"{x:g}" for x in point)
            where = f"the planned path's waypoint {i}, " if planned else ""
            raise SceneError(
                scene.source,
                "leader.moves" if planned else f"leader.waypoints[{i}].p",
                f"{where}[{shown}] is out of the Panda's reach with the gripper pointing down; "
                "reachable points lie within about 0.85 m of the shoulder (0, 0, 0.333) and "
                "0.15 m or more from the base axis, above the ground",
            )


def build_leader(scene: Scene, start: np.ndarray) -> Leader:
    """The scene's leader, its device opened (release it with `close_leader`), seen through
    the scene's human operator (`leader.operator`) when it adds anything.

    Args:
        scene: The scene; its leader must not be the browser's gizmo.
        start: (3,) the reference a device leader holds until its first sample [m].

    Raises:
        SandboxError: A gizmo leader; a device that cannot be opened (`DeviceError`); a
            missing VirtuoseAPI library; an unreadable recording.
    """
    spec = scene.leader
    leader: Leader
    if isinstance(spec, ScriptedLeaderSpec | PickPlaceLeaderSpec):
        times, points, events = scripted_path(scene)
        speed = spec.operator.speed_scale  # times divided by it (exactly 1: unchanged)
        leader = ScriptedLeader(times / speed, points, [(t / speed, c) for t, c in events])
    elif isinstance(spec, ReplayLeaderSpec):
        from sandbox.run.recording.replay import ReplayLeader

        leader = ReplayLeader(spec.file)
    elif isinstance(spec, SerialLeaderSpec | HaptionLeaderSpec):
        leader = _device(scene, spec, start)
    else:
        raise SandboxError(
            f"{scene.source}: leader.kind: a headless run needs a leader that runs without the "
            f"browser (scripted, serial, haption or replay), got {spec.kind!r}"
        )
    return with_operator(scene, leader)


def scripted_path(scene: Scene) -> tuple[np.ndarray, np.ndarray, list[tuple[float, bool]]]:
    """The path of a scripted or pick-and-place leader: (k,) times [s], (k, 3) points [m]
    and (t [s], closed) gripper events. A pick-and-place operator plans it from the objects
    where the scene puts them (`sandbox.leader.planner`).

    Raises:
        SceneError: A move names no movable sphere of the scene.
    """
    spec = scene.leader
    if isinstance(spec, ScriptedLeaderSpec):
        return spec.times, spec.points, [(e.t, e.action == "close") for e in spec.gripper]
    assert isinstance(spec, PickPlaceLeaderSpec)
    from sandbox.leader.planner import START, Ball, plan

    balls = {o.name: o for o in scene.objects if o.shape == "sphere" and o.movable}
    for i, move in enumerate(spec.moves):
        for role in ("ball", "over"):
            name = getattr(move, role)
            if name not in balls:
                raise SceneError(
                    scene.source,
                    f"leader.moves[{i}].{role}",
                    f"{name!r} is not a movable sphere of the scene; movable "
                    f"spheres: {', '.join(balls) or 'none'}",
                )
    script = plan(
        [
            Ball(o.name, float(o.position[0]), float(o.position[1]), float(o.radius or 0.0))
            for o in balls.values()
        ],
        [(m.ball, m.over) for m in spec.moves],
        start=spec.points[0] if len(spec.points) else START,
    )
    times = np.array([w["t"] for w in script.waypoints])
    points = np.array([w["p"] for w in script.waypoints])
    return times, points, [(g["t"], g["action"] == "close") for g in script.gripper]


def with_operator(scene: Scene, leader: Leader) -> Leader:
    """`leader` seen through the scene's `leader.operator` (tremor, latency), if it adds any."""
    model = scene.leader.operator
    if not model.wraps:
        return leader
    from sandbox.leader.operator import HumanOperator

    planar = scene.robot in PLANAR_ROBOTS
    return HumanOperator(leader, model, scene.dt, planar=planar)


def _device(scene: Scene, spec: SerialLeaderSpec | HaptionLeaderSpec, start: np.ndarray) -> Leader:
    """A device leader, opened."""
    device: SerialLeader | HaptionLeader
    if isinstance(spec, SerialLeaderSpec):
        from sandbox.leader.serial import SerialLeader

        device = SerialLeader(
            spec.port,
            baud=spec.baud,
            start=start.tolist(),
            scale=spec.scale,
            offset=spec.offset.tolist(),
            timeout_s=spec.timeout_s,
        )
    else:
        from sandbox.leader.haption import HaptionLeader, library_path

        device = HaptionLeader(
            library=library_path(spec.library),
            address=spec.address,
            time_step=scene.dt,
            gripper_button=spec.gripper_button,
            start=start.tolist(),
            scale=spec.scale,
            offset=spec.offset.tolist(),
            timeout_s=spec.timeout_s,
        )
    device.start()
    return device


def build_follower(scene: Scene) -> tuple[Follower, World | None]:
    """The scene's robot (and, for the Panda, the PyBullet world it lives in; a real arm,
    `franka`, has none).

    Raises:
        SceneError: A Panda scene whose leader leaves the arm's reach; a Franka workspace
            that is no box.
        SandboxError: A Franka that does not answer, or franky not installed.
    """
    spec = scene.follower
    if isinstance(spec, PandaFollowerSpec):
        check_reach(scene)
        from sandbox.follower.panda import PandaFollower
        from sandbox.sim.world import World

        world = World(scene.objects, dt_physics=scene.dt / PANDA_SUBSTEPS)
        follower = PandaFollower(
            world,
            rate_hz=scene.rate_hz,
            substeps=PANDA_SUBSTEPS,
            payload=spec.payload,
            yaw=math.radians(spec.gripper_yaw_deg),
        )
        return follower, world
    if isinstance(spec, FrankaFollowerSpec):
        check_workspace(scene)
        from sandbox.follower.franka import ArmLimits, FrankaFollower

        limits = ArmLimits(
            low=spec.workspace_low,
            high=spec.workspace_high,
            max_speed=spec.max_speed,
            max_acceleration=spec.max_acceleration,
            gain=spec.gain,
        )
        try:
            return FrankaFollower(spec.host, dt=scene.dt, limits=limits), None
        except SandboxError as e:  # the arm does not answer: name the file it came from
            raise SandboxError(f"{scene.source}: {e}") from e
    from sandbox.follower.point import PointFollower

    assert isinstance(spec, Point2DFollowerSpec)  # the scene's robot picks its spec
    disturbance = spec.disturbance
    follower_point = PointFollower(
        dt=scene.dt,
        mass_error=spec.mass_error,
        amplitude=disturbance.amplitude if disturbance else 0.0,
        omega=disturbance.omega if disturbance else 1.0,
        stiffness=spec.stiffness,
        damping=spec.damping,
        planar=spec.planar,
    )
    return follower_point, None


def _camera_centers(
    scene: Scene,
    world: World,
    follower: Follower,
    perception: Literal["inline", "process"],
    view: Mailbox | None = None,
) -> CameraCenters:
    """Boundary centres from the camera pipeline at the camera's rate: synchronous on the
    tick (`inline`, a headless run's simulated clock hides its cost) or in a process of its
    own (`process`: PyBullet holds the GIL while it renders, which would stall a paced
    tick)."""
    from sandbox.perception import Perception, PerceptionProcess

    robot = follower.body
    assert robot is not None
    if perception == "inline":
        pipeline: Perception | PerceptionProcess = Perception.from_scene(scene, robot=robot)
    else:
        pipeline = PerceptionProcess.from_scene(scene, robot=robot, view=view)
    every = round(scene.rate_hz / scene.perception.camera.rate_hz)
    return CameraCenters(pipeline, world, robot, dt=scene.dt, every=every)


class Session:
    """One scene, built: leader, safety layer, follower, world, handling, judges, loop.

    Build it with `from_scene`; use it as a context manager (or call `close`).

    Attributes:
        scene: The scene.
        start: (3,) where the run starts [m].
        leader, safety, follower, world, loop: The parts (`world` None for point robots).
        handling: Grasp assist and moving boundaries of a Panda scene, else None.
        camera: The camera pipeline with `perception.source: camera`, else None.
        judge: Per-tick contacts and clearances (a Panda scene with `judge`), else None.
        recorder: The MCAP recorder with `record`, else None.
        pacer: Paces ticks to the wall clock, None on the simulated clock.
        steps: Ticks in the scene's `duration_s`.
        reference_path: (m, 3) the leader's path, the polyline path errors are measured to.
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.start = start_point(scene)
        self.steps = int(round(scene.duration_s * scene.rate_hz))
        self.world: World | None = None
        self.handling: ObjectHandling | None = None
        self.camera: CameraCenters | None = None
        self.judge: ContactJudge | None = None
        self.recorder: Recorder | None = None
        self.pacer: Pacer | None = None
        self._leader: Leader | None = None
        self._closed = False

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        *,
        clock: Clock = "auto",
        leader: Callable[[np.ndarray], Leader] | None = None,
        perception: Literal["inline", "process"] = "inline",
        judge: bool = True,
        record: str | Path | None = None,
        camera_view: Mailbox | None = None,
    ) -> Session:
        """Build everything a run of `scene` needs (module docstring).

        Args:
            scene: The scene, overrides applied.
            clock: `auto` (device leaders paced to the wall clock), `simulated` or `wall`.
            leader: Builds the leader from the start point instead of the scene's leader
                (`serve`'s gizmo); None: the scene's.
            perception: Where a camera pipeline runs: on the tick (`inline`) or in a
                process of its own (`process`, for `serve`).
            judge: Judge contacts and clearances every tick (Panda scenes; `serve` does
                not).
            record: Record every tick to this MCAP file.
            camera_view: With `perception="process"`, where the camera's annotated frames
                go (`sandbox.perception.pipeline`; `serve`'s panel); None: nowhere.

        Raises:
            SandboxError: A device that cannot be opened, a recording that cannot be read or
                written, a Panda scene out of reach (`SceneError`).
        """
        self = cls(scene)
        try:
            self._build(
                clock=clock,
                leader=leader,
                perception=perception,
                judge=judge,
                record=record,
                camera_view=camera_view,
            )
        except BaseException:  # a device that fails, a bad recording path, Ctrl-C
            self.close()
            raise
        return self

    def _build(
        self,
        *,
        clock: Clock,
        leader: Callable[[np.ndarray], Leader] | None,
        perception: Literal["inline", "process"],
        judge: bool,
        record: str | Path | None,
        camera_view: Mailbox | None,
    ) -> None:
        scene, start = self.scene, self.start
        planned = isinstance(scene.leader, ScriptedLeaderSpec | PickPlaceLeaderSpec)
        self.reference_path = scripted_path(scene)[1] if planned else scene.leader.points
        self._leader = (
            with_operator(scene, leader(start))
            if leader is not None
            else build_leader(scene, start)
        )
        self.safety = SafetyLayer(scene.safety, boundaries_of(scene), start, dt=scene.dt)
        self.follower, self.world = build_follower(scene)
        listeners: list[Listener] = []
        if self.world is not None:
            if scene.perception.source == "camera" and self.safety.names:
                self.camera = _camera_centers(
                    scene, self.world, self.follower, perception, camera_view
                )
            self.handling = ObjectHandling(
                scene, self.world, self.follower, self.safety, centers_source=self.camera
            )
            listeners.append(self.handling)
            if judge:
                assert self.follower.body is not None
                self.judge = ContactJudge(
                    self.world, self.follower.body.body_id, scene.objects, self.steps, self.handling
                )
                listeners.append(self.judge)
        self.follower.reset(start)
        if record is not None:
            from sandbox.run.recording.foxglove import SceneWriter
            from sandbox.run.recording.recorder import Recorder

            scene_writer = SceneWriter(scene, self.safety, self.follower, self.world)
            self.recorder = Recorder(record, scene, start, self.safety.names, scene_writer)
            listeners.append(self.recorder)
        self.loop = ControlLoop(
            safety=self.safety,
            follower=self.follower,
            leader=self._leader,
            dt=scene.dt,
            listeners=listeners,
            feedback_scale=scene.leader.feedback_scale,
            feedback_limit=scene.leader.feedback_limit,
        )
        arm = isinstance(scene.follower, FrankaFollowerSpec)  # a real arm: always the wall
        paced = (
            clock == "wall"
            or arm
            or (clock == "auto" and isinstance(scene.leader, DeviceLeaderSpec))
        )
        self.pacer = Pacer(scene.dt) if paced else None

    def _arm(self) -> FrankaFollower | None:
        """The follower if it is a real arm."""
        from sandbox.follower.franka import FrankaFollower

        follower = getattr(self, "follower", None)
        return follower if isinstance(follower, FrankaFollower) else None

    @property
    def leader(self) -> Leader:
        assert self._leader is not None
        return self._leader

    def run(
        self,
        *,
        progress: Callable[[int, int], None] | None = None,
        out_dir: str | Path | None = None,
    ) -> RunResult:
        """Run the scene's `duration_s` and judge it.

        Args:
            progress: Called as progress(done, total) after every tick.
            out_dir: If given, write `metrics.json` and `trace.npz` there.

        Returns:
            The trace and the metrics (CONTRACT section 3).
        """
        scene, world = self.scene, self.world
        pace = self.pacer.wait if self.pacer is not None else None
        arm = self._arm()
        until = None
        if arm is not None:
            auto = isinstance(scene.follower, FrankaFollowerSpec) and scene.follower.auto_recover
            until = functools.partial(arm_halted, arm, auto_recover=auto)
        wall0 = time.perf_counter()
        trace = self.loop.run(self.steps, progress, pace=pace, until=until)
        wall = time.perf_counter() - wall0
        movable = [o.name for o in scene.objects if o.movable]
        if world is not None:
            final = dict(zip(movable, map(np.array, world.object_positions(movable)), strict=True))
        else:  # a point robot or a real arm: nothing moves
            final = {o.name: o.position for o in scene.objects if o.movable}
        p_f = trace.arrays()["p_follower"]
        planar = scene.robot in PLANAR_ROBOTS  # point robots: judged on the tool point
        tool = {o.name: point_clearance(p_f, o, planar=planar) for o in scene.objects}
        contact: dict[str, np.ndarray] | None
        if self.judge is not None:
            clearance, contact = self.judge.clearance, self.judge.contact
        elif arm is not None:  # no true geometry of a real arm's links
            clearance = {name: np.full(trace.length, np.nan) for name in tool}
            contact = None
        else:
            clearance = tool
            contact = {name: c < 0.0 for name, c in clearance.items()}
        task_success = None
        if scene.task is not None and scene.task.kind == "sort_halves":
            task_success = judge_sort_halves(scene, final)
        metrics = compute_metrics(
            scene,
            trace,
            clearance=clearance,
            contact=contact,
            wall_time_s=wall,
            task_success=task_success,
            leader_faults=leader_faults(self.leader),
            late_ticks=self.pacer.late_ticks if self.pacer else None,
            reference_path=self.reference_path,
        )
        if arm is not None:
            metrics["tool_clearance_m"] = {
                name: float(np.min(c)) if len(c) else None for name, c in tool.items()
            }
            metrics["follower"] = {"kind": "franka", "host": arm.host, **arm.link_stats()}
        if out_dir is not None:
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
            trace.save(out / "trace.npz")
        if arm is not None and arm.status != "ok":
            from sandbox.follower.franka import ArmError

            raise ArmError(
                f"{scene.source}: franka at {arm.host} {arm.status} at "
                f"t = {trace.length * scene.dt:.3f} s: {arm.error}"
            )
        return RunResult(scene=scene, trace=trace, metrics=metrics, clearance=clearance)

    def close(self) -> None:
        """Release the device, finish the recording, stop the camera, close the world
        (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._leader is not None:
            close_leader(self._leader)
        arm = self._arm()
        if arm is not None:  # stop the arm's motion first
            arm.close()
        if self.recorder is not None:
            self.recorder.close()
        if self.camera is not None:
            self.camera.close()
        if self.world is not None:
            self.world.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
