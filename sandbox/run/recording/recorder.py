"""Recordings of runs: every tick's leader sample and loop state in an MCAP file.

MCAP (https://mcap.dev) is the open container format of Foxglove and ROS 2 (`ros2 bag`
reads and writes it); its messages here are JSON with a JSON Schema each, so Foxglove opens
a recording as it is (plot `/loop.p_proxy[0]`, ...), `mcap cat --json` prints it, and the
`mcap` Python package reads it without this project.

Topics, one message of each per tick, log time = recording start + tick time:

- `/leader` (`sandbox.LeaderSample`): what the leader gave the loop this tick: `t` (tick
  time [s]), `sample_t` (when the source produced it [s] or null), `position` (world [m];
  a non-finite value is written as null), `gripper_closed`, `stale`, `yaw` (the gripper's
  yaw [rad] or null; recordings without it read as null).
- `/loop` (`sandbox.LoopState`): the tick's recorded quantities (`sandbox.run.tick.QUANTITIES`
  with `recorded`): `t`, `p_reference` (the reference used, held while stale), `p_proxy`,
  `v_proxy`, `p_follower`, `u_nominal`, `u_safe`, per boundary `h_tilde`, `confidence`,
  `delta_h`, `interaction`, `e2` (in the order of the metadata's `boundaries`), the events
  `e1`, `e3`, `e4`, `qp_ok`, `solve_path`, `gripper_closed`, `stale`, `rejected`,
  `f_feedback`.

Metadata `sandbox.recording`: `format_version`, `scene`, `scene_file`, `robot`, `rate_hz`,
`start` (the run's start point, JSON) and `boundaries` (JSON list of names).

With the live session at hand (`Session.from_scene(record=...)`), 50 times a second it also
writes `/tf` (`foxglove.FrameTransforms`) and `/scene` (`foxglove.SceneUpdate`), Foxglove's
well-known schemas, so Foxglove's 3-D panel draws the run (`sandbox.run.recording.foxglove`); the metadata
then has `frames` (JSON list of the `/tf` child frames).

`leader.kind: replay` plays the `/leader` topic back through the same loop (`ReplayLeader`);
`serve --replay` shows a recording as it was recorded (`sandbox.ui.replay`).
"""

from __future__ import annotations

import json
import math
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.writer import Writer

from sandbox.errors import SandboxError
from sandbox.run.recording.foxglove import (
    FRAME_TRANSFORMS_SCHEMA,
    SCENE_TOPIC,
    SCENE_UPDATE_SCHEMA,
    TF_TOPIC,
    SceneWriter,
)
from sandbox.run.tick import QUANTITIES, Tick, json_schema, json_value

if TYPE_CHECKING:
    from sandbox.scene import Scene

FORMAT_VERSION = "1"
METADATA = "sandbox.recording"  # the metadata record's name: the format's, whatever the module
LEADER_TOPIC, LOOP_TOPIC = "/leader", "/loop"

_VEC3 = {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 3, "maxItems": 3}
_RECORDED = tuple(q for q in QUANTITIES if q.recorded)
LEADER_SCHEMA: dict[str, Any] = {
    "title": "sandbox.LeaderSample",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "tick time [s]"},
        "sample_t": {"type": ["number", "null"], "description": "when the source produced it [s]"},
        "position": {**_VEC3, "description": "world reference [m]; null: not finite"},
        "gripper_closed": {"type": "boolean"},
        "stale": {"type": "boolean"},
        "yaw": {"type": ["number", "null"], "description": "gripper yaw [rad]; null: none given"},
    },
}
LOOP_SCHEMA: dict[str, Any] = {
    "title": "sandbox.LoopState",
    "type": "object",
    "properties": {q.name: json_schema(q) for q in _RECORDED},
}


class RecordingError(SandboxError):
    """A recording that cannot be written or read."""


def _vec(values) -> list[float | None]:
    return [v if math.isfinite(v) else None for v in map(float, values)]


