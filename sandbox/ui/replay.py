"""`serve` of a recording: the page plays a run back as it was recorded, with play/pause,
a speed (0.25x to 4x) and a timeline to scrub.

`serve --replay FILE` (or `serve` of a scene whose leader is `replay`) starts no loop: the
recording holds every tick's loop state (`/loop`, at the scene's rate) and the scene at
50 Hz (`/tf`, `/scene`: the arm's links, the balls, the safety spheres, `sandbox.run.recording.foxglove`),
so the page shows any tick by looking it up. Seeking costs a lookup and one redraw, not a
re-simulation: the proxy, the tool, the reference and the plots are those of the recorded
tick at the slider's time; the arm, the balls and the spheres those of the last 50 Hz frame
at or before it (at most 20 ms older).

The page is the live one's 3-D view (`SceneView`) and plots (`Panel`), fed with snapshots
built from the recording instead of the loop's.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import viser

from sandbox.errors import SandboxError
from sandbox.leader.kinds import start_of
from sandbox.run.recording.foxglove import SCENE_TOPIC, TF_TOPIC, SceneFrames, decode_frames
from sandbox.run.recording.recorder import LOOP_TOPIC, RecordingError, read_messages, read_metadata
from sandbox.run.recording.replay import ReplayLeaderSpec
from sandbox.run.session import check_scene
from sandbox.scene import Scene, load_scene
from sandbox.ui.panel import PLOT_SECONDS, Panel, leader_status
from sandbox.ui.snapshot import LINKS, PER_BOUNDARY, STATUS_FIELDS, Snapshot
from sandbox.ui.view import SceneView

SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
VIEW_HZ = 30.0  # redraws per second
PLOT_HZ = 5.0  # plot and status refreshes per second
SLIDER_HZ = 4.0  # timeline moves per second while playing
VECTORS = {
    "p_reference": "p_reference",
    "p_proxy": "p_proxy",
    "p_tool": "p_follower",
    "u_nominal": "u_nominal",
    "u_safe": "u_safe",
    "f_feedback": "f_feedback",
}
PER_TICK_BOUNDARY = ("confidence", "delta_h", "interaction", "e2", "h_tilde")


def _floats(rows: list[Any]) -> np.ndarray:
    """Rows of the recording's JSON numbers as floats, null as nan (numpy's conversion)."""
    return np.array(rows, dtype=float)


class Playback:
    """A recording read for the page: the snapshot of any recorded tick.

    Args:
        path: The recording.
        scene: The scene it was recorded with (its objects and boundaries are drawn).

    Raises:
        RecordingError: Not a readable recording, one without the 3-D topics, or one whose
            boundaries are not the scene's.
    """

    def __init__(self, path: str | Path, scene: Scene) -> None:
        metadata, messages = read_messages(path, [LOOP_TOPIC, TF_TOPIC, SCENE_TOPIC])
        names = [o.name for o in scene.objects if o.boundary_radius is not None]
        recorded = json.loads(metadata["boundaries"])
        if recorded != names:
            raise RecordingError(
                f"{path}: recorded with the boundaries {recorded}; the scene "
                f"{scene.source} has {names}: open it with its own scene"
            )
        if not messages[SCENE_TOPIC]:
            raise RecordingError(
                f"{path}: it has no 3-D topics (/tf, /scene), it was recorded "
                "by an older version: replay it with `run` (leader.kind: "
                "replay) and `--record` a new one"
            )
        loop = messages[LOOP_TOPIC]
        self.scene, self.path = scene, Path(path)
        self.dt = 1.0 / float(metadata["rate_hz"])
        self.t = np.array([m["t"] for m in loop], dtype=float)
        self.duration = float(self.t[-1])
        n = len(names)
        self.vectors = {
            shown: _floats([m[name] for m in loop]).reshape(-1, 3)
            for shown, name in VECTORS.items()
        }
        self.boundaries = {
            name: _floats([m[name] for m in loop]).reshape(-1, n) for name in PER_TICK_BOUNDARY
        }
        self.flags = {
            name: np.array([bool(m[name]) for m in loop])
            for name in ("e1", "e3", "e4", "gripper_closed", "stale")
        }
        self.fallbacks = np.cumsum([not m["qp_ok"] for m in loop])
        self.stale_ticks = np.cumsum(self.flags["stale"])
        self.rejected = np.cumsum([bool(m["rejected"]) for m in loop])
        links = json.loads(metadata["frames"])[:-1]  # the last one is the tool
        self.frames: SceneFrames = decode_frames(
            messages[TF_TOPIC], messages[SCENE_TOPIC], links, scene
        )

    def index(self, t: float) -> int:
        """The recorded tick at time t [s] (the nearest, within the recording)."""
        return int(np.clip(round(t / self.dt), 0, len(self.t) - 1))

    def snapshot(self, i: int, *, rate_hz: float = 0.0) -> Snapshot:
        """What the page shows at recorded tick i (`rate_hz`: ticks shown per second)."""
        frames = self.frames
        j = frames.at(float(self.t[i]))
        flags = self.flags
        status = dict.fromkeys(STATUS_FIELDS, 0.0)
        status.update(
            {
                "generation": 1.0,
                "t": float(self.t[i]),
                "loop_hz": rate_hz,
                "ticks": float(i + 1),
                "qp_failures": float(self.fallbacks[i]),
                "stale": float(flags["stale"][i]),
                "stale_ticks": float(self.stale_ticks[i]),
                "rejected": float(self.rejected[i]),
                "gripper_closed": float(flags["gripper_closed"][i]),
                "e1": float(flags["e1"][i]),
                "e3": float(flags["e3"][i]),
                "e4": float(flags["e4"][i]),
                "rho": 1.0,
                "camera_hz": -1.0,
            }
        )
        links = np.zeros((LINKS, 7))
        links[:, 6] = 1.0
        rows = min(LINKS, frames.links.shape[1])
        links[:rows] = frames.links[j, :rows]
        boundaries = np.zeros((frames.radii.shape[1], len(PER_BOUNDARY)))
        boundaries[:, 0:3] = frames.centers[j]
        boundaries[:, 3] = frames.radii[j]
        for name in PER_TICK_BOUNDARY:
            boundaries[:, PER_BOUNDARY.index(name)] = self.boundaries[name][i]
        vectors = {name: values[i] for name, values in self.vectors.items()}
        return Snapshot(status, vectors, links, frames.objects[j].copy(), boundaries)

    def history(self, i: int, step: int) -> list[tuple[float, np.ndarray, np.ndarray, tuple]]:
        """The plots' rows (`Panel.history`) of the `PLOT_SECONDS` before tick i, one every
        `step` ticks, ending at tick i."""
        first = max(0, i - int(round(PLOT_SECONDS / self.dt)))
        flags, b = self.flags, self.boundaries
        return [
            (
                float(self.t[k]),
                b["confidence"][k],
                b["delta_h"][k],
                (
                    float(flags["e1"][k]),
                    float(np.any(b["e2"][k] > 0.5)),
                    float(flags["e3"][k]),
                    float(flags["e4"][k]),
                ),
            )
            for k in range(i - (i - first) // step * step, i + 1, step)
        ]


class ReplayPanel(Panel):
    """The side panel of a recording: playback controls, then the live page's plots.

    Args:
        server: The viser server.
        names: Boundary names.
        playback: The recording shown.
        on_play: Called with True (play) or False (pause).
        on_speed: Called with the playback speed [-].
        on_seek: Called with the time the user moved the timeline to [s].
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        names: tuple[str, ...],
        playback: Playback,
        on_play: Callable[[bool], None],
        on_speed: Callable[[float], None],
        on_seek: Callable[[float], None],
    ) -> None:
        gui = server.gui
        self.names, self.leader, self.notice = names, "replay", ""
        self.clients = None  # no arm is driven from a recording
        self.playback = playback
        self.handles: list[Any] = []
        add = self._keep
        with gui.add_folder("Recording") as folder:
            self.handles.append(folder)
            play = add(gui.add_button_group("playback", ("play", "pause")))
            play.on_click(lambda event: on_play(event.target.value == "play"))
            speed = add(gui.add_dropdown("speed", SPEEDS, initial_value="1x"))
            speed.on_update(lambda event: on_speed(float(event.target.value.rstrip("x"))))
            self.timeline = add(
                gui.add_slider(
                    "time [s]",
                    0.0,
                    playback.duration,
                    playback.dt,
                    0.0,
                    hint="drag to any tick of the recording",
                )
            )

            def seek(event: viser.GuiEvent) -> None:
                if event.client is not None:  # a user's move, not the playback's own
                    on_seek(float(event.target.value))

            self.timeline.on_update(seek)
        self.status = add(gui.add_markdown("starting..."))
        self.history: deque[tuple[float, np.ndarray, np.ndarray, tuple]] = deque()
        self.plots = self._make_plots(gui)

    def refresh(self, snap: Snapshot, playing: bool = True, speed: float = 1.0) -> None:
        """Redraw the plots and the status text."""
        super().refresh(snap)
        s = snap.status
        lag = float(np.linalg.norm(snap.vectors["p_proxy"] - snap.vectors["p_tool"]))
        state = f"**{speed:g}x**" if playing else "**paused**"
        self.status.content = "  \n".join(
            [
                f"recording `{self.playback.path.name}`: t = {s['t']:.3f} s of "
                f"{self.playback.duration:.1f} s, {state}",
                f"solver fallbacks {int(s['qp_failures'])}, tool {lag * 1e3:.0f} mm from the proxy",
                leader_status(s, self.leader),
            ]
        )


