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
writes `/tf` (`foxglove.FrameTransforms`) and `/scene` (`foxglove.SceneUpdate`), the Foxglove
SDK's protobuf messages, so Foxglove's 3-D panel draws the run
(`sandbox.run.recording.foxglove`); the metadata then has `frames` (JSON list of the `/tf`
child frames). Recordings of format 1 carried the same two topics as JSON; they read alike.

**A crash loses at most `CHUNK_S`.** The writer completes a chunk every `CHUNK_S` of
recorded time and hands it to the OS (a background thread then asks the disk to keep it,
`os.fsync`), so a process killed by SIGKILL or the OOM killer leaves a file whose complete
chunks hold every tick but the last ones. Such a file has no summary: the readers here read
it from its start up to its last complete chunk and say once that it ended early, and
`repair` (`python -m sandbox repair FILE`) rewrites it whole.

`leader.kind: replay` plays the `/leader` topic back through the same loop (`ReplayLeader`);
`serve --replay` shows a recording as it was recorded (`sandbox.ui.replay`).
"""

from __future__ import annotations

import json
import math
import os
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np
from mcap import records
from mcap.exceptions import McapError
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from sandbox.errors import SandboxError
from sandbox.run.recording.foxglove import (
    SCENE_TOPIC,
    SCHEMAS,
    TF_TOPIC,
    ProtobufDecoder,
    SceneWriter,
)
from sandbox.run.tick import QUANTITIES, Tick, json_schema, json_value

if TYPE_CHECKING:
    from sandbox.scene import Scene

FORMAT_VERSION = "2"  # 1: the 3-D topics as JSON; 2: as the Foxglove SDK's protobuf
CHUNK_S = 0.5  # a chunk is completed every this much recorded time [s]
CHUNK_BYTES = 64 << 20  # and at this size, whatever the time (bounds the writer's memory)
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


def leader_message(tick: Tick) -> dict[str, Any]:
    """A tick's `/leader` message (`LEADER_SCHEMA`); also `serve --foxglove`'s live one."""
    sample = tick.sample
    return {
        "t": tick.t,
        "sample_t": sample.t,
        "position": _vec(sample.position),
        "gripper_closed": bool(sample.gripper_closed),
        "stale": bool(sample.stale),
        "yaw": None if sample.yaw is None else float(sample.yaw),
    }


def loop_message(tick: Tick) -> dict[str, Any]:
    """A tick's `/loop` message (`LOOP_SCHEMA`); also `serve --foxglove`'s live one."""
    return {q.name: json_value(q, q.value(tick)) for q in _RECORDED}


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
        self._writer = writer = Writer(self._file, chunk_size=CHUNK_BYTES)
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
        json_topics = [(LEADER_TOPIC, LEADER_SCHEMA), (LOOP_TOPIC, LOOP_SCHEMA)]
        channels = []
        for topic, schema in json_topics:
            schema_id = writer.register_schema(
                schema["title"], "jsonschema", json.dumps(schema).encode()
            )
            channels.append(writer.register_channel(topic, "json", schema_id))
        if scene_writer is not None:
            metadata["frames"] = json.dumps(scene_writer.frames)
            for topic in (TF_TOPIC, SCENE_TOPIC):
                sdk = SCHEMAS[topic]
                schema_id = writer.register_schema(sdk.name, sdk.encoding, sdk.data)
                channels.append(writer.register_channel(topic, sdk.encoding, schema_id))
        writer.add_metadata(METADATA, metadata)
        self._leader_channel, self._loop_channel = channels[:2]
        self._3d_channels = channels[2:]
        self._start_ns = time.time_ns()
        self._sequence = 0
        self._chunk_end = CHUNK_S
        self._syncer = _Syncer(self._file.fileno())
        self._closed = False

    def __call__(self, tick: Tick) -> None:
        """Write one tick: the leader's sample and the loop's state after the tick (and
        every `CHUNK_S` of recorded time, complete the chunk)."""
        t = tick.t
        log_time, now = self._start_ns + round(t * 1e9), time.time_ns()
        leader, state = leader_message(tick), loop_message(tick)
        for channel, message in ((self._leader_channel, leader), (self._loop_channel, state)):
            # msgspec: the same JSON as json.dumps in a third of the time
            self._writer.add_message(
                channel, log_time, msgspec.json.encode(message), now, self._sequence
            )
        self._sequence += 1
        scene_writer = self._scene_writer
        if scene_writer is not None and tick.k % scene_writer.every == 0:
            tf, update = scene_writer.messages(tick, log_time)
            frames = (tf.encode(), update.encode())
            for channel_3d, data in zip(self._3d_channels, frames, strict=True):
                self._writer.add_message(channel_3d, log_time, data, now, self._sequence)
                self._sequence += 1
        if t >= self._chunk_end:  # the chunk to the OS, then (another thread) to the disk
            self._writer.flush()
            self._syncer.request()
            self._chunk_end = t + CHUNK_S

    def close(self) -> None:
        """Write the summary and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._syncer.stop()
        self._file.close()


