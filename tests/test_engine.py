"""The loop process's engine, driven in-process: gizmo mailbox in, snapshots out."""

from __future__ import annotations

import numpy as np

from sandbox.paths import DEFAULT_SCENE
from sandbox.scene import load_scene
from sandbox.ui.engine import Engine
from sandbox.ui.shared import Mailbox
from sandbox.ui.snapshot import SnapshotLayout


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
