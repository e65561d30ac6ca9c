"""`serve` with a scene whose leader names a device or a recording: that source drives the
loop instead of the gizmo, its faults reach the status panel, the feedback arrow is drawn."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tty
from pathlib import Path

import numpy as np
import viser
from serial_device import line
from test_serve import free_port

from sandbox.mailbox import Mailbox
from sandbox.run.runner import run_scene
from sandbox.scene import scene_from_dict
from sandbox.ui.engine import Engine
from sandbox.ui.panel import leader_status
from sandbox.ui.view import FEEDBACK_M_PER_N, SceneView

ROOT = Path(__file__).resolve().parents[1]
WALL = {
    "name": "wall",
    "shape": "sphere",
    "radius": 0.04,
    "position": [0.2, 0.0, 0.0],
    "boundary_radius": 0.05,
}


def point2d(leader: dict, **keys) -> dict:
    return {
        "version": 1,
        "name": "devices",
        "robot": "point2d",
        "safety": {"method": "cbf"},
        "leader": leader,
        "objects": [WALL],
        **keys,
    }


def test_a_replayed_recording_drives_serve_and_the_gizmo_is_ignored(tmp_path):
    recording = tmp_path / "run.mcap"
    waypoints = [{"t": 0, "p": [0.0, 0.0, 0.0]}, {"t": 1.0, "p": [0.35, 0.0, 0.0]}]
    recorded = run_scene(
        scene_from_dict(point2d({"waypoints": waypoints}, duration_s=1.5), "inline"),
        record=recording,
    )
    scene = scene_from_dict(point2d({"kind": "replay", "file": str(recording)}), "inline")
    gizmo, snapshots = Mailbox(4), Mailbox(4096)
    gizmo.write(np.array([0.0, 0.3, 0.0, 1.0]))  # somewhere else: must not matter
    engine = Engine(scene, gizmo, snapshots, generation=1, record=str(tmp_path / "again.mcap"))
    try:
        for _ in range(750):
            engine.tick(0.0)
        engine.publish()
        snap = engine.layout.decode(snapshots.read())
    finally:
        engine.close()
    # the recorded follower came to rest against the wall; so did the served one
    np.testing.assert_allclose(snap.vectors["p_tool"], recorded.trace.p_follower[-1], atol=1e-9)
    assert snap.status["gripper_closed"] == 0.0
    force = snap.vectors["f_feedback"]
    np.testing.assert_array_equal(force, recorded.trace.f_feedback[-1])
    assert force[0] < -0.5  # held back by the wall, pushed back toward the start
    assert leader_status(snap.status, "replay") == "leader replay"
    served = {"kind": "replay", "file": str(tmp_path / "again.mcap")}  # what serve recorded
    again = run_scene(scene_from_dict(point2d(served, duration_s=1.5), "inline"))
    np.testing.assert_array_equal(again.trace.p_follower, recorded.trace.p_follower)


def test_a_serial_device_drives_serve_and_its_faults_reach_the_status(tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    scene = scene_from_dict(
        point2d({"kind": "serial", "port": os.ttyname(slave), "offset": [0.05, 0.0, 0.0]}), "inline"
    )
    engine = Engine(scene, Mailbox(4), Mailbox(4096), generation=1)
    try:
        os.write(master, line("LDR,0,0.0,0.1,0.0,0"))
        os.write(master, b"$LDR,1,0.0,0.1*00\r\n")  # a bad line
        os.write(master, line("LDR,3,0.0,0.1,0.0,0"))  # 0 -> 3: one gap
        deadline = time.monotonic() + 2.0
        while engine.leader.faults()["samples"] < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        for _ in range(500):
            engine.tick(0.0)
        os.close(master)  # unplugged
        while engine.leader.faults()["disconnects"] < 1 and time.monotonic() < deadline + 2:
            time.sleep(0.01)
        time.sleep(0.15)  # past timeout_s
        engine.tick(0.0)
        engine.publish()
        snap = engine.layout.decode(engine.snapshots.read())
    finally:
        engine.close()
        os.close(slave)
    np.testing.assert_allclose(snap.vectors["p_reference"], [0.05, 0.1, 0.0], atol=1e-9)
    assert np.linalg.norm(snap.vectors["p_tool"] - [0.05, 0.1, 0.0]) < 0.005
    assert leader_status(snap.status, "serial") == (
        "leader serial **stale**: stale ticks 1, bad lines 1, sequence gaps 1, disconnects 1"
    )


def test_the_view_hides_the_gizmo_for_a_device_and_draws_the_feedback_arrow(tmp_path):
    from sandbox.ui.snapshot import SnapshotLayout

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        scene = scene_from_dict(point2d({"kind": "serial", "port": "/dev/ttyACM0"}), "inline")
        view = SceneView(server, scene, np.zeros(3))
        assert not view.gizmo.visible and not view.feedback.visible
        layout = SnapshotLayout(1, 1)
        snap = layout.decode(np.zeros(layout.size))
        snap.vectors["p_tool"][:] = [0.1, 0.0, 0.0]
        snap.vectors["f_feedback"][:] = [-2.0, 0.5, 0.0]
        view.update(snap)
        assert view.feedback.visible
        np.testing.assert_allclose(
            view.feedback.points[0],
            [[0.1, 0, 0], [0.1 - 2 * FEEDBACK_M_PER_N, 0.5 * FEEDBACK_M_PER_N, 0]],
            atol=1e-7,
        )
        snap.vectors["f_feedback"][:] = 0.0
        view.update(snap)
        assert not view.feedback.visible
        gizmo_scene = scene_from_dict(point2d({"waypoints": [{"t": 0, "p": [0, 0, 0]}]}), "s")
        assert SceneView(server, gizmo_scene, np.zeros(3)).gizmo.visible
    finally:
        server.stop()


def test_serve_exits_2_when_the_device_does_not_open(tmp_path):
    scene = tmp_path / "serial.yaml"
    port = tmp_path / "ttyACM7"
    scene.write_text(
        f"version: 1\nname: s\nrobot: point2d\n"
        f"leader: {{kind: serial, port: {port}}}\nobjects: [{WALL}]\n"
    )
    result = subprocess.run(
        [sys.executable, "-m", "sandbox", "serve", str(scene), "--port", str(free_port())],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.endswith(
        f"error: serial port {port}: cannot open it ([Errno 2] could not open port {port}: "
        f"[Errno 2] No such file or directory: '{port}'); check that the device is plugged in "
        "and leader.port names it (ls /dev/serial/by-id/ on Linux)\n"
    )
