"""`serve` with several tabs and with the objects' gizmos: a real viser server, the loop
process, and websocket clients speaking the page's protocol (`ViewerProbe`)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from test_serve import ARTIFACTS, drawn_fractions, free_port

from sandbox.paths import DEFAULT_SCENE, SCENES_DIR
from sandbox.ui.app import SandboxApp
from sandbox.ui.chromium import Browser
from sandbox.ui.probe import ViewerProbe
from sandbox.ui.tabs import DRIVING, WATCHING

DEADLINE = 60.0  # [s] generous: the machine may be busy


def until(condition: Callable[[], object], what: str, timeout: float = DEADLINE) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


@pytest.fixture()
def app() -> Iterator[SandboxApp]:
    app = SandboxApp(DEFAULT_SCENE, SCENES_DIR, host="127.0.0.1", port=free_port())
    threading.Thread(target=app.serve_forever, daemon=True).start()
    until(lambda: app.views_drawn > 3, "the first snapshots")
    yield app
    app.close()


def tab(app: SandboxApp, watch: tuple[str, ...] = ("/tool", "/gizmo")) -> ViewerProbe:
    assert app.server is not None
    probe = ViewerProbe(f"ws://127.0.0.1:{app.server.get_port()}", watch=watch)
    until(lambda: "take control" in probe.gui and probe.texts(), "the tab's controls")
    return probe


def tool(app: SandboxApp) -> np.ndarray:
    assert app.last_snapshot is not None
    return app.last_snapshot.vectors["p_tool"].copy()


def test_one_tab_drives_others_take_control_and_a_closed_driver_hands_it_back(app):
    first = tab(app)
    second = tab(app)
    try:
        until(lambda: DRIVING in first.texts() and WATCHING in second.texts(), "the roles")
        start = tool(app)
        # the watching tab's drag is refused: the gizmo is put back, the tool stays
        second.drag_gizmo(tuple(start + [0.0, 0.12, 0.0]))
        until(
            lambda: np.allclose(second.positions.get("/gizmo", (0, 0, 0)), app._gizmo_at),
            "the refused drag put back",
        )
        time.sleep(1.0)  # the tool would move ~0.1 m in this time if the drag went through
        assert np.linalg.norm(tool(app) - start) < 0.01
        # the driving tab's drag goes through; both tabs see the tool move
        target = start + np.array([0.0, -0.1, 0.05])
        first.drag_gizmo(tuple(target))
        until(lambda: np.linalg.norm(tool(app) - target) < 0.01, "the tool at the gizmo")
        until(
            lambda: all(
                np.linalg.norm(np.array(p.positions["/tool"]) - target) < 0.01
                for p in (first, second)
            ),
            "both tabs showing it",
        )
        # the watching tab takes control; the first one now watches, and is refused
        second.set_gui("take control", True)
        until(lambda: DRIVING in second.texts() and WATCHING in first.texts(), "the hand-over")
        first.set_gui("paused", True)
        until(lambda: "take control first" in app.panel.notice, "the refusal")
        assert not app.last_snapshot.status["paused"]
        second.drag_gizmo(tuple(start))
        until(lambda: np.linalg.norm(tool(app) - start) < 0.01, "the second tab driving")
        # the driving tab closes: control goes back to the one still open
        second.close()
        until(lambda: DRIVING in first.texts(), "control handed back")
        first.drag_gizmo(tuple(target))
        until(lambda: np.linalg.norm(tool(app) - target) < 0.01, "the first tab driving again")
    finally:
        first.close()
        second.close()


def test_the_object_gizmos_drag_a_ball_and_its_boundary(app):
    names = [o.name for o in app.scene.objects]
    i = names.index("red1")
    probe = tab(app, watch=("/objects/red1", "/object_gizmos/red1"))
    try:
        probe.set_gui("move objects", True)
        until(lambda: app.objects_shown, "the toggle")
        start = app.last_snapshot.objects[i, :3].copy()
        target = start + np.array([0.0, -0.05, 0.15])  # lifted off the table
        probe.drag_gizmo(tuple(target), name="/object_gizmos/red1")

        def there() -> bool:
            snap = app.last_snapshot
            return bool(
                np.linalg.norm(snap.objects[i, :3] - target) < 1e-3
                and np.linalg.norm(snap.boundaries[i, 0:3] - target) < 1e-3
            )

        until(there, "the ball and its boundary at the gizmo")
        # the page draws it there too
        until(
            lambda: np.linalg.norm(np.array(probe.positions["/objects/red1"]) - target) < 1e-3,
            "the page's ball at the gizmo",
        )
        time.sleep(0.5)  # held in the air while dragged: not falling
        assert np.linalg.norm(app.last_snapshot.objects[i, :3] - target) < 1e-3
        # toggled off, the ball is let go and falls back onto the table
        probe.set_gui("move objects", False)
        radius = app.scene.objects[i].radius
        until(lambda: abs(app.last_snapshot.objects[i, 2] - radius) < 2e-3, "the ball fallen")
    finally:
        probe.close()


def test_the_collision_spheres_ride_the_proxy_and_a_physical_barrier_is_marked(app):
    probe = tab(app, watch=("/collision", "/proxy"))
    try:
        time.sleep(0.5)
        assert probe.updates["/collision"] == 0  # hidden until asked for: not moved
        probe.set_gui("collision spheres", True)
        until(lambda: probe.updates["/collision"] >= 1, "the spheres drawn")
        probe.drag_gizmo((0.45, 0.0, -0.2))  # under the table
        until(lambda: "physical barrier acting" in " ".join(probe.texts()), "the marker")
        assert app.last_snapshot.vectors["p_proxy"][2] > 0.0  # the proxy stays above it

        def on_proxy() -> bool:  # the spheres ride the proxy down to the table
            proxy = app.last_snapshot.vectors["p_proxy"]
            return bool(np.linalg.norm(np.array(probe.positions["/collision"]) - proxy) < 5e-3)

        until(on_proxy, "the spheres on the proxy")
    finally:
        probe.close()


def gizmo_pixels(png: Path) -> int:
    """Pixels of the gizmos' blue (z) arrows in the 3-D view."""
    import matplotlib.image

    image = matplotlib.image.imread(png)[..., :3]
    view = image[:, : int(image.shape[1] * 0.75)]  # left of the panel
    return int(
        np.sum((view[..., 2] > 0.75) & (view[..., 0] < 0.35) & (view[..., 2] - view[..., 1] > 0.2))
    )


