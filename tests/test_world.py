"""The PyBullet world: objects, contacts and clearances against their geometry."""

from __future__ import annotations

import os

import numpy as np
import pybullet_data
import pytest

from sandbox.errors import ConfigError, SceneError
from sandbox.follower.panda import PandaFollower
from sandbox.scene import ObjectSpec
from sandbox.sim.world import World

DT = 0.002  # the physics step of every Panda run (500 Hz)


def sphere(name: str, position, radius: float = 0.02, **kw) -> ObjectSpec:
    return ObjectSpec(
        name=name, shape="sphere", position=np.array(position), radius=radius, movable=True, **kw
    )


def box(name: str, position, size, **kw) -> ObjectSpec:
    return ObjectSpec(
        name=name, shape="box", position=np.array(position), size=np.array(size), **kw
    )


def test_objects_are_built_where_the_scene_puts_them_with_their_colour_and_mass():
    objects = (
        box("wall", [0.38, -0.05, 0.2], [0.08, 0.02, 0.08], color=(1.0, 0.0, 0.0)),
        sphere("ball", [0.5, 0.1, 0.025], radius=0.025, color=(0.0, 0.0, 1.0), mass=0.05),
    )
    with World(objects, dt_physics=DT) as world:
        client = world.client
        assert world.names == ("wall", "ball")
        np.testing.assert_allclose(world.object_position("wall"), [0.38, -0.05, 0.2], atol=1e-9)
        np.testing.assert_allclose(world.object_position("ball"), [0.5, 0.1, 0.025], atol=1e-9)
        colours = {
            name: client.getVisualShapeData(world.body_of(name))[0][7] for name in world.names
        }
        assert colours == {"wall": (1.0, 0.0, 0.0, 1.0), "ball": (0.0, 0.0, 1.0, 1.0)}
        assert client.getDynamicsInfo(world.body_of("wall"), -1)[0] == 0.0
        assert client.getDynamicsInfo(world.body_of("ball"), -1)[0] == pytest.approx(0.05)
        (lower, upper) = client.getAABB(world.body_of("wall"))
        np.testing.assert_allclose(np.subtract(upper, lower), [0.08, 0.02, 0.08], atol=1e-3)


def test_movable_objects_fall_to_the_ground_and_static_ones_stay():
    objects = (
        sphere("ball", [0.5, 0.0, 0.3], radius=0.025),
        box("shelf", [0.3, 0.0, 0.3], [0.05, 0.05, 0.05]),
    )
    with World(objects, dt_physics=DT) as world:
        for _ in range(1500):
            world.step()
        ball = world.object_position("ball")
        assert ball[2] == pytest.approx(0.025, abs=1e-3)  # resting on the plane z = 0
        np.testing.assert_allclose(ball[:2], [0.5, 0.0], atol=1e-3)
        np.testing.assert_allclose(world.object_position("shelf"), [0.3, 0.0, 0.3], atol=1e-9)


def test_worlds_in_one_process_are_independent():
    with (
        World((sphere("ball", [0.5, 0.0, 0.3]),), dt_physics=DT) as falling,
        World((sphere("ball", [0.5, 0.0, 0.3]),), dt_physics=DT) as still,
    ):
        for _ in range(200):
            falling.step()
        assert falling.object_position("ball")[2] < 0.2
        assert still.object_position("ball")[2] == pytest.approx(0.3)


def test_bad_input_is_refused_with_a_message():
    with pytest.raises(ConfigError, match="dt_physics must be > 0 s, got 0.0"):
        World((), dt_physics=0.0)
    with pytest.raises(ConfigError, match="object names must be unique"):
        World((sphere("a", [0.5, 0, 0.1]), sphere("a", [0.6, 0, 0.1])), dt_physics=DT)
    with pytest.raises(ConfigError, match="object 'b': a box needs `size`"):
        World((ObjectSpec(name="b", shape="box", position=np.zeros(3)),), dt_physics=DT)
    with World((sphere("a", [0.5, 0, 0.1]),), dt_physics=DT) as world:
        for lookup in (world.body_of, world.object_position):
            with pytest.raises(ConfigError) as info:
                lookup("z")
            assert str(info.value) == "no object 'z' in the world; objects: a"
        for lookup in (world.object_positions, world.object_velocities):
            with pytest.raises(ConfigError) as info:
                lookup(["a", "z"])
            assert str(info.value) == "no object 'z' in the world; objects: a"


