"""The Panda hand's collision spheres against PyBullet's own geometry of the hand and fingers:
they hold it to 1 mm, stick out of it by their bulge at most, and leave the gap between the
open pads free for a 50 mm ball."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

from sandbox.follower import hand
from sandbox.follower.panda import PANDA_URDF
from sandbox.sim.bullet import connect

TOOL_LINK, HAND_LINK, FINGERS = 11, 8, (9, 10)  # panda_grasptarget, panda_hand, the fingers
HOLD = 1e-3  # [m] no point of the hand's geometry lies farther than this outside the spheres


@pytest.fixture(scope="module")
def bullet():
    import pybullet_data

    client = connect()
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    body = client.loadURDF(PANDA_URDF, useFixedBase=True)
    probe = client.createMultiBody(
        baseCollisionShapeIndex=client.createCollisionShape(pybullet.GEOM_SPHERE, radius=1e-4),
        basePosition=[2.0, 2.0, 2.0],
    )
    yield client, body, probe
    client.disconnect()


def posed(client, body, opening: float, q7: float) -> np.ndarray:
    """The arm at a posture with the fingers at `opening`; (k, 4) the model's spheres in the
    world, through the tool link's pose."""
    joints = [0.1, -0.3, 0.05, -2.2, 0.0, 1.9, q7]
    for j, q in enumerate(joints):
        client.resetJointState(body, j, q)
    for finger in FINGERS:
        client.resetJointState(body, finger, opening)
    position, orientation = client.getLinkState(body, TOOL_LINK, computeForwardKinematics=True)[:2]
    R = np.array(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    spheres = hand.load().spheres(opening)
    return np.column_stack([spheres[:, :3] @ R.T + position, spheres[:, 3]])


def outside(spheres: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(m,) how far each point lies outside the union of the spheres [m] (<= 0: inside)."""
    d = np.linalg.norm(points[:, None, :] - spheres[None, :, :3], axis=2) - spheres[None, :, 3]
    return d.min(axis=1)


def geometry_points(client, body, probe, around: np.ndarray, rng, count: int = 1500):
    """Points of PyBullet's hand and finger geometry: the closest points to probes scattered
    around it, and those probes' distances to it [m]."""
    points, distances, probes = [], [], []
    for _ in range(count):
        x = around + rng.normal(scale=0.07, size=3)
        client.resetBasePositionAndOrientation(probe, x.tolist(), [0, 0, 0, 1])
        best = None
        for link in (HAND_LINK, *FINGERS):
            for c in client.getClosestPoints(probe, body, 0.5, linkIndexB=link):
                if best is None or c[8] < best[8]:
                    best = c
        if best is not None:
            points.append(best[6])
            distances.append(best[8])
            probes.append(x)
    return np.array(points), np.array(distances), np.array(probes)


@pytest.mark.parametrize("opening", [0.0, 0.02, 0.04])
def test_the_spheres_hold_the_hand_and_fingers_to_a_millimetre(bullet, opening):
    client, body, probe = bullet
    rng = np.random.default_rng(int(opening * 1000))
    spheres = posed(client, body, opening, q7=0.785)
    tool = np.array(client.getLinkState(body, TOOL_LINK)[0])
    points, distances, probes = geometry_points(client, body, probe, tool + [0, 0, 0.05], rng)
    assert len(points) > 1000
    assert outside(spheres, points).max() <= HOLD
    # and the model is conservative: no probe is nearer PyBullet's geometry than the spheres
    assert np.all(outside(spheres, probes) <= np.maximum(distances, 0.0) + HOLD)


def test_the_spheres_stick_out_of_the_hand_by_their_bulge_at_most(bullet):
    client, body, probe = bullet
    spheres = posed(client, body, 0.04, q7=0.785)
    rng = np.random.default_rng(3)
    worst = 0.0
    for c, r in zip(spheres[:, :3], spheres[:, 3], strict=True):
        for direction in rng.normal(size=(12, 3)):
            x = c + r * direction / np.linalg.norm(direction)  # on the sphere
            client.resetBasePositionAndOrientation(probe, x.tolist(), [0, 0, 0, 1])
            d = min(
                c[8]
                for link in (HAND_LINK, *FINGERS)
                for c in client.getClosestPoints(probe, body, 0.5, linkIndexB=link)
            )
            worst = max(worst, d)
    assert worst <= max(hand.HAND_BULGE, hand.FINGER_BULGE) + HOLD


def test_a_50_mm_ball_fits_between_the_open_pads():
    spheres = hand.load().spheres(hand.MAX_OPENING)
    fingers = spheres[len(hand.load().hand) :]
    ball = np.array([[0.0, 0.0, z] for z in np.linspace(-0.04, 0.0, 9)])  # along the pads
    assert outside(fingers, ball).min() >= 0.025
    closed = hand.load().spheres(0.0)[len(hand.load().hand) :]
    assert outside(closed, np.array([[0.0, 0.0, -0.02]])).min() < 0.0  # closed: no room


def test_the_palm_stays_clear_of_a_ball_held_at_the_tool_point():
    """A 25-mm ball whose centre is the tool point fits under the palm's spheres."""
    model = hand.load()
    palm = model.spheres(hand.MAX_OPENING)[: len(model.hand)]
    assert outside(palm, np.zeros((1, 3)))[0] >= 0.025 + 0.005


def test_the_arm_reaches_its_whole_workspace():
    """Every point of the Panda's default workspace box inside its reach sphere is reachable
    with the gripper down, at yaw 0 and turned (sampled), so the follower can always be
    where the physical barriers keep the proxy."""
    from sandbox.follower.panda import reachable
    from sandbox.follower.robots import PANDA_REACH, PANDA_WORKSPACE

    rng = np.random.default_rng(5)
    (low, high), (centre, radius) = PANDA_WORKSPACE, PANDA_REACH
    points = []
    while len(points) < 60:
        p = rng.uniform(low, high)
        if np.linalg.norm(p - centre) <= radius:
            points.append(p)
    corners = [np.clip(centre + radius * d / np.linalg.norm(d), low, high) for d in np.eye(3)]
    for i, p in enumerate([*points, *corners]):
        yaw = 0.0 if i % 2 == 0 else 1.5
        assert reachable(p, yaw=yaw), (p, yaw)
