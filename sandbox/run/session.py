"""A scene built into everything its run needs: the one place runs are put together.

`Session.from_scene(scene)` builds, in this order, the safety layer with the scene's
boundaries, the leader (a device opened), the follower (and for the Panda its PyBullet world), the
perception pipeline and object handling of a Panda scene, the judges, an optional recorder,
and the `ControlLoop` that ties them together. Every entry point builds through it: `run`
and the studies (`Session.run`, through `sandbox.run.runner.run_scene`), `serve`'s loop process
(`sandbox.ui.engine.Engine`), `bench tick`, and the tests. A session is a context manager:
leaving it releases the device, finishes the recording, stops the camera and disconnects
PyBullet.

Each part is built by its kind's entry in the registries (`sandbox.registry`: `LEADERS`,
`METHODS`, `ROBOTS`); nothing here names a kind.

The clock: scripted and replay runs go as fast as they can on the simulated clock; a run
whose leader streams in real time (a device) is paced to the wall clock at `rate_hz`; so is
every run of a real arm, whatever the clock asked; `serve` is always paced.

A real arm has no PyBullet world: its boundaries come from the scene's objects (virtual
obstacles), and the judges that need the robot's true geometry (link-object clearance,
contacts) report null instead of inventing it; the tool point's clearance is reported as
`tool_clearance_m`. A headless run ends early when the arm stops or is lost (its entry's
`failure`, exit status 1), or when a plugin's leader or method fails (`PluginError`, exit
status 1: the proxy braked at that tick), its trace and metrics written up to that tick.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from sandbox.errors import ConfigError, SandboxError, SceneError
from sandbox.follower.base import Follower
from sandbox.follower.robots import Robot
from sandbox.leader.base import Leader, close_leader, leader_faults
from sandbox.leader.kinds import PluginLeader, ScriptedPath, start_of
from sandbox.pacing import Pacer
from sandbox.registry import LEADERS, METHODS, ROBOTS
from sandbox.run.handling import CameraCenters, ObjectHandling
from sandbox.run.judges import ContactJudge, judge_sort_halves
from sandbox.run.loop import ControlLoop, Listener
from sandbox.run.metrics import compute_metrics, point_clearance
from sandbox.run.tick import Trace
from sandbox.safety import Boundary, SafetyLayer
from sandbox.safety.physical import Obstacle
from sandbox.scene import Scene

if TYPE_CHECKING:
    from sandbox.mailbox import Mailbox
    from sandbox.run.recording.recorder import Recorder
    from sandbox.sim.world import World

#: A session's clock: `auto` paces device leaders to the wall and runs the rest as fast as
#: possible; `simulated` never waits; `wall` paces every tick.
Clock = Literal["auto", "simulated", "wall"]


class PluginError(SandboxError):
    """A plugin's leader or method failed during a run (exit status 1): the proxy braked
    (or the reference was held) and the run ended at that tick."""

    exit_status = 1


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


def obstacles_of(scene: Scene) -> list[Obstacle]:
    """The true shapes the physical barriers keep the robot off: every object with a body
    (a box or a sphere; a zone is its safety boundary alone)."""
    obstacles = []
    for o in scene.objects:
        size = o.radius if o.shape == "sphere" else o.size
        if o.shape in ("sphere", "box") and size is not None:
            obstacles.append(Obstacle(name=o.name, shape=o.shape, center=o.position, size=size))
    return obstacles


def scripted_path(scene: Scene) -> ScriptedPath:
    """The scripted path of the scene's leader: (k,) times [s], (k, 3) points [m] and
    (t [s], closed) gripper events.

    Raises:
        SceneError: The kind has no scripted path, or a pick-and-place move names no
            movable sphere.
    """
    path = LEADERS[scene.leader.kind].path
    if path is None:
        raise SceneError(scene.source, "leader.kind", f"{scene.leader.kind!r} has no scripted path")
    return path(scene)


def reference_path(scene: Scene) -> np.ndarray:
    """(m, 3) the polyline a run's path errors are measured to: the leader's scripted path,
    else its waypoints [m]."""
    path = LEADERS[scene.leader.kind].path
    return path(scene)[1] if path is not None else scene.leader.points


def check_scene(scene: Scene) -> None:
    """What a scene file cannot say for itself, checked before a run (`check`, `serve`):
    every zone has its boundary, the robot's own checks (a Panda's reach, a Franka's
    workspace box), and a plugin method's `safety.options` (its factory is called once).

    Raises:
        SceneError: Naming the key.
    """
    boundaries_of(scene)
    ROBOTS[scene.robot].check(scene)
    plugin_options(scene)


def plugin_options(scene: Scene) -> None:
    """Refuse options a plugin's method or leader does not take: their factories are called
    once (a plugin leader is built, then closed).

    Raises:
        SceneError: Naming `safety.options` or `leader.options`, with the plugin's message.
    """
    entry = METHODS[scene.safety.method]
    if not entry.in_kernel:
        try:
            entry.build(scene.safety.options)
        except ConfigError as e:
            raise SceneError(scene.source, "safety.options", str(e)) from e
    kind = LEADERS[scene.leader.kind]
    if kind.plugin is not None and kind.build is not None:
        close_leader(kind.build(scene, start_of(scene)))


def build_leader(scene: Scene, start: np.ndarray) -> Leader:
    """The scene's leader, its device opened (release it with `close_leader`), seen through
    the scene's human operator (`leader.operator`) when it adds anything.

    Args:
        scene: The scene; its leader must not be the browser's gizmo.
        start: (3,) the reference a device leader holds until its first sample [m].

    Raises:
        SandboxError: A leader only the browser drives; a device that cannot be opened
            (`DeviceError`); a missing VirtuoseAPI library; an unreadable recording; a
            plugin's options refused (`SceneError` naming `leader.options`).
    """
    kind = LEADERS[scene.leader.kind]
    if kind.build is None:
        runnable = ", ".join(name for name, k in LEADERS.items() if k.build is not None)
        raise SandboxError(
            f"{scene.source}: leader.kind: a headless run needs a leader that runs without the "
            f"browser ({runnable}), got {scene.leader.kind!r}"
        )
    return with_operator(scene, kind.build(scene, start))


def with_operator(scene: Scene, leader: Leader) -> Leader:
    """`leader` seen through the scene's `leader.operator` (tremor, latency), if it adds any."""
    model = scene.leader.operator
    if not model.wraps:
        return leader
    from sandbox.leader.operator import HumanOperator

    return HumanOperator(leader, model, scene.dt, planar=ROBOTS[scene.robot].planar)


