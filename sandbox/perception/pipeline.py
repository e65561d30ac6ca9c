"""Camera -> detection -> tracking, in the caller's process or in a process of its own.

`Perception.step(poses)` renders the scene as a `PoseSnapshot` shows it, detects the balls and
updates the tracker: one synchronous call of tens of milliseconds (`docs/perception.md`).
It is deterministic: a headless run calls it every `1 / camera.rate_hz` of simulated
time, and its clock does not notice the cost.

`PerceptionProcess` runs the same `Perception` in a spawned process for a loop paced to the
wall clock (`serve`): PyBullet holds the GIL while it renders, so a thread would stall the
500 Hz tick for the whole capture. The loop `submit`s a snapshot (~30 us to read, a few us to
write) at the camera's rate and picks up the newest result with `latest()`; both sides
exchange only the latest value through shared memory (`sandbox.mailbox.Mailbox`) and never
wait for each other. A result describes the world at its snapshot's time `t`, ~60 ms (one
capture and detection) before it arrives; `Perceived.centers_at(t_now)` extrapolates over
that latency. A process serves one run: its tracker skips snapshots older than the last.
Given a `view` mailbox, the process also publishes its newest frame at `VIEW_HZ` with the
detections drawn on it, a circle and the name of the ball it was matched to (`annotated`;
`serve`'s panel shows it, `pack_image`/`unpack_image`).
"""

from __future__ import annotations

import multiprocessing as mp
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from sandbox.follower.base import RobotBody
from sandbox.mailbox import Mailbox
from sandbox.pacing import pin_off_loop
from sandbox.perception.camera import CameraRig, PoseSnapshot, snapshot_size
from sandbox.perception.detect import BallDetector
from sandbox.perception.tracking import STATUSES, BallTracker, TrackerConfig, TrackStatus
from sandbox.scene import CameraSpec, ObjectSpec, Scene

_HEADER = 5  # t, detections, capture_s, detect_s, track_s
VIEW_HZ = 4.0  # annotated frames per second for a `view` mailbox
#: Floats of a view mailbox: a 640 x 480 RGB image and its size (larger ones are halved).
VIEW_CAPACITY = 2 + 640 * 480 * 3 // 8


@dataclass(frozen=True, eq=False)
class Perceived:
    """What one frame told about the boundaries.

    Attributes:
        t: Time of the world state the frame showed [s].
        names: Boundary names, the order of the arrays.
        centers: (n, 3) estimated centres [m].
        velocities: (n, 3) estimated velocities [m/s].
        status: Each track's status.
        detections: Balls detected in the frame.
        capture_s, detect_s, track_s: Wall-clock cost of the frame's three stages [s].
    """

    t: float
    names: tuple[str, ...]
    centers: np.ndarray
    velocities: np.ndarray
    status: tuple[TrackStatus, ...]
    detections: int
    capture_s: float
    detect_s: float
    track_s: float

    def centers_at(self, t: float) -> np.ndarray:
        """The centres extrapolated with their velocities to time `t` [s], (n, 3) [m]."""
        return self.centers + self.velocities * (float(t) - self.t)

    def to_vector(self) -> np.ndarray:
        """Flat float64 vector for shared memory (`names` travel separately)."""
        codes = [float(STATUSES.index(s)) for s in self.status]
        header = [self.t, self.detections, self.capture_s, self.detect_s, self.track_s]
        return np.concatenate([header, self.centers.ravel(), self.velocities.ravel(), codes])

    @classmethod
    def from_vector(cls, vector: np.ndarray, names: tuple[str, ...]) -> Perceived:
        """The inverse of `to_vector`."""
        n = len(names)
        body = vector[_HEADER:]
        return cls(
            t=float(vector[0]),
            names=names,
            centers=body[: 3 * n].reshape(n, 3).copy(),
            velocities=body[3 * n : 6 * n].reshape(n, 3).copy(),
            status=tuple(STATUSES[int(code)] for code in body[6 * n : 7 * n]),
            detections=int(vector[1]),
            capture_s=float(vector[2]),
            detect_s=float(vector[3]),
            track_s=float(vector[4]),
        )


