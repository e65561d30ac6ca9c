"""`serve --foxglove`: the loop's topics live on Foxglove's WebSocket protocol (`docs/foxglove.md`).

The server runs in the loop process, created once by `run_engine` and kept across resets and
scene switches (the Foxglove SDK's own threads serve the clients, off the loop's core), on a
loopback port: the clients reach it through `sandbox.ui.relay`, which takes the protocol's
old subprotocol name as well as the SDK's:

- **Topics**, those of a recording (`sandbox.run.recording.recorder`), built by the same
  functions: `/leader` and `/loop` (JSON, with their JSON Schemas) every tick, `/tf` and
  `/scene` (`foxglove.FrameTransforms`, `foxglove.SceneUpdate`) every `SceneWriter.every`
  ticks (50 Hz). A topic no client subscribes to costs the tick nothing; log time is the
  wall clock at the tick. A new scene first deletes the old one's entities from `/scene`.
- **Parameters** `safety.FIELD`, the fields the page's panel changes (`PARAMETERS`): a set
  goes to the loop as the panel's change does, `("config", {field: value})` through
  `Engine.apply`, and every change (from the page too) is published to the clients.
- **`/gizmo`**, a channel a client advertises (JSON, `GIZMO_SCHEMA`): drives the leader as
  the page's gizmo does, through the `GizmoLeader`'s second mailbox.

The SDK calls the listener's callbacks on its own threads: they never touch the engine. They
put changes on a queue `run_engine` drains with the viewer's commands, read the
configuration the loop last published, and write the gizmo mailbox (latest value wins).
"""

from __future__ import annotations

import contextlib
import math
import queue
import sys
import threading
import time
from typing import TYPE_CHECKING, Any

import foxglove
import msgspec
import numpy as np
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.messages import SceneEntityDeletion, SceneEntityDeletionType, SceneUpdate, Timestamp
from foxglove.websocket import (
    Capability,
    Client,
    ClientChannel,
    Parameter,
    ParameterType,
    ServerListener,
    StatusLevel,
)

from sandbox.errors import SandboxError
from sandbox.mailbox import Mailbox
from sandbox.registry import METHODS
from sandbox.run.recording.foxglove import SCENE_TOPIC, TF_TOPIC, SceneWriter
from sandbox.run.recording.recorder import (
    LEADER_SCHEMA,
    LEADER_TOPIC,
    LOOP_SCHEMA,
    LOOP_TOPIC,
    leader_message,
    loop_message,
)
from sandbox.safety.config import INTENTION_FILTERS, SafetyConfig
from sandbox.ui.engine import GIZMO_VALUES
from sandbox.ui.panel import SLIDERS

if TYPE_CHECKING:
    from sandbox.run.tick import Tick
    from sandbox.ui.engine import Engine

