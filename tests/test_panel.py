"""The side panel on a real viser server: settings reach the loop only when they are valid."""

from __future__ import annotations

import numpy as np
import viser
from test_serve import free_port

from sandbox.safety import SafetyConfig
from sandbox.ui.panel import Panel
from sandbox.ui.snapshot import LINKS, PER_BOUNDARY, STATUS_FIELDS, VECTORS, Snapshot


def test_invalid_settings_are_refused_with_the_reason_and_valid_ones_sent():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    sent = []
    try:
        panel = Panel(
            server,
            names=("b1", "b2"),
            config=SafetyConfig(),
            scenes=["a.yaml"],
            current_scene="a.yaml",
            send=sent.append,
            on_gripper=lambda c: None,
            on_home=lambda: None,
            on_scene=lambda name: None,
        )
        panel._change("c1", 0.97)  # above c2 = 0.95
        assert sent == []
        assert panel.notice == "not applied: c1 must be below c2, got c1=0.97, c2=0.95"
        panel._change("c2", 0.99)
        panel._change("c1", 0.97)
        panel._change("method", "apf")
        assert sent == [
            ("config", {"c2": 0.99}),
            ("config", {"c1": 0.97}),
            ("config", {"method": "apf"}),
        ]
        assert panel.notice == "" and panel.config.method == "apf"
    finally:
        server.stop()


def test_a_scene_without_boundaries_gets_a_note_instead_of_empty_plots():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        panel = Panel(
            server,
            names=(),
            config=SafetyConfig(),
            scenes=["a.yaml"],
            current_scene="a.yaml",
            send=lambda c: None,
            on_gripper=lambda c: None,
            on_home=lambda: None,
            on_scene=lambda name: None,
        )
        assert set(panel.plots) == {"events"}
    finally:
        server.stop()


def test_the_status_says_how_far_the_tool_is_behind_the_proxy():
    """Dragged out of reach, the proxy goes on and the arm stops at its edge: say so."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        panel = Panel(
            server,
            names=("b1",),
            config=SafetyConfig(),
            scenes=["a.yaml"],
            current_scene="a.yaml",
            send=lambda c: None,
            on_gripper=lambda c: None,
            on_home=lambda: None,
            on_scene=lambda name: None,
        )
        status = {**dict.fromkeys(STATUS_FIELDS, 0.0), "t": 1.0, "camera_hz": -1.0}
        vectors = {name: np.zeros(3) for name in VECTORS}
        vectors["p_proxy"], vectors["p_tool"] = np.array([1.2, 0.0, 0.3]), np.array([0.8, 0.0, 0.0])
        snap = Snapshot(
            status,
            vectors,
            np.zeros((LINKS, 7)),
            np.zeros((0, 7)),
            np.zeros((1, len(PER_BOUNDARY))),
        )
        panel.record(snap)
        panel.refresh(snap)
        assert "tool 500 mm from the proxy" in panel.status.content
        assert "perception ground truth" in panel.status.content
    finally:
        server.stop()