class Recorder:
    """Writes one run to an MCAP file: a listener of the control loop
    (`ControlLoop(listeners=[recorder])`), closed when the run ends.

    Args:
        path: The file to write (replaced if it exists).
        scene: The scene that runs.
        start: (3,) the run's start point [m].
        boundaries: Boundary names, in the safety layer's order.
        scene_writer: Writes the 3-D topics from the live session; None: only `/leader`
            and `/loop`.

    Raises:
        RecordingError: The file cannot be created.
    """

    def __init__(
        self,
        path: str | Path,
        scene: Scene,
        start: np.ndarray,
        boundaries: tuple[str, ...],
        scene_writer: SceneWriter | None = None,
    ) -> None:
        self.path = Path(path)
        try:
            self._file = self.path.open("wb")
        except OSError as e:
            raise RecordingError(f"--record {path}: cannot write it ({e.strerror or e})") from e
        self._writer = writer = Writer(self._file)
        writer.start(profile="", library="ia-acbf-sandbox")
        self._scene_writer = scene_writer
        metadata = {
            "format_version": FORMAT_VERSION,
            "scene": scene.name,
            "scene_file": scene.source,
            "robot": scene.robot,
            "rate_hz": repr(scene.rate_hz),
            "start": json.dumps([float(v) for v in start]),
            "boundaries": json.dumps(boundaries),
        }
        topics = [(LEADER_TOPIC, LEADER_SCHEMA), (LOOP_TOPIC, LOOP_SCHEMA)]
        if scene_writer is not None:
            metadata["frames"] = json.dumps(scene_writer.frames)
            topics += [(TF_TOPIC, FRAME_TRANSFORMS_SCHEMA), (SCENE_TOPIC, SCENE_UPDATE_SCHEMA)]
        writer.add_metadata(METADATA, metadata)
        channels = []
        for topic, schema in topics:
            schema_id = writer.register_schema(
                schema["title"], "jsonschema", json.dumps(schema).encode()
            )
            channels.append(writer.register_channel(topic, "json", schema_id))
        self._leader_channel, self._loop_channel = channels[:2]
        self._3d_channels = channels[2:]
        self._start_ns = time.time_ns()
        self._sequence = 0
        self._closed = False

    def __call__(self, tick: Tick) -> None:
        """Write one tick: the leader's sample and the loop's state after the tick."""
        t, sample = tick.t, tick.sample
        log_time, now = self._start_ns + round(t * 1e9), time.time_ns()
        leader = {
            "t": t,
            "sample_t": sample.t,
            "position": _vec(sample.position),
            "gripper_closed": bool(sample.gripper_closed),
            "stale": bool(sample.stale),
            "yaw": None if sample.yaw is None else float(sample.yaw),
        }
        state = {q.name: json_value(q, q.value(tick)) for q in _RECORDED}
        for channel, message in ((self._leader_channel, leader), (self._loop_channel, state)):
            # msgspec: the same JSON as json.dumps in a third of the time
            self._writer.add_message(
                channel, log_time, msgspec.json.encode(message), now, self._sequence
            )
        self._sequence += 1
        scene_writer = self._scene_writer
        if scene_writer is not None and tick.k % scene_writer.every == 0:
            stamp = {"sec": log_time // 1_000_000_000, "nsec": log_time % 1_000_000_000}
            for channel, data in zip(
                self._3d_channels, scene_writer.messages(tick, stamp), strict=True
            ):
                self._writer.add_message(channel, log_time, data, now, self._sequence)
                self._sequence += 1

    def close(self) -> None:
        """Write the summary and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._file.close()


@dataclass(frozen=True)
class Recording:
    """A recording read back. Arrays have one row per recorded tick."""

    metadata: dict[str, str]
    t: np.ndarray  # (k,) tick times [s]
    sample_t: np.ndarray  # (k,) [s], nan where unknown
    position: np.ndarray  # (k, 3) leader positions [m], nan where not finite
    gripper_closed: np.ndarray  # (k,) bool
    stale: np.ndarray  # (k,) bool
    yaw: (
        np.ndarray
    )  # (k,) the leader's yaw [rad], nan where it gave none (or before it was recorded)
    p_follower: np.ndarray  # (k, 3) [m]
    p_proxy: np.ndarray  # (k, 3) [m]

    @property
    def start(self) -> np.ndarray:
        """(3,) where the recorded run started [m]."""
        return _start(self.metadata)


def _start(metadata: dict[str, str]) -> np.ndarray:
    return np.array(json.loads(metadata["start"]), dtype=float)


def recording_start(path: str | Path) -> np.ndarray:
    """(3,) where the recorded run started [m], from the file's metadata alone (its ticks
    are not read: this is what a run needs before its `ReplayLeader` loads them).

    Raises:
        RecordingError: As `read_recording`.
    """
    return _start(read_metadata(path))


def read_metadata(path: str | Path) -> dict[str, str]:
    """The `sandbox.recording` metadata of a recording (its ticks are not read).

    Raises:
        RecordingError: As `read_recording`.
    """
    try:
        with open(path, "rb") as f:
            metadata = _metadata(make_reader(f))
    except _UNREADABLE as e:
        raise RecordingError(f"{path}: not a readable MCAP recording ({e})") from e
    if metadata is None:
        raise RecordingError(f"{path}: not a sandbox recording (no {METADATA} metadata or ticks)")
    return metadata


#: What reading a file that is not a whole MCAP file raises (struct.error: shorter than
#: MCAP's magic bytes).
_UNREADABLE = (OSError, ValueError, KeyError, McapError, msgspec.DecodeError, struct.error)


def _metadata(reader: McapReader) -> dict[str, str] | None:
    """The sandbox's metadata record of an open MCAP reader, None without one."""
    return next((dict(m.metadata) for m in reader.iter_metadata() if m.name == METADATA), None)


