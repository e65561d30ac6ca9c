"""Scene files: loading, every validation rule's exact message, `--set` overrides."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sandbox.errors import ConfigError, SceneError
from sandbox.safety.config import ADAPTATION_FIELDS, SafetyConfig, field_names
from sandbox.scene import apply_overrides, load_scene, scene_from_dict

SOURCE = "scene.yaml"

FULL_SCENE = """\
version: 1
name: sim2-crowded
description: Two crowded boxes.
robot: panda
rate_hz: 250
duration_s: 6.5
safety:
  method: cbf
  framework: direct
  proxy_mass: 2.0
  u_max: 40
  fast_path: false
follower:
  payload: {mass: 0.5, length: 0.12}
  gripper_yaw_deg: 90
leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.4, -0.15, 0.2]}
    - {t: 6.0, p: [0.4, 0.15, 0.2]}
  gripper:
    - {t: 2.5, action: close}
    - {t: 4, action: open}
objects:
  - name: o1
    shape: box
    size: [0.08, 0.02, 0.08]
    position: [0.38, -0.05, 0.2]
    color: red
    role: obstacle
    boundary_radius: 0.06
    movable: false
    mass: 0.05
  - name: ball
    shape: sphere
    radius: 0.025
    position: [0.5, 0.1, 0.025]
    color: [0.1, 0.2, 0.3]
    role: object
    boundary_radius: 0.04
    movable: true
    mass: 0.1
    adaptation: {growth_rate: 3, learning_gain: 2e-4, delta_h_max: 0.03}
perception:
  source: camera
  camera: {position: [1.0, 0.0, 0.8], target: [0.45, 0.0, 0.0], width: 160, height: 120,
           fov_deg: 45, rate_hz: 10}
task:
  kind: reach_goal
  goal: [0.4, 0.15, 0.2]
  tolerance: 0.02
