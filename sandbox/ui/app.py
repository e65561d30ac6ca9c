"""`python -m sandbox serve`: the viser server in this process, the 500 Hz loop in another.

A viser server in the same process as a 500 Hz Python loop stalls ticks for up to tens of
milliseconds (GIL contention, `docs/performance.md`), so the loop runs in its own process.
The page's gizmo pose and gripper go to the loop as latest values, settings as commands; the
loop publishes snapshots that this process draws at the viewer's rate. A slow or closed
browser tab only slows this process, never the loop.
"""

from __future__ import annotations

import contextlib
import ipaddress
import multiprocessing as mp
import os
import queue
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import viser

from sandbox.errors import SandboxError
from sandbox.leader.base import yaw_of
from sandbox.leader.kinds import start_of
from sandbox.mailbox import Mailbox
from sandbox.pacing import loop_cpus, pin
from sandbox.perception.pipeline import VIEW_CAPACITY, unpack_image
from sandbox.registry import ROBOTS
from sandbox.run.session import check_scene
from sandbox.scene import Scene, load_scene
from sandbox.ui.engine import GIZMO_VALUES, gizmo_drives, run_engine
from sandbox.ui.panel import Panel
from sandbox.ui.relay import FoxgloveRelay
from sandbox.ui.snapshot import Snapshot, SnapshotLayout
from sandbox.ui.tabs import Control
from sandbox.ui.view import SceneView, gizmo_wxyz

VIEW_HZ = 30.0
PLOT_HZ = 5.0
SNAPSHOT_CAPACITY = 4096  # floats: 4 status blocks of a 64-object, 64-boundary scene


