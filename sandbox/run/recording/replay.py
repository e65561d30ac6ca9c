"""Replay leader: a recording's leader samples played back through the loop.

Tick k of the replay gets the sample recorded at tick k (the last recorded tick at or before
its time, zero-order hold; the last one after the recording ends), stale flags included, so
the loop does what it did when recording and the follower retraces the recorded path.
"""

from __future__ import annotations

import bisect
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sandbox.errors import SceneError
from sandbox.leader.base import Leader, LeaderSample
from sandbox.leader.kinds import LeaderKind
from sandbox.run.recording.recorder import Recording, read_recording, recording_start
from sandbox.scene import Scene
from sandbox.scene.keys import Text, key
from sandbox.scene.model import LeaderSpec

TIME_TOLERANCE = 1e-9  # [s] a tick time this close to a recorded one is that tick


@dataclass(frozen=True, kw_only=True)
class ReplayLeaderSpec(LeaderSpec):
    """The leader samples of a recording (`run --record`), played back."""

    kind: str = field(default="replay", init=False)
    file: str = key(Text(), doc="The recording (MCAP), relative to the scene file")

    def relative_to(self, folder: Path, source: str) -> ReplayLeaderSpec:
        """The recording's path made relative to the scene file's folder; it must exist.

        Raises:
            SceneError: No such file, naming `leader.file`.
        """
        file = Path(self.file)
        if not file.is_absolute():
            file = folder / file
        if not file.is_file():
            raise SceneError(source, "leader.file", f"no such file: {file}")
        return dataclasses.replace(self, file=str(file))


class ReplayLeader:
    """Plays back the `/leader` topic of a recording (`leader.kind: replay`).

    Args:
        path: The recording (`run --record` or `serve --record`).

    Raises:
        RecordingError: The file is not a readable recording.
    """

    def __init__(self, path: str | Path) -> None:
        self.recording: Recording = read_recording(path)
        self._t = self.recording.t.tolist()

    @property
    def start(self) -> np.ndarray:
        """(3,) where the recorded run started [m]."""
        return self.recording.start

    def sample(self, t: float) -> LeaderSample:
        rec = self.recording
        i = max(bisect.bisect_right(self._t, t + TIME_TOLERANCE) - 1, 0)
        sample_t, yaw = float(rec.sample_t[i]), float(rec.yaw[i])
        return LeaderSample(
            position=rec.position[i].copy(),
            gripper_closed=bool(rec.gripper_closed[i]),
            stale=bool(rec.stale[i]),
            t=None if np.isnan(sample_t) else sample_t,
            yaw=None if np.isnan(yaw) else yaw,
        )


def _replay(scene: Scene, start: np.ndarray) -> Leader:
    spec = scene.leader
    assert isinstance(spec, ReplayLeaderSpec)
    return ReplayLeader(spec.file)


def _recorded_start(scene: Scene) -> np.ndarray:
    spec = scene.leader
    assert isinstance(spec, ReplayLeaderSpec)
    return recording_start(spec.file)


#: The `replay` leader kind (`sandbox.leader.kinds.LEADERS` loads it from here).
KINDS = (LeaderKind("replay", ReplayLeaderSpec, _replay, start=_recorded_start),)
