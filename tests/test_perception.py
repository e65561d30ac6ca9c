"""Perception: the camera model against PyBullet's renderer, ball detection on the shipped
scene, tracking through motion, occlusion and same-colour passes, and the camera process."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from sandbox.errors import ConfigError
from sandbox.follower.panda import PandaFollower
from sandbox.leader.kinds import start_of
from sandbox.paths import DEFAULT_SCENE
from sandbox.perception import (
    BallDetector,
    BallTracker,
    CameraRig,
    Detection,
    Perception,
    PerceptionProcess,
    PinholeCamera,
    PoseSnapshot,
    TrackerConfig,
    color_classes,
    read_poses,
    render,
)
from sandbox.perception.tracking import _gated_assignment
from sandbox.run.session import boundaries_of
from sandbox.scene import load_scene, scene_from_dict
from sandbox.sim.bullet import connect, pybullet
from sandbox.sim.world import World

FRAME_DT = 1.0 / 15.0  # the camera's rate in the scene files [s]
R = 0.025  # ball radius of the inline scenes [m]
PARKED = [2.0, 0.0, 0.1]  # an occluder out of the camera's view [m]


def inline_scene(*objects: dict):
    """A panda scene with these objects and the default camera."""
    data = {
        "version": 1,
        "name": "perception-test",
        "leader": {"kind": "scripted", "waypoints": [{"t": 0.0, "p": [0.45, 0.0, 0.25]}]},
        "objects": list(objects),
    }
    return scene_from_dict(data, "test_perception")


def ball(name: str, color: str, x: float, y: float) -> dict:
    return {
        "name": name,
        "shape": "sphere",
        "radius": R,
        "position": [x, y, R],
        "color": color,
        "boundary_radius": 0.05,
    }


OCCLUDER = {
    "name": "occluder",
    "shape": "box",
    "size": [0.08, 0.08, 0.08],
    "position": PARKED,
    "color": "gray",
}


def place(world: World, name: str, position) -> None:
    world.client.resetBasePositionAndOrientation(world.body_of(name), list(position), [0, 0, 0, 1])


def empty_client():
    """A PyBullet client holding nothing."""
    return connect()


# --- the camera model -----------------------------------------------------------------------


def test_camera_matrices_are_pybullets_own():
    spec = load_scene(DEFAULT_SCENE).perception.camera
    camera = PinholeCamera.from_spec(spec)
    view = pybullet.computeViewMatrix(spec.position.tolist(), spec.target.tolist(), [0, 0, 1])
    projection = pybullet.computeProjectionMatrixFOV(
        spec.fov_deg, spec.width / spec.height, camera.near, camera.far
    )
    np.testing.assert_allclose(camera.view_matrix, view, atol=1e-6)
    np.testing.assert_allclose(camera.projection_matrix, projection, atol=1e-6)
    uv, z = camera.project(spec.target)  # the target is on the view axis
    np.testing.assert_allclose(uv, [camera.cx, camera.cy], atol=1e-9)
    assert z == pytest.approx(np.linalg.norm(spec.target - spec.position))


def test_depth_is_the_metric_z_depth_of_a_wall_facing_the_camera():
    client = empty_client()
    half = [0.01, 2.0, 2.0]
    wall = client.createMultiBody(
        0.0,
        client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half),
        client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[0.7, 0.7, 0.7, 1]),
        basePosition=[1.0, 0.0, 0.5],
    )
    camera = PinholeCamera.look_at(
        [0.3, 0.0, 0.5], [1.0, 0.0, 0.5], width=64, height=48, fov_deg=60
    )
    frame = render(client._client, camera, segmentation=True)
    assert (frame.segmentation == wall).all()
    # the face is at x = 0.99: z-depth 0.69 m at every pixel, though the corner rays are longer
    np.testing.assert_allclose(frame.depth, 0.69, atol=2e-5)
    camera_far = PinholeCamera.look_at(
        [0.3, 0.0, 0.5], [1.0, 0.0, 0.5], width=64, height=48, fov_deg=60, near=0.01, far=0.5
    )
    assert np.isinf(render(client._client, camera_far).depth).all()  # beyond the far plane
    np.testing.assert_allclose(camera.linearize_depth(np.array([0.0])), [camera.near], atol=1e-12)
    client.disconnect()


def test_backprojected_pixels_lie_on_the_planes_they_show():
    """Ground pixels on z = 0 and wall pixels on y = 0.3: exact intrinsics and extrinsics."""
    scene = load_scene(DEFAULT_SCENE)
    with CameraRig(scene.objects, scene.perception.camera, robot=None) as rig:
        frame = rig.capture(segmentation=True)
        rows, cols = np.nonzero(frame.segmentation == rig.world.ground_id)
        points = rig.camera.backproject(cols, rows, frame.depth[rows, cols])
        assert len(points) > 50_000
        np.testing.assert_allclose(points[:, 2], 0.0, atol=2e-5)
    client = empty_client()
    half = [2.0, 0.01, 2.0]
    client.createMultiBody(
        0.0,
        client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half),
        client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half),
        basePosition=[0.0, 0.31, 0.0],
    )
    camera = PinholeCamera.look_at(
        [0.1, -0.5, 0.3], [0.6, 0.3, 0.2], width=80, height=60, fov_deg=60
    )
    frame = render(client._client, camera)
    rows, cols = np.nonzero(np.isfinite(frame.depth))
    points = camera.backproject(cols, rows, frame.depth[rows, cols])
    np.testing.assert_allclose(points[:, 1], 0.3, atol=2e-5)
    uv, _ = camera.project(points)
    np.testing.assert_allclose(uv, np.column_stack([cols, rows]), atol=1e-6)
    client.disconnect()


def test_camera_arguments_are_checked():
    with pytest.raises(ConfigError, match=r"fov_deg must be in \(0, 180\) deg, got 180"):
        PinholeCamera.look_at([1, 0, 1], [0, 0, 0], width=32, height=24, fov_deg=180)
    with pytest.raises(ConfigError, match="target must differ from the camera position"):
        PinholeCamera.look_at([1, 0, 1], [1, 0, 1], width=32, height=24, fov_deg=60)
    down = PinholeCamera.look_at([0.5, 0, 1], [0.5, 0, 0], width=32, height=24, fov_deg=60)
    np.testing.assert_allclose(down.T_world_camera[:3, 2], [0, 0, -1], atol=1e-12)  # straight down


# --- the mirror world -----------------------------------------------------------------------


def test_the_mirror_copies_the_objects_and_the_panda():
    scene = load_scene(DEFAULT_SCENE)
    with World(scene.objects, dt_physics=0.002) as world:
        follower = PandaFollower(world)
        follower.reset([0.5, -0.1, 0.12])
        place(world, "red1", [0.3, 0.2, 0.1])
        snapshot = read_poses(world, follower.body, t=1.5)
        snapshot = PoseSnapshot.from_vector(snapshot.to_vector())  # what a process receives
        with CameraRig(scene.objects, scene.perception.camera, robot=follower.body) as rig:
            rig.set_poses(snapshot)
            for spec in scene.objects:
                np.testing.assert_allclose(
                    rig.world.object_position(spec.name),
                    world.object_position(spec.name),
                    atol=1e-12,
                )
            links = range(12)
            ours = pybullet.getLinkStates(
                rig.robot_body_id, links, physicsClientId=rig.world.client_id
            )
            theirs = pybullet.getLinkStates(
                follower.body_id, links, physicsClientId=world.client_id
            )
            np.testing.assert_allclose([s[4] for s in ours], [s[4] for s in theirs], atol=1e-6)
            assert rig.capture(snapshot.t).t == 1.5


# --- detection ------------------------------------------------------------------------------


def test_colour_classes_come_from_the_scene_balls():
    scene = load_scene(DEFAULT_SCENE)
    red, pink = color_classes(scene.objects)
    assert (red.name, red.hue_deg, red.hue_tolerance_deg, red.min_saturation) == (
        "red",
        0.0,
        15.0,
        0.5,
    )
    assert pink.name == "hotpink"
    assert pink.hue_deg == pytest.approx(330.0)
    assert pink.hue_tolerance_deg == pytest.approx(15.0)
    assert pink.min_saturation == pytest.approx(0.5 * 150 / 255)
    assert red.radius_range == pytest.approx((0.0125, 0.045))
    grey = inline_scene(ball("g", "silver", 0.5, 0.0))
    with pytest.raises(ConfigError, match="ball 'g' has colour silver of saturation 0.00"):
        color_classes(grey.objects)
    close = inline_scene(ball("a", "red", 0.5, 0.0), ball("b", "firebrick", 0.5, 0.1))
    with pytest.raises(ConfigError, match="ball colours red and firebrick are 0.0 deg apart"):
        color_classes(close.objects)


@pytest.mark.parametrize("robot", [False, True], ids=["arm-absent", "arm-at-start-pose"])
def test_shipped_scene_balls_within_5_mm_in_centre_and_3_mm_in_radius(robot):
    scene = load_scene(DEFAULT_SCENE)
    with World(scene.objects, dt_physics=0.002) as world:
        body = None
        if robot:  # the Panda at the scene's start, its hand in the image above the balls
            follower = PandaFollower(world)
            follower.reset(start_of(scene))
            body = follower.body
        with CameraRig(scene.objects, scene.perception.camera, robot=body) as rig:
            frame = rig.capture_poses(read_poses(world, body))
    detections = BallDetector.from_objects(scene.objects).detect(frame)
    assert len(detections) == 4
    for spec in scene.objects:
        mine = [
            d for d in detections if d.color == ("red" if spec.color == (1, 0, 0) else "hotpink")
        ]
        found = min(mine, key=lambda d: np.linalg.norm(d.center - spec.position))
        assert found.method == "sphere_fit"
        assert np.linalg.norm(found.center - spec.position) < 5e-3  # measured 0.1-0.4 mm
        assert abs(found.radius - spec.radius) < 3e-3  # measured 1.0-1.5 mm too small
        assert found.confidence > 0.8


def test_the_silhouette_fallback_is_within_5_mm_and_3_mm_too():
    scene = load_scene(DEFAULT_SCENE)
    with CameraRig(scene.objects, scene.perception.camera, robot=None) as rig:
        frame = rig.capture()
    detector = BallDetector.from_objects(scene.objects, min_fit_pixels=10**6)
    detections = detector.detect(frame)
    assert {d.method for d in detections} == {"silhouette"}
    for spec in scene.objects:
        found = min(detections, key=lambda d: np.linalg.norm(d.center - spec.position))
        assert np.linalg.norm(found.center - spec.position) < 5e-3  # measured 0.4-0.8 mm
        assert abs(found.radius - spec.radius) < 3e-3  # measured 0.2-0.9 mm


def test_boxes_of_a_ball_colour_and_grey_things_are_not_balls():
    scene = inline_scene(
        ball("a", "red", 0.5, 0.0),
        {
            "name": "box",
            "shape": "box",
            "size": [0.05] * 3,
            "position": [0.5, 0.15, 0.025],
            "color": "red",
        },
        {
            "name": "grey",
            "shape": "sphere",
            "radius": R,
            "position": [0.5, -0.15, R],
            "color": "gray",
        },
    )
    detector = BallDetector(color_classes(scene.objects[:1]))  # grey balls have no class
    with CameraRig(scene.objects, scene.perception.camera, robot=None) as rig:
        detections = detector.detect(rig.capture())
    assert len(detections) == 1
    np.testing.assert_allclose(detections[0].center, [0.5, 0.0, R], atol=1e-3)


def test_a_half_hidden_ball_is_still_measured():
    scene = inline_scene(ball("a", "red", 0.5, 0.0), OCCLUDER)
    a = np.array([0.5, 0.0, R])
    with CameraRig(scene.objects, scene.perception.camera, robot=None) as rig:
        view_line = a + 0.3 * (rig.camera.position - a)
        place(rig.world, "occluder", view_line + [0.0, 0.04, 0.0])  # its edge on the ball
        frame = rig.capture(segmentation=True)
        visible = int((frame.segmentation == rig.world.body_of("a")).sum())
    (found,) = BallDetector.from_objects(scene.objects).detect(frame)
    assert 20 < visible < 70  # of ~90 unhidden
    assert np.linalg.norm(found.center - a) < 2e-3
    assert abs(found.radius - R) < 3e-3
    assert found.confidence < 0.8  # part of the disc is missing


# --- tracking -------------------------------------------------------------------------------


def run_frames(scene, paths, frames, *, occlusion=None, config=None):
    """Move the balls along `paths` (name -> p(t)) and track them.

    Args:
        occlusion: (name, frame numbers): the occluder hides that ball in those frames.

    Returns:
        Per frame: (truth by name (3,), tracks by name).
    """
    history = []
    with (
        World(scene.objects, dt_physics=0.002) as world,
        Perception(
            scene.objects, scene.perception.camera, robot=None, tracker=config
        ) as perception,
    ):
        for k in range(1, frames + 1):
            t = k * FRAME_DT
            truth = {name: np.asarray(path(t), dtype=float) for name, path in paths.items()}
            for name, p in truth.items():
                place(world, name, p)
            occluder = PARKED
            if occlusion is not None and k in occlusion[1]:
                hidden = truth[occlusion[0]]
                occluder = hidden + 0.3 * (perception.rig.camera.position - hidden)
            if "occluder" in world.names:
                place(world, "occluder", occluder)
            perception.step(read_poses(world, t=t))
            history.append((truth, {tr.name: tr for tr in perception.tracker.tracks()}))
    return history


def test_a_moving_ball_keeps_its_identity_and_gets_its_velocity():
    scene = inline_scene(ball("r1", "red", 0.45, -0.15), ball("r2", "red", 0.6, -0.1))
    velocity = np.array([0.05, 0.2, 0.0])  # [m/s]
    history = run_frames(scene, {"r1": lambda t: [0.45, -0.15, R] + velocity * t}, frames=18)
    for k, (truth, tracks) in enumerate(history, start=1):
        assert tracks["r1"].status == tracks["r2"].status == "tracked"
        np.testing.assert_allclose(tracks["r2"].center, [0.6, -0.1, R], atol=1e-3)
        if k >= 6:  # the filter starts at rest: a few frames to pick up the velocity
            assert np.linalg.norm(tracks["r1"].center - truth["r1"]) < 2e-3
            np.testing.assert_allclose(tracks["r1"].velocity, velocity, atol=0.01)
            np.testing.assert_allclose(tracks["r2"].velocity, 0.0, atol=0.01)


def test_a_hidden_ball_coasts_and_is_taken_back():
    scene = inline_scene(ball("a", "hotpink", 0.4, -0.2), ball("b", "hotpink", 0.6, 0.2), OCCLUDER)
    paths = {"a": lambda t: [0.4, -0.2 + 0.3 * t, R], "b": lambda t: [0.6, 0.2 - 0.3 * t, R]}
    hidden = range(8, 13)  # 5 frames, 0.33 s, while a and b pass each other
    history = run_frames(scene, paths, frames=20, occlusion=("a", hidden))
    for k, (truth, tracks) in enumerate(history, start=1):
        assert tracks["a"].status == ("coasting" if k in hidden else "tracked"), k
        assert tracks["b"].status == "tracked"
        if k < 5:
            continue  # the filters start at rest: a few frames to pick up the velocities
        assert np.linalg.norm(tracks["b"].center - truth["b"]) < 3e-3
        if k in hidden:  # the estimate stays with a, behind it as its velocity decays
            assert np.linalg.norm(tracks["a"].center - truth["a"]) < 0.06
        elif k >= 16:
            assert np.linalg.norm(tracks["a"].center - truth["a"]) < 3e-3


def test_two_balls_of_one_colour_keep_their_identities_as_they_pass():
    """They pass 6 cm apart along the view direction: for a frame their blobs overlap."""
    scene = inline_scene(ball("a", "hotpink", 0.47, -0.2), ball("b", "hotpink", 0.53, 0.2))
    paths = {"a": lambda t: [0.47, -0.2 + 0.3 * t, R], "b": lambda t: [0.53, 0.2 - 0.3 * t, R]}
    history = run_frames(scene, paths, frames=20)
    statuses = [tracks["a"].status for _, tracks in history]
    assert "coasting" in statuses  # the merged blob was dropped, not split or mistaken
    for truth, tracks in history[5:]:
        for name, other in (("a", "b"), ("b", "a")):
            mine = np.linalg.norm(tracks[name].center - truth[name])
            assert mine < 5e-3
            assert mine < np.linalg.norm(tracks[name].center - truth[other])


def detection(color: str, center, radius: float = R) -> Detection:
    return Detection(
        color=color,
        center=np.asarray(center, dtype=float),
        radius=radius,
        pixels=90,
        confidence=0.9,
        method="sphere_fit",
        rms=3e-4,
        pixel=np.zeros(2),
    )


def test_a_track_unseen_for_its_timeout_is_lost_then_taken_back_anywhere():
    scene = inline_scene(ball("a", "red", 0.4, 0.0), ball("b", "hotpink", 0.5, 0.0))
    tracker = BallTracker(scene.objects, config=TrackerConfig(coast_timeout=0.5))
    tracker.update([detection("red", [0.41, 0.0, R]), detection("hotpink", [0.5, 0.0, R])], 0.1)
    assert tracker.track("a").velocity[0] > 0.0
    tracker.update([detection("hotpink", [0.5, 0.0, R])], 0.7)
    lost = tracker.track("a")
    assert lost.status == "lost"
    np.testing.assert_allclose(lost.velocity, 0.0, atol=1e-12)
    tracker.update([detection("hotpink", [0.3, 0.2, R])], 0.8)  # another colour: not taken
    assert tracker.track("a").status == "lost"
    tracker.update([detection("red", [0.3, 0.2, R]), detection("hotpink", [0.5, 0.0, R])], 0.9)
    back = tracker.track("a")
    assert back.status == "tracked"
    np.testing.assert_allclose(back.center, [0.3, 0.2, R], atol=1e-12)
    np.testing.assert_allclose(back.velocity, 0.0, atol=1e-12)
    with pytest.raises(ConfigError, match=r"frames must come in time order: t = 0.5 s after 0.9 s"):
        tracker.update([], 0.5)


def test_tracker_outputs_follow_the_boundary_order():
    scene = inline_scene(
        {
            "name": "wall",
            "shape": "box",
            "size": [0.1, 0.02, 0.1],
            "position": [0.4, 0.3, 0.05],
            "boundary_radius": 0.08,
        },
        ball("p", "hotpink", 0.5, -0.1),
        {
            "name": "loose",
            "shape": "sphere",
            "radius": R,
            "position": [0.6, 0.0, R],
            "color": "red",
        },  # a ball without a boundary: tracked, not output
        ball("r", "red", 0.45, 0.1),
    )
    tracker = BallTracker(scene.objects)
    assert tracker.names == tuple(b.name for b in boundaries_of(scene)) == ("wall", "p", "r")
    tracker.update([detection("red", [0.61, 0.0, R]), detection("red", [0.45, 0.11, R])], 0.1)
    np.testing.assert_allclose(tracker.centers()[0], [0.4, 0.3, 0.05], atol=1e-12)
    assert tracker.track("wall").status == "fixed"
    assert tracker.track("loose").status == "tracked"
    assert tracker.track("p").status == "coasting"
    assert tracker.centers().shape == tracker.velocities().shape == (3, 3)
    alpha = 0.7
    np.testing.assert_allclose(tracker.centers()[2], [0.45, 0.1 + alpha * 0.01, R], atol=1e-12)
    np.testing.assert_allclose(
        tracker.centers(t=0.2) - tracker.centers(), 0.1 * tracker.velocities(), atol=1e-12
    )
    with pytest.raises(ConfigError) as info:
        tracker.track("b")
    assert str(info.value) == "no track 'b'; tracks: wall, p, loose, r"
    with pytest.raises(ConfigError, match=r"alpha must be in \(0, 1\], got 1.5"):
        TrackerConfig(alpha=1.5)


def test_the_gated_assignment_matches_the_most_tracks_at_least_cost():
    rng = np.random.default_rng(7)
    for _ in range(200):
        n, m = int(rng.integers(1, 4)), int(rng.integers(0, 5))
        cost, gates = rng.random((n, m)), rng.random(n)
        pairs = _gated_assignment(cost, gates)
        assert all(cost[i, j] <= gates[i] for i, j in pairs)
        best = (0, 0.0)
        for choice in itertools.product(range(-1, m), repeat=n):
            taken = [j for j in choice if j >= 0]
            if len(taken) != len(set(taken)) or any(
                j >= 0 and cost[i, j] > gates[i] for i, j in enumerate(choice)
            ):
                continue
            score = (len(taken), -sum(cost[i, j] for i, j in enumerate(choice) if j >= 0))
            best = max(best, score)
        assert (len(pairs), -sum(cost[i, j] for i, j in pairs)) == pytest.approx(best)


# --- the process ----------------------------------------------------------------------------


def test_the_perception_process_tracks_what_it_is_sent():
    scene = inline_scene(ball("a", "red", 0.45, 0.0), ball("b", "hotpink", 0.5, 0.1))
    with (
        World(scene.objects, dt_physics=0.002) as world,
        PerceptionProcess.from_scene(scene, robot=None) as process,
    ):
        assert process.latest() is None
        place(world, "a", [0.5, -0.1, R])  # 11 cm: within the gate 0.02 m + 1 m/s * 0.5 s
        submitted = time.perf_counter()
        process.submit(read_poses(world, t=0.5))
        result = process.latest(timeout=60.0)
        waited = time.perf_counter() - submitted
        assert result is not None
        assert result.names == ("a", "b")
        assert result.status == ("tracked", "tracked")
        assert result.t == 0.5
        np.testing.assert_allclose(result.centers[1], [0.5, 0.1, R], atol=1e-3)
        # alpha-beta from the scene position: 0.7 of the way, velocity beta * residual / dt
        np.testing.assert_allclose(result.centers[0], [0.485, -0.07, R], atol=2e-3)
        # the stages' costs, in seconds: spent on this frame, so within the wait for it
        # (perf_counter is the same clock in both processes; a loaded machine lengthens both)
        assert result.capture_s > 0.0 and result.detect_s >= 0.0
        assert result.capture_s + result.detect_s + result.track_s <= waited
        assert process.latest() is None  # nothing new
    assert not process.is_alive()
    np.testing.assert_allclose(
        result.centers_at(0.6), result.centers + 0.1 * result.velocities, atol=1e-12
    )
