"""A headless viser client: what a browser tab receives, and the gizmo drags it sends.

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
        self._zstd = zstandard.ZstdDecompressor()
        self._closed = False
        self._thread = threading.Thread(target=self._receive, name="viewer-probe", daemon=True)
        self._thread.start()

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

    def close(self) -> None:
        self._closed = True
        self.socket.close()
        self._thread.join(timeout=2.0)
