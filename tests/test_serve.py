"""The browser sandbox as a user meets it: `python -m sandbox serve` in its own process, a real
headless Chromium on the page, and a websocket client that drags the gizmo like the page."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sandbox.ui.chromium import Browser
from sandbox.ui.probe import ViewerProbe

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening_addresses(port: int) -> set[str]:
    """Local addresses of the TCP sockets listening on `port` (from /proc/net/tcp)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, port_hex = local.split(":")
        if int(port_hex, 16) == port and state == "0A":  # LISTEN
            found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return found


class Served:
    """`python -m sandbox serve --port PORT ARGS` in a process group of its own, as a
    terminal runs it; `output` its lines up to the one that says it serves."""

    def __init__(self, port: int, *args: str) -> None:
        self.port = port
        self.process = subprocess.Popen(
            [sys.executable, "-m", "sandbox", "serve", "--port", str(port), *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        deadline = time.monotonic() + 120
        self.output = []
        while time.monotonic() < deadline:
            line = self.process.stdout.readline()
            self.output.append(line)
            if line.startswith("sandbox:") or self.process.poll() is not None:
                break
        assert self.process.poll() is None, "".join(self.output)

    def stop(self) -> int:
        os.killpg(self.process.pid, signal.SIGINT)  # what Ctrl-C sends to the terminal's group
        return self.process.wait(timeout=30)


@pytest.fixture(scope="module")
def served():
    server = Served(free_port())
    yield server
    if server.process.poll() is None:
        server.stop()


def test_binds_to_loopback_only_by_default(served):
    assert listening_addresses(served.port) == {"127.0.0.1"}


def tool_position(probe: ViewerProbe) -> np.ndarray:
    """The tool point the page shows, (3,) [m], once the first update has arrived."""
    deadline = time.monotonic() + 30
    while "/tool" not in probe.positions and time.monotonic() < deadline:
        time.sleep(0.1)
    return np.array(probe.positions["/tool"])


def test_dragging_the_gizmo_moves_the_follower_toward_it(served):
    probe = ViewerProbe(f"ws://127.0.0.1:{served.port}")
    try:
        start = tool_position(probe)
        target = start + np.array([0.05, 0.08, -0.05])
        probe.drag_gizmo(tuple(target))
        time.sleep(3.0)
        end = np.array(probe.positions["/tool"])
    finally:
        probe.close()
    assert np.linalg.norm(target - start) > 0.1
    assert np.linalg.norm(end - target) < 0.01  # free space: the tool reaches the gizmo


def served_tool(*args: str) -> np.ndarray:
    """The tool point the page of `serve ARGS` first shows, (3,) [m]; the server stopped."""
    server = Served(free_port(), *args)
    probe = ViewerProbe(f"ws://127.0.0.1:{server.port}")
    try:
        return tool_position(probe)
    finally:
        probe.close()
        server.stop()


def test_set_overrides_reach_the_loop_process():
    """`serve --set`: the loop process runs the overridden scene (here: where it starts)."""
    start = (0.5, 0.12, 0.27)
    waypoint = f"leader.waypoints=[{{t: 0.0, p: [{start[0]}, {start[1]}, {start[2]}]}}]"
    np.testing.assert_allclose(served_tool("--set", waypoint), start, atol=2e-3)


def drawn_fractions(png_path: Path) -> tuple[float, int, int]:
    """(share of non-background pixels, red-ball pixels, grey robot pixels) of the 3-D view."""
    import matplotlib.image

    image = matplotlib.image.imread(png_path)[..., :3]
    view = image[:, : int(image.shape[1] * 0.75)]  # left of the panel
    drawn = float(np.mean(np.any(view < 0.85, axis=2)))
    red = int(
        np.sum(
            (view[..., 0] > 0.6)
            & (view[..., 0] - view[..., 1] > 0.3)
            & (view[..., 0] - view[..., 2] > 0.3)
        )
    )
    grey = int(
        np.sum(
            np.all(np.abs(view - view.mean(axis=2, keepdims=True)) < 0.03, axis=2)
            & (view[..., 0] < 0.6)
        )
    )
    return drawn, red, grey


@pytest.mark.usefixtures("chromium")  # tests/conftest.py
def test_page_renders_the_scene_and_the_plots(served):
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "serve.png"
    browser = Browser(1500, 950)
    try:
        browser.goto(f"http://127.0.0.1:{served.port}/")
        text = browser.wait_for(
            "document.querySelectorAll('canvas').length > 0 && "
            "document.body.innerText.includes('confidence c_t') && document.body.innerText"
        )
        # Software WebGL on a busy machine: take screenshots until the meshes have arrived.
        deadline = time.monotonic() + 120
        while True:
            shot.write_bytes(browser.screenshot())
            drawn, red, grey = drawn_fractions(shot)
            if (drawn > 0.03 and red > 200 and grey > 2000) or time.monotonic() > deadline:
                break
            time.sleep(3.0)
    finally:
        browser.close()
    for label in (
        "confidence c_t",
        "delta h [mm]",
        "events",
        "method",
        "gizmo to tool point",
        "red1",
        "pink2",
        "loop",
    ):
        assert label in text
    assert drawn > 0.03, "the 3-D view is (almost) empty"
    assert red > 200, "no red ball drawn"
    assert grey > 2000, "no robot drawn"


def test_ctrl_c_stops_both_processes_and_frees_the_port():
    port = free_port()
    server = Served(port)
    assert server.stop() == 0
    time.sleep(0.5)
    with socket.socket() as s:  # the port is free again
        s.bind(("127.0.0.1", port))
    assert (
        "sandbox-loop"
        not in subprocess.run(["ps", "-eo", "comm"], capture_output=True, text=True).stdout
    )


def test_the_view_keeps_drawing_after_a_reset():
    import threading

    from sandbox.paths import DEFAULT_SCENE, SCENES_DIR
    from sandbox.ui.app import SandboxApp

    app = SandboxApp(DEFAULT_SCENE, SCENES_DIR, host="127.0.0.1", port=free_port())
    viewer = threading.Thread(target=app.serve_forever, daemon=True)
    viewer.start()
    try:
        deadline = time.monotonic() + 60
        while app.views_drawn < 5 and time.monotonic() < deadline:
            time.sleep(0.1)
        app.commands.put(("reset", None))  # what the panel's "reset scene" sends
        time.sleep(1.0)
        drawn = app.views_drawn
        time.sleep(2.0)
        assert app.views_drawn > drawn + 20  # still drawing at ~30 Hz
        assert app.last_snapshot.status["t"] < 4.0  # the reset scene's clock started again
    finally:
        app.close()