def build_follower(scene: Scene) -> tuple[Follower, World | None]:
    """The scene's robot (and the simulated world it lives in; a point robot or a real arm
    has none), by its entry in `sandbox.follower.robots.ROBOTS`.

    Raises:
        SceneError: The robot's checks (a Panda path out of reach, a Franka workspace that
            is no box).
        SandboxError: A Franka that does not answer, or franky not installed.
    """
    return ROBOTS[scene.robot].build(scene)


def plugin_leader_of(leader: Leader) -> PluginLeader | None:
    """A plugin's leader, also behind the human operator model; else None."""
    from sandbox.leader.operator import HumanOperator

    if isinstance(leader, HumanOperator):
        leader = leader.leader
    return leader if isinstance(leader, PluginLeader) else None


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
        self.robot: Robot = ROBOTS[scene.robot]
        self.start = start_of(scene)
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
        self.reference_path = reference_path(scene)
        try:
            self.safety = SafetyLayer(
                scene.safety,
                boundaries_of(scene),
                start,
                dt=scene.dt,
                initial_yaw=self.robot.yaw(scene),
                collision=None if self.robot.collision is None else self.robot.collision(),
                obstacles=obstacles_of(scene),
                limits=self.robot.limits(scene),
            )
        except ConfigError as e:  # a plugin method's factory refused its options
            raise SceneError(scene.source, "safety.options", str(e)) from e
        self._leader = (
            with_operator(scene, leader(start))
            if leader is not None
            else build_leader(scene, start)
        )
        self.follower, self.world = self.robot.build(scene)
        failing = plugin_leader_of(self._leader)
        if failing is not None:  # when it fails, the proxy brakes that very tick
            failing.on_error = self.safety.halt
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
                body = self.follower.body
                self.judge = ContactJudge(
                    self.world,
                    body.body_id,
                    scene.objects,
                    self.steps,
                    self.handling,
                    base_links=body.base_links,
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
        paced = (
            clock == "wall"
            or self.robot.real  # a real arm: always the wall
            or (clock == "auto" and LEADERS[scene.leader.kind].realtime)
        )
        self.pacer = Pacer(scene.dt) if paced else None

    def _plugins(self) -> bool:
        """Whether the leader or the method is a plugin's (then a run watches them)."""
        return LEADERS[self.scene.leader.kind].plugin is not None or not (
            self.safety.method_entry.in_kernel
        )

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
            The trace and the metrics (`docs/metrics.md`).
        """
        scene, world, robot = self.scene, self.world, self.robot
        pace = self.pacer.wait if self.pacer is not None else None
        halted, safety = robot.halted, self.safety
        plugins = self._plugins()
        until: Callable[[], bool] | None = None
        if halted is not None or plugins:  # a failing plugin has halted the layer

            def until() -> bool:
                arm_halted = halted is not None and halted(self.follower, scene)
                return arm_halted or safety.method_error is not None

        wall0 = time.perf_counter()
        trace = self.loop.run(self.steps, progress, pace=pace, until=until)
        wall = time.perf_counter() - wall0
        movable = [o.name for o in scene.objects if o.movable]
        if world is not None:
            final = dict(zip(movable, map(np.array, world.object_positions(movable)), strict=True))
        else:  # a point robot or a real arm: nothing moves
            final = {o.name: o.position for o in scene.objects if o.movable}
        p_f = trace.arrays()["p_follower"]
        tool = {o.name: point_clearance(p_f, o, planar=robot.planar) for o in scene.objects}
        contact: dict[str, np.ndarray] | None
        if self.judge is not None:
            clearance, contact = self.judge.clearance, self.judge.contact
        elif robot.real:  # no true geometry of a real arm's links
            clearance = {name: np.full(trace.length, np.nan) for name in tool}
            contact = None
        else:
            clearance = tool
            contact = {name: c < 0.0 for name, c in clearance.items()}
        table = None  # the table judged: a robot with links in the simulated world
        if self.judge is not None:
            table = (
                self.judge.table_clearance[: trace.length],
                self.judge.table_contact[: trace.length],
            )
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
            table=table,
        )
        if robot.real:
            metrics["tool_clearance_m"] = {
                name: float(np.min(c)) if len(c) else None for name, c in tool.items()
            }
        if robot.report is not None:
            metrics["follower"] = robot.report(self.follower)
        if out_dir is not None:
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
            trace.save(out / "trace.npz")
        t_end = trace.length * scene.dt
        failure = robot.failure(self.follower, scene, t_end) if robot.failure else None
        if failure is not None:
            raise failure
        error = safety.method_error  # a plugin's method, or its leader (it halted the layer)
        if error is not None:
            raise PluginError(f"{scene.source}: {error} (at t = {t_end:.3f} s; the proxy braked)")
        return RunResult(scene=scene, trace=trace, metrics=metrics, clearance=clearance)

    def close(self) -> None:
        """Release the device, finish the recording, stop the camera, close the world
        (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._leader is not None:
            close_leader(self._leader)
        close = getattr(getattr(self, "follower", None), "close", None)
        if close is not None:  # a real arm: stop its motion first
            close()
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
