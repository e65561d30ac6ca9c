"""Moving obstacles: boundaries on a path or a drag, kept by the barrier; the scene keys."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox.errors import SceneError
from sandbox.run.motion import DRAG_SPEED_MAX, DragPath, ObjectPath, finite_differences
from sandbox.run.session import Session
from sandbox.safety import Boundary, SafetyConfig, SafetyLayer
from sandbox.scene import load_scene, scene_from_dict

SCENES = Path(__file__).resolve().parents[1] / "scenes"
DT = 0.002
RADIUS = 0.06
KEPT = -1e-3  # [m] h~ on every tick (docs/safety.md)


def run_layer(
    method: str, proxy_start: np.ndarray, reference: ObjectPath, centre: Any, ticks: int
) -> tuple[np.ndarray, np.ndarray]:
    """A safety layer with one boundary whose centre is `centre(j)` on tick j (given its
    finite-difference velocity and acceleration, as `ObjectHandling` gives them), the
    reference on `reference`. Returns per tick the h~ the layer reports (the new position
    against the tick's centre) and h~ measured from the new position to the centre on the
    next tick, when the proxy is there, at the radius of the step."""
    layer = SafetyLayer(
        SafetyConfig(method=method), [Boundary("b", centre(0), RADIUS)], proxy_start, dt=DT
    )
    reported, measured = np.empty(ticks), np.empty(ticks)
    for k in range(ticks):
        v, a = finite_differences(centre(k - 1), centre(k), centre(k + 1), DT)
        layer.set_boundary_centers([centre(k)], [v], [a])
        radius = float(layer.radii[0])
        out = layer.step(reference.at(k))
        reported[k] = out.h_tilde[0]
        measured[k] = np.linalg.norm(out.position - np.asarray(centre(k + 1))) - radius
    return reported, measured


unit = (
    st.tuples(*[st.floats(-1.0, 1.0)] * 3)
    .map(np.array)
    .filter(lambda v: np.linalg.norm(v) > 0.1)
    .map(lambda v: v / np.linalg.norm(v))
)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    method=st.sampled_from(["ia-acbf", "cbf"]),
    towards=unit,
    speed=st.floats(0.05, 0.3),
    miss=st.floats(0.0, 0.05),  # [m] how far the centre's line passes from the proxy's start
    proxy_speed=st.one_of(st.just(0.0), st.floats(0.01, 0.3)),  # 0: a resting proxy
    heading=unit,
    toward_boundary=st.floats(0.0, 1.0),  # the proxy's heading: sideways (0) .. at it (1)
)
def test_a_boundary_moving_at_up_to_0_3_m_s_towards_the_proxy_is_kept(
    method: str,
    towards: np.ndarray,
    speed: float,
    miss: float,
    proxy_speed: float,
    heading: np.ndarray,
    toward_boundary: float,
) -> None:
    start = np.array([0.4, 0.0, 0.2])
    side = np.cross(towards, [0.0, 0.0, 1.0] if abs(towards[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    c0 = start - 0.15 * towards + miss * side  # outside, heading at the proxy
    back_at = 0.2 / speed  # it turns back (an acceleration) 5 cm past the proxy's start
    centre_path = ObjectPath([0.0, back_at, 2.0 * back_at], [c0, c0 + 0.2 * towards, c0], DT)
    across = heading - (heading @ towards) * towards
    norm = np.linalg.norm(across)
    across = across / norm if norm > 1e-6 else side
    course = (1.0 - toward_boundary) * across - toward_boundary * towards
    course /= np.linalg.norm(course)
    reference = ObjectPath([0.0, 2.0], [start, start + 2.0 * proxy_speed * course], DT)
    ticks = int(2.0 * back_at / DT) + 50
    reported, measured = run_layer(method, start, reference, centre_path.at, ticks)
    assert reported.min() >= KEPT
    assert measured.min() >= KEPT
    if proxy_speed == 0.0:  # the boundary did reach the resting proxy and pushed it
        assert reported.min() < 0.005


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    targets=st.lists(st.tuples(*[st.floats(-0.3, 0.3)] * 3), min_size=2, max_size=8),
    every=st.integers(5, 40),  # ticks between two gizmo poses (a browser at 12-100 Hz)
)
def test_a_dragged_boundary_is_kept_and_its_speed_capped(
    targets: list[tuple[float, float, float]], every: int
) -> None:
    start = np.array([0.4, 0.0, 0.2])
    drag = DragPath(start + [0.12, 0.0, 0.0], DT)
    centres = [drag.target]  # centres[j]: tick j; the drag is a tick ahead of the layer
    after = [drag.target]
    poses = [start + np.array(t) for t in targets]

    def centre(j: int) -> Any:
        while len(centres) <= j + 1:
            i = len(centres)
            if i % every == 0 and i // every < len(poses):
                drag.target = tuple(poses[i // every])
            c, nxt = drag.step()
            centres.append(c)
            after.append(nxt)
        return centres[max(j, 0)]

    ticks = every * len(poses) + 2500  # the farthest pose is ~1 m away: 3.5 s at 0.3 m/s
    reference = ObjectPath([0.0], [start], DT)
    reported, measured = run_layer("ia-acbf", start, reference, centre, ticks)
    assert reported.min() >= KEPT
    assert measured.min() >= KEPT
    steps = np.linalg.norm(np.diff(np.array(centres), axis=0), axis=1) / DT
    assert steps.max() <= DRAG_SPEED_MAX * (1.0 + 1e-9) + 1e-12
    # it got to the last pose and came to rest there
    assert np.allclose(centres[-1], poses[-1], atol=1e-4)


def test_a_path_is_piecewise_linear_and_held_at_its_ends() -> None:
    path = ObjectPath([0.0, 1.0, 2.0], [[0, 0, 0], [1, 0, 0], [1, 2, 0]], 0.5)
    assert [path.at(j) for j in (-1, 0, 1, 2, 3, 4, 9)] == [
        (0, 0, 0),
        (0, 0, 0),
        (0.5, 0, 0),
        (1, 0, 0),
        (1, 1, 0),
        (1, 2, 0),
        (1, 2, 0),
    ]
    v, a = finite_differences(path.at(1), path.at(2), path.at(3), 0.5)
    assert v == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    assert a == pytest.approx((-2.0, 4.0, 0.0), abs=1e-12)  # (1, 1) - 2 (1, 0) + (0.5, 0) / 0.25


def test_the_sweeping_ball_keeps_clear_of_the_arm() -> None:
    scene = load_scene(SCENES / "moving_obstacle.yaml")
    ball = scene.objects[0]
    path = ObjectPath.of(ball, scene.dt)
    with Session.from_scene(scene) as session:
        result = session.run()
        world = session.world
        assert world is not None
        final = world.object_position(ball.name)
    arrays = result.trace.arrays()
    h = arrays["h_tilde"][:, 0]  # the new proxy position against the tick's centre
    assert h.min() >= KEPT
    # and against the ball's centre when the proxy is there, on the next tick
    centres = np.array([path.at(k + 1) for k in range(len(h))])
    true_h = np.linalg.norm(arrays["p_proxy"] - centres, axis=1) - (
        ball.boundary_radius - arrays["delta_h"][:, 0]
    )
    assert true_h.min() >= KEPT
    assert true_h.min() >= -1e-5  # the barrier's prediction of the centre is exact
    # the ball went where its waypoints say, and crossed the operator's line at y = 0
    assert np.allclose(final, ball.waypoints[-1].p, atol=1e-9)
    assert h.min() < 0.005  # it did push the proxy aside
    assert result.metrics["collisions"] == 0
    assert result.clearance[ball.name].min() > 0.002  # the whole arm, not only the tool
    assert result.metrics["reached_goal"]


def obj(**keys: Any) -> dict[str, Any]:
    return {
        "name": "b",
        "shape": "sphere",
        "radius": 0.02,
        "position": [0.5, 0.0, 0.2],
        "movable": False,
        "waypoints": [{"t": 1.0, "p": [0.3, 0.0, 0.2]}],
        **keys,
    }


def error_of(**scene: Any) -> str:
    data = {
        "version": 1,
        "name": "t",
        "leader": {"waypoints": [{"t": 0.0, "p": [0.4, 0, 0.2]}]},
        **scene,
    }
    with pytest.raises(SceneError) as info:
        scene_from_dict(data, "s.yaml")
    return str(info.value)


def test_object_waypoints_may_start_at_t_0_in_the_leaders_form() -> None:
    """A first waypoint at t = 0 at the object's position is the path's start: the same path
    as without it."""
    data = {
        "version": 1,
        "name": "t",
        "leader": {"waypoints": [{"t": 0.0, "p": [0.4, 0, 0.2]}]},
    }
    later = scene_from_dict({**data, "objects": [obj()]}, "s.yaml").objects[0]
    first = {"t": 0.0, "p": [0.5, 0.0, 0.2]}
    leaders_form = obj(waypoints=[first, {"t": 1.0, "p": [0.3, 0.0, 0.2]}])
    at_zero = scene_from_dict({**data, "objects": [leaders_form]}, "s.yaml").objects[0]
    for a, b in zip(at_zero.path, later.path, strict=True):
        np.testing.assert_array_equal(a, b)
    assert at_zero.path[0].tolist() == [0.0, 1.0]


@pytest.mark.parametrize(
    ("scene", "message"),
    [
        (
            {"objects": [obj(movable=True)]},
            "objects[0].movable: must be false for an object that follows waypoints: its path "
            "moves it, the physics does not (set movable: false)",
        ),
        (
            {"objects": [{k: v for k, v in obj().items() if k != "movable"}]},
            "objects[0].movable: must be false for an object that follows waypoints: its path "
            "moves it, the physics does not (set movable: false)",
        ),
        (
            {"objects": [obj(waypoints=[{"t": 0.0, "p": [0.3, 0, 0.2]}])]},
            "objects[0].waypoints: must start where the object is placed: a first one at "
            "t = 0 s must be its position [0.5, 0.0, 0.2], got [0.3, 0.0, 0.2] (give the start "
            "as `position`, or start the waypoints later)",
        ),
        (
            {
                "objects": [
                    obj(waypoints=[{"t": 2.0, "p": [0.3, 0, 0.2]}, {"t": 1.0, "p": [0.3, 0, 0.2]}])
                ]
            },
            "objects[0].waypoints[1].t: times must be strictly increasing, got 1.0 after 2.0",
        ),
        (
            {
                "objects": [
                    {
                        k: v
                        for k, v in obj(shape="zone", boundary_radius=0.05).items()
                        if k not in ("radius", "movable")
                    }
                ]
            },
            "objects[0].waypoints: not allowed for shape 'zone'; only for shape 'box' or 'sphere'",
        ),
        (
            {"robot": "point3d", "objects": [obj()]},
            "objects[0].waypoints: not allowed for robot 'point3d'; only for robot 'panda'",
        ),
    ],
)
def test_bad_object_waypoints(scene: dict[str, Any], message: str) -> None:
    assert error_of(**scene) == f"s.yaml: {message}"


def test_object_waypoints_load() -> None:
    data = {
        "version": 1,
        "name": "t",
        "leader": {"waypoints": [{"t": 0.0, "p": [0.4, 0, 0.2]}]},
        "objects": [obj()],
    }
    ball = scene_from_dict(data, "s.yaml").objects[0]
    times, points = ball.path
    assert times.tolist() == [0.0, 1.0]
    assert points.tolist() == [[0.5, 0.0, 0.2], [0.3, 0.0, 0.2]]


def test_a_ball_dragged_past_the_resting_tool_keeps_clear_of_the_arm() -> None:
    """`serve`'s object gizmo, headless: a ball dragged at 0.3 m/s along x, its centre 4 cm
    beside the resting tool point, new gizmo poses every 20 ms like a browser's; the proxy is
    pushed aside and comes back behind it. (Along y, the fingers' axis, the hand is 20 cm
    wide: an 8.5-cm sphere would let the ball graze it.)"""
    start, goal = np.array([0.72, 0.04, 0.2]), np.array([0.22, 0.04, 0.2])
    data = {
        "version": 1,
        "name": "drag",
        "robot": "panda",
        "duration_s": 4.0,
        "leader": {
            "kind": "scripted",
            "waypoints": [{"t": 0.0, "p": [0.45, 0.0, 0.2]}],
            "gripper": [{"t": 0.0, "action": "close"}],
        },
        "objects": [
            {
                "name": "ball",
                "shape": "sphere",
                "radius": 0.03,
                "position": start.tolist(),
                "movable": False,
                "boundary_radius": 0.085,
            }
        ],
    }
    scene = scene_from_dict(data, "drag")
    with Session.from_scene(scene) as session:
        handling = session.handling
        assert handling is not None

        def hand(done: int, total: int) -> None:  # the gizmo, from t = 0.5 s
            if done >= 250 and done % 10 == 0:
                s = min((done - 250) * scene.dt * 0.3 / 0.5, 1.0)
                handling.drag("ball", (1.0 - s) * start + s * goal)

        result = session.run(progress=hand)
        assert session.world is not None
        final = session.world.object_position("ball")
    arrays = result.trace.arrays()
    h = arrays["h_tilde"][:, 0]
    assert h.min() >= KEPT
    assert h.min() < 0.005  # it did reach the proxy and push it
    assert np.abs(arrays["p_proxy"][:, 1]).max() > 0.03  # aside
    assert np.linalg.norm(final - goal) < 1e-3  # the ball got to the last gizmo pose
    assert result.metrics["collisions"] == 0
    assert result.clearance["ball"].min() > 0.002