def lowest_finger_vertex(follower: PandaFollower) -> np.ndarray:
    """World position (3,) of the lowest vertex of the left finger's collision mesh."""
    client, body, link = follower.world.client, follower.body_id, 9
    mesh = os.path.join(pybullet_data.getDataPath(), "franka_panda/meshes/collision/finger.obj")
    with open(mesh) as f:
        vertices = np.array([line.split()[1:4] for line in f if line.startswith("v ")], float)
    com_position, com_orientation = client.getLinkState(body, link)[:2]
    local_position, local_orientation = client.getCollisionShapeData(body, link)[0][5:7]
    position, orientation = client.multiplyTransforms(
        com_position, com_orientation, local_position, local_orientation
    )
    rotation = np.array(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    world_vertices = vertices @ rotation.T + position
    return world_vertices[np.argmin(world_vertices[:, 2])]


@pytest.mark.parametrize("gap", [0.05, 0.01, 0.002, -0.003])
def test_clearance_matches_the_geometry_and_goes_negative_on_penetration(gap):
    # A sphere right below the lowest point of a convex hull is nearest to that point: its
    # distance to the hull is exactly the vertical gap.
    radius = 0.02
    with World((sphere("ball", [1.0, 1.0, 0.5], radius=radius),), dt_physics=DT) as world:
        follower = PandaFollower(world)
        follower.reset([0.45, 0.0, 0.25])
        centre = lowest_finger_vertex(follower) - [0.0, 0.0, radius + gap]
        world.client.resetBasePositionAndOrientation(world.body_of("ball"), centre, [0, 0, 0, 1])
        clearance = world.clearances(follower.body_id, max_distance=0.1)["ball"]
        assert clearance == pytest.approx(gap, abs=2e-4 if gap > 0 else 5e-4)
        assert (clearance < 0.0) == (gap < 0.0)


def test_clearance_beyond_the_search_radius_is_the_search_radius():
    objects = (sphere("near", [0.45, 0.0, 0.2]), sphere("far", [0.45, 0.6, 0.02]))
    with World(objects, dt_physics=DT) as world:
        follower = PandaFollower(world)
        follower.reset([0.45, 0.0, 0.25])
        clearances = world.clearances(follower.body_id, max_distance=0.05)
        assert clearances["far"] == 0.05
        assert 0.0 < clearances["near"] < 0.05
        assert world.clearances(follower.body_id, ["far"], max_distance=1.0)["far"] < 1.0


def test_contact_is_detected_when_the_hand_is_pushed_into_a_box():
    objects = (
        box("table", [0.45, 0.0, 0.1], [0.12, 0.2, 0.05]),  # top at z = 0.125
        sphere("ball", [0.3, 0.3, 0.02]),
    )
    with World(objects, dt_physics=DT) as world:
        follower = PandaFollower(world)
        follower.reset([0.45, 0.0, 0.2])
        assert world.contacts(follower.body_id) == set()
        for k in range(500):  # down at 0.2 m/s to 1 cm below the top, then press
            follower.command([0.45, 0.0, max(0.2 - 0.2 * k * follower.dt, 0.115)])
            follower.step()
        assert world.contacts(follower.body_id) == {"table"}
        assert world.contacts(follower.body_id, ["ball"]) == set()
        assert world.clearances(follower.body_id, ["table"])["table"] < 1.5e-3


def test_a_zone_is_a_keep_out_sphere_with_no_body_kept_by_the_proxy_and_judged_on_the_tool():
    """A zone has no body in the world (nothing to touch), its boundary is kept like any
    other, and the run judges it on the tool point: its clearance is the tool point's
    distance to the zone's sphere."""
    from sandbox.run.runner import run_scene
    from sandbox.scene import scene_from_dict

    zone = {
        "name": "keep_out",
        "shape": "zone",
        "position": [0.45, 0.0, 0.2],
        "boundary_radius": 0.05,
        "role": "obstacle",
    }
    scene = scene_from_dict(
        {
            "version": 1,
            "name": "zone",
            "robot": "panda",
            "duration_s": 3.0,
            "safety": {"method": "cbf"},
            "leader": {
                "waypoints": [
                    {"t": 0.0, "p": [0.45, -0.15, 0.2]},
                    {"t": 2.0, "p": [0.45, 0.0, 0.2]},
                ]
            },
            "objects": [zone],
        },
        "inline",
    )
    with World(scene.objects, dt_physics=0.002) as world:
        assert world.names == () and world.object_positions(["keep_out"]) == [(0.45, 0.0, 0.2)]
        with pytest.raises(ConfigError, match="'keep_out' is a zone: a safety boundary without"):
            world.body_of("keep_out")
    result = run_scene(scene)
    m, a = result.metrics, result.trace.arrays()
    assert m["boundary_violations"] == 0  # the proxy keeps out
    distance = np.linalg.norm(a["p_follower"] - [0.45, 0.0, 0.2], axis=1) - 0.05
    assert m["min_clearance_m"]["keep_out"] == pytest.approx(distance.min(), abs=1e-12)
    # the tool follows the proxy held at the sphere: it grazes it by its tracking error
    assert -0.001 < m["min_clearance_m"]["keep_out"] < 0.001
    from sandbox.run.metrics import episodes

    assert m["collisions"] == episodes(distance < 0.0)  # entering the zone is a contact
    bad = scene_from_dict(
        {**scene_data(scene), "objects": [{**zone, "boundary_radius": None}]}, "inline"
    )
    with pytest.raises(SceneError) as info:
        run_scene(bad)
    assert str(info.value) == (
        "inline: objects[0].boundary_radius: required for shape 'zone': "
        "a zone is its safety boundary"
    )


def scene_data(scene) -> dict:
    return {
        "version": 1,
        "name": scene.name,
        "robot": "panda",
        "duration_s": 0.1,
        "leader": {"waypoints": [{"t": 0.0, "p": [0.45, -0.15, 0.2]}]},
    }


@pytest.mark.parametrize("height", [0.09, 0.05, 0.02])
def test_the_ground_clearance_is_the_lowest_link_point_s_height(height):
    """The links but the base: the lowest point of their geometry is a fingertip's."""
    with World((), dt_physics=DT) as world:
        follower = PandaFollower(world)
        follower.reset([0.45, 0.0, height])
        body = follower.body
        clearance, touching = world.ground_clearance(body.body_id, body.base_links)
        assert clearance == pytest.approx(lowest_finger_vertex(follower)[2], abs=2e-4)
        assert not touching
        # the base stands on the ground: left out, it is not a table contact
        assert world.ground_clearance(body.body_id, ())[0] < 1e-3


def test_a_hand_pushed_into_the_ground_is_a_table_contact():
    from sandbox.run.runner import run_scene
    from sandbox.scene import scene_from_dict

    press = {
        "version": 1,
        "name": "press",
        "robot": "panda",
        "duration_s": 2.0,
        "safety": {"method": "none", "physical_barriers": False},
        "leader": {
            "kind": "scripted",
            "waypoints": [
                {"t": 0.0, "p": [0.45, 0.0, 0.1]},
                {"t": 1.0, "p": [0.45, 0.0, 0.001]},
            ],
        },
    }
    metrics = run_scene(scene_from_dict(press, "inline")).metrics
    assert metrics["table_contacts"] >= 1
    assert metrics["min_table_clearance_m"] < 1e-3  # touching (the ground does not give)
    # the physical barriers hold the hand above the table: the lowest sphere its clearance
    held = scene_from_dict({**press, "safety": {"method": "none"}}, "inline")
    metrics = run_scene(held).metrics
    assert metrics["table_contacts"] == 0
    assert metrics["min_table_clearance_m"] >= 0.002
    point = scene_from_dict({**scene_dict_point3d()}, "inline")
    assert run_scene(point).metrics["table_contacts"] is None  # a point robot has no links


def scene_dict_point3d() -> dict:
    return {
        "version": 1,
        "name": "point",
        "robot": "point3d",
        "duration_s": 0.2,
        "leader": {"kind": "scripted", "waypoints": [{"t": 0.0, "p": [0.4, 0.0, 0.2]}]},
    }