class _Syncer:
    """`os.fsync` of a file descriptor on request, on a thread of its own (the loop's thread
    never waits for the disk); requests made while one runs are merged into the next."""

    def __init__(self, fd: int) -> None:
        self._fd = fd
        self._wanted = threading.Event()
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="recording-fsync", daemon=True)
        self._thread.start()

    def request(self) -> None:
        self._wanted.set()

    def stop(self) -> None:
        self._stopping = True
        self._wanted.set()
        self._thread.join()

    def _run(self) -> None:
        while True:
            self._wanted.wait()
            self._wanted.clear()
            if self._stopping:
                return
            try:
                os.fsync(self._fd)
            except OSError:  # a file system without fsync: the OS keeps what it has
                return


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
    """The `sandbox.recording` metadata of a recording (its ticks are not read: the
    metadata is written before them).

    Raises:
        RecordingError: As `read_recording`.
    """
    metadata = None
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f).records:
                if isinstance(record, records.Metadata) and record.name == METADATA:
                    metadata = dict(record.metadata)
                    break
    except _UNREADABLE as e:
        raise RecordingError(f"{path}: not a readable MCAP recording ({e})") from e
    if metadata is None:
        raise RecordingError(f"{path}: not a sandbox recording (no {METADATA} metadata or ticks)")
    return metadata


#: What reading a file that is not an MCAP file, or one cut short, raises (struct.error:
#: shorter than MCAP's magic bytes).
_UNREADABLE = (OSError, ValueError, KeyError, McapError, msgspec.DecodeError, struct.error)


@dataclass
class McapContents:
    """Everything an MCAP file holds, read from its start (`read_mcap`).

    Attributes:
        schemas: By id.
        channels: By id.
        metadata: The metadata records, in file order.
        messages: (channel id, log time [ns], publish time [ns], sequence, data), in file order.
        cut: The file ended before its footer (a crash while recording): what is here is
            what its complete chunks held.
    """

    schemas: dict[int, records.Schema] = field(default_factory=dict)
    channels: dict[int, records.Channel] = field(default_factory=dict)
    metadata: list[records.Metadata] = field(default_factory=list)
    messages: list[tuple[int, int, int, int, bytes]] = field(default_factory=list)
    cut: bool = False


def read_mcap(
    path: str | Path, keep: Callable[[records.Channel], bool] = lambda channel: True
) -> McapContents:
    """Read an MCAP file as a stream from its start, the messages of the channels `keep`
    accepts; a file cut short (no footer: the writer was killed) is read up to its last
    complete record, and said so (`McapContents.cut`).

    Raises:
        RecordingError: Not an MCAP file (or not one up to its first records).
    """
    contents = McapContents()
    ended = False
    try:
        with open(path, "rb") as f:
            stream = StreamReader(f).records
            while True:
                try:
                    record = next(stream)
                except StopIteration:
                    break
                except _UNREADABLE as e:
                    if not contents.channels:  # not even its start: not a recording
                        raise RecordingError(f"{path}: not a readable MCAP recording ({e})") from e
                    break
                if isinstance(record, records.Message):
                    channel = contents.channels.get(record.channel_id)
                    if channel is not None and keep(channel):
                        contents.messages.append(
                            (
                                record.channel_id,
                                record.log_time,
                                record.publish_time,
                                record.sequence,
                                record.data,
                            )
                        )
                elif isinstance(record, records.Schema):
                    contents.schemas[record.id] = record
                elif isinstance(record, records.Channel):
                    contents.channels[record.id] = record
                elif isinstance(record, records.Metadata):
                    contents.metadata.append(record)
                elif isinstance(record, records.Footer):
                    ended = True
    except OSError as e:
        raise RecordingError(f"{path}: not a readable MCAP recording ({e})") from e
    contents.cut = not ended
    return contents


_WARNED: set[tuple[str, int, int]] = set()