def _nan(values: list[float | None]) -> list[float]:
    return [math.nan if v is None else v for v in values]


def read_messages(
    path: str | Path, topics: list[str]
) -> tuple[dict[str, str], dict[str, list[dict[str, Any]]]]:
    """The metadata and the decoded messages of some topics of a recording, each topic's in
    time order.

    Raises:
        RecordingError: Not a readable MCAP file of this sandbox, or it has no ticks.
    """
    messages: dict[str, list[dict[str, Any]]] = {topic: [] for topic in topics}
    decode = msgspec.json.decode  # a third of json.loads's time
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            metadata = _metadata(reader)
            # in file order: the recorder writes the ticks in time order, and mcap's merge by
            # log time costs a fifth of the read (4.9 s against 3.9 s for 2 minutes)
            for _, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
                messages[channel.topic].append(decode(message.data))
    except _UNREADABLE as e:
        raise RecordingError(f"{path}: not a readable MCAP recording ({e})") from e
    ticks = [messages[t] for t in (LEADER_TOPIC, LOOP_TOPIC) if t in messages]
    if metadata is None or not all(ticks):
        raise RecordingError(f"{path}: not a sandbox recording (no {METADATA} metadata or ticks)")
    for topic in (LEADER_TOPIC, LOOP_TOPIC):  # a file another tool rewrote out of order
        if topic in messages:
            messages[topic].sort(key=lambda m: m["t"])  # stable
    return metadata, messages


def read_recording(path: str | Path) -> Recording:
    """Read a recording written by `Recorder`.

    Raises:
        RecordingError: Not a readable MCAP file of this sandbox, or it has no ticks.
    """
    metadata, messages = read_messages(path, [LEADER_TOPIC, LOOP_TOPIC])
    leader, loop = messages[LEADER_TOPIC], messages[LOOP_TOPIC]
    if len(leader) != len(loop):
        raise RecordingError(f"{path}: not a sandbox recording (no {METADATA} metadata or ticks)")
    return Recording(
        metadata=metadata,
        t=np.array([m["t"] for m in leader]),
        sample_t=np.array([math.nan if m["sample_t"] is None else m["sample_t"] for m in leader]),
        position=np.array([_nan(m["position"]) for m in leader]).reshape(-1, 3),
        gripper_closed=np.array([m["gripper_closed"] for m in leader], dtype=bool),
        stale=np.array([m["stale"] for m in leader], dtype=bool),
        yaw=np.array([math.nan if m.get("yaw") is None else m["yaw"] for m in leader]),
        p_follower=np.array([_nan(m["p_follower"]) for m in loop]).reshape(-1, 3),
        p_proxy=np.array([_nan(m["p_proxy"]) for m in loop]).reshape(-1, 3),
    )
