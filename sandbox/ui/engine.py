"""The loop process of `serve`: the scene's control loop paced to the wall clock at 500 Hz.

It never waits for the viewer. The leader is the browser's gizmo, unless the scene names a
device (serial, haption) or a recording to replay: then that source drives the loop and the
gizmo is hidden (`serve` of a replay scene plays the recording back without a loop,
`sandbox.ui.replay`; one picked in the panel runs here). The gizmo pose and gripper arrive
in a `Mailbox` (latest value wins);
settings and commands arrive on a queue drained every few ticks without blocking; a
`Snapshot` goes out in another mailbox at the viewer's rate. `serve --record FILE` records
the first scene from its start until Ctrl-C, or until it is reset or another scene is opened.
`serve --foxglove` also runs a Foxglove WebSocket server here, started once and kept across
scenes (`sandbox.ui.live`): its clients' parameter changes join the viewer's commands and
their `/gizmo` poses the gizmo's mailbox.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import queue
import sys
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sandbox.errors import SandboxError
from sandbox.leader.base import LeaderSample, leader_faults
from sandbox.mailbox import Mailbox
from sandbox.pacing import OFF_LOOP_ENV, pin
from sandbox.registry import LEADERS
from sandbox.run.session import Session, plugin_leader_of, with_operator
from sandbox.scene import Scene, load_scene
from sandbox.ui.snapshot import LINKS, PER_BOUNDARY, Snapshot, SnapshotLayout

SNAPSHOT_HZ = 30.0
COMMAND_EVERY = 10  # ticks between two looks at the command queue (20 ms at 500 Hz)
LOOP_NICENESS = -10  # the loop process's priority, if the OS allows raising it
#: A real arm's link states, as the snapshot's `arm` field counts them.
ARM_STATES = ("ok", "stopped", "lost")
GIZMO_VALUES = 5  # [x, y, z, gripper, yaw] from the viewer's gizmo
FALLBACK_METHOD = "cbf"  # what a failing plugin method is replaced by in `serve`
STATS_WINDOW = 500  # ticks behind the status medians (1 s at 500 Hz)
BAD_LINES = ("bad_checksum", "bad_format", "non_finite")  # device counters shown as "bad"


def gizmo_drives(scene: Scene) -> bool:
    """Whether `serve` drives the scene with the gizmo (the scene names no device or
    recording: its scripted, pick-and-place or gizmo leader is replaced by the gizmo)."""
    kind = LEADERS[scene.leader.kind]
    return kind.path is not None or kind.build is None


class GizmoLeader:
    """The leader of `serve`: the pose the browser's transform gizmo was last dragged to.

    The viewer writes [x, y, z, gripper, yaw] into `mailbox` (`GIZMO_VALUES`: the gizmo's
    position [m], the gripper command, its turn about z [rad]; a writer without the yaw
    leaves it out); `sample` reads the latest value (a few microseconds, never blocking)
    and holds it between drags. `remote`, a second mailbox of the same values, is a
    Foxglove client's `/gizmo` (`sandbox.ui.live`), where a nan gripper or yaw means "as it
    was"; whichever mailbox got the newest drag drives (the client's, if both got one since
    the last tick).
    """

    def __init__(self, mailbox: Mailbox, start: np.ndarray, remote: Mailbox | None = None) -> None:
        self.mailboxes = (mailbox,) if remote is None else (mailbox, remote)
        self.position = np.array(start, dtype=float)
        self.gripper_closed = False
        self.yaw: float | None = None  # None until the first drag: the scene's yaw holds
        self.t_sample: float | None = None  # loop time the last drag arrived [s]

    def sample(self, t: float) -> LeaderSample:
        for mailbox in self.mailboxes:
            values = mailbox.read()
            if values is not None and len(values) in (4, 5):
                self._take(values, t)
        return LeaderSample(
            position=self.position,
            gripper_closed=self.gripper_closed,
            t=self.t_sample,
            yaw=self.yaw,
        )

    def _take(self, values: np.ndarray, t: float) -> None:
        """A drag: a position of 3 finite values, a gripper command (nan: as it was) and a
        yaw (nan: as it was; none given: the scene's); anything else is not a drag."""
        finite = np.isfinite(values)
        gripper = float(values[3])
        if not finite[:3].all() or np.isinf(gripper) or (len(values) == 5 and np.isinf(values[4])):
            return
        self.position = values[:3]
        if finite[3]:
            self.gripper_closed = gripper > 0.5
        if len(values) == 4:  # no turn given
            self.yaw = None
        elif finite[4]:
            self.yaw = float(values[4])
        self.t_sample = t


class Engine:
    """One scene's loop, its pacing and its snapshots (runs inside the loop process).

    Args:
        scene: The scene.
        gizmo: Mailbox of [x, y, z, gripper] from the viewer (unused when a device drives).
        snapshots: Mailbox for the snapshots.
        generation: Scene generation, published in every snapshot.
        record: If given, record every tick to this MCAP file until `close`.
        camera_view: Where the camera's annotated frames go (`perception.source: camera`).
        remote_gizmo: A second mailbox of the gizmo's values (`GizmoLeader`'s `remote`: a
            Foxglove client's `/gizmo`, `sandbox.ui.live`).

    Raises:
        SandboxError: The scene's device cannot be opened, or the recording written.
    """

    def __init__(
        self,
        scene: Scene,
        gizmo: Mailbox,
        snapshots: Mailbox,
        generation: int,
        record: str | None = None,
        camera_view: Mailbox | None = None,
        remote_gizmo: Mailbox | None = None,
    ) -> None:
        self.scene = scene
        self.snapshots = snapshots
        self.generation = generation
        self.gizmo: GizmoLeader | None = None  # the hand the panel's tremor applies to

        def hand(start: np.ndarray) -> GizmoLeader:
            self.gizmo = GizmoLeader(gizmo, start, remote_gizmo)
            return self.gizmo

        self.session = Session.from_scene(
            scene,
            clock="wall",
            perception="process",
            judge=False,
            record=record,
            leader=hand if gizmo_drives(scene) else None,
            camera_view=camera_view,
        )
        session = self.session
        self.safety, self.follower, self.leader = session.safety, session.follower, session.leader
        self.world, self.camera, self.loop = session.world, session.camera, session.loop
        self.handling = session.handling
        assert session.pacer is not None
        self.pacer = session.pacer
        self.layout = SnapshotLayout(len(scene.objects), len(self.safety.names))
        self.paused = False
        self.tick_times: deque[float] = deque(maxlen=STATS_WINDOW)
        self.safety_times: deque[float] = deque(maxlen=STATS_WINDOW)
        self.physical_acting = False  # a physical barrier shaped the input since publish()
        self.tick_starts: deque[float] = deque(maxlen=STATS_WINDOW)
        self.camera_counts: deque[tuple[float, int]] = deque()  # (wall time, frames)
        # a real arm: drawn from its measured joint positions
        self.arm: Any = session.follower if session.robot.real else None
        self.arm_poses = None
        if self.arm is not None:
            from sandbox.follower.franka import ArmPoses

            self.arm_poses = ArmPoses()

    def close(self) -> None:
        """Stop the arm, release the device, finish the recording, close the world."""
        self.session.close()
        if self.arm_poses is not None:
            self.arm_poses.close()

    @property
    def held(self) -> bool:
        """No ticks now: paused, or a real arm stopped or lost (the proxy holds until the
        arm recovers; the page still shows why)."""
        return self.paused or (self.arm is not None and self.arm.status != "ok")

    def apply(self, command: tuple[str, Any]) -> None:
        """A command from the viewer (the queue's latest values, in order)."""
        kind, value = command
        if kind == "config":
            changes = {k: v for k, v in value.items() if v != getattr(self.safety.config, k)}
            if changes:
                try:
                    self.safety.update_config(dataclasses.replace(self.safety.config, **changes))
                except SandboxError as e:  # the panel checks most; keep the last valid one
                    print(f"sandbox: setting not applied: {e}", file=sys.stderr, flush=True)
        elif kind == "pause":
            self.paused = bool(value)
        elif kind == "drag" and self.handling is not None:  # an object's gizmo
            name, target = value
            self.handling.drag(name, target)
        elif kind == "release" and self.handling is not None:
            self.handling.release_drags()
        elif kind == "recover" and self.arm is not None:
            self.arm.recover()
        elif kind == "tremor_mm" and self.gizmo is not None:  # the hand on the gizmo
            scene = self.scene
            hand = dataclasses.replace(scene.leader.operator, tremor_mm=max(float(value), 0.0))
            leader = dataclasses.replace(scene.leader, operator=hand)
            self.loop.leader = with_operator(dataclasses.replace(scene, leader=leader), self.gizmo)

    def tick(self, start: float) -> None:
        """One tick; its time as the status counts it includes the loop's listeners (the
        object handling, a recorder, the Foxglove stream): all a tick costs the period."""
        self.tick_starts.append(start)
        t0 = time.perf_counter_ns()
        tick = self.loop.tick()
        self.tick_times.append((time.perf_counter_ns() - t0) * 1e-3)
        self.safety_times.append(tick.safety_us)
        if tick.step.raw("physical_active"):
            self.physical_acting = True

    def fall_back(self) -> str | None:
        """A plugin that failed: a method is replaced by `FALLBACK_METHOD`; a leader stays
        held (stale) and the brake is lifted. Returns the line to show, once per failure."""
        error = self.safety.method_error  # a failed plugin leader halted the layer too
        if error is None:  # (cleared below: each failure is said once)
            return None
        leader = plugin_leader_of(self.leader)
        if leader is not None and leader.error is not None:  # the reference stays held
            self.safety.update_config(self.safety.config)  # the proxy braked; lift the brake
        else:
            config = self.safety.config.replace(method=FALLBACK_METHOD)
            self.safety.update_config(config)  # the proxy braked; cbf from the next tick
            error = f"{error}; the method is now {FALLBACK_METHOD}"
        print(f"sandbox: {error}", file=sys.stderr, flush=True)
        return error

    def publish(self) -> None:
        last = self.loop.last
        out = last.step if last is not None else None
        scene, safety = self.scene, self.safety
        n = len(safety.names)
        starts = self.tick_starts
        rate = (
            (len(starts) - 1) / (starts[-1] - starts[0])
            if len(starts) > 1 and starts[-1] > starts[0]
            else 0.0
        )
        loop, faults = self.loop, leader_faults(self.leader)
        ticks = sorted(self.tick_times)
        status = {
            "generation": self.generation,
            "t": loop.k * scene.dt,
            "loop_hz": rate,
            "late_ticks": self.pacer.late_ticks,
            "ticks": loop.k,
            "tick_us": _quantile(ticks, 0.5),
            "tick_p99_us": _quantile(ticks, 0.99),
            "safety_us": _quantile(sorted(self.safety_times), 0.5),
            "qp_failures": safety.qp_failures,
            "stale": float(loop.stale),
            "stale_ticks": loop.stale_ticks,
            "rejected": loop.rejected_references,
            "bad_lines": sum(faults.get(name, 0) for name in BAD_LINES),
            "seq_gaps": faults.get("seq_gaps", 0),
            "disconnects": faults.get("disconnects", 0),
            "reconnects": faults.get("reconnects", 0),
            "paused": float(self.paused),
            "gripper_closed": float(loop.gripper_closed),
            "e1": float(out.events.e1) if out else 0.0,
            "e3": float(out.events.e3) if out else 0.0,
            "e4": float(out.events.e4) if out else 0.0,
            "rho": out.events.rho if out else 1.0,
            "yaw": safety.yaw,
            "opening": safety.opening,
            "physical": float(self.physical_acting),
            **self._camera_status(),
            **self._arm_status(),
        }
        zeros = np.zeros(3)
        vectors = {
            "p_reference": np.asarray(loop.p_reference),
            "p_proxy": safety.position,
            "p_tool": self.follower.tool_point(),
            "u_nominal": out.u_nominal if out else zeros,
            "u_safe": out.u_safe if out else zeros,
            "f_feedback": np.array(loop.force_feedback),
        }
        boundaries = np.zeros((n, len(PER_BOUNDARY)))
        if n:
            boundaries[:, 0:3] = safety.centers
            boundaries[:, 3] = safety.radii
            if out is not None:
                boundaries[:, 4] = out.confidence
                boundaries[:, 5] = out.delta_h
                boundaries[:, 6] = out.interaction
                boundaries[:, 7] = out.events.e2
                boundaries[:, 8] = out.h_tilde
        links, objects = self._poses()
        snapshot = Snapshot(status, vectors, links, objects, boundaries)
        self.snapshots.write(self.layout.encode(snapshot))
        self.physical_acting = False

    def _camera_status(self) -> dict[str, float]:
        """The camera's frame rate over the last second and its newest frame's track counts."""
        counts = dict.fromkeys(("tracked", "coasting", "lost"), 0.0)
        if self.camera is None:
            return {"camera_hz": -1.0, **counts}
        now, window = time.monotonic(), self.camera_counts
        window.append((now, self.camera.frames))
        while now - window[0][0] > 1.0:
            window.popleft()
        span = now - window[0][0]
        hz = (window[-1][1] - window[0][1]) / span if span > 0.0 else 0.0
        if self.camera.last is not None:
            for status in self.camera.last.status:
                if status in counts:
                    counts[status] += 1.0
        return {"camera_hz": hz, **counts}

    def _arm_status(self) -> dict[str, float]:
        """The real arm's link: its state, command rate, latency and state age."""
        if self.arm is None:
            return {
                "arm": -1.0,
                "arm_hz": 0.0,
                "arm_latency_ms": 0.0,
                "arm_latency_p99_ms": 0.0,
                "arm_age_ms": 0.0,
            }
        link = self.arm.link_stats()
        latency = link["latency_ms"]
        return {
            "arm": float(ARM_STATES.index(link["status"])),
            "arm_hz": link["command_rate_hz"],
            "arm_latency_ms": latency["median"] or 0.0,
            "arm_latency_p99_ms": latency["p99"] or 0.0,
            "arm_age_ms": link["state_age_ms"],
        }

    def _poses(self) -> tuple[np.ndarray, np.ndarray]:
        robot = self.follower.body
        if self.world is not None and robot is not None:
            return self.world.poses(robot.body_id, LINKS, self.scene.objects)
        links = np.zeros((LINKS, 7))
        links[:, 6] = 1.0
        objects = np.zeros((len(self.scene.objects), 7))
        objects[:, 6] = 1.0
        for i, o in enumerate(self.scene.objects):  # where the scene puts them: no world
            objects[i, :3] = o.position
        if self.arm is not None and self.arm_poses is not None:  # a real arm, drawn
            self.arm_poses.links(self.arm.joint_positions(), links)
        return links, objects


def run_engine(
    scene_path: str,
    gizmo: Mailbox,
    snapshots: Mailbox,
    commands: Any,
    stop: Any,
    errors: Any,
    record: str | None = None,
    overrides: Sequence[str] = (),
    notices: Any = None,
    camera_view: Mailbox | None = None,
    cpus: tuple[int, frozenset[int]] | None = None,
    realtime: bool = True,
    foxglove: tuple[str, int] | None = None,
    started: Any = None,
) -> None:
    """Entry point of the loop process: run the scene until `stop` is set.

    Args:
        scene_path: The scene file (validated by the parent already).
        gizmo: Mailbox of [x, y, z, gripper] from the viewer.
        snapshots: Mailbox for the snapshots to the viewer.
        commands: Queue of (kind, value) from the viewer: ("config", {field: value}),
            ("pause", bool), ("reset", None), ("load", path), ("drag", (object, (x, y, z)))
            from an object's gizmo, ("release", None) to let the dragged objects go.
        stop: Event that ends the process.
        errors: Queue that gets the message of a `SandboxError` (e.g. a device that does
            not open) before the process ends.
        record: Record the first scene to this MCAP file.
        overrides: `--set` overrides of the first scene, applied whenever it is (re)loaded.
        notices: Queue that gets (line, {field: value}) when the loop changes a safety
            setting the page did not: a plugin that failed (`Engine.fall_back`), a
            Foxglove client's parameter; the page's panel then shows the new values.
        camera_view: Mailbox for the camera's annotated frames, to the viewer.
        cpus: (the loop's CPU, the others) from `pacing.loop_cpus`: this process keeps to
            the first, the processes it starts (the camera's) to the others; None: no pinning.
        realtime: Ask for a real-time priority (`_raise_priority`); False: as any process.
        foxglove: (host, port) of a Foxglove WebSocket server (`serve --foxglove`,
            `sandbox.ui.live`), started once before the first scene and kept until the end;
            the clients' parameter changes join the viewer's commands.
        started: Queue that gets the Foxglove server's port once it listens (a server that
            cannot start puts its error on `errors` and ends the process).
    """
    live = None
    generation = 1
    engine = None
    first = Path(scene_path).resolve()

    def load(path: str) -> Scene:
        return load_scene(path, overrides if Path(path).resolve() == first else ())

    try:
        if foxglove is not None:  # its threads keep to the other cores, as the viewer's
            from sandbox.ui.live import LiveServer

            if cpus is not None:
                pin(cpus[1])
            live = LiveServer(*foxglove)
            if started is not None:
                started.put(live.port)
        remote = live.gizmo if live is not None else None
        if cpus is not None:
            loop_cpu, others = cpus
            pin({loop_cpu})
            os.environ[OFF_LOOP_ENV] = ",".join(map(str, sorted(others)))
        if realtime:
            _raise_priority()
        engine = Engine(load(scene_path), gizmo, snapshots, generation, record, camera_view, remote)
        if live is not None:
            live.attach(engine)
        publish_every = max(1, int(round(1.0 / (SNAPSHOT_HZ * engine.scene.dt))))
        with engine.loop.quiet_collector() as collector:
            k = 0
            while not stop.is_set():
                if k % COMMAND_EVERY == 0:
                    changes = live.drain() if live is not None else []  # a client's
                    for kind, value in _drain(commands) + changes:
                        if kind in ("reset", "load"):
                            engine.close()
                            engine = None
                            if kind == "load":  # a new layout; a reset keeps the viewer's
                                generation += 1
                                scene_path = value
                            engine = Engine(
                                load(scene_path),
                                gizmo,
                                snapshots,
                                generation,
                                camera_view=camera_view,
                                remote_gizmo=remote,
                            )
                            if live is not None:
                                live.attach(engine)
                        else:
                            engine.apply((kind, value))
                    if changes and notices is not None:  # the page's panel follows
                        config = engine.safety.config
                        fields = {f: getattr(config, f) for _, value in changes for f in value}
                        said = ", ".join(f"{f} = {v}" for f, v in fields.items())
                        notices.put((f"set from Foxglove: {said}", fields))
                    if live is not None:
                        live.sync(engine, force=bool(changes))
                start = engine.pacer.wait()
                if not engine.held:
                    engine.tick(start)
                if k % publish_every == 0:
                    engine.publish()
                    failure = engine.fall_back()
                    if failure is not None:
                        notices.put((failure, {"method": engine.safety.config.method}))
                collector.between_ticks()
                k += 1
    except KeyboardInterrupt:  # Ctrl-C reaches the whole process group; the parent stops us
        pass
    except SandboxError as e:
        errors.put(str(e))
    finally:
        if engine is not None:
            engine.close()
        if live is not None:
            live.close()


def _raise_priority() -> None:
    """Ask the OS to run the loop before the viewer, where it allows (else a no-op).

    On a 2-core machine the viewer, the browser and the loop compete for the cores. The
    loop asks for the lowest real-time priority (SCHED_FIFO 1: it sleeps most of each
    period, so it cannot starve the rest), else a higher nice value.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        return
    except (AttributeError, PermissionError, OSError):
        pass
    with contextlib.suppress(OSError):  # PermissionError included
        os.setpriority(os.PRIO_PROCESS, 0, LOOP_NICENESS)


def _quantile(ordered: Sequence[float], q: float) -> float:
    """The q-quantile of sorted values, interpolated linearly as numpy's default; 0 for none.
    (On 500 values, a sort and an index cost a third of numpy's median and percentile.)"""
    if not ordered:
        return 0.0
    x = q * (len(ordered) - 1)
    i = int(x)
    j = min(i + 1, len(ordered) - 1)
    return float(ordered[i] + (x - i) * (ordered[j] - ordered[i]))


def _drain(commands: Any) -> list[tuple[str, Any]]:
    """Everything waiting on the queue, without blocking; config changes merged."""
    items: list[tuple[str, Any]] = []
    while True:
        try:
            items.append(commands.get_nowait())
        except queue.Empty:
            return items
        except (EOFError, OSError):  # the viewer is gone
            return items
