"""The loop process's engine, driven in-process: gizmo mailbox in, snapshots out."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from sandbox.leader.scripted import ScriptedLeader
from sandbox.mailbox import Mailbox
from sandbox.paths import DEFAULT_SCENE
from sandbox.run.session import Session, with_operator
from sandbox.scene import load_scene
from sandbox.ui.engine import Engine, _quantile
from sandbox.ui.panel import perception_status
from sandbox.ui.snapshot import SnapshotLayout
from sandbox.ui.view import BOUNDARY_COLORS, BOUNDARY_LEVELS, boundary_color


def test_mailbox_keeps_the_latest_value_only():
    box = Mailbox(8)
    assert box.read() is None
    box.write(np.array([1.0, 2.0]))
    box.write(np.array([3.0, 4.0, 5.0]))
    assert box.read().tolist() == [3.0, 4.0, 5.0]
    assert box.read() is None  # nothing new
    assert box.read(only_new=False).tolist() == [3.0, 4.0, 5.0]


def test_engine_follows_the_gizmo_applies_settings_and_publishes():
    scene = load_scene(DEFAULT_SCENE)
    gizmo, snapshots = Mailbox(4), Mailbox(4096)
    engine = Engine(scene, gizmo, snapshots, generation=3)
    try:
        target = np.array([0.5, -0.05, 0.3])
        gizmo.write(np.array([*target, 1.0]))
        for _ in range(750):
            engine.tick(0.0)
        engine.apply(("config", {"method": "cbf", "proxy_mass": 2.0}))
        assert engine.safety.config.method == "cbf" and engine.safety.config.proxy_mass == 2.0
        engine.apply(("pause", True))
        assert engine.paused
        engine.publish()
        layout = SnapshotLayout(len(scene.objects), 4)
        snap = layout.decode(snapshots.read())
    finally:
        engine.close()
    assert snap.status["generation"] == 3 and snap.status["ticks"] == 750
    assert snap.status["gripper_closed"] == 1.0
    assert np.linalg.norm(snap.vectors["p_tool"] - target) < 0.005
    assert np.allclose(snap.links[12, :3], snap.vectors["p_tool"], atol=1e-6)  # the tool link
    assert np.allclose(snap.boundary("radius"), 0.05)
    assert np.allclose(snap.objects[:, :3], [o.position for o in scene.objects], atol=2e-3)


def test_holding_the_gizmo_inside_a_sphere_shrinks_it():

    scene = load_scene(DEFAULT_SCENE)
    gizmo, snapshots = Mailbox(4), Mailbox(4096)
    engine = Engine(scene, gizmo, snapshots, generation=1)
    red1 = next(o for o in scene.objects if o.name == "red1")
    try:
        above = np.array([*red1.position[:2], 0.15])
        gizmo.write(np.array([*above, 0.0]))
        for _ in range(500):  # 1 s to get above the ball
            engine.tick(0.0)
        gizmo.write(np.array([*red1.position[:2], red1.position[2] + 0.03, 0.0]))  # inside
        radii = []
        for _ in range(1500):  # hold for 3 s
            engine.tick(0.0)
            radii.append(engine.safety.radii[0])
    finally:
        engine.close()
    first_shrink = next(k for k, r in enumerate(radii) if r < 0.05) * scene.dt
    assert 0.3 < first_shrink < 2.0
    assert radii[-1] < 0.045


def test_a_boundary_s_colour_is_what_the_method_decided():
    """The colour follows c_t and Delta h, not the tick's transient intention."""
    assert boundary_color(0.0, 0.0, 0.1) == (BOUNDARY_COLORS["idle"], 0)
    assert boundary_color(1.0, 0.0, 0.1) == (BOUNDARY_COLORS["confident"], BOUNDARY_LEVELS)
    half, level = boundary_color(0.5, 0.0, 0.1)
    assert half not in (BOUNDARY_COLORS["idle"], BOUNDARY_COLORS["confident"])
    assert boundary_color(0.5 + 0.5 / BOUNDARY_LEVELS, 0.0, 0.1, level) == (half, level)
    assert boundary_color(0.96, 0.004, 0.1)[0] == BOUNDARY_COLORS["shrunk"]
    assert boundary_color(0.05, 0.004, 0.1)[0] == BOUNDARY_COLORS["recovering"]


def test_a_shaking_hand_against_a_ball_does_not_flicker_its_colour():
    """Held against a ball with 2 mm of tremor: the transient intention flips many times,
    and the page's colour never goes back to the one it left within 0.2 s (it steps with
    the confidence, which rises and falls over seconds)."""
    scene = load_scene(DEFAULT_SCENE, ["leader.operator.tremor_mm=2.0"])
    layer = Session.from_scene(scene, clock="simulated", judge=False)
    try:
        red1 = next(o for o in scene.objects if o.name == "red1")
        target = np.array([*red1.position[:2], red1.position[2] + 0.03])
        loop = layer.loop
        loop.leader = with_operator(scene, ScriptedLeader([0.0], target[None, :], []))
        i = layer.safety.names.index("red1")
        flips, last_interaction, level = 0, None, 0
        shown: list[tuple[int, tuple[int, int, int]]] = []  # (tick, colour) at each change
        for k in range(1500):
            tick = loop.tick()
            interaction = bool(tick.step.raw("interaction")[i])
            color, level = boundary_color(
                tick.step.raw("confidence")[i], tick.step.raw("delta_h")[i], scene.safety.c1, level
            )
            flips += last_interaction is not None and interaction != last_interaction
            last_interaction = interaction
            if not shown or color != shown[-1][1]:
                shown.append((k, color))
    finally:
        layer.close()
    assert flips > 20  # the transient intention does flicker
    assert len(shown) > 2  # and the colour does follow the confidence
    back = [b for a, b in zip(shown, shown[2:], strict=False) if b[1] == a[1] and b[0] - a[0] < 100]
    assert back == []