class ReplayApp:
    """The page of a recording (no loop process).

    Args:
        recording: The recording.
        scene: The scene it was recorded with.
        host: Interface to bind.
        port: TCP port.

    Raises:
        RecordingError: As `Playback`.
    """

    def __init__(self, recording: Path, scene: Scene, *, host: str, port: int) -> None:
        self.scene = scene
        self.playback = Playback(recording, scene)
        self.playing, self.speed, self.t = True, 1.0, 0.0
        self._seek: float | None = None  # the time the user moved the timeline to [s]
        self._lock = threading.Lock()
        self._closed = False
        self.shown = -1  # the recorded tick on the page
        self.views_drawn = 0
        self.server = viser.ViserServer(host=host, port=port, label="IA-ACBF sandbox")
        try:
            self.view = SceneView(self.server, scene, start_of(scene))
            self.view.gizmo.visible = False  # the recording drives the page
            names = tuple(o.name for o in scene.objects if o.boundary_radius is not None)
            self.panel = ReplayPanel(
                self.server,
                names=names,
                playback=self.playback,
                on_play=self._play,
                on_speed=self._speed,
                on_seek=self._seek_to,
            )
        except BaseException:
            self.server.stop()
            raise

    def _play(self, playing: bool) -> None:
        with self._lock:
            if playing and self.t >= self.playback.duration:
                self.t = 0.0  # play again from the start
            self.playing = playing

    def _speed(self, speed: float) -> None:
        with self._lock:
            self.speed = speed

    def _seek_to(self, t: float) -> None:
        with self._lock:
            self._seek = t

    def step(self, elapsed: float) -> None:
        """Advance the playback clock by `elapsed` wall seconds and draw what changed."""
        playback = self.playback
        with self._lock:
            seek, self._seek = self._seek, None
            if seek is not None:
                self.t = min(max(seek, 0.0), playback.duration)
            elif self.playing:
                self.t = min(self.t + elapsed * self.speed, playback.duration)
                if self.t >= playback.duration:
                    self.playing = False
            t, playing, speed = self.t, self.playing, self.speed
        i = playback.index(t)
        if i == self.shown and seek is None:
            return
        snap = playback.snapshot(i, rate_hz=speed / playback.dt if playing else 0.0)
        self.view.update(snap)
        panel = self.panel
        if seek is not None or i < self.shown:  # a jump: the plots' window of the new time
            step = max(1, int(round(1.0 / (VIEW_HZ * playback.dt))))
            panel.history = deque(playback.history(i, step))
            panel.refresh(snap, playing, speed)
        else:
            panel.record(snap)
        self.shown = i
        self.views_drawn += 1

    def serve_forever(self) -> None:
        """Play until interrupted (Ctrl-C), then free the port."""
        last = time.monotonic()
        next_plot = next_slider = 0.0
        try:
            while not self._closed:
                now = time.monotonic()
                self.step(now - last)
                last = now
                if self.shown >= 0 and now >= next_plot:
                    snap = self.playback.snapshot(self.shown)
                    self.panel.refresh(snap, self.playing, self.speed)
                    next_plot = now + 1.0 / PLOT_HZ
                if self.playing and now >= next_slider:
                    self.panel.timeline.value = round(float(self.playback.t[self.shown]), 6)
                    next_slider = now + 1.0 / SLIDER_HZ
                time.sleep(1.0 / VIEW_HZ)
        finally:
            self.close()

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.server.stop()