def _say_cut(path: str | Path, end_s: float) -> None:
    """Say once per file (as it is now) that it ended early, on stderr."""
    stat = os.stat(path)
    key = (str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns)
    if key in _WARNED:
        return
    _WARNED.add(key)
    print(
        f"warning: {path} ended early, at t = {end_s:.2f} s (a crash while recording?): "
        f"read up to its last complete chunk; `python -m sandbox repair {path}` rewrites "
        "it whole",
        file=sys.stderr,
    )


def _decoders(contents: McapContents) -> dict[int, Callable[[bytes], Any]]:
    """A decoder per channel: JSON, or protobuf with the file's own schema."""
    decode = msgspec.json.decode  # a third of json.loads's time
    protobuf: dict[int, ProtobufDecoder] = {}
    decoders: dict[int, Callable[[bytes], Any]] = {}
    for channel in contents.channels.values():
        if channel.message_encoding == "protobuf":
            schema = contents.schemas[channel.schema_id]
            if schema.id not in protobuf:
                protobuf[schema.id] = ProtobufDecoder(schema.name, schema.data)
            decoders[channel.id] = protobuf[schema.id]
        else:
            decoders[channel.id] = decode
    return decoders


def _nan(values: list[float | None]) -> list[float]:
    return [math.nan if v is None else v for v in values]


def read_messages(
    path: str | Path, topics: list[str]
) -> tuple[dict[str, str], dict[str, list[dict[str, Any]]]]:
    """The metadata and the decoded messages of some topics of a recording, each topic's in
    time order. A file cut short is read up to its last complete chunk, and said so once.

    Raises:
        RecordingError: Not a readable MCAP file of this sandbox, or it has no ticks.
    """
    wanted = set(topics)
    contents = read_mcap(path, lambda channel: channel.topic in wanted)
    metadata = next((dict(m.metadata) for m in contents.metadata if m.name == METADATA), None)
    messages: dict[str, list[dict[str, Any]]] = {topic: [] for topic in topics}
    try:
        decoders = _decoders(contents)
        for channel_id, _, _, _, data in contents.messages:
            messages[contents.channels[channel_id].topic].append(decoders[channel_id](data))
    except _UNREADABLE as e:
        raise RecordingError(f"{path}: not a readable MCAP recording ({e})") from e
    ticks = [messages[t] for t in (LEADER_TOPIC, LOOP_TOPIC) if t in messages]
    if metadata is None or not all(ticks):
        raise RecordingError(f"{path}: not a sandbox recording (no {METADATA} metadata or ticks)")
    for topic in (LEADER_TOPIC, LOOP_TOPIC):  # a file another tool rewrote out of order
        if topic in messages:
            messages[topic].sort(key=lambda m: m["t"])  # stable
    if contents.cut:
        _say_cut(path, max(m[-1]["t"] for m in ticks))
    return metadata, messages


def repair(path: str | Path, out: str | Path | None = None) -> tuple[bool, float]:
    """Rewrite a recording whole: every record it holds (up to the last complete chunk of a
    file cut short), with its summary, into `out` (None: in its place, through a temporary
    file in the same folder; a whole file is then left as it is).

    Returns:
        Whether the file was cut short, and the recorded time it holds [s].

    Raises:
        RecordingError: Not a readable recording.
    """
    source = Path(path)
    contents = read_mcap(source)
    metadata = next((dict(m.metadata) for m in contents.metadata if m.name == METADATA), None)
    if metadata is None or not contents.messages:
        raise RecordingError(f"{path}: not a sandbox recording (no {METADATA} metadata or ticks)")
    first, last = (m[1] for m in (contents.messages[0], contents.messages[-1]))
    if out is None and not contents.cut:
        return False, (last - first) * 1e-9
    target = Path(out) if out is not None else source.with_name(source.name + ".repairing")
    with target.open("wb") as f:
        writer = Writer(f, chunk_size=CHUNK_BYTES)
        writer.start(profile="", library="ia-acbf-sandbox")
        schema_ids = {0: 0}  # the writer numbers them anew; 0: no schema
        for schema in contents.schemas.values():
            schema_ids[schema.id] = writer.register_schema(
                schema.name, schema.encoding, schema.data
            )
        ids = {}
        for channel in contents.channels.values():
            ids[channel.id] = writer.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids[channel.schema_id],
                dict(channel.metadata),
            )
        for record in contents.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        for channel_id, log_time, publish_time, sequence, data in contents.messages:
            writer.add_message(ids[channel_id], log_time, data, publish_time, sequence)
        writer.finish()
    if out is None:
        os.replace(target, source)
    return contents.cut, (last - first) * 1e-9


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