"""


def write(tmp_path: Path, text: str, name: str = "scene.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def scene(**keys: Any) -> dict[str, Any]:
    """The smallest valid scene, with `keys` added or replaced at the top level."""
    data: dict[str, Any] = {
        "version": 1,
        "name": "t",
        "leader": {"waypoints": [{"t": 0.0, "p": [0.4, 0.0, 0.2]}]},
    }
    data.update(keys)
    return data


def sphere(name: str = "s1", **keys: Any) -> dict[str, Any]:
    return {"name": name, "shape": "sphere", "radius": 0.02, "position": [0.4, 0.0, 0.02], **keys}


def box(name: str = "b1", **keys: Any) -> dict[str, Any]:
    return {
        "name": name,
        "shape": "box",
        "size": [0.1, 0.1, 0.1],
        "position": [0.4, 0, 0.05],
    } | keys


def waypoints(*times: float) -> dict[str, Any]:
    return {"waypoints": [{"t": t, "p": [0.4, 0.0, 0.2]} for t in times]}


def error_of(data: object) -> str:
    with pytest.raises(SceneError) as info:
        scene_from_dict(data, SOURCE)
    return str(info.value)


def config_message(**values: Any) -> str:
    """What `SafetyConfig` says about `values`, without the leading field name."""
    with pytest.raises(ConfigError) as info:
        SafetyConfig(**values)
    return str(info.value).partition(" ")[2]


# --- a full valid scene ---------------------------------------------------------------------


def test_full_scene_loads_every_key(tmp_path: Path) -> None:
    path = write(tmp_path, FULL_SCENE)
    s = load_scene(path)

    assert (s.version, s.name, s.robot, s.source) == (1, "sim2-crowded", "panda", str(path))
    assert s.description == "Two crowded boxes."
    assert (s.rate_hz, s.duration_s, s.dt) == (250.0, 6.5, 0.004)
    assert s.safety == SafetyConfig(
        method="cbf", framework="direct", proxy_mass=2.0, u_max=40.0, fast_path=False
    )
    assert s.follower.payload is not None
    assert (s.follower.payload.mass, s.follower.payload.length) == (0.5, 0.12)
    assert s.follower.gripper_yaw_deg == 90.0
    assert getattr(s.follower, "disturbance", None) is None  # a point2d key

    leader = s.leader
    assert leader.kind == "scripted"
    np.testing.assert_array_equal(leader.times, [0.0, 6.0])
    np.testing.assert_array_equal(leader.points, [[0.4, -0.15, 0.2], [0.4, 0.15, 0.2]])
    assert leader.times.dtype == np.float64 and leader.points.shape == (2, 3)
    assert [(e.t, e.action) for e in leader.gripper] == [(2.5, "close"), (4.0, "open")]

    o1, ball = s.objects
    assert (o1.name, o1.shape, o1.radius, o1.role, o1.movable) == (
        "o1",
        "box",
        None,
        "obstacle",
        False,
    )
    np.testing.assert_array_equal(o1.size, [0.08, 0.02, 0.08])
    np.testing.assert_array_equal(o1.position, [0.38, -0.05, 0.2])
    assert (o1.color, o1.boundary_radius, o1.mass, o1.adaptation) == (
        (1.0, 0.0, 0.0),
        0.06,
        0.05,
        {},
    )
    assert (ball.shape, ball.size, ball.radius, ball.role) == ("sphere", None, 0.025, "object")
    assert (ball.color, ball.boundary_radius, ball.movable, ball.mass) == (
        (0.1, 0.2, 0.3),
        0.04,
        True,
        0.1,
    )
    assert ball.adaptation == {"growth_rate": 3.0, "learning_gain": 2e-4, "delta_h_max": 0.03}

    camera = s.perception.camera
    assert s.perception.source == "camera"
    np.testing.assert_array_equal(camera.position, [1.0, 0.0, 0.8])
    np.testing.assert_array_equal(camera.target, [0.45, 0.0, 0.0])
    assert (camera.width, camera.height, camera.fov_deg, camera.rate_hz) == (160, 120, 45.0, 10.0)

    assert s.task is not None
    assert (s.task.kind, s.task.tolerance) == ("reach_goal", 0.02)
    np.testing.assert_array_equal(s.task.goal, [0.4, 0.15, 0.2])


def test_arrays_are_read_only(tmp_path: Path) -> None:
    s = load_scene(write(tmp_path, FULL_SCENE))
    serial = scene_from_dict(scene(leader={"kind": "serial", "port": "COM3"}), SOURCE)
    arrays = [
        s.leader.times,
        s.leader.points,
        serial.leader.offset,  # a device key
        s.objects[0].position,
        s.objects[0].size,
        s.perception.camera.position,
        s.task.goal,
    ]
    assert not any(a.flags.writeable for a in arrays)


def test_point2d_scene_with_disturbance_zeroes_z() -> None:
    s = scene_from_dict(
        scene(
            robot="point2d",
            follower={"mass_error": 1, "disturbance": {"amplitude": 1.5, "omega": 1.0}},
            leader={"waypoints": [{"t": 0, "p": [0.0, 0.0, 0.3]}, {"t": 2, "p": [1, 1, 0]}]},
            objects=[sphere(position=[0.5, 0.5, 0.7])],
            task={"kind": "reach_goal", "goal": [1, 1, 5]},
        ),
        SOURCE,
    )
    assert s.robot == "point2d"
    assert s.follower.mass_error == 1.0 and getattr(s.follower, "payload", None) is None
    assert s.follower.disturbance is not None
    assert (s.follower.disturbance.amplitude, s.follower.disturbance.omega) == (1.5, 1.0)
    np.testing.assert_array_equal(s.leader.points, [[0, 0, 0], [1, 1, 0]])
    np.testing.assert_array_equal(s.objects[0].position, [0.5, 0.5, 0.0])
    np.testing.assert_array_equal(s.task.goal, [1, 1, 0])


def test_serial_leader_and_sort_task() -> None:
    s = scene_from_dict(
        scene(
            leader={
                "kind": "serial",
                "port": "/dev/ttyUSB0",
                "baud": 9600,
                "scale": 0.5,
                "offset": [0.4, 0, 0.2],
                "timeout_s": 0.25,
            },
            task={"kind": "sort_halves", "axis": "x", "split": 0.45},
        ),
        SOURCE,
    )
    leader = s.leader
    assert (leader.kind, leader.port, leader.baud, leader.scale, leader.timeout_s) == (
        "serial",
        "/dev/ttyUSB0",
        9600,
        0.5,
        0.25,
    )
    np.testing.assert_array_equal(leader.offset, [0.4, 0.0, 0.2])
    assert leader.times.shape == (0,) and leader.points.shape == (0, 3)
    assert (s.task.kind, s.task.axis, s.task.split, s.task.goal) == ("sort_halves", "x", 0.45, None)


def test_haption_leader_and_feedback_keys() -> None:
    s = scene_from_dict(
        scene(
            leader={
                "kind": "haption",
                "library": "/opt/haption/libvirtuose.so",
                "address": "192.168.100.53#53210",
                "gripper_button": 2,
                "scale": 2.0,
                "offset": [0.4, 0, 0.2],
                "timeout_s": 0.05,
                "feedback_scale": 0.25,
                "feedback_limit": 8,
            }
        ),
        SOURCE,
    )
    leader = s.leader
    assert (leader.kind, leader.library, leader.address, leader.gripper_button) == (
        "haption",
        "/opt/haption/libvirtuose.so",
        "192.168.100.53#53210",
        2,
    )
    assert (leader.scale, leader.timeout_s, leader.feedback_scale, leader.feedback_limit) == (
        2.0,
        0.05,
        0.25,
        8.0,
    )
    defaults = scene_from_dict(scene(leader={"kind": "haption"}), SOURCE).leader
    assert (defaults.library, defaults.address, defaults.gripper_button) == (
        None,
        "127.0.0.1#53210",
        1,
    )
    assert (defaults.feedback_scale, defaults.feedback_limit) == (1.0, 5.0)


@pytest.mark.parametrize(
    "leader,message",
    [
        (
            {**waypoints(0), "speed": 1},
            "leader.speed: unknown key; allowed: kind, waypoints, gripper, start, port, baud, "
            "scale, offset, timeout_s, library, address, gripper_button, moves, file, "
            "feedback_scale, feedback_limit, operator",
        ),
        (
            {**waypoints(0), "scale": 2},
            "leader.scale: not allowed for kind 'scripted'; only for kind 'serial' or 'haption'",
        ),
        (
            {"kind": "replay", "file": "r.mcap", "timeout_s": 0.2},
            "leader.timeout_s: not allowed for kind 'replay'; only for kind 'serial' or 'haption'",
        ),
        (
            {"kind": "haption", "port": "COM3"},
            "leader.port: not allowed for kind 'haption'; only for kind 'serial'",
        ),
        (
            {"kind": "serial", "port": "COM3", "library": "libvirtuose.so"},
            "leader.library: not allowed for kind 'serial'; only for kind 'haption'",
        ),
        (
            {"kind": "haption", "address": ""},
            "leader.address: must be a non-empty string, got '' (a string)",
        ),
        (
            {"kind": "haption", "gripper_button": -1},
            "leader.gripper_button: must be an integer >= 0, got -1",
        ),
        (
            {**waypoints(0), "feedback_scale": -1},
            "leader.feedback_scale: must be a number >= 0, got -1",
        ),
        (
            {"kind": "gizmo", "feedback_limit": 0},
            "leader.feedback_limit: must be a number > 0 [N], got 0",
        ),
    ],
)
def test_bad_device_leader_message(leader: dict[str, Any], message: str) -> None:
    assert error_of(scene(leader=leader)) == f"{SOURCE}: {message}"


def test_gizmo_leader_may_give_a_start_waypoint() -> None:
    s = scene_from_dict(scene(leader={"kind": "gizmo", **waypoints(0.0)}), SOURCE)
    assert s.leader.kind == "gizmo" and s.leader.points.shape == (1, 3)
    assert scene_from_dict(scene(leader={"kind": "gizmo"}), SOURCE).leader.points.shape == (0, 3)


def test_replay_file_is_read_from_the_scene_folder(tmp_path: Path) -> None:
    (tmp_path / "run.csv").write_text("t,x,y,z\n", encoding="utf-8")
    path = write(tmp_path, "version: 1\nname: r\nleader: {kind: replay, file: run.csv}\n")
    assert load_scene(path).leader.file == str(tmp_path / "run.csv")

    missing = write(
        tmp_path, "version: 1\nname: r\nleader: {kind: replay, file: no.csv}\n", "m.yaml"
    )
    with pytest.raises(SceneError) as info:
        load_scene(missing)
    assert str(info.value) == f"{missing}: leader.file: no such file: {tmp_path / 'no.csv'}"


# --- defaults -------------------------------------------------------------------------------


def test_defaults() -> None:
    s = scene_from_dict(scene(objects=[sphere(), box()]), SOURCE)
    assert (s.robot, s.rate_hz, s.duration_s, s.description) == ("panda", 500.0, 8.0, "")
    assert s.safety == SafetyConfig()
    assert s.leader.kind == "scripted" and s.leader.gripper == ()
    assert s.follower.gripper_yaw_deg == 0.0
    assert (s.perception.source, s.perception.camera.width, s.task) == ("ground_truth", 320, None)
    ball, block = s.objects
    assert (ball.movable, block.movable) == (True, False)
    for obj in s.objects:
        assert (obj.role, obj.mass, obj.boundary_radius) == ("obstacle", 0.05, None)
        assert (obj.color, obj.adaptation) == ((0.5, 0.5, 0.5), {})


def test_null_sections_are_absent() -> None:
    s = scene_from_dict(scene(safety=None, follower=None, objects=None, task=None), SOURCE)
    assert (s.safety, s.objects, s.task) == (SafetyConfig(), (), None)


def test_explicit_movable_and_no_boundary() -> None:
    s = scene_from_dict(
        scene(objects=[sphere(movable=False, boundary_radius=None), box(movable=True)]), SOURCE
    )
    assert [(o.movable, o.boundary_radius) for o in s.objects] == [(False, None), (True, None)]


def test_colour_names_are_css_and_case_insensitive() -> None:
    s = scene_from_dict(
        scene(objects=[sphere(color="SteelBlue"), box(color="rebeccapurple")]), SOURCE
    )
    assert s.objects[0].color == pytest.approx((70 / 255, 130 / 255, 180 / 255))
    assert s.objects[1].color == pytest.approx((102 / 255, 51 / 255, 153 / 255))


def test_every_safety_field_is_a_scene_key() -> None:
    defaults = SafetyConfig()
    given = {name: getattr(defaults, name) for name in field_names()}
    assert scene_from_dict(scene(safety=given), SOURCE).safety == defaults


# --- bad input: the exact message -----------------------------------------------------------

BAD = [
    (
        scene(colour="red"),
        "colour: unknown key; allowed: version, name, description, robot, "
        "rate_hz, duration_s, safety, follower, leader, objects, perception, task",
    ),
    ({"version": 1, "leader": {}}, "name: required key missing"),
    (scene(version=2), "version: must be 1 (the scene format this sandbox reads), got 2"),
    (
        scene(version="1"),
        "version: must be 1 (the scene format this sandbox reads), got '1' (a string)",
    ),
    (scene(name=""), "name: must be a non-empty string, got '' (a string)"),
    (scene(robot="ur5"), "robot: 'ur5' is not allowed; allowed: panda, point2d, point3d, franka"),
    (scene(rate_hz=0), "rate_hz: must be a number > 0 [Hz], got 0"),
    (scene(duration_s="long"), "duration_s: must be a number > 0 [s], got 'long' (a string)"),
    (scene(duration_s=float("inf")), "duration_s: must be a finite number > 0 [s], got inf"),
    (
        scene(safety={"method": "ia_acbf"}),
        "safety.method: 'ia_acbf' is not allowed; allowed: ia-acbf, cbf, apf, none",
    ),
    (scene(safety={"fast_path": 1}), "safety.fast_path: must be true or false, got 1"),
    (scene(safety={"proxy_mass": [1]}), "safety.proxy_mass: must be a number, got [1] (a list)"),
    (
        scene(safety={"u_max": "big"}),
        "safety.u_max: must be a number or null, got 'big' (a string)",
    ),
    (
        scene(safety=[]),
        "safety: must be a mapping (keys: " + ", ".join(field_names()) + "), got [] (a list)",
    ),
    (scene(follower={"payload": {"mass": 0.5}}), "follower.payload.length: required key missing"),
    (
        scene(follower={"payload": {"mass": 0, "length": 0.1}}),
        "follower.payload.mass: must be a number > 0 [kg], got 0",
    ),
    (
        scene(follower={"gripper_yaw_deg": 270}),
        "follower.gripper_yaw_deg: must be a number in [-180, 180] [deg], got 270",
    ),
    (
        scene(robot="point2d", follower={"gripper_yaw_deg": 0}),
        "follower.gripper_yaw_deg: not allowed for robot 'point2d'; only for robot 'panda'",
    ),
    (
        scene(follower={"mass_error": 1.0}),
        "follower.mass_error: not allowed for robot 'panda'; only for robot 'point2d' or 'point3d'",
    ),
    (
        scene(robot="point2d", follower={"payload": {"mass": 0.5, "length": 0.1}}),
        "follower.payload: not allowed for robot 'point2d'; only for robot 'panda'",
    ),
    (
        scene(robot="point2d", follower={"mass_error": -1}),
        "follower.mass_error: must be a number > -1 [kg], got -1",
    ),
    (
        scene(robot="point2d", follower={"disturbance": {"amplitude": -1, "omega": 1}}),
        "follower.disturbance.amplitude: must be a number >= 0 [N], got -1",
    ),
    ({"version": 1, "name": "t"}, "leader: required key missing"),
    (
        scene(leader={"kind": "joystick"}),
        "leader.kind: 'joystick' is not allowed; allowed: scripted, gizmo, serial, haption, "
        "pick_and_place, replay",
    ),
    (scene(leader={}), "leader.waypoints: required key missing for kind 'scripted'"),
    (
        scene(leader={"waypoints": []}),
        "leader.waypoints: must be a non-empty list, got [] (a list)",
    ),
    (
        scene(leader=waypoints(0, 3, 3)),
        "leader.waypoints[2].t: times must be strictly increasing, got 3.0 after 3.0",
    ),
    (scene(leader=waypoints(-1)), "leader.waypoints[0].t: must be a number >= 0 [s], got -1"),
    (
        scene(leader={"waypoints": [{"t": 0, "p": [0.4, 0.0]}]}),
        "leader.waypoints[0].p: must be a list of 3 numbers [m], got [0.4, 0.0] (a list)",
    ),
    (
        scene(leader={"waypoints": [{"t": 0, "p": [0.4, None, 0.2]}]}),
        "leader.waypoints[0].p[1]: must be a number [m], got null",
    ),
    (
        scene(leader={"waypoints": [{"t": 0, "q": [0.4, 0.0, 0.2]}]}),
        "leader.waypoints[0].q: unknown key; allowed: t, p, yaw_deg",
    ),
    (
        scene(leader={**waypoints(0), "gripper": [{"t": 1, "action": "grab"}]}),
        "leader.gripper[0].action: 'grab' is not allowed; allowed: close, open",
    ),
    (
        scene(robot="point2d", leader={**waypoints(0), "gripper": []}),
        "leader.gripper: not allowed for robot 'point2d'; only for robot 'panda' or 'franka'",
    ),
    (
        scene(leader={**waypoints(0), "port": "/dev/ttyUSB0"}),
        "leader.port: not allowed for kind 'scripted'; only for kind 'serial'",
    ),
    (scene(leader={"kind": "serial"}), "leader.port: required key missing for kind 'serial'"),
    (
        scene(leader={"kind": "serial", "port": "COM3", "baud": 0}),
        "leader.baud: must be an integer > 0 [bit/s], got 0",
    ),
    (scene(leader={"kind": "replay"}), "leader.file: required key missing for kind 'replay'"),
    (
        scene(objects={"o1": sphere()}),
        "objects: must be a list, got {'o1': {'name': 's1', "
        "'shape': 'sphere', 'radius': 0.02, ... (a mapping)",
    ),
    (scene(objects=[sphere(), {"shape": "sphere"}]), "objects[1].name: required key missing"),
    (
        scene(objects=[sphere(), box(shape="cube")]),
        "objects[1].shape: 'cube' is not allowed; allowed: box, sphere, zone",
    ),
    (
        scene(objects=[box(), sphere(), sphere("s2", radius=-0.01)]),
        "objects[2].radius: must be a number > 0 [m], got -0.01",
    ),
    (
        scene(objects=[box(), sphere(), box("b2"), box("b1")]),
        "objects[3].name: duplicate name 'b1' (also objects[0])",
    ),
    (
        scene(objects=[box(radius=0.02)]),
        "objects[0].radius: not allowed for shape 'box'; only for shape 'sphere'",
    ),
    (
        scene(objects=[{"name": "b", "shape": "box", "position": [0, 0, 0]}]),
        "objects[0].size: required key missing for shape 'box'",
    ),
    (
        scene(objects=[box(size=[0.1, -0.02, 0.1])]),
        "objects[0].size[1]: must be a number > 0 [m], got -0.02",
    ),
    (
        scene(objects=[box(color="redd")]),
        "objects[0].color: must be a CSS colour name or [r, g, b] in 0..1, got 'redd' (a string)",
    ),
    (
        scene(objects=[box(color=[255, 0, 0])]),
        "objects[0].color[0]: must be a number in [0, 1], got 255",
    ),
    (
        scene(objects=[box(role="target")]),
        "objects[0].role: 'target' is not allowed; allowed: obstacle, object",
    ),
    (
        scene(objects=[box(movable="maybe")]),
        "objects[0].movable: must be true or false, got 'maybe' (a string)",
    ),
    (
        scene(objects=[sphere(boundary_radius=0)]),
        "objects[0].boundary_radius: must be a number > 0 [m] or null, got 0",
    ),
    (
        scene(objects=[sphere(adaptation={"c1": 0.1})]),
        "objects[0].adaptation: not allowed "
        "without a boundary_radius; only for objects with a safety boundary",
    ),
    (
        scene(objects=[sphere(boundary_radius=0.05, adaptation={"gain": 1})]),
        "objects[0].adaptation.gain: unknown key; allowed: " + ", ".join(ADAPTATION_FIELDS),
    ),
    (
        scene(objects=[sphere(boundary_radius=0.05, adaptation={"c2": "high"})]),
        "objects[0].adaptation.c2: must be a number, got 'high' (a string)",
    ),
    (
        scene(perception={"source": "lidar"}),
        "perception.source: 'lidar' is not allowed; allowed: ground_truth, camera",
    ),
    (
        scene(perception={"camera": {"fov_deg": 180}}),
        "perception.camera.fov_deg: must be a number in (0, 180) [deg], got 180",
    ),
    (
        scene(perception={"camera": {"width": 320.5}}),
        "perception.camera.width: must be an integer > 0 [px], got 320.5",
    ),
    (
        scene(perception={"camera": {"position": [1, 0, 1], "target": [1, 0, 1]}}),
        "perception.camera.target: must be a point other than the camera position, "
        "got [1.0, 0.0, 1.0]",
    ),
    (scene(task={"goal": [0, 0, 0]}), "task.kind: required key missing"),
    (scene(task={"kind": "reach_goal"}), "task.goal: required key missing for kind 'reach_goal'"),
    (
        scene(task={"kind": "sort_halves", "axis": "z"}),
        "task.axis: 'z' is not allowed; allowed: x, y",
    ),
    (
        scene(task={"kind": "sort_halves", "goal": [0, 0, 0]}),
        "task.goal: not allowed for kind 'sort_halves'; only for kind 'reach_goal'",
    ),
    (
        scene(task={"kind": "reach_goal", "goal": [0, 0, 0], "tolerance": 0}),
        "task.tolerance: must be a number > 0 [m], got 0",
    ),
]


@pytest.mark.parametrize(("data", "message"), BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_input_message(data: object, message: str) -> None:
    assert error_of(data) == f"{SOURCE}: {message}"


def test_top_level_must_be_a_mapping() -> None:
    assert error_of([1, 2]) == (
        f"{SOURCE}: must be a mapping (keys: version, name, description, robot, rate_hz, "
        "duration_s, safety, follower, leader, objects, perception, task), got [1, 2] (a list)"
    )


def test_unknown_safety_key_lists_every_field() -> None:
    message = error_of(scene(safety={"metod": "cbf"}))
    assert message == f"{SOURCE}: safety.metod: unknown key; allowed: {', '.join(field_names())}"
    assert message.startswith(f"{SOURCE}: safety.metod: unknown key; allowed: method, framework, ")


def test_safety_range_error_comes_from_safety_config_keyed_by_field() -> None:
    with pytest.raises(SceneError) as info:
        scene_from_dict(scene(safety={"proxy_mass": -1}), SOURCE)
    assert (info.value.source, info.value.key) == (SOURCE, "safety.proxy_mass")
    assert info.value.message == config_message(proxy_mass=-1.0)


def test_adaptation_is_checked_merged_with_the_safety_defaults() -> None:
    c2 = SafetyConfig().c2
    data = scene(objects=[sphere(boundary_radius=0.05, adaptation={"c1": c2})])
    with pytest.raises(SceneError) as info:
        scene_from_dict(data, SOURCE)
    assert info.value.key == "objects[0].adaptation.c1"
    assert info.value.message == config_message(c1=c2)
    # A c2 that rises with it is fine.
    ok = scene(objects=[sphere(boundary_radius=0.05, adaptation={"c1": c2, "c2": 1.0})])
    assert scene_from_dict(ok, SOURCE).objects[0].adaptation == {"c1": c2, "c2": 1.0}


# --- files ----------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value) == f"{path}: no such file"


def test_yaml_syntax_error_names_the_line(tmp_path: Path) -> None:
    path = write(tmp_path, "version: 1\nname: t\nleader: {kind: gizmo\nrobot: panda\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value) == (
        f"{path}: invalid YAML at line 4, column 6: expected ',' or '}}', but got ':' "
        "(while parsing a flow mapping at line 3)"
    )


def test_yaml_duplicate_key_is_an_error(tmp_path: Path) -> None:
    path = write(tmp_path, "version: 1\nname: a\nname: b\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value) == (
        f"{path}: invalid YAML at line 3, column 1: duplicate key 'name' (first at line 2)"
    )


def test_empty_file(tmp_path: Path) -> None:
    path = write(tmp_path, "# nothing yet\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value) == (
        f"{path}: the file is empty; a scene needs at least version, name and leader"
    )


def test_exponent_without_a_dot_is_a_number(tmp_path: Path) -> None:
    text = "version: 1\nname: t\nleader: {kind: gizmo}\nsafety: {qp_eps: 1e-6, u_max: 2E+1}\n"
    s = load_scene(write(tmp_path, text))
    assert (s.safety.qp_eps, s.safety.u_max) == (1e-6, 20.0)


# --- overrides ------------------------------------------------------------------------------

TWO_OBJECTS = """\
version: 1
name: t
duration_s: 8
leader:
  waypoints:
    - {t: 0, p: [0.4, -0.1, 0.2]}
    - {t: 2, p: [0.4, 0.1, 0.2]}