@dataclass(frozen=True)
class _Setup:
    """A pipeline's arguments, as `_Pipeline` takes them; picklable for a spawned child."""

    objects: tuple[ObjectSpec, ...]
    camera: CameraSpec
    robot: RobotBody | None
    t0: float
    tracker: TrackerConfig | None
    view: Mailbox | None = None


class _Pipeline(ABC):
    """Camera -> detection -> tracking of a scene's objects, wherever it runs: the arguments,
    `from_scene`, `names` and closing, which `Perception` and `PerceptionProcess` share.

    Args:
        objects: The scene's objects.
        camera: The scene's camera.
        robot: The robot to mirror in the camera's world (`Follower.body`); None: none.
        t0: Time of the objects' scene positions [s].
        tracker: Tracker parameters; None: `TrackerConfig()`.
        view: `PerceptionProcess` only: where to publish annotated frames (module
            docstring); None: nowhere.
    """

    _names: tuple[str, ...]  # set by `_open`

    def __init__(
        self,
        objects: Sequence[ObjectSpec],
        camera: CameraSpec,
        *,
        robot: RobotBody | None,
        t0: float = 0.0,
        tracker: TrackerConfig | None = None,
        view: Mailbox | None = None,
    ) -> None:
        self._open(_Setup(tuple(objects), camera, robot, t0, tracker, view))

    @abstractmethod
    def _open(self, setup: _Setup) -> None:
        """Build the pipeline from the constructor's arguments; set `_names`."""

    @classmethod
    def from_scene(cls, scene: Scene, **options: Any) -> Self:
        """The pipeline of a scene's objects and `perception.camera`; options as above."""
        return cls(scene.objects, scene.perception.camera, **options)

    @property
    def names(self) -> tuple[str, ...]:
        """Boundary names, the order of the results."""
        return self._names

    @abstractmethod
    def close(self) -> None:
        """Release what the pipeline holds."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Perception(_Pipeline):
    """The synchronous pipeline: a `CameraRig`, a `BallDetector` and a `BallTracker`.

    Args: as `_Pipeline`.
    """

    def _open(self, setup: _Setup) -> None:
        self.detector = BallDetector.from_objects(setup.objects)
        self.tracker = BallTracker(setup.objects, t0=setup.t0, config=setup.tracker)
        self.rig = CameraRig(setup.objects, setup.camera, robot=setup.robot)
        self._names = self.tracker.names

    def step(self, poses: PoseSnapshot) -> Perceived:
        """Render the snapshot, detect the balls and update the tracks.

        Args:
            poses: The world's state (`read_poses(world, robot, t=t)`), not older than
                the last one.

        Returns:
            The tracker's estimate at `poses.t`, with the stages' costs.
        """
        t0 = time.perf_counter()
        frame = self.rig.capture_poses(poses)
        t1 = time.perf_counter()
        detections = self.detector.detect(frame)
        t2 = time.perf_counter()
        self.tracker.update(detections, poses.t)
        t3 = time.perf_counter()
        self.frame, self.detections = frame, detections  # the newest, for `annotated`
        return Perceived(
            t=poses.t,
            names=self.tracker.names,
            centers=self.tracker.centers(),
            velocities=self.tracker.velocities(),
            status=tuple(self.tracker.track(name).status for name in self.tracker.names),
            detections=len(detections),
            capture_s=t1 - t0,
            detect_s=t2 - t1,
            track_s=t3 - t2,
        )

    def close(self) -> None:
        """Release the camera's PyBullet client."""
        self.rig.close()


