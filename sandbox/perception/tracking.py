"""Ball tracking: one identity per scene ball, in the safety layer's boundary order.

The safety layer holds one boundary per scene object with a `boundary_radius`, in scene
order (`sandbox.run.session.boundaries_of`), and takes their centres and velocities
(`SafetyLayer.set_boundary_centers(centers (n, 3), velocities (n, 3))`). A `BallTracker`
built from the scene's objects keeps one track per sphere, started at its scene position,
and answers `centers()` and `velocities()` in that boundary order; boundary objects that are
not spheres (boxes) are `fixed` tracks at their scene position, at rest.

Each frame (`update(detections, t)`):

1. **Predict** every track to the frame's time with a constant velocity.
2. **Assign** detections to tracks, per colour class, in two rounds. First the live tracks
   (`tracked` or `coasting`), each within its gate `gate + max_speed * (t - last_seen)`
   (how far a ball can have gone since it was last seen): as many tracks as possible get a
   detection, and of those assignments the one of least total squared distance between
   predictions and detections wins (Hungarian algorithm), so a coasting track's wide gate
   cannot take a ball from the track that sees it. Then the detections left over go to the
   `lost` tracks of their class, nearest first, without a gate: a ball reappearing anywhere
   is taken back by the one track of its colour that misses it.
3. **Correct** an assigned track with an alpha-beta filter (a steady-state Kalman filter of
   the constant-velocity model): x = x_pred + alpha r, v = v + beta r / (t - last_seen),
   r = z - x_pred. alpha = 0.7 trusts the measurement (its error is well below a millimetre)
   and beta = alpha^2 / (2 - alpha) (the Benedict-Bordner pair) damps the velocity at 15 Hz
   without lag for a constant velocity. A lost track taken back restarts at the detection
   with zero velocity.
4. **Coast** an unassigned track: its velocity decays with time constant `velocity_decay`
   (a hidden ball is likely held or stopped, and a stale velocity must not carry the
   boundary away) and its centre follows that velocity. After `coast_timeout` unseen it is
   `lost`: held at its last centre with zero velocity until a detection takes it back.

Limits: two balls of one colour that touch, or overlap in the image, make one blob that the
detector drops (its fit is no sphere): both tracks coast through the contact on their
velocities. If they part in directions other than those velocities, their identities may
swap. A ball of the scene's colour that the scene does not list is ignored unless a lost
track takes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from sandbox.errors import ConfigError
from sandbox.perception.detect import Detection, color_name
from sandbox.scene import ObjectSpec

TrackStatus = Literal["tracked", "coasting", "lost", "fixed"]
STATUSES: tuple[TrackStatus, ...] = ("tracked", "coasting", "lost", "fixed")


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of `BallTracker`.

    Attributes:
        gate: Largest distance between a just-seen track's prediction and its detection [m].
        max_speed: Speed a ball may reach while unseen; the gate grows by it [m/s].
        coast_timeout: Time unseen after which a track is lost [s].
        velocity_decay: Time constant of a coasting track's velocity [s]; `math.inf` coasts
            at constant velocity.
        alpha: Position gain of the alpha-beta filter, in (0, 1].
        beta: Velocity gain, in [0, 2); None: alpha^2 / (2 - alpha).
        min_confidence: Detections below this confidence are ignored, in [0, 1].
    """

    gate: float = 0.02
    max_speed: float = 1.0
    coast_timeout: float = 1.0
    velocity_decay: float = 0.25
    alpha: float = 0.7
    beta: float | None = None
    min_confidence: float = 0.1

    def __post_init__(self) -> None:
        for name in ("gate", "coast_timeout", "velocity_decay"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.max_speed >= 0.0:
            raise ConfigError(f"max_speed must be >= 0 m/s, got {self.max_speed}")
        if not 0.0 < self.alpha <= 1.0:
            raise ConfigError(f"alpha must be in (0, 1], got {self.alpha}")
        if self.beta is not None and not 0.0 <= self.beta < 2.0:
            raise ConfigError(f"beta must be in [0, 2) or None, got {self.beta}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ConfigError(f"min_confidence must be in [0, 1], got {self.min_confidence}")

    @property
    def beta_value(self) -> float:
        """The velocity gain in use."""
        return self.alpha**2 / (2.0 - self.alpha) if self.beta is None else self.beta


@dataclass(frozen=True, eq=False)
class Track:
    """One ball's estimate.

    Attributes:
        name: The scene object's name.
        color: Its colour class name, None for a fixed track.
        center: (3,) estimated centre [m].
        velocity: (3,) estimated velocity [m/s].
        radius: Last measured radius (the scene's until one is measured) [m].
        status: 'tracked' (seen in the last frame), 'coasting', 'lost' or 'fixed'.
        last_seen: Time of its last detection (its start time until then) [s].
    """

    name: str
    color: str | None
    center: np.ndarray
    velocity: np.ndarray
    radius: float
    status: TrackStatus
    last_seen: float


class BallTracker:
    """Keeps each scene ball's identity, centre and velocity across frames.

    Args:
        objects: The scene's objects. Every sphere is tracked from its scene position; the
            outputs are the objects with a `boundary_radius`, in scene order.
        t0: Time of the scene positions [s].
        config: Parameters; None: `TrackerConfig()`.

    Raises:
        ConfigError: When names repeat.
    """

    def __init__(
        self, objects: Sequence[ObjectSpec], *, t0: float = 0.0, config: TrackerConfig | None = None
    ) -> None:
        names = [spec.name for spec in objects]
        if len(set(names)) != len(names):
            raise ConfigError(f"object names must be unique, got {names}")
        self._config = config or TrackerConfig()
        kept = [s for s in objects if s.shape == "sphere" or s.boundary_radius is not None]
        self._names = tuple(s.name for s in kept)
        self._colors = tuple(color_name(s.color) if s.shape == "sphere" else None for s in kept)
        self._fixed = np.array([s.shape != "sphere" for s in kept], dtype=bool)
        self._x = np.array([s.position for s in kept], dtype=float).reshape(-1, 3)  # (k, 3)
        self._v = np.zeros_like(self._x)  # (k, 3) [m/s]
        radii: list[float | None] = []
        for s in kept:
            if s.shape == "sphere":
                radii.append(s.radius)
            else:
                assert s.size is not None  # the scene loader requires it of a box
                radii.append(0.5 * float(np.max(s.size)))
        self._radius = np.array(radii, dtype=float)  # (k,)
        self._last_seen = np.full(len(kept), float(t0))  # (k,) [s]
        self._seen_now = np.zeros(len(kept), dtype=bool)
        self._lost = np.zeros(len(kept), dtype=bool)
        self._t = float(t0)
        index = {name: i for i, name in enumerate(self._names)}
        self._outputs = np.array(
            [index[s.name] for s in objects if s.boundary_radius is not None], dtype=int
        )

    @property
    def names(self) -> tuple[str, ...]:
        """The output order: the scene objects with a boundary, in scene order."""
        return tuple(self._names[i] for i in self._outputs)

    @property
    def t(self) -> float:
        """Time of the last update [s]."""
        return self._t

    @property
    def config(self) -> TrackerConfig:
        """The parameters."""
        return self._config

    def centers(self, t: float | None = None) -> np.ndarray:
        """Estimated centres in `names` order, (n, 3) [m].

        Args:
            t: Extrapolate with the velocities to this time [s] (for a consumer running ahead
                of the frames, e.g. by the camera latency); None: at the last update.
        """
        x = self._x[self._outputs]
        if t is None:
            return x.copy()
        return x + self._v[self._outputs] * (float(t) - self._t)

    def velocities(self) -> np.ndarray:
        """Estimated velocities in `names` order, (n, 3) [m/s]."""
        return self._v[self._outputs].copy()

    def tracks(self) -> tuple[Track, ...]:
        """Every track: the spheres and the fixed boundaries, in scene order."""
        return tuple(self._track(i) for i in range(len(self._names)))

    def track(self, name: str) -> Track:
        """The track of object `name`.

        Raises:
            ConfigError: When there is no such track; the message lists the names.
        """
        if name not in self._names:
            raise ConfigError(f"no track {name!r}; tracks: {', '.join(self._names) or '(none)'}")
        return self._track(self._names.index(name))

    def update(self, detections: Sequence[Detection], t: float) -> None:
        """Take one frame's detections.

        Args:
            detections: The frame's detections (`BallDetector.detect`).
            t: The frame's time [s], not before the last update.

        Raises:
            ConfigError: When `t` is before the last update.
        """
        t = float(t)
        if t < self._t:
            raise ConfigError(f"frames must come in time order: t = {t} s after {self._t} s")
        cfg = self._config
        dt = t - self._t
        live = ~self._fixed & ~self._lost
        x_pred = self._x + self._v * dt  # (k, 3)
        matches: dict[int, Detection] = {}
        usable = [d for d in detections if d.confidence >= cfg.min_confidence]
        for color in dict.fromkeys(c for c in self._colors if c is not None):
            candidates = [d for d in usable if d.color == color]
            tracks = [i for i in range(len(self._names)) if live[i] and self._colors[i] == color]
            gates = [cfg.gate + cfg.max_speed * (t - self._last_seen[i]) for i in tracks]
            free = list(range(len(candidates)))
            if tracks and candidates:
                z = np.array([d.center for d in candidates])  # (m, 3)
                d2 = ((x_pred[tracks][:, None, :] - z[None, :, :]) ** 2).sum(-1)  # (n, m)
                for row, col in _gated_assignment(d2, np.square(gates)):
                    matches[tracks[row]] = candidates[col]
                    free.remove(col)
            lost = [
                i for i in range(len(self._names)) if self._lost[i] and self._colors[i] == color
            ]
            while lost and free:  # lost tracks take leftovers back, nearest pair first
                i, j = min(
                    ((i, j) for i in lost for j in free),
                    key=lambda ij: float(np.sum((self._x[ij[0]] - candidates[ij[1]].center) ** 2)),
                )
                matches[i] = candidates[j]
                lost.remove(i)
                free.remove(j)
        beta = cfg.beta_value
        decay = math.exp(-dt / cfg.velocity_decay)
        self._seen_now[:] = False
        for i in range(len(self._names)):
            if self._fixed[i]:
                continue
            if i in matches:
                z = matches[i].center
                if self._lost[i]:
                    self._x[i], self._v[i] = z, 0.0
                else:
                    residual = z - x_pred[i]
                    self._x[i] = x_pred[i] + cfg.alpha * residual
                    elapsed = t - self._last_seen[i]
                    if elapsed > 0.0:
                        self._v[i] = self._v[i] + beta * residual / elapsed
                self._radius[i] = matches[i].radius
                self._last_seen[i] = t
                self._seen_now[i] = True
                self._lost[i] = False
            elif not self._lost[i]:
                # the exact integral of a velocity decaying with time constant `velocity_decay`
                travel = dt if math.isinf(cfg.velocity_decay) else cfg.velocity_decay * (1 - decay)
                self._x[i] = self._x[i] + self._v[i] * travel
                self._v[i] = self._v[i] * decay
                if t - self._last_seen[i] > cfg.coast_timeout:
                    self._lost[i] = True
                    self._v[i] = 0.0
        self._t = t

    def _track(self, i: int) -> Track:
        status: TrackStatus
        if self._fixed[i]:
            status = "fixed"
        elif self._lost[i]:
            status = "lost"
        elif self._seen_now[i]:
            status = "tracked"
        else:
            status = "coasting"
        return Track(
            name=self._names[i],
            color=self._colors[i],
            center=self._x[i].copy(),
            velocity=self._v[i].copy(),
            radius=float(self._radius[i]),
            status=status,
            last_seen=float(self._last_seen[i]),
        )


def _gated_assignment(cost: np.ndarray, gates: np.ndarray) -> list[tuple[int, int]]:
    """The most row-column matches within the rows' gates, and of those the least total cost.

    Leaving a row unmatched costs more than any match it may take (the largest gate), so
    the assignment first matches as many rows as it can, then minimises the matched cost:
    a track coasting with a wide gate cannot take a detection from a track that needs it.

    Args:
        cost: (n, m) cost of matching row i to column j.
        gates: (n,) largest cost row i accepts.

    Returns:
        The (row, column) pairs matched.
    """
    n, m = cost.shape
    unmatched = 2.0 * float(np.max(gates, initial=0.0)) + 1.0
    forbidden = 1e6 * unmatched * max(n, 1)
    padded = np.full((n, m + n), forbidden)  # columns m..m+n-1: "row i unmatched"
    padded[:, :m] = np.where(cost <= gates[:, None], cost, forbidden)
    padded[np.arange(n), m + np.arange(n)] = unmatched
    return [(i, j) for i, j in enumerate(_hungarian(padded)) if j < m]


def _hungarian(cost: np.ndarray) -> list[int]:
    """Column of each row in the least-cost assignment of an (n, m) matrix, n <= m.

    The O(n^2 m) shortest augmenting path form of the Hungarian algorithm (Kuhn-Munkres, with
    row and column potentials u, v).
    """
    n, m = cost.shape
    a = cost.tolist()
    inf = math.inf
    u = [0.0] * (n + 1)
    v = [0.0] * (m + 1)
    owner = [0] * (m + 1)  # owner[j]: row (1-based) assigned to column j, 0 free
    way = [0] * (m + 1)
    for row in range(1, n + 1):
        owner[0] = row
        j0 = 0
        min_to = [inf] * (m + 1)
        used = [False] * (m + 1)
        while True:
            used[j0] = True
            i0, delta, j1 = owner[j0], inf, 0
            for j in range(1, m + 1):
                if not used[j]:
                    reduced = a[i0 - 1][j - 1] - u[i0] - v[j]
                    if reduced < min_to[j]:
                        min_to[j], way[j] = reduced, j0
                    if min_to[j] < delta:
                        delta, j1 = min_to[j], j
            for j in range(m + 1):
                if used[j]:
                    u[owner[j]] += delta
                    v[j] -= delta
                else:
                    min_to[j] -= delta
            j0 = j1
            if owner[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            owner[j0] = owner[j1]
            j0 = j1
    column = [0] * n
    for j in range(1, m + 1):
        if owner[j]:
            column[owner[j] - 1] = j - 1
    return column