def test_with_the_camera_the_boundaries_follow_the_perception_process():
    import time

    scene = load_scene(DEFAULT_SCENE, ["perception.source=camera"])
    gizmo, snapshots = Mailbox(4), Mailbox(4096)
    engine = Engine(scene, gizmo, snapshots, generation=1)
    try:
        assert engine.camera is not None and not engine.camera.synchronous
        deadline = time.monotonic() + 30.0
        while engine.camera.frames < 3 and time.monotonic() < deadline:
            engine.tick(0.0)
            time.sleep(0.002)  # roughly the paced rate: the process renders meanwhile
        assert engine.camera.frames >= 3
        truth = np.array([o.position for o in scene.objects])
        assert np.allclose(engine.safety.centers, truth, atol=0.005)
        engine.publish()
        status = engine.layout.decode(snapshots.read()).status
    finally:
        engine.close()
    assert not engine.camera.perception.is_alive()
    # the panel says where the centres come from: the camera, at some rate, all balls seen
    assert status["camera_hz"] >= 0.0 and status["tracked"] == len(scene.objects)
    assert perception_status(status).startswith("perception camera ")
    assert perception_status(status).endswith(f": {len(scene.objects)} tracked")


def test_without_the_camera_the_panel_says_ground_truth():
    scene = load_scene(DEFAULT_SCENE)
    snapshots = Mailbox(4096)
    engine = Engine(scene, Mailbox(4), snapshots, generation=1)
    try:
        engine.tick(0.0)
        engine.publish()
        status = engine.layout.decode(snapshots.read()).status
    finally:
        engine.close()
    assert status["camera_hz"] == -1.0
    assert perception_status(status) == "perception ground truth"
    coasting = {**status, "camera_hz": 14.6, "tracked": 3.0, "coasting": 0.0, "lost": 1.0}
    assert perception_status(coasting) == "perception camera 15 Hz: 3 tracked, 1 lost"


def test_the_ball_task_can_be_done_by_hand_through_the_gizmo():
    """The serve engine, fed as the page feeds it (the gizmo pose and gripper at ~30 Hz,
    held in between), sorts the balls along the shipped scene's operator script."""
    from sandbox.leader.scripted import ScriptedLeader
    from sandbox.run.judges import judge_sort_halves
    from sandbox.run.session import scripted_path

    scene = load_scene(DEFAULT_SCENE)
    hand = ScriptedLeader(*scripted_path(scene))  # the shipped scene's operator, by hand
    gizmo, snapshots = Mailbox(4), Mailbox(4096)
    engine = Engine(scene, gizmo, snapshots, generation=1)
    try:
        steps = int(round(scene.duration_s * scene.rate_hz))
        for k in range(steps):
            if k % 17 == 0:  # the page's rate
                t = k * scene.dt
                gizmo.write(np.array([*hand.position(t), float(hand.gripper_closed(t))]))
            engine.tick(0.0)
        from sandbox.sim.bullet import pybullet

        positions = {
            o.name: np.array(
                pybullet.getBasePositionAndOrientation(
                    engine.world.body_of(o.name), physicsClientId=engine.world.client_id
                )[0]
            )
            for o in scene.objects
            if o.movable
        }
        grasps = engine.handling.grasps
    finally:
        engine.close()
    assert grasps == 2
    assert judge_sort_halves(scene, positions)


def test_the_panels_hand_tremor_shakes_the_gizmos_reference_and_stops():
    scene = load_scene(DEFAULT_SCENE)
    gizmo, snapshots = Mailbox(4), Mailbox(4096)
    engine = Engine(scene, gizmo, snapshots, generation=1)
    try:
        held = np.array([0.5, -0.05, 0.3])
        gizmo.write(np.array([*held, 0.0]))

        def references(ticks: int) -> np.ndarray:
            return np.array([np.asarray(engine.loop.tick().p_reference) for _ in range(ticks)])

        still = references(50)
        engine.apply(("tremor_mm", 2.0))
        shaking = references(1500)
        engine.apply(("tremor_mm", 0.0))
        again = references(50)
    finally:
        engine.close()
    np.testing.assert_array_equal(still, np.tile(held, (50, 1)))
    rms = np.sqrt(np.mean((shaking - held) ** 2, axis=0)) * 1e3
    assert np.all((rms > 1.0) & (rms < 3.5)), rms  # 2 mm RMS per axis, 3 s of it
    np.testing.assert_array_equal(again, np.tile(held, (50, 1)))


@given(
    st.lists(st.floats(0.0, 1e4), min_size=1, max_size=600), st.sampled_from([0.0, 0.5, 0.99, 1.0])
)
def test_the_status_quantiles_are_numpys(values, q):
    """The page's tick median and p99 (a sort and an index) equal numpy's linear quantile."""
    expected = float(np.quantile(values, q))
    assert abs(_quantile(sorted(values), q) - expected) <= 1e-12 * expected + 1e-12