objects:
  - {name: o1, shape: box, size: [0.1, 0.1, 0.1], position: [0.4, 0, 0.05], boundary_radius: 0.1}
  - {name: s1, shape: sphere, radius: 0.02, position: [0.5, 0, 0.02]}
"""


def load_with(tmp_path: Path, *overrides: str) -> Any:
    return load_scene(write(tmp_path, TWO_OBJECTS), overrides)


def override_error(tmp_path: Path, *overrides: str) -> str:
    with pytest.raises(SceneError) as info:
        load_with(tmp_path, *overrides)
    return str(info.value)


def test_override_by_name_by_index_and_top_level(tmp_path: Path) -> None:
    s = load_with(
        tmp_path,
        "objects.o1.boundary_radius=0.02",
        "objects.1.radius=0.03",
        "leader.waypoints.1.t=4",
        "duration_s=3",
        "safety.proxy_mass=2",  # the scene has no safety section
    )
    assert (s.objects[0].boundary_radius, s.objects[1].radius) == (0.02, 0.03)
    np.testing.assert_array_equal(s.leader.times, [0.0, 4.0])
    assert (s.duration_s, s.safety.proxy_mass) == (3.0, 2.0)


def test_override_values_are_yaml(tmp_path: Path) -> None:
    s = load_with(
        tmp_path,
        "objects.s1.position=[0.45, 0, 0.02]",
        "objects.s1.movable=false",
        "objects.o1.boundary_radius=null",
        "objects.o1.color=steelblue",
        "safety.method=cbf",
        "perception.camera={width: 64, height: 48}",
        "name=a=b",
    )
    np.testing.assert_array_equal(s.objects[1].position, [0.45, 0.0, 0.02])
    assert (s.objects[1].movable, s.objects[0].boundary_radius) == (False, None)
    assert (s.safety.method, s.perception.camera.width, s.name) == ("cbf", 64, "a=b")


def test_apply_overrides_copies() -> None:
    data = scene(objects=[sphere()])
    before = copy.deepcopy(data)
    assert apply_overrides(data, ["objects.s1.radius=0.5"])["objects"][0]["radius"] == 0.5
    assert data == before


BAD_OVERRIDES = [
    (
        "objects.o9.radius=0.1",
        "--set: objects.o9.radius: no item 'o9' in objects; allowed: o1, s1 or an index 0..1",
    ),
    (
        "objects.2.radius=0.1",
        "--set: objects.2.radius: no item '2' in objects; allowed: o1, s1 or an index 0..1",
    ),
    (
        "leader.waypoints.first.t=1",
        "--set: leader.waypoints.first.t: no item 'first' in "
        "leader.waypoints; allowed: an index 0..1",
    ),
    (
        "duration_s.x=1",
        "--set: duration_s.x: no item 'x' in duration_s; it is 8, not a mapping or a list",
    ),
    (
        "leader.gripper.0.t=1",
        "--set: leader.gripper.0.t: no item '0' in leader.gripper; it has no items",
    ),
    (
        "safety.proxy_mass",
        "--set: safety.proxy_mass: must be KEY=VALUE with a dotted KEY "
        "(e.g. safety.proxy_mass=2), got 'safety.proxy_mass'",
    ),
    (
        "safety..c1=0.2",
        "--set: safety..c1: must be KEY=VALUE with a dotted KEY "
        "(e.g. safety.proxy_mass=2), got 'safety..c1=0.2'",
    ),
    ("=2", "--set: must be KEY=VALUE with a dotted KEY (e.g. safety.proxy_mass=2), got '=2'"),
    (
        "objects.s1.position=[0.4, 0",
        "--set: objects.s1.position: invalid YAML in value "
        "'[0.4, 0' at line 1, column 8: expected ',' or ']', but got '<stream end>' "
        "(while parsing a flow sequence at line 1)",
    ),
]


@pytest.mark.parametrize(("override", "message"), BAD_OVERRIDES, ids=[o for o, _ in BAD_OVERRIDES])
def test_bad_override(tmp_path: Path, override: str, message: str) -> None:
    assert override_error(tmp_path, override) == message


def test_invalid_overridden_value_is_blamed_on_set(tmp_path: Path) -> None:
    assert override_error(tmp_path, "objects.s1.radius=-1") == (
        "--set: objects[1].radius: must be a number > 0 [m], got -1"
    )
    assert override_error(tmp_path, "safety.metod=cbf") == (
        f"--set: safety.metod: unknown key; allowed: {', '.join(field_names())}"
    )
    assert override_error(
        tmp_path, "objects.1={name: o1, shape: sphere, radius: 1, position: [0, 0, 1]}"
    ) == ("--set: objects[1].name: duplicate name 'o1' (also objects[0])")


def test_invalid_value_in_the_file_is_still_blamed_on_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, TWO_OBJECTS.replace("radius: 0.02", "radius: -0.02"))
    with pytest.raises(SceneError) as info:
        load_scene(path, ["duration_s=3"])
    assert str(info.value) == f"{path}: objects[1].radius: must be a number > 0 [m], got -0.02"


def test_a_star_sets_a_key_of_every_item_of_a_list():
    data = {
        "version": 1,
        "name": "s",
        "leader": {"waypoints": [{"t": 0, "p": [0.4, 0, 0.2]}]},
        "objects": [
            {"name": n, "shape": "sphere", "radius": 0.02, "position": [0.4, y, 0.02]}
            for n, y in (("a", -0.1), ("b", 0.1))
        ],
    }
    out = apply_overrides(data, ["objects.*.boundary_radius=0.03", "objects.b.radius=0.025"])
    assert [o["boundary_radius"] for o in out["objects"]] == [0.03, 0.03]
    assert [o["radius"] for o in out["objects"]] == [0.02, 0.025]
    assert "boundary_radius" not in data["objects"][0]  # the input is not changed
    with pytest.raises(SceneError) as info:
        apply_overrides(data, ["leader.*.t=1"])
    assert str(info.value).startswith("--set: leader.*.t: * stands for every item of a list")
    with pytest.raises(SceneError) as info:
        scene_from_dict(apply_overrides(data, ["objects.*.radius=-1"]), "--set")
    assert str(info.value) == "--set: objects[0].radius: must be a number > 0 [m], got -1"
