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
        self.gui: dict[str, str] = {}  # label -> uuid of the panel's controls this tab has
        self.gui_props: dict[str, dict] = {}  # uuid -> the element's props, updates merged
        self._zstd = zstandard.ZstdDecompressor()
        self._closed = False
        self._thread = threading.Thread(target=self._receive, name="viewer-probe", daemon=True)
        self._thread.start()
        # A page reports its camera first; only then does the server count it as a tab
        # (its connect callbacks run: `sandbox.ui.tabs`).
        camera = {
            "type": "ViewerCameraMessage",
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [1.0, -0.7, 0.6],
            "fov": 1.0,
            "near": 0.01,
            "far": 100.0,
            "image_height": 600,
            "image_width": 800,
            "look_at": [0.4, 0.0, 0.2],
            "up_direction": [0.0, 0.0, 1.0],
        }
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
                self._gui(message)
                name = message.get("name")
                if name in self.watch and "position" in message:
                    self.positions[name] = tuple(message["position"])
                    self.updates[name] += 1
                    moved = True
            if moved:
                self.update_times.append(time.monotonic())

    def _gui(self, message: dict) -> None:
        kind, uuid = message.get("type", ""), message.get("uuid")
        if uuid is None or not kind.startswith("Gui"):
            return
        if kind == "GuiUpdateMessage":
            self.gui_props.setdefault(uuid, {}).update(message.get("updates", {}))
        elif kind == "GuiRemoveMessage":
            self.gui_props.pop(uuid, None)
        elif "props" in message:
            self.gui_props[uuid] = dict(message["props"])
            if "value" in message:
                self.gui_props[uuid]["value"] = message["value"]
            if "label" in message["props"]:
                self.gui[message["props"]["label"]] = uuid

    def texts(self) -> list[str]:
        """The markdown this tab shows."""
        return [p["_markdown"] for p in list(self.gui_props.values()) if "_markdown" in p]

    def set_gui(self, label: str, value: object) -> None:
        """Send what the page sends when the control `label` is changed (a button: True)."""
        message = {"type": "GuiUpdateMessage", "uuid": self.gui[label], "updates": {"value": value}}
        self.socket.send(msgspec.msgpack.encode(message))

    def drag_gizmo(
        self,
        position: tuple[float, float, float],
        name: str = "/gizmo",
        wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
    ) -> None:
        """Send what the page sends while its transform gizmo is dragged (and turned)."""
        message = {
            "type": "TransformControlsUpdateMessage",
            "name": name,
            "wxyz": [float(v) for v in wxyz],
            "position": [float(v) for v in position],
            "owner": "",
        }
        self.socket.send(msgspec.msgpack.encode(message))

    def close(self) -> None:
        self._closed = True
        self.socket.close()
        self._thread.join(timeout=2.0)
