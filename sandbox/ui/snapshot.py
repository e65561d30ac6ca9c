"""What the loop publishes to the viewer, about 30 times a second, as one float vector."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sandbox.follower.panda import LINKS  # the poses drawn: the Panda's base and 12 links

STATUS_FIELDS = (
    "generation",  # scene generation: bumped on every (re)load so stale layouts are ignored
    "t",  # simulated time [s]
    "loop_hz",  # achieved tick rate over the last second [Hz]
    "late_ticks",  # ticks that started more than one period after their deadline
    "ticks",  # ticks since (re)load
    "tick_us",  # median tick time over the last second [us]
    "tick_p99_us",  # 99th percentile of the tick time over the last second [us]
    "safety_us",  # median safety-step time over the last second [us]
    "qp_failures",  # solver fallbacks since (re)load
    "stale",  # 1 while the leader is stale
    "stale_ticks",  # ticks the leader was stale, since (re)load
    "rejected",  # non-finite references rejected (the held one used instead)
    "bad_lines",  # device samples dropped: bad checksum, bad format, not finite
    "seq_gaps",  # gaps in the device's sequence numbers
    "disconnects",  # device disconnects
    "reconnects",  # device reconnects
    "paused",  # 1 while paused
    "gripper_closed",
    "e1",
    "e3",
    "e4",
    "rho",
    "yaw",  # the proxy's gripper yaw [rad]
    "opening",  # the gripper's opening, as the collision model has it [m]
    "physical",  # 1 when a physical barrier shaped the input since the last snapshot
    "camera_hz",  # frames the boundary centres got from the camera over the last second; -1: no camera
    "tracked",  # in the camera's newest frame: balls seen,
    "coasting",  # ... unseen for a moment (extrapolated),
    "lost",  # ... unseen for longer (held where last seen)
    "arm",  # a real arm's link: -1 none (a simulated robot), 0 ok, 1 stopped (reflex), 2 lost
    "arm_hz",  # its measured command rate [Hz]
    "arm_latency_ms",  # median command-to-state latency [ms]
    "arm_latency_p99_ms",  # its 99th percentile [ms]
    "arm_age_ms",  # age of the arm's newest state [ms]
)
VECTORS = ("p_reference", "p_proxy", "p_tool", "u_nominal", "u_safe", "f_feedback")
PER_BOUNDARY = ("cx", "cy", "cz", "radius", "confidence", "delta_h", "interaction", "e2", "h_tilde")


@dataclass
class Snapshot:
    """A decoded snapshot. Arrays: vectors (3,), links (LINKS, 7) and objects (m, 7) as
    position + quaternion (x, y, z, w), boundaries (n, len(PER_BOUNDARY))."""

    status: dict[str, float]
    vectors: dict[str, np.ndarray]
    links: np.ndarray
    objects: np.ndarray
    boundaries: np.ndarray

    def boundary(self, field: str) -> np.ndarray:
        """(n,) one per-boundary field."""
        return self.boundaries[:, PER_BOUNDARY.index(field)]


class SnapshotLayout:
    """Where each quantity sits in the vector, for a scene's object and boundary counts."""

    def __init__(self, n_objects: int, n_boundaries: int) -> None:
        self.n_objects, self.n_boundaries = n_objects, n_boundaries
        sizes = [
            len(STATUS_FIELDS),
            3 * len(VECTORS),
            LINKS * 7,
            n_objects * 7,
            n_boundaries * len(PER_BOUNDARY),
        ]
        self.offsets = np.cumsum([0, *sizes])
        self.size = int(self.offsets[-1])

    def encode(self, snapshot: Snapshot) -> np.ndarray:
        out = np.empty(self.size)
        o = self.offsets
        out[o[0] : o[1]] = [snapshot.status[name] for name in STATUS_FIELDS]
        out[o[1] : o[2]] = np.concatenate([snapshot.vectors[name] for name in VECTORS])
        out[o[2] : o[3]] = snapshot.links.ravel()
        out[o[3] : o[4]] = snapshot.objects.ravel()
        out[o[4] : o[5]] = snapshot.boundaries.ravel()
        return out

    def decode(self, values: np.ndarray) -> Snapshot:
        o = self.offsets
        status = dict(zip(STATUS_FIELDS, values[o[0] : o[1]].tolist(), strict=True))
        vec = values[o[1] : o[2]].reshape(len(VECTORS), 3)
        return Snapshot(
            status=status,
            vectors={name: vec[i] for i, name in enumerate(VECTORS)},
            links=values[o[2] : o[3]].reshape(LINKS, 7),
            objects=values[o[3] : o[4]].reshape(self.n_objects, 7),
            boundaries=values[o[4] : o[5]].reshape(self.n_boundaries, len(PER_BOUNDARY)),
        )