def replayed(
    scene_path: str | Path | None, replay: str | Path | None, overrides: Sequence[str] = ()
) -> tuple[Path, Scene] | None:
    """The recording and scene `serve` plays back, or None for a live scene.

    `serve --replay FILE [SCENE]`: FILE, drawn with SCENE (default: the scene file the
    recording names); `serve SCENE` with `leader.kind: replay`: the scene's recording.

    Raises:
        SandboxError: A scene or recording that cannot be read.
    """
    if replay is None:
        if scene_path is None:
            return None
        scene = load_scene(scene_path, overrides)
        if not isinstance(scene.leader, ReplayLeaderSpec):
            return None
        check_scene(scene)
        return Path(scene.leader.file), scene
    recording = Path(replay)
    if scene_path is None:
        metadata = read_metadata(recording)
        named = Path(metadata.get("scene_file", ""))
        candidates = [named, recording.parent / named.name]
        scene_path = next((p for p in candidates if named.name and p.is_file()), None)
        if scene_path is None:
            raise SandboxError(
                f"{recording}: the scene it was recorded with "
                f"({metadata.get('scene_file') or 'not named'}) is not there; "
                "name it: serve SCENE --replay FILE"
            )
    scene = load_scene(scene_path, overrides)
    check_scene(scene)
    return recording, scene