class PerceptionProcess(_Pipeline):
    """`Perception` in a spawned process, fed and read without waiting.

    Args: as `_Pipeline`; the child builds its `Perception` from them.
    """

    def _open(self, setup: _Setup) -> None:
        self._names = BallTracker(setup.objects).names
        n = len(self._names)
        context = mp.get_context("spawn")  # no forked PyBullet state in the child
        self._poses = Mailbox(snapshot_size(len(setup.objects), setup.robot), context)
        self._results = Mailbox(_HEADER + 7 * n, context)
        self._stop = context.Event()
        self._process = context.Process(
            target=_serve,
            args=(setup, self._poses, self._results, self._stop),
            name="sandbox-perception",
            daemon=True,
        )
        self._process.start()

    def submit(self, poses: PoseSnapshot) -> None:
        """Hand the process the newest world state; an unrendered older one is dropped.

        Raises:
            RuntimeError: When the process has died.
        """
        self._check_alive()
        self._poses.write(poses.to_vector())

    def latest(self, *, timeout: float = 0.0) -> Perceived | None:
        """The newest result not yet returned, or None.

        Args:
            timeout: Wait up to this long for one [s]; 0: never wait (the loop's case).

        Raises:
            RuntimeError: When the process has died.
        """
        deadline = time.monotonic() + timeout
        while True:
            vector = self._results.read()
            if vector is not None:
                return Perceived.from_vector(vector, self._names)
            self._check_alive()
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.002)

    def is_alive(self) -> bool:
        """Whether the process runs."""
        return self._process.is_alive()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the process (waiting up to `timeout` [s], then terminating it)."""
        self._stop.set()
        self._process.join(timeout)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join()

    def _check_alive(self) -> None:
        if not self._process.is_alive() and not self._stop.is_set():
            raise RuntimeError(
                f"the perception process exited with code {self._process.exitcode}"
                " (its traceback is on stderr)"
            )


def annotated(perception: Perception) -> np.ndarray:
    """The newest frame with its detections drawn: a circle as large as each blob and above
    it the name of the track nearest to it, (h, w, 3) uint8."""
    import cv2

    image = np.ascontiguousarray(perception.frame.rgb)
    centers, names = perception.tracker.centers(), perception.tracker.names
    for d in perception.detections:
        x, y = int(round(d.pixel[0])), int(round(d.pixel[1]))
        radius = max(int(round(np.sqrt(d.pixels / np.pi))), 3) + 2
        cv2.circle(image, (x, y), radius, (255, 255, 0), 1, cv2.LINE_AA)
        if len(names):
            name = names[int(np.argmin(np.linalg.norm(centers - d.center, axis=1)))]
            cv2.putText(
                image,
                name,
                (x - radius, y - radius - 3),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.35,
                (255, 255, 0),
                1,
                cv2.LINE_AA,
            )
    return image


def pack_image(rgb: np.ndarray, capacity: int = VIEW_CAPACITY) -> np.ndarray:
    """An (h, w, 3) uint8 image as floats for a mailbox: [h, w, the bytes]; halved until it
    fits `capacity`."""
    import cv2

    while 2 + (rgb.size + 7) // 8 > capacity:
        rgb = cv2.resize(rgb, (rgb.shape[1] // 2, rgb.shape[0] // 2), interpolation=cv2.INTER_AREA)
    data = np.zeros(((rgb.size + 7) // 8) * 8, dtype=np.uint8)
    data[: rgb.size] = rgb.ravel()
    return np.concatenate([[rgb.shape[0], rgb.shape[1]], data.view(np.float64)])


def unpack_image(vector: np.ndarray) -> np.ndarray:
    """The inverse of `pack_image`: (h, w, 3) uint8."""
    h, w = int(vector[0]), int(vector[1])
    return np.ascontiguousarray(vector[2:]).view(np.uint8)[: h * w * 3].reshape(h, w, 3)


def _serve(setup: _Setup, poses: Mailbox, results: Mailbox, stop: Any) -> None:
    """The child process: render every new snapshot until `stop` is set."""
    pin_off_loop()  # started by `serve`'s loop: off its core
    next_view = 0.0
    with Perception(
        setup.objects, setup.camera, robot=setup.robot, t0=setup.t0, tracker=setup.tracker
    ) as perception:
        while not stop.is_set():
            vector = poses.read()
            if vector is None:
                time.sleep(0.001)
                continue
            snapshot = PoseSnapshot.from_vector(vector)
            if snapshot.t < perception.tracker.t:
                continue  # the loop restarted its clock or sent an old state: skip it
            results.write(perception.step(snapshot).to_vector())
            if setup.view is not None and time.monotonic() >= next_view:
                setup.view.write(pack_image(annotated(perception), setup.view.capacity))
                next_view = time.monotonic() + 1.0 / VIEW_HZ