def settled_shot(browser: Browser, path: Path, ready: Callable[[Path], bool]) -> None:
    """Screenshots until `ready` (software WebGL on a busy machine is slow to draw)."""
    deadline = time.monotonic() + 120
    while True:
        path.write_bytes(browser.screenshot())
        if ready(path) or time.monotonic() > deadline:
            return
        time.sleep(2.0)


@pytest.mark.usefixtures("chromium")  # tests/conftest.py
def test_the_page_shows_a_gizmo_on_every_object(app):
    ARTIFACTS.mkdir(exist_ok=True)
    before, after = ARTIFACTS / "serve_objects_off.png", ARTIFACTS / "serve_moving.png"
    driver = tab(app)  # the first tab drives; the browser's tab watches
    browser = Browser(1500, 950)
    try:
        browser.goto(f"http://127.0.0.1:{app.server.get_port()}/")
        browser.wait_for(
            "document.querySelectorAll('canvas').length > 0 && "
            "document.body.innerText.includes('take control')"
        )
        settled_shot(browser, before, lambda p: drawn_fractions(p)[2] > 2000)
        gizmos_off = gizmo_pixels(before)
        driver.set_gui("move objects", True)
        until(lambda: app.objects_shown, "the toggle")
        i = [o.name for o in app.scene.objects].index("red1")
        target = app.last_snapshot.objects[i, :3] + np.array([0.0, -0.05, 0.15])
        driver.drag_gizmo(tuple(target), name="/object_gizmos/red1")
        until(
            lambda: np.linalg.norm(app.last_snapshot.objects[i, :3] - target) < 1e-3,
            "the ball lifted",
        )
        settled_shot(browser, after, lambda p: gizmo_pixels(p) > gizmos_off + 400)
        text = browser.evaluate("document.body.innerText")
    finally:
        browser.close()
        driver.close()
    assert "move objects" in text and "take control" in text
    # four more gizmos (one per ball) than the leader's alone (measured: ~100 -> ~1100)
    assert gizmo_pixels(after) > gizmos_off + 400
    assert drawn_fractions(after)[1] > 200  # the red balls are drawn