SERVER_NAME = "IA-ACBF sandbox"
PREFIX = "safety."  # a parameter's name: PREFIX + the SafetyConfig field
#: The SafetyConfig fields the page's panel changes, as Foxglove parameters: (field, range)
#: with the panel slider's range, or None for a name (`method`, `intention_filter`).
PARAMETERS: dict[str, tuple[float, float] | None] = {
    "method": None,
    "intention_filter": None,
    **{field: (low, high) for field, _, low, high, _ in SLIDERS},
}
GIZMO_TOPIC = "/gizmo"
GIZMO_SCHEMA: dict[str, Any] = {
    "title": "sandbox.Gizmo",
    "type": "object",
    "properties": {
        "position": {
            "description": "where the gizmo goes, world frame [m]: [x, y, z] or {x, y, z}",
            "oneOf": [
                {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
                {
                    "type": "object",
                    "properties": {k: {"type": "number"} for k in "xyz"},
                    "required": ["x", "y", "z"],
                },
            ],
        },
        "gripper_closed": {"type": "boolean", "description": "left out: as it was"},
        "yaw": {
            "type": "number",
            "description": "the gripper's turn about z [rad]; left out: held",
        },
    },
    "required": ["position"],
}
GIZMO_MAX_BYTES = 4096  # a longer /gizmo message is not even parsed
GIZMO_REACH_M = 10.0  # a coordinate farther from the origin than this is refused [m]
NOTICE_EVERY_S = 1.0  # at most one line a second about ignored /gizmo messages


def parameter(field: str, value: Any) -> Parameter:
    """A `safety.FIELD` parameter; a number is always sent as a float."""
    if isinstance(value, str):
        return Parameter(PREFIX + field, value=value)
    return Parameter(PREFIX + field, value=float(value), type=ParameterType.Float64)


def parameters_of(config: SafetyConfig, names: list[str] | None = None) -> list[Parameter]:
    """The parameters of `config`, all or those named (unknown names left out)."""
    fields = list(PARAMETERS) if not names else [_field(n) for n in names]
    return [parameter(f, getattr(config, f)) for f in fields if f in PARAMETERS]


def _field(name: str) -> str:
    """The SafetyConfig field of a parameter's name; "" for a name not ours."""
    return name[len(PREFIX) :] if name.startswith(PREFIX) else ""


def checked_value(field: str, value: Any) -> Any:
    """A client's value for `field` as the panel would send it.

    Raises:
        SandboxError: Not of the field's type, or out of the panel's range.
    """
    bounds = PARAMETERS[field]
    if bounds is None:
        allowed = METHODS.names() if field == "method" else INTENTION_FILTERS
        if not isinstance(value, str) or value not in allowed:
            raise SandboxError(
                f"{PREFIX}{field} must be one of {', '.join(allowed)}, got {value!r}"
            )
        return value
    low, high = bounds
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SandboxError(f"{PREFIX}{field} must be a number, got {value!r}")
    if not (math.isfinite(value) and low <= value <= high):
        raise SandboxError(f"{PREFIX}{field} must be in [{low:g}, {high:g}], got {value!r}")
    return float(value)


def gizmo_values(data: bytes) -> np.ndarray:
    """The gizmo mailbox's values of a `/gizmo` message (`GIZMO_SCHEMA`): [x, y, z,
    gripper, yaw], nan for a gripper or a yaw left out (`GizmoLeader`: as it was).

    Raises:
        ValueError: Too long, not JSON, or not the schema (saying which).
    """
    if len(data) > GIZMO_MAX_BYTES:
        raise ValueError(f"longer than {GIZMO_MAX_BYTES} bytes")
    try:
        message = msgspec.json.decode(data)
    except msgspec.DecodeError as e:
        raise ValueError(f"not JSON ({e})") from None
    if not isinstance(message, dict):
        raise ValueError("not a JSON object")
    position = message.get("position")
    if isinstance(position, dict):
        position = [position.get(k) for k in "xyz"]
    if not isinstance(position, list) or len(position) != 3:
        raise ValueError("position must be [x, y, z] or {x, y, z}")
    point = [_finite(v) for v in position]
    if any(v is None or abs(v) > GIZMO_REACH_M for v in point):
        raise ValueError(f"position must be 3 numbers within {GIZMO_REACH_M:g} m of the origin")
    gripper = message.get("gripper_closed", False)
    if not isinstance(gripper, bool):
        raise ValueError("gripper_closed must be true or false")
    turn = _finite(message["yaw"]) if "yaw" in message else math.nan  # nan: left out
    if turn is None:
        raise ValueError("yaw must be a finite number [rad]")
    closed = float(gripper) if "gripper_closed" in message else math.nan
    return np.array([*point, closed, math.remainder(turn, math.tau)], dtype=float)


def _finite(value: Any) -> float | None:
    """A JSON number as a finite float; None for anything else (a bool, a huge integer)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


class _Listener(ServerListener):
    """The SDK's callbacks (its threads): parameters and the clients' `/gizmo` messages."""

    def __init__(self, live: LiveServer) -> None:
        self.live = live
        self._lock = threading.Lock()  # several clients' threads; one gizmo writer at a time
        self._gizmo_channels: set[tuple[int, int]] = set()  # (client id, channel id)
        self.gizmo_messages = 0  # /gizmo messages that drove the gizmo
        self.ignored = 0  # client messages ignored (garbage, other topics)
        self._said = -math.inf  # monotonic time of the last line about ignored ones

    def on_get_parameters(
        self, client: Client, param_names: list[str], request_id: str | None = None
    ) -> list[Parameter]:
        return parameters_of(self.live.config, param_names)

    def on_set_parameters(
        self, client: Client, parameters: list[Parameter], request_id: str | None = None
    ) -> list[Parameter]:
        """Each valid change goes to the loop; the answer is the values as they will be
        (an invalid one: the current value), all of them."""
        config = self.live.config
        for p in parameters:
            field = _field(p.name)
            if field not in PARAMETERS:
                continue
            try:
                value = checked_value(field, p.get_value())
                config = config.replace(**{field: value})
            except SandboxError as e:
                print(f"sandbox: setting not applied: {e}", file=sys.stderr, flush=True)
                continue
            self.live.commands.put(("config", {field: value}))
        return parameters_of(config)

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        if channel.topic == GIZMO_TOPIC and channel.encoding == "json":
            with self._lock:
                self._gizmo_channels.add((client.id, channel.id))

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        with self._lock:
            self._gizmo_channels.discard((client.id, client_channel_id))

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        with self._lock:
            if (client.id, client_channel_id) not in self._gizmo_channels:
                self._ignore(f"a message on a channel other than {GIZMO_TOPIC} (json)")
                return
            try:
                values = gizmo_values(data)
            except ValueError as e:
                self._ignore(f"a {GIZMO_TOPIC} message: {e}")
                return
            self.live.gizmo.write(values)
            self.gizmo_messages += 1

    def _ignore(self, what: str) -> None:
        """Count an ignored message; say so at most once every `NOTICE_EVERY_S`."""
        self.ignored += 1
        now = time.monotonic()
        if now - self._said < NOTICE_EVERY_S:
            return
        self._said = now
        line = f"ignored {what} ({self.ignored} ignored so far)"
        print(f"sandbox: foxglove: {line}", file=sys.stderr, flush=True)
        with contextlib.suppress(Exception):  # the server may be stopping
            self.live.server.publish_status(line, StatusLevel.Warning, id="gizmo")

    # the rest of the protocol: nothing to do
    def on_subscribe(self, client: Client, channel: Any) -> None:
        return None

    def on_unsubscribe(self, client: Client, channel: Any) -> None:
        return None

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        return None

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        return None


class LiveServer:
    """The Foxglove WebSocket server of `serve --foxglove` and its channels (loop process).

    Args:
        host: Interface to bind (`serve --host`).
        port: TCP port; 0: any free one (`port` says which).

    Raises:
        SandboxError: The port cannot be bound (in use, or a host that is not this machine's).
    """

    def __init__(self, host: str, port: int) -> None:
        self.context = ctx = foxglove.Context()
        self.leader_channel = foxglove.Channel(LEADER_TOPIC, schema=LEADER_SCHEMA, context=ctx)
        self.loop_channel = foxglove.Channel(LOOP_TOPIC, schema=LOOP_SCHEMA, context=ctx)
        self.tf_channel = FrameTransformsChannel(TF_TOPIC, context=ctx)
        self.scene_channel = SceneUpdateChannel(SCENE_TOPIC, context=ctx)
        self.commands: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.gizmo = Mailbox(GIZMO_VALUES)  # the GizmoLeader's second source
        self.config = SafetyConfig()  # what the loop runs, as it last published it
        self._published: SafetyConfig | None = None
        self.listener = _Listener(self)
        try:
            self.server = foxglove.start_server(
                name=SERVER_NAME,
                host=host,
                port=port,
                capabilities=[Capability.Parameters, Capability.ClientPublish],
                supported_encodings=["json"],
                server_listener=self.listener,
                context=ctx,
            )
        except (RuntimeError, OverflowError, ValueError) as e:  # a port beyond 65535: Overflow
            reason = str(e).removeprefix("FoxgloveError: ")
            raise SandboxError(f"serve --foxglove: cannot listen on {host}:{port}: {reason}") from e
        self.port = self.server.port
        self._closed = False

    def attach(self, engine: Engine) -> None:
        """Stream `engine`'s ticks (a new engine: after a reset or a scene switch)."""
        session = engine.session
        writer = SceneWriter(session.scene, session.safety, session.follower, session.world)
        engine.loop.listeners.append(LiveStream(self, writer))
        self.sync(engine)

    def drain(self) -> list[tuple[str, Any]]:
        """The clients' parameter changes waiting, as the viewer's commands."""
        items = []
        with contextlib.suppress(queue.Empty):
            while True:
                items.append(self.commands.get_nowait())
        return items

    def sync(self, engine: Engine, *, force: bool = False) -> None:
        """Publish the parameters when the loop's configuration changed (from the page, a
        client, a plugin's fall-back or a new scene), or with `force` (after a client's
        change, which the loop may have refused after the answer said it would apply)."""
        config = engine.safety.config
        if config is self._published and not force:
            return
        self.config = self._published = config
        with contextlib.suppress(Exception):  # a stopping server: nobody to tell
            self.server.publish_parameter_values(parameters_of(config))

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if not self._closed:
            self._closed = True
            self.server.stop()


class LiveStream:
    """A listener of one engine's loop: logs each tick on the server's channels (only those
    a client subscribes to)."""

    def __init__(self, live: LiveServer, writer: SceneWriter) -> None:
        self.live, self.writer = live, writer
        self.every = writer.every
        self._cleared = False  # the previous scene's entities deleted from /scene

    def __call__(self, tick: Tick) -> None:
        live = self.live
        now = time.time_ns()
        leader, state = live.leader_channel, live.loop_channel
        if leader.has_sinks():
            leader.log(msgspec.json.encode(leader_message(tick)), log_time=now)
        if state.has_sinks():
            state.log(msgspec.json.encode(loop_message(tick)), log_time=now)
        if tick.k % self.every:
            return
        tf, scene = live.tf_channel, live.scene_channel
        if not (tf.has_sinks() or scene.has_sinks()):
            return
        transforms, update = self.writer.messages(tick, now)
        if tf.has_sinks():
            tf.log(transforms, log_time=now)
        if scene.has_sinks():
            if not self._cleared:
                before = now - 1  # deletes what came before this scene's first update
                stamp = Timestamp(before // 1_000_000_000, before % 1_000_000_000)
                clear = SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)
                scene.log(SceneUpdate(deletions=[clear]), log_time=now)
                self._cleared = True
            scene.log(update, log_time=now)