class SandboxApp:
    """The page and the loop process behind it.

    Args:
        scene_path: The scene to open.
        scenes_dir: The folder the scene picker lists (only its *.yaml files).
        host: Interface to bind; 127.0.0.1 unless the user asks for another.
        port: TCP port.
        record: Record the first scene's ticks to this MCAP file (`sandbox.run.recording.recorder`).
        overrides: `--set` overrides (KEY=VALUE) of the first scene; they apply to it each
            time it is opened, not to the other scenes of the picker.
        pin_loop: Keep a core for the loop process (`sandbox.pacing.loop_cpus`) where there
            are two or more (not for a real arm's scene); False: let the OS place every
            process (to compare).
        realtime: The loop asks for a real-time priority where the OS grants it; False: it
            runs as any process does (to measure a machine without the privilege).
        foxglove: Also serve the loop's topics and safety parameters on Foxglove's WebSocket
            protocol on host:foxglove (`sandbox.ui.live`, in the loop process, on a loopback
            port of its own, reached through `sandbox.ui.relay` under either name of the
            subprotocol; 0: any free port); `foxglove_port` then says which.
        remote_arm: The user allows a real arm (`robot: franka`) to be driven from a page
            served beyond this machine (`--allow-remote-arm`); without it such a scene is
            refused on any host but loopback.

    Raises:
        SandboxError: An invalid scene, a real arm's scene served beyond loopback without
            `remote_arm`, or a Foxglove port that cannot be bound.
    """

    def __init__(
        self,
        scene_path: Path,
        scenes_dir: Path,
        *,
        host: str,
        port: int,
        record: str | None = None,
        overrides: Sequence[str] = (),
        pin_loop: bool = True,
        remote_arm: bool = False,
        realtime: bool = True,
        foxglove: int | None = None,
    ) -> None:
        self.host, self.remote_arm = host, remote_arm
        self.scenes = {p.name: p for p in sorted(scenes_dir.glob("*.yaml"))}
        self.scene_path = scene_path
        self._first, self._overrides = scene_path.resolve(), tuple(overrides)
        self.scene = self._load(scene_path)
        ctx = mp.get_context("spawn")  # no forked PyBullet or viser threads in the child
        self.gizmo_box = Mailbox(GIZMO_VALUES, ctx)
        self.snapshot_box = Mailbox(SNAPSHOT_CAPACITY, ctx)
        self.camera_box = Mailbox(VIEW_CAPACITY, ctx)  # annotated camera frames
        self.commands = ctx.Queue()
        self.stop_event = ctx.Event()
        self.errors = ctx.Queue()  # a SandboxError of the loop process (a device that fails)
        self.notices = ctx.Queue()  # (line, {field: value}): a setting the loop changed
        self.foxglove_started = ctx.Queue()  # the Foxglove server's port, once it listens
        self.foxglove_port: int | None = None
        self.relay: FoxgloveRelay | None = None
        # Not a daemon: the loop process starts the perception process of a scene with
        # `perception.source: camera`, and daemons may not have children. `close` stops it.
        # The loop keeps a core to itself where there are two (`sandbox.pacing`); this
        # process, its viser threads and the browser it serves keep to the others. Not with a
        # real arm: the arm's link thread and libfranka's own run beside the loop.
        keep_core = pin_loop and not ROBOTS[self.scene.robot].real
        cpus = self.cpus = loop_cpus() if keep_core else None
        self._affinity = os.sched_getaffinity(0) if cpus is not None else None
        self.process = ctx.Process(
            target=run_engine,
            name="sandbox-loop",
            daemon=False,
            args=(
                str(scene_path),
                self.gizmo_box,
                self.snapshot_box,
                self.commands,
                self.stop_event,
                self.errors,
                record,
                self._overrides,
                self.notices,
            ),
            kwargs={
                "camera_view": self.camera_box,
                "cpus": cpus,
                "realtime": realtime,
                # the SDK's server on loopback; `FoxgloveRelay` serves host:foxglove
                "foxglove": None if foxglove is None else ("127.0.0.1", 0),
                "started": self.foxglove_started,
            },
        )
        self.generation = 1
        self.gripper_closed = False
        self.view: SceneView | None = None
        self.panel: Panel | None = None
        self.last_snapshot: Snapshot | None = None
        self.views_drawn = 0
        self.camera_frames = 0  # annotated camera frames shown
        self._closed = False
        self.server: viser.ViserServer | None = None
        self.process.start()
        if cpus is not None:
            pin(cpus[1])  # before viser starts its threads, which inherit it
        try:
            if foxglove is not None:  # first: a port in use ends it before the page starts
                self.relay = FoxgloveRelay(host, foxglove, self._foxglove_listening())
                self.foxglove_port = self.relay.port
            self.server = viser.ViserServer(host=host, port=port, label="IA-ACBF sandbox")
            self.control = Control(self.server)
            self._build()
        except BaseException:  # never leave the loop process running behind a failed start
            self.close()
            raise

    def _foxglove_listening(self, timeout: float = 120.0) -> int:
        """Wait until the loop process's Foxglove server listens; its port.

        Raises:
            SandboxError: It could not (the loop process's message), or the process ended.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with contextlib.suppress(queue.Empty):
                return int(self.foxglove_started.get(timeout=0.1))
            if not self.process.is_alive():
                with contextlib.suppress(queue.Empty):
                    raise SandboxError(self.errors.get(timeout=1.0))
                raise SandboxError(
                    f"serve --foxglove: the loop process exited (code {self.process.exitcode})"
                )
        raise SandboxError(f"serve --foxglove: no server after {timeout:.0f} s")

    def _load(self, path: Path) -> Scene:
        scene = load_scene(path, self._overrides if path.resolve() == self._first else ())
        check_scene(scene)
        real = ROBOTS[scene.robot].real
        if real and not loopback(self.host) and not self.remote_arm:
            raise SandboxError(
                f"{path}: robot: franka: refusing to serve a real arm on {self.host}, where "
                "anyone who opens the page can drive it; serve it on 127.0.0.1, or pass "
                "--allow-remote-arm to allow it"
            )
        return scene

    def _build(self) -> None:
        assert self.server is not None  # built once the server is up
        scene = self.scene
        start = start_of(scene)
        real = ROBOTS[scene.robot].real
        self.layout = SnapshotLayout(
            len(scene.objects), sum(o.boundary_radius is not None for o in scene.objects)
        )
        self.view = SceneView(self.server, scene, start)
        self._gizmo_at = tuple(start)  # where the driving tab last put the gizmo
        self._gizmo_yaw = ROBOTS[scene.robot].yaw(scene)  # and how it turned it about z [rad]
        self.view.gizmo.on_update(self._on_gizmo)
        self.objects_shown = False
        self._object_at: dict[str, tuple[float, float, float]] = {}
        for name, gizmo in self.view.object_gizmos.items():
            gizmo.on_update(self._on_object_gizmo(name))
        names = tuple(o.name for o in scene.objects if o.boundary_radius is not None)
        current = self.scene_path.name if self.scene_path.name in self.scenes else ""
        self.panel = Panel(
            self.server,
            names=names,
            config=scene.safety,
            scenes=list(self.scenes) or [current],
            current_scene=current or next(iter(self.scenes), ""),
            send=self._command,
            on_gripper=self._set_gripper,
            on_home=self._gizmo_home,
            on_scene=self._switch_scene,
            leader="gizmo" if gizmo_drives(scene) else scene.leader.kind,
            tremor_mm=scene.leader.operator.tremor_mm,
            on_objects=self._show_objects if self.view.object_gizmos else None,
            on_collision=self.view.show_collision if self.view.has_collision else None,
            allowed=self.control.allowed,
            camera=scene.perception.source == "camera",
            arm=real,
            clients=self._clients if real and not loopback(self.host) else None,
        )
        self._send_gizmo()

    def _command(self, command: tuple[str, Any]) -> None:
        """A panel command to the loop; a reset also puts the object gizmos back."""
        self.commands.put(command)
        if command[0] == "reset" and self.objects_shown and self.view is not None:
            self.view.show_object_gizmos(True, None)  # on the objects where the scene puts them

    def _on_gizmo(self, event: viser.TransformControlsEvent) -> None:
        assert self.view is not None
        gizmo = self.view.gizmo
        if not self.control.allowed(event.client_id):  # another tab's: put it back
            gizmo.position = self._gizmo_at
            gizmo.wxyz = gizmo_wxyz(self._gizmo_yaw)
            return
        self._gizmo_at = tuple(gizmo.position)
        w, x, y, z = gizmo.wxyz
        yaw = yaw_of(x, y, z, w)
        if yaw is not None:
            self._gizmo_yaw = yaw
        upright = gizmo_wxyz(self._gizmo_yaw)
        if not np.allclose(gizmo.wxyz, upright, atol=1e-6):  # its other rotations ignored
            gizmo.wxyz = upright
        self._send_gizmo()

    def _on_object_gizmo(self, name: str) -> Callable[[viser.TransformControlsEvent], None]:
        def dragged(event: viser.TransformControlsEvent) -> None:
            gizmo = event.target
            if not self.objects_shown:
                return
            if not self.control.allowed(event.client_id):  # another tab's: put it back
                gizmo.position = self._object_at.get(name, gizmo.position)
                return
            x, y, z = gizmo.position
            self._object_at[name] = (x, y, z)
            self.commands.put(("drag", (name, (float(x), float(y), float(z)))))

        return dragged

    def _show_objects(self, shown: bool) -> None:
        """The "move objects" toggle: a gizmo on every object, or none (the objects let go)."""
        assert self.view is not None
        self.objects_shown = shown
        self._object_at.clear()
        self.view.show_object_gizmos(shown, self.last_snapshot)
        if not shown:
            self.commands.put(("release", None))

    def _clients(self) -> list[int]:
        assert self.server is not None
        return sorted(self.server.get_clients())

    def _send_gizmo(self) -> None:
        assert self.view is not None
        x, y, z = self.view.gizmo.position
        self.gizmo_box.write(np.array([x, y, z, float(self.gripper_closed), self._gizmo_yaw]))

    def _set_gripper(self, closed: bool) -> None:
        self.gripper_closed = closed
        self._send_gizmo()

    def _gizmo_home(self) -> None:
        if self.last_snapshot is not None and self.view is not None:
            self.view.gizmo.position = tuple(self.last_snapshot.vectors["p_tool"])
            self._send_gizmo()

    def _switch_scene(self, name: str) -> None:
        path = self.scenes.get(name)  # only the listed files: the page opens no other path
        if path is None or path == self.scene_path:
            return
        try:
            scene = self._load(path)
        except SandboxError as e:  # a broken file in scenes/: say so, keep the current scene
            if self.panel is not None:
                self.panel.notice = f"cannot open {name}: {e}"
            return
        assert self.server is not None  # a page callback: the server is up
        self.server.scene.reset()
        if self.panel is not None:
            self.panel.remove()
        self.scene_path, self.scene = path, scene
        self.generation += 1
        self.commands.put(("load", str(path)))
        self._build()

    def _show_camera(self) -> None:
        """The camera's newest annotated frame in the panel, if a new one came."""
        values = self.camera_box.read()
        if values is not None and self.panel is not None and self.panel.camera is not None:
            self.panel.camera.image = unpack_image(values)
            self.camera_frames += 1

    def serve_forever(self) -> None:
        """Draw snapshots until interrupted (Ctrl-C), then stop the loop and free the port."""
        next_plot = 0.0
        try:
            while self.process.is_alive() and not self._closed:
                values = self.snapshot_box.read()
                if values is not None and len(values) == self.layout.size:
                    snap = self.layout.decode(values)
                    if int(snap.status["generation"]) == self.generation:
                        assert self.view is not None and self.panel is not None  # _build's
                        self.last_snapshot = snap
                        self.view.update(snap)
                        self.panel.record(snap)
                        self.views_drawn += 1
                        now = time.monotonic()
                        if now >= next_plot:
                            self.panel.refresh(snap)
                            next_plot = now + 1.0 / PLOT_HZ
                            self._show_camera()
                with contextlib.suppress(queue.Empty):
                    notice, changes = self.notices.get_nowait()
                    if self.panel is not None:
                        self.panel.changed_by_loop(notice, changes)
                time.sleep(1.0 / VIEW_HZ)
            if not self._closed:  # the loop process ended by itself: say why, if it can
                with contextlib.suppress(queue.Empty):
                    raise SandboxError(self.errors.get(timeout=1.0))
                raise RuntimeError(f"the loop process exited (code {self.process.exitcode})")
        finally:
            self.close()

    def close(self) -> None:
        """Stop the loop process and the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.stop_event.set()
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=2.0)
        if self.server is not None:
            self.server.stop()
        if self.relay is not None:
            self.relay.close()
        if self._affinity is not None:  # the calling thread runs where it did before
            pin(self._affinity)


def loopback(host: str) -> bool:
    """Whether `host` is this machine only (localhost, 127.x.y.z, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a name: not known to stay on this machine
        return False


def serve(
    scene_path: str | Path | None,
    *,
    scenes_dir: Path,
    host: str = "127.0.0.1",
    port: int = 8080,
    record: str | None = None,
    overrides: Sequence[str] = (),
    replay: str | None = None,
    remote_arm: bool = False,
    foxglove: int | None = None,
) -> None:
    """Open the sandbox page on http://host:port and run until Ctrl-C.

    Args:
        scene_path: The scene; None: the default one, or with `replay` the recorded one.
        replay: Play this recording back (`sandbox.ui.replay`); a scene whose leader is
            `replay` plays its recording back too.
        foxglove: Also stream the loop live on Foxglove's WebSocket protocol on
            ws://host:foxglove (`docs/foxglove.md`); not with a recording played back.

    Raises:
        SandboxError: The scene or an override is invalid, its device fails to open in the
            loop process, or the recording cannot be read.
    """
    from sandbox.paths import DEFAULT_SCENE
    from sandbox.ui.replay import ReplayApp, replayed

    no_stream = SandboxError(
        "serve --foxglove: a recording played back has no live loop to stream; "
        "open the recording itself in Foxglove (docs/foxglove.md)"
    )
    if replay is not None and foxglove is not None:
        raise no_stream
    source = replayed(scene_path, replay, overrides)
    app: SandboxApp | ReplayApp
    if source is not None:
        if record is not None:
            raise SandboxError(
                "serve --record: a recording plays back as it was recorded, "
                "there is nothing new to record (record with `run --record`)"
            )
        if foxglove is not None:  # a scene whose leader is `replay`
            raise no_stream
        app = ReplayApp(*source, host=host, port=port)
    else:
        app = SandboxApp(
            Path(scene_path or DEFAULT_SCENE),
            scenes_dir,
            host=host,
            port=port,
            record=record,
            overrides=overrides,
            remote_arm=remote_arm,
            foxglove=foxglove,
        )
    signal.signal(signal.SIGTERM, _interrupt)  # `kill` stops as cleanly as Ctrl-C
    try:
        assert app.server is not None  # SandboxApp raises when the server does not start
        port = app.server.get_port()  # viser moves on to the next port if this one is taken
        live = getattr(app, "foxglove_port", None)
        also = f", Foxglove on ws://{host}:{live}" if live is not None else ""
        print(f"sandbox: {app.scene.name} on http://{host}:{port}{also} (Ctrl-C stops)", flush=True)
        app.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut shutdown
        app.close()


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
