"""Replay leader: a recording's leader samples played back through the loop.

Tick k of the replay gets the sample recorded at tick k (the last recorded tick at or before
its time, zero-order hold; the last one after the recording ends), stale flags included, so
the loop does what it did when recording and the follower retraces the recorded path.
"""

from __future__ import annotations

import bisect
from pathlib import Path

import numpy as np

from sandbox.leader.base import LeaderSample
from sandbox.run.recording.recorder import Recording, read_recording

TIME_TOLERANCE = 1e-9  # [s] a tick time this close to a recorded one is that tick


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
        sample_t = float(rec.sample_t[i])
        return LeaderSample(
            position=rec.position[i].copy(),
            gripper_closed=bool(rec.gripper_closed[i]),
            stale=bool(rec.stale[i]),
            t=None if np.isnan(sample_t) else sample_t,
        )
