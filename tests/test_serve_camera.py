"""The camera in the page: annotated frames from the perception process, shown in the panel."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from test_serve import ARTIFACTS, Served, free_port

from sandbox.paths import DEFAULT_SCENE
from sandbox.perception import Perception, read_poses
from sandbox.perception.pipeline import annotated, pack_image, unpack_image
from sandbox.run.session import Session
from sandbox.scene import load_scene
from sandbox.ui.chromium import Browser, chromium_path
from sandbox.ui.probe import ViewerProbe


def yellow(image: np.ndarray) -> np.ndarray:
    """(h, w) where the detections are drawn (yellow, anti-aliased)."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return (r > 200) & (g > 200) & (b < 90)


def test_the_annotated_frame_circles_every_detection_and_survives_the_mailbox():
    scene = load_scene(DEFAULT_SCENE)
    with Session.from_scene(scene) as session:
        robot = session.follower.body
        world = session.world
        assert robot is not None and world is not None
        with Perception.from_scene(scene, robot=robot) as perception:
            perception.step(read_poses(world, robot, t=0.0))
            image = annotated(perception)
            detections = perception.detections
    assert len(detections) == 4  # the four balls
    drawn = yellow(image)
    for d in detections:  # a yellow ring around each blob's centroid, none at its middle
        x, y = (int(round(v)) for v in d.pixel)
        r = max(int(round(np.sqrt(d.pixels / np.pi))), 3) + 2
        ring = drawn[max(y - r - 1, 0) : y + r + 2, max(x - r - 1, 0) : x + r + 2]
        assert ring.sum() >= 2 * np.pi * r * 0.5
        assert not drawn[y, x]
    packed = pack_image(image)
    np.testing.assert_array_equal(unpack_image(packed), image)
    small = unpack_image(pack_image(image, capacity=2 + image.size // 8 // 3))  # halved
    assert small.shape == (image.shape[0] // 2, image.shape[1] // 2, 3)


#: JavaScript: the panel's camera image as [width, height, yellow pixels, its URL], or null
#: (each new frame gets a URL of its own).
IMAGE_STATE = """(() => {
  const img = [...document.querySelectorAll('img')].find(i => i.naturalWidth >= 200);
  if (!img) return null;
  const c = document.createElement('canvas');
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext('2d'); g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  let yellow = 0;
  for (let i = 0; i < d.length; i += 4)
    if (d[i] > 170 && d[i + 1] > 170 && d[i + 2] < 130) yellow++;  // JPEG-blurred yellow
  return [img.naturalWidth, img.naturalHeight, yellow, img.src];
})()"""


def test_serve_with_the_camera_shows_its_detections_in_the_page():
    if chromium_path() is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install Debian's chromium for the browser test")
        pytest.skip("no chromium on this machine (apt-get install chromium)")
    server = Served(free_port(), "--set", "perception.source=camera")
    ARTIFACTS.mkdir(exist_ok=True)
    hand = ViewerProbe(f"ws://127.0.0.1:{server.port}")  # the first tab: it drives the arm
    browser = Browser(1500, 950)
    try:
        browser.goto(f"http://127.0.0.1:{server.port}/")
        browser.wait_for(
            "document.body.innerText.includes('detections') && "
            "document.body.innerText.includes('perception camera')"
        )
        deadline = time.monotonic() + 120
        states = []
        while time.monotonic() < deadline:  # new frames keep coming, each with its circles
            swing = 0.1 if int(time.monotonic()) % 2 else -0.1  # the arm moves in the image
            hand.drag_gizmo((0.45, swing, 0.25))
            state = browser.evaluate(IMAGE_STATE)
            if state and (not states or state[3] != states[-1][3]):
                states.append(state)
            if len(states) >= 4 and all(s[2] > 100 for s in states[-3:]):
                break
            time.sleep(0.3)
        (ARTIFACTS / "serve_camera.png").write_bytes(browser.screenshot())
        text = browser.evaluate("document.body.innerText")
    finally:
        browser.close()
        hand.close()
        server.stop()
    scene = load_scene(DEFAULT_SCENE, ["perception.source=camera"])
    camera = scene.perception.camera
    assert states, "no camera image in the page"
    assert states[-1][:2] == [camera.width, camera.height]
    assert len(states) >= 4, f"the image did not keep changing: {states}"
    assert all(s[2] > 100 for s in states[-3:]), f"no detections drawn: {states}"
    assert "tracked" in text
