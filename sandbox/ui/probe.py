"""A headless viser client: what a browser tab receives, and the gizmo drags and control
changes it sends.

Used by `bench serve` and the tests: it speaks viser's own websocket protocol (the page's
subprotocol, zstd-compressed msgpack windows in, msgpack messages out), so the server cannot
tell it from a browser tab.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Any

import msgspec
import viser
import zstandard
from websockets.sync.client import connect
from websockets.typing import Subprotocol


class ViewerProbe:
    """Connect to a sandbox page's websocket and watch it.

    Args:
        url: e.g. `ws://127.0.0.1:8080`.
        watch: Scene node names whose position updates are recorded (e.g. `/tool`).
    """

    def __init__(self, url: str, watch: tuple[str, ...] = ("/tool",)) -> None:
        subprotocol = Subprotocol(f"viser-v{viser.__version__}")
        self.socket = connect(url, subprotocols=[subprotocol], max_size=None, open_timeout=30)
        self.watch = watch
        self.positions: dict[str, tuple[float, float, float]] = {}
        self.updates: Counter[str] = Counter()  # position updates per watched node
        self.update_times: list[float] = []  # arrival of windows that moved a watched node
        self.windows = 0
        self.gui: dict[str, str] = {}  # uuid of each GUI element, by label
        self.gui_values: dict[str, Any] = {}  # latest value of each GUI element, by uuid
        self._zstd = zstandard.ZstdDecompressor()
        self._closed = False
        self._thread = threading.Thread(target=self._receive, name="viewer-probe", daemon=True)
        self._thread.start()
        # a page reports its camera at once; viser counts a client as connected (and runs
        # its GUI callbacks) from that message on
        camera = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
                  "position": [1.05, -0.7, 0.62], "fov": 1.3, "near": 0.01, "far": 1000.0,
                  "image_height": 720, "image_width": 1280, "look_at": [0.42, 0.0, 0.18],
                  "up_direction": [0.0, 0.0, 1.0]}  # fmt: skip
        self.socket.send(msgspec.msgpack.encode(camera))

    def _receive(self) -> None:
        while not self._closed:
            try:
                raw = self.socket.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:  # closed by either side
                return
            if not isinstance(raw, bytes) or len(raw) < 16:
                continue
            size = int.from_bytes(raw[0:8], "little")
            compressed = int.from_bytes(raw[8:16], "little")
            inner = self._zstd.decompress(raw[16 : 16 + compressed], max_output_size=size)
            window = msgspec.msgpack.decode(inner)
            self.windows += 1
            moved = False
            for message in window.get("messages", ()):
                uuid = message.get("uuid")
                if uuid is not None and "label" in message.get("props", {}):
                    self.gui[message["props"]["label"]] = uuid
                    self.gui_values[uuid] = message.get("value")
                elif uuid is not None and "value" in message.get("updates", {}):
                    self.gui_values[uuid] = message["updates"]["value"]
                name = message.get("name")
                if name in self.watch and "position" in message:
                    self.positions[name] = tuple(message["position"])
                    self.updates[name] += 1
                    moved = True
            if moved:
                self.update_times.append(time.monotonic())

    def drag_gizmo(self, position: tuple[float, float, float], name: str = "/gizmo") -> None:
        """Send what the page sends while its transform gizmo is dragged."""
        message = {"type": "TransformControlsUpdateMessage", "name": name,
                   "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [float(v) for v in position],
                   "owner": ""}  # fmt: skip
        self.socket.send(msgspec.msgpack.encode(message))

    def set_gui(self, label: str, value: Any) -> None:
        """Send what the page sends when the user changes a control (a slider moved, a
        button of a group clicked, a dropdown entry picked)."""
        message = {"type": "GuiUpdateMessage", "uuid": self.gui[label], "updates": {"value": value}}
        self.socket.send(msgspec.msgpack.encode(message))

    def close(self) -> None:
        self._closed = True
        self.socket.close()
        self._thread.join(timeout=2.0)
