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


class _Client:
    """A websocket client whose thread hands every message it receives to `_handle`."""

    def __init__(self, url: str, subprotocols: list[Subprotocol], name: str) -> None:
        self.socket = connect(url, subprotocols=subprotocols, max_size=None, open_timeout=30)
        self._closed = False
        self._thread = threading.Thread(target=self._receive, name=name, daemon=True)

    def _receive(self) -> None:
        while not self._closed:
            try:
                raw = self.socket.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:  # closed by either side
                return
            self._handle(raw)

    def _handle(self, raw: str | bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self._closed = True
        self.socket.close()
        self._thread.join(timeout=2.0)


class ViewerProbe(_Client):
    """Connect to a sandbox page's websocket and watch it.

    Args:
        url: e.g. `ws://127.0.0.1:8080`.
        watch: Scene node names whose position updates are recorded (e.g. `/tool`).
    """

    def __init__(self, url: str, watch: tuple[str, ...] = ("/tool",)) -> None:
        super().__init__(url, [Subprotocol(f"viser-v{viser.__version__}")], "viewer-probe")
        self.watch = watch
        self.positions: dict[str, tuple[float, float, float]] = {}
        self.updates: Counter[str] = Counter()  # position updates per watched node
        self.update_times: list[float] = []  # arrival of windows that moved a watched node
        self.windows = 0
        self.gui: dict[str, str] = {}  # label -> uuid of the panel's controls this tab has
        self.gui_props: dict[str, dict] = {}  # uuid -> the element's props, updates merged
        self._zstd = zstandard.ZstdDecompressor()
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

    def _handle(self, raw: str | bytes) -> None:
        if not isinstance(raw, bytes) or len(raw) < 16:
            return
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


#: What a current Foxglove client offers in the handshake: the protocol's new name and its
#: old one (the same protocol, renamed; `sandbox.ui.relay`).
FOXGLOVE_SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


class FoxgloveProbe(_Client):
    """A client of `serve --foxglove` speaking Foxglove's WebSocket protocol, as the Foxglove
    app does: what it was advertised, the messages of what it subscribed to, the parameter
    values and statuses it was sent, and the channel it may advertise and publish on.

    Used by `bench serve --foxglove` and the tests.

    Args:
        url: e.g. `ws://127.0.0.1:8765`.
        subscribe_all: Subscribe to every channel as it is advertised (subscription id =
            the order of advertising, from 1).
        subprotocols: The names it offers in the handshake.
    """

    def __init__(
        self,
        url: str,
        *,
        subscribe_all: bool = False,
        subprotocols: tuple[str, ...] = FOXGLOVE_SUBPROTOCOLS,
    ) -> None:
        super().__init__(url, [Subprotocol(p) for p in subprotocols], "foxglove-probe")
        self.subscribe_all = subscribe_all
        self.channels: dict[str, dict] = {}  # advertised, by topic
        self.topics: dict[int, str] = {}  # subscription id -> topic
        self.received: dict[int, list[tuple[float, bytes]]] = {}  # (monotonic time, payload)
        self.parameter_values: list[dict] = []
        self.statuses: list[dict] = []
        self._thread.start()

    def counts(self) -> dict[str, int]:
        """Messages received so far, by topic."""
        return {self.topics[i]: len(m) for i, m in list(self.received.items())}

    def _handle(self, raw: str | bytes) -> None:
        if isinstance(raw, bytes):
            if raw[:1] == b"\x01":  # messageData: opcode, u32 subscription, u64, payload
                i = int.from_bytes(raw[1:5], "little")
                self.received.setdefault(i, []).append((time.monotonic(), raw[13:]))
            return
        message = msgspec.json.decode(raw)
        op = message.get("op")
        if op == "advertise":
            for channel in message["channels"]:
                self.channels[channel["topic"]] = channel
                if self.subscribe_all:
                    self.subscribe(channel["topic"], len(self.topics) + 1)
        elif op == "parameterValues":
            self.parameter_values.append(message)
        elif op == "status":
            self.statuses.append(message)

    def send(self, message: dict) -> None:
        self.socket.send(msgspec.json.encode(message).decode())

    def subscribe(self, topic: str, subscription: int) -> None:
        self.topics[subscription] = topic
        self.received.setdefault(subscription, [])
        channel = self.channels[topic]["id"]
        self.send(
            {"op": "subscribe", "subscriptions": [{"id": subscription, "channelId": channel}]}
        )

    def request(self, op: str, request_id: str, timeout: float = 30.0, **fields) -> dict:
        """A parameter request (`getParameters`, `setParameters`); its parameterValues
        answer as {name: value}.

        Raises:
            TimeoutError: No answer within `timeout` [s].
        """
        self.send({"op": op, "id": request_id, **fields})
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            answer = next((m for m in self.parameter_values if m.get("id") == request_id), None)
            if answer is not None:
                return {p["name"]: p.get("value") for p in answer["parameters"]}
            time.sleep(0.02)
        raise TimeoutError(f"no answer to {op} {request_id}")

    def advertise(self, channel: int, topic: str, schema: dict) -> None:
        """Advertise a JSON channel of this client's, to publish on."""
        spec = {
            "id": channel,
            "topic": topic,
            "encoding": "json",
            "schemaName": schema["title"],
            "schema": msgspec.json.encode(schema).decode(),
            "schemaEncoding": "jsonschema",
        }
        self.send({"op": "advertise", "channels": [spec]})

    def publish(self, channel: int, data: bytes) -> None:
        self.socket.send(b"\x01" + channel.to_bytes(4, "little") + data)
