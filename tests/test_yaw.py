"""The gripper's yaw: on the proxy with the position's dynamics, from every leader (scripted
`yaw_deg`, the serial line's optional field, a Haption's orientation, the gizmo), to the
Panda's hand, and in the recordings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox.errors import SceneError
from sandbox.leader.base import yaw_of
from sandbox.leader.scripted import ScriptedLeader
from sandbox.leader.serial import LineError, checksum, parse_line
from sandbox.run.recording.recorder import read_recording
from sandbox.run.recording.replay import ReplayLeader
from sandbox.run.runner import run_scene
from sandbox.safety import SafetyConfig, SafetyLayer
from sandbox.safety.yaw import MAX_RATE
from sandbox.scene import scene_from_dict

DATA = Path(__file__).parent / "data"


def turn(layer: SafetyLayer, yaw: float | None) -> float:
    """One tick with the position held, towards the yaw reference; the yaw after it."""
    layer.step([0.0, 0.0, 0.0], None, yaw)
    return layer.yaw


def test_the_yaw_has_the_dynamics_of_the_position():
    """A step of the yaw reference is followed as a step of x is by a free proxy (one whose
    rate stays below the yaw's limit)."""
    config = SafetyConfig(method="none", reference_acceleration=False)
    layer = SafetyLayer(config, [], [0.0, 0.0, 0.0], initial_yaw=0.0)
    free = SafetyLayer(config, [], [0.0, 0.0, 0.0])
    for _ in range(600):
        yaw = turn(layer, 0.3)
        x = free.step([0.3, 0.0, 0.0]).position[0]
        assert yaw == pytest.approx(x, abs=1e-9)
    assert layer.yaw == pytest.approx(0.3, abs=1e-4)


def test_a_jump_of_the_yaw_reference_turns_no_faster_than_the_arm_can():
    layer = SafetyLayer(SafetyConfig(method="none"), [], [0.0, 0.0, 0.0], initial_yaw=0.0)
    yaws = [turn(layer, 2.0) for _ in range(1500)]
    rates = np.diff([0.0, *yaws]) / layer.dt
    assert rates.max() == pytest.approx(MAX_RATE, abs=1e-9)  # it does reach the limit
    assert yaws[-1] == pytest.approx(2.0, abs=1e-4)


def test_a_yaw_at_rest_stays_put_and_none_holds_the_reference():
    layer = SafetyLayer(SafetyConfig(), [], [0.0, 0.0, 0.0], initial_yaw=0.3)
    assert [turn(layer, None) for _ in range(5)] == [0.3] * 5
    for _ in range(3000):
        turn(layer, -0.2)
    assert layer.yaw == -0.2 and turn(layer, None) == -0.2  # settled exactly, then held
    assert turn(layer, math.nan) == -0.2  # a non-finite reference is not taken


@settings(max_examples=200)
@given(
    st.floats(-math.pi + 1e-6, math.pi - 1e-6),
    st.floats(-1.2, 1.2),
    st.floats(-1.2, 1.2),
    st.floats(0.1, 3.0),
)
def test_yaw_of_a_quaternion_is_its_turn_about_z(yaw, pitch, roll, norm):
    """yaw_of of Rz(yaw) Ry(pitch) Rx(roll) as a quaternion of any norm gives yaw back."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    qw = cr * cp * cy + sr * sp * sy
    qx = sr * cp * cy - cr * sp * sy
    qy = cr * sp * cy + sr * cp * sy
    qz = cr * cp * sy - sr * sp * cy
    assert yaw_of(norm * qx, norm * qy, norm * qz, norm * qw) == pytest.approx(yaw, abs=1e-9)


def test_yaw_of_nothing_is_none():
    assert yaw_of(0.0, 0.0, 0.0, 0.0) is None and yaw_of(math.nan, 0.0, 0.0, 1.0) is None


def line(*fields: str) -> bytes:
    payload = ",".join(("LDR", *fields)).encode()
    return b"$" + payload + b"*" + f"{checksum(payload):02X}".encode() + b"\r\n"


def test_the_serial_line_takes_an_optional_yaw():
    assert parse_line(line("7", "0.1", "0.2", "0.3", "1")).yaw is None
    parsed = parse_line(line("8", "0.1", "0.2", "0.3", "0", "-0.75"))
    assert parsed.yaw == -0.75 and parsed.position == (0.1, 0.2, 0.3)
    with pytest.raises(LineError) as e:
        parse_line(line("9", "0.1", "0.2", "0.3", "0", "nan"))
    assert e.value.kind == "non_finite"
    with pytest.raises(LineError) as e:
        parse_line(line("9", "0.1", "0.2", "0.3", "0", "1", "2"))
    assert e.value.kind == "bad_format"


def test_a_scripted_yaw_is_interpolated_like_the_points_and_held_by_waypoints_without():
    leader = ScriptedLeader([0.0, 1.0, 2.0], np.zeros((3, 3)), yaws=[0.0, 1.0, 1.0])
    assert [leader.sample(t).yaw for t in (-1.0, 0.25, 1.0, 1.5, 9.0)] == [
        0.0,
        0.25,
        1.0,
        1.0,
        1.0,
    ]
    assert ScriptedLeader([0.0], np.zeros((1, 3))).sample(0.0).yaw is None


PANDA = {
    "version": 1,
    "name": "turn",
    "robot": "panda",
    "duration_s": 2.0,
    "follower": {"gripper_yaw_deg": 30.0},
    "leader": {
        "kind": "scripted",
        "waypoints": [
            {"t": 0.0, "p": [0.45, 0.0, 0.25]},
            {"t": 0.5, "p": [0.45, 0.0, 0.25]},
            {"t": 1.0, "p": [0.45, 0.05, 0.25], "yaw_deg": 90.0},
        ],
    },
}


def test_the_scene_yaw_starts_the_script_and_a_waypoint_yaw_turns_the_hand(tmp_path):
    scene = scene_from_dict(PANDA, "inline")
    assert scene.leader.yaws(math.radians(30.0)).tolist() == pytest.approx(
        [math.radians(30.0), math.radians(30.0), math.radians(90.0)]
    )
    result = run_scene(scene, record=tmp_path / "turn.mcap")
    yaw = result.trace.arrays()["yaw"]
    t = result.trace.arrays()["t"]
    assert yaw[0] == pytest.approx(math.radians(30.0), abs=1e-12)
    assert np.all(np.abs(yaw[t < 0.5] - math.radians(30.0)) < 1e-9)  # held until it turns
    assert yaw[-1] == pytest.approx(math.radians(90.0), abs=1e-3)
    recorded = read_recording(tmp_path / "turn.mcap")
    assert recorded.yaw[-1] == pytest.approx(math.radians(90.0), abs=1e-12)
    assert ReplayLeader(tmp_path / "turn.mcap").sample(1.9).yaw == pytest.approx(math.radians(90.0))


def test_the_hand_follows_the_yaw(tmp_path):
    """The Panda's hand, as PyBullet poses it, turns to the proxy's yaw."""
    from sandbox.run.session import Session

    scene = scene_from_dict(PANDA, "inline")
    with Session.from_scene(scene) as session:
        session.run()
        world, body = session.world, session.follower.body
        assert world is not None and body is not None
        _, orientation = world.client.getLinkState(body.body_id, 11)[:2]
        R = np.array(world.client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    opening = R[:, 1]  # the fingers open along the tool frame's y
    # downward_orientation: the fingers open along (sin yaw, -cos yaw, 0), up to the sign
    expected = np.array([math.sin(math.radians(90.0)), -math.cos(math.radians(90.0)), 0.0])
    assert abs(float(opening @ expected)) > math.cos(math.radians(2.0))
    assert abs(R[2, 2] + 1.0) < 1e-3  # still pointing down


def test_a_yaw_out_of_range_names_the_waypoint():
    data = {
        **PANDA,
        "leader": {
            **PANDA["leader"],
            "waypoints": [{"t": 0.0, "p": [0.45, 0, 0.25], "yaw_deg": 200}],
        },
    }
    with pytest.raises(
        SceneError,
        match=r"^inline: leader\.waypoints\[0\]\.yaw_deg: must be a number in \[-180, 180\] \[deg\] or null, got 200$",
    ):
        scene_from_dict(data, "inline")


def test_a_recording_made_before_the_yaw_reads_and_replays():
    recording = read_recording(DATA / "recording_without_yaw.mcap")
    assert len(recording.t) > 100 and np.all(np.isnan(recording.yaw))
    sample = ReplayLeader(DATA / "recording_without_yaw.mcap").sample(0.1)
    assert sample.yaw is None and np.all(np.isfinite(sample.position))


def test_the_gizmo_turns_the_hand_about_the_vertical_and_nothing_else():
    """A tab turns the gizmo 60 degrees about z and tilts it: the gizmo is put back upright
    at 60 degrees, and the hand turns to it."""
    import threading

    from test_serve import free_port
    from test_tabs import until

    from sandbox.paths import DEFAULT_SCENE, SCENES_DIR
    from sandbox.ui.app import SandboxApp
    from sandbox.ui.probe import ViewerProbe

    app = SandboxApp(DEFAULT_SCENE, SCENES_DIR, host="127.0.0.1", port=free_port())
    threading.Thread(target=app.serve_forever, daemon=True).start()
    try:
        until(lambda: app.views_drawn > 3, "the first snapshots")
        assert app.server is not None and app.view is not None
        page = ViewerProbe(f"ws://127.0.0.1:{app.server.get_port()}", watch=("/gizmo",))
        until(lambda: "take control" in page.gui and page.texts(), "the panel")
        start = tuple(app.view.gizmo.position)
        yaw, tilt = math.radians(60.0), math.radians(20.0)
        # Rz(yaw) Rx(tilt) as wxyz
        w = math.cos(yaw / 2) * math.cos(tilt / 2)
        x = math.cos(yaw / 2) * math.sin(tilt / 2)
        y = math.sin(yaw / 2) * math.sin(tilt / 2)
        z = math.sin(yaw / 2) * math.cos(tilt / 2)
        page.drag_gizmo(start, wxyz=(w, x, y, z))
        upright = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        until(lambda: np.allclose(app.view.gizmo.wxyz, upright, atol=1e-9), "the gizmo upright")

        def hand_yaw() -> float:
            qx, qy, qz, qw = app.last_snapshot.links[12, 3:7]  # the tool link
            return yaw_of(qx, qy, qz, qw)

        until(lambda: abs(hand_yaw() - yaw) < math.radians(1.0), "the hand turned")
        page.close()
    finally:
        app.close()
