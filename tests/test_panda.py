"""The Panda follower: joint-space tracking, gripper, payload, direct framework, reach."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sandbox.errors import ConfigError
from sandbox.follower.panda import FINGER_OPEN, PandaFollower, reachable
from sandbox.follower.robots import Payload
from sandbox.sim.world import World

CENTRE = np.array([0.45, 0.0, 0.25])
RADIUS = 0.1


def circle(t: float, omega: float) -> np.ndarray:
    """Horizontal circle of radius RADIUS around CENTRE, speed RADIUS * omega [m/s]."""
    return CENTRE + [RADIUS * math.cos(omega * t), RADIUS * math.sin(omega * t), 0.0]


def velocity(t: float, omega: float) -> np.ndarray:
    """Velocity of `circle` [m/s]."""
    return RADIUS * omega * np.array([-math.sin(omega * t), math.cos(omega * t), 0.0])


def track_circle(follower: PandaFollower, omega: float, duration: float) -> np.ndarray:
    """Tool-point distance to the target after every control period, (n,) [m]."""
    follower.reset(circle(0.0, omega))
    errors = []
    for k in range(1, round(duration / follower.dt) + 1):
        target = circle(k * follower.dt, omega)
        follower.command(target, velocity(k * follower.dt, omega))
        follower.step()
        errors.append(np.linalg.norm(follower.tool_point() - target))
    return np.array(errors)


@pytest.fixture
def follower():
    with World((), dt_physics=0.002) as world:
        yield PandaFollower(world)


def test_reset_puts_the_tool_point_at_rest_on_the_target_pointing_down(follower):
    for point in ([0.4, -0.15, 0.2], [0.55, 0.1, 0.3], [0.3, 0.2, 0.1]):
        follower.reset(point)
        np.testing.assert_allclose(follower.tool_point(), point, atol=1e-4)
        np.testing.assert_allclose(follower.tool_velocity(), 0.0, atol=1e-9)
    orientation = follower.world.client.getLinkState(follower.body_id, 11)[5]
    rotation = np.array(follower.world.client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    np.testing.assert_allclose(rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-4)  # tool z down
    np.testing.assert_allclose(abs(rotation[1, 1]), 1.0, atol=1e-4)  # fingers along world y


def test_it_holds_still_at_rest(follower):
    follower.reset([0.4, 0.0, 0.2])
    for _ in range(500):
        follower.command([0.4, 0.0, 0.2])
        follower.step()
    np.testing.assert_allclose(follower.tool_point(), [0.4, 0.0, 0.2], atol=1e-3)


def test_it_tracks_a_slow_circle_within_5_mm_after_half_a_second(follower):
    errors = track_circle(follower, omega=1.0, duration=2 * math.pi)  # 0.1 m/s
    settled = errors[round(0.5 / follower.dt) :]
    assert settled.max() < 5e-3


def test_tool_velocity_is_the_tool_points_rate_of_change(follower):
    follower.reset(circle(0.0, 1.0))
    for k in range(1, 400):
        follower.command(circle(k * follower.dt, 1.0))
        follower.step()
    before = follower.tool_point()
    follower.command(circle(400 * follower.dt, 1.0))
    follower.step()
    finite_difference = (follower.tool_point() - before) / follower.dt
    np.testing.assert_allclose(follower.tool_velocity(), finite_difference, atol=2e-3)
    assert np.linalg.norm(follower.tool_velocity()) == pytest.approx(0.1, rel=0.05)


def test_yaw_turns_the_fingers_about_the_vertical():
    with World((), dt_physics=0.002) as world:
        follower = PandaFollower(world, yaw=math.pi / 2)
        follower.reset([0.45, 0.0, 0.25])
        orientation = world.client.getLinkState(follower.body_id, 11)[5]
        rotation = np.array(world.client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        np.testing.assert_allclose(rotation[:, 1], [1.0, 0.0, 0.0], atol=1e-4)  # along world x


def test_gripper_opens_and_closes(follower):
    follower.reset([0.45, 0.0, 0.25])
    np.testing.assert_allclose(follower.joint_positions()[7:], FINGER_OPEN, atol=1e-6)
    follower.set_gripper(closed=True)
    for _ in range(250):
        follower.command([0.45, 0.0, 0.25])
        follower.step()
    assert follower.gripper_closed
    np.testing.assert_allclose(follower.joint_positions()[7:], 0.0, atol=1e-3)
    follower.set_gripper(closed=False)
    for _ in range(250):
        follower.command([0.45, 0.0, 0.25])
        follower.step()
    np.testing.assert_allclose(follower.joint_positions()[7:], FINGER_OPEN, atol=1e-3)


def test_an_unmodelled_payload_perturbs_fast_tracking():
    mean_errors = []
    for payload in (None, Payload(mass=0.5, length=0.12)):
        with World((), dt_physics=0.002) as world:
            follower = PandaFollower(world, payload=payload)
            errors = track_circle(follower, omega=3.0, duration=2.0)  # 0.3 m/s
            mean_errors.append(errors[round(0.5 / follower.dt) :].mean())
            if payload is not None:
                hanging = world.client.getBasePositionAndOrientation(follower.payload_body_id)[0]
                offset = np.subtract(hanging, follower.tool_point())
                assert np.linalg.norm(offset) == pytest.approx(0.12, abs=2e-3)  # on its string
                assert np.hypot(offset[0], offset[1]) > 0.005  # swinging
    plain, loaded = mean_errors
    assert loaded > 2.0 * plain
    assert loaded - plain > 1e-3


def test_direct_framework_acceleration_control_reaches_a_goal(follower):
    goal = np.array([0.4, 0.15, 0.2])
    follower.reset([0.4, -0.15, 0.2])
    for _ in range(1000):
        p, v = follower.tool_point(), follower.tool_velocity()
        follower.command_acceleration(100.0 * (goal - p) - 20.0 * v)
        follower.step()
    np.testing.assert_allclose(follower.tool_point(), goal, atol=3e-3)
    orientation = follower.world.client.getLinkState(follower.body_id, 11)[5]
    rotation = np.array(follower.world.client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    np.testing.assert_allclose(rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-2)


def test_reachable_refuses_points_out_of_reach():
    assert reachable([0.4, 0.0, 0.2])
    assert reachable([0.45, 0.1, 0.3])
    assert not reachable([1.5, 0.0, 0.2])  # beyond the arm
    assert not reachable([0.0, 0.0, 0.1])  # inside the base
    assert not reachable([0.4, 0.0, -0.05])  # below the ground
    assert not reachable([0.7, 0.0, 0.6])  # in the shell, but not with the gripper down


def test_bad_configuration_is_refused_with_a_message():
    with World((), dt_physics=0.002) as world:
        with pytest.raises(ConfigError, match=r"build the World with dt_physics=0\.001"):
            PandaFollower(world, rate_hz=500.0, substeps=2)
        with pytest.raises(ConfigError, match="substeps must be an integer >= 1, got 0"):
            PandaFollower(world, substeps=0)
        follower = PandaFollower(world, substeps=1)
        with pytest.raises(ConfigError, match=r"tool point \[1.5, 0.0, 0.2\] is out of the"):
            follower.reset([1.5, 0.0, 0.2])
        with pytest.raises(ConfigError, match="payload mass and length must be > 0"):
            PandaFollower(world, substeps=1, payload=Payload(mass=0.0, length=0.1))


def test_replaying_the_torques_sent_retraces_the_arm():
    """`joint_torques` is what was sent: from the same start, sending those torques again
    retraces the tracked circle to the bit (what `bench tick`'s PyBullet floor replays)."""
    world = World(dt_physics=1.0 / 500.0)
    follower = PandaFollower(world)
    follower.reset(circle(0.0, 2.0))
    client, body = world.client, follower.body_id
    start = client.saveState()
    torques, joints = [], []
    for k in range(1, 201):
        follower.command(circle(k * follower.dt, 2.0), velocity(k * follower.dt, 2.0))
        follower.step()
        torques.append(follower.joint_torques)
        joints.append(follower.joint_positions())
    assert max(abs(t) for tau in torques for t in tau) > 1.0  # the arm is driven, not idle
    client.restoreState(stateId=start)
    for tau, q in zip(torques, joints, strict=True):
        client.setJointMotorControlArray(body, list(range(7)), client.TORQUE_CONTROL, forces=tau)
        client.stepSimulation()
        replayed = [s[0] for s in client.getJointStates(body, [0, 1, 2, 3, 4, 5, 6, 9, 10])]
        np.testing.assert_array_equal(replayed, q)
