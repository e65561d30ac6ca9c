"""`serve` of a recording: the page's own controls (play/pause, speed, the timeline) driven
by a websocket client, and what the page shows at time t is the recorded tick at t."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from test_recording import PANDA, replay_scene
from test_serve import Served, free_port

from sandbox.errors import SandboxError
from sandbox.run.recording.foxglove import SCENE_HZ
from sandbox.run.recording.recorder import read_recording
from sandbox.run.runner import run_scene
from sandbox.scene import scene_from_dict
from sandbox.ui.probe import ViewerProbe
from sandbox.ui.replay import Playback, ReplayApp, replayed

BOX = {"name": "crate", "shape": "box", "size": [0.1, 0.08, 0.06], "position": [0.6, 0.2, 0.03]}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, Path]:
    """(recording, its scene file) of a Panda pushing into a ball's boundary."""
    folder = tmp_path_factory.mktemp("replay")
    scene = folder / "scene.yaml"
    scene.write_text(json.dumps({**PANDA, "objects": [*PANDA["objects"], BOX]}))
    recording = folder / "run.mcap"
    from sandbox.scene import load_scene

    run_scene(load_scene(scene), record=recording)
    return recording, scene


def wait_for(condition, what: str, seconds: float = 60.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def shown_at(probe: ViewerProbe, k: int, rec) -> bool:
    """The page shows recorded tick k's tool point and proxy (within 1e-9 m)."""
    tool, proxy = probe.positions.get("/tool"), probe.positions.get("/proxy")
    return (
        tool is not None
        and proxy is not None
        and np.abs(np.subtract(tool, rec.p_follower[k])).max() <= 1e-9
        and np.abs(np.subtract(proxy, rec.p_proxy[k])).max() <= 1e-9
    )


def test_the_timeline_shows_the_recorded_tick_at_its_time(recorded):
    """`serve --replay FILE` in its own process; a websocket client pauses it and moves the
    slider as the page does; the page then shows that tick's tool and proxy."""
    recording, _ = recorded
    rec = read_recording(recording)
    server = Served(free_port(), "--replay", str(recording))  # the scene named in the file
    probe = ViewerProbe(f"ws://127.0.0.1:{server.port}", watch=("/tool", "/proxy"))
    try:
        wait_for(lambda: {"playback", "speed", "time [s]"} <= set(probe.gui), "the controls")
        probe.set_gui("playback", "pause")
        time.sleep(0.5)  # let a frame drawn before the pause arrive first
        moving = np.linalg.norm(np.diff(rec.p_follower, axis=0), axis=1) > 1e-5
        ticks = [int(np.flatnonzero(moving)[len(np.flatnonzero(moving)) // 2]), 1300, 3, 1499]
        for k in ticks:
            probe.set_gui("time [s]", float(rec.t[k]))
            wait_for(lambda k=k: shown_at(probe, k, rec), f"tick {k} on the page")
        k = ticks[0]  # and nothing else moves it while paused
        probe.set_gui("time [s]", float(rec.t[k]))
        wait_for(lambda: shown_at(probe, k, rec), f"tick {k} on the page")
        time.sleep(0.5)
        assert shown_at(probe, k, rec)
        assert np.abs(rec.p_follower[ticks[0]] - rec.p_follower[1300]).max() > 1e-3  # distinct
    finally:
        probe.close()
        assert server.stop() == 0


def test_play_pause_and_speed_drive_the_playback_clock(recorded):
    """The page's play/pause and speed controls, sent by a client, set the playback clock
    (stepped here by hand, so the test does not depend on the wall clock)."""
    recording, scene_file = recorded
    source = replayed(scene_file, str(recording))
    assert source is not None
    app = ReplayApp(*source, host="127.0.0.1", port=free_port())
    probe = ViewerProbe(f"ws://127.0.0.1:{app.server.get_port()}", watch=("/tool",))
    try:
        wait_for(lambda: {"playback", "speed", "time [s]"} <= set(probe.gui), "the controls")
        assert app.playing and app.speed == 1.0
        app.step(0.5)
        assert app.shown == 250  # 0.5 s at 1x, 500 Hz
        probe.set_gui("speed", "4x")
        wait_for(lambda: app.speed == 4.0, "the speed")
        app.step(0.25)
        assert app.shown == 750  # + 1 s of the recording
        probe.set_gui("speed", "0.25x")
        wait_for(lambda: app.speed == 0.25, "the speed")
        app.step(0.4)
        assert app.shown == 800
        probe.set_gui("playback", "pause")
        wait_for(lambda: not app.playing, "the pause")
        app.step(1.0)
        assert app.shown == 800
        probe.set_gui("time [s]", 0.1)
        wait_for(lambda: app._seek is not None, "the seek")
        app.step(1.0)  # paused: the seek alone moves it
        assert app.shown == 50 and not app.playing
        probe.set_gui("playback", "play")
        wait_for(lambda: app.playing, "play")
        app.step(20.0)  # at 0.25x, past the end: it stops on the last tick
        assert app.shown == 1499 and not app.playing
        assert app.panel.history[-1][0] == pytest.approx(2.998)
    finally:
        probe.close()
        app.close()


def test_a_snapshot_is_the_recorded_tick_and_its_scene_frame(recorded):
    recording, scene_file = recorded
    source = replayed(scene_file, str(recording))
    assert source is not None
    playback = Playback(*source)
    rec = read_recording(recording)
    every = round(500 / SCENE_HZ)
    for k in (0, 7, 633, 1499):
        snap = playback.snapshot(playback.index(float(rec.t[k])))
        np.testing.assert_array_equal(snap.vectors["p_tool"], rec.p_follower[k])
        np.testing.assert_array_equal(snap.vectors["p_proxy"], rec.p_proxy[k])
        assert snap.status["t"] == rec.t[k]
        j = k // every  # the 3-D frame at or before tick k
        assert playback.frames.t[j] == pytest.approx(j * every / 500, abs=1e-9)
        r0 = PANDA["objects"][0]["boundary_radius"]  # the sphere of the frame's own tick
        delta_h = playback.boundaries["delta_h"][j * every][0]
        assert snap.boundary("radius")[0] == pytest.approx(r0 - delta_h, abs=1e-12)
        np.testing.assert_array_equal(snap.links, playback.frames.links[j])
    assert playback.frames.radii.min() < 0.05 - 0.002  # the sphere shrank in the recording
    moved = np.abs(playback.frames.links[-1] - playback.frames.links[0]).max()
    assert moved > 0.05  # the arm moved


def test_serve_of_a_replay_scene_plays_its_recording(recorded, capsys):
    recording, scene_file = recorded
    scene = replay_scene(recording, recording.parent, objects=[*PANDA["objects"], BOX])
    source = replayed(scene, None)
    assert source is not None and source[0] == recording
    assert replayed(scene_file, None) is None  # a live scene
    from sandbox.cli import main

    assert main(["serve", str(scene), "--record", str(recording.parent / "again.mcap")]) == 2
    assert capsys.readouterr().err == (
        "error: serve --record: a recording plays back as it was recorded, there is nothing "
        "new to record (record with `run --record`)\n"
    )


def test_a_recording_that_does_not_fit_the_scene_is_a_user_error(recorded, tmp_path):
    recording, _ = recorded
    other = tmp_path / "other.yaml"
    other.write_text(json.dumps({**PANDA, "objects": []}))
    with pytest.raises(SandboxError) as info:
        Playback(*replayed(other, str(recording)))
    assert str(info.value) == (
        f"{recording}: recorded with the boundaries ['ball']; the scene "
        f"{other} has []: open it with its own scene"
    )
    lost = tmp_path / "lost.mcap"
    lost.write_bytes(recording.read_bytes())
    moved = scene_from_dict({**PANDA, "duration_s": 0.1}, "gone/scene.yaml")
    run_scene(moved, record=lost)
    with pytest.raises(SandboxError) as info:
        replayed(None, str(lost))
    assert str(info.value) == (
        f"{lost}: the scene it was recorded with (gone/scene.yaml) is "
        "not there; name it: serve SCENE --replay FILE"
    )


def test_the_player_opens_a_recording_made_before_with_json_3d_topics():
    """tests/data/recording_json_3d.mcap: 1.5 s of the ball task, recorded with the 3-D
    topics as JSON (format 1); the player shows it as it shows a new recording."""
    from sandbox.paths import SCENES_DIR
    from sandbox.scene import load_scene

    fixture = Path(__file__).parent / "data" / "recording_json_3d.mcap"
    playback = Playback(fixture, load_scene(SCENES_DIR / "ball_classification.yaml"))
    rec = read_recording(fixture)
    assert playback.duration == pytest.approx(1.498, abs=1e-9)
    k = len(rec.t) - 1
    snap = playback.snapshot(playback.index(float(rec.t[k])))
    np.testing.assert_array_equal(snap.vectors["p_tool"], rec.p_follower[k])
    np.testing.assert_array_equal(snap.links, playback.frames.links[k // round(500 / SCENE_HZ)])
    assert np.abs(playback.frames.links[-1] - playback.frames.links[0]).max() > 0.01
