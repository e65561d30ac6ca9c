"""The scene model (`docs/scenes.md`): frozen dataclasses, one field per scene key.

Each field is declared once with `key(...)` (`sandbox.scene.keys`): its name, default, value
kind (unit, range or allowed values), where it is allowed and what it means. Leaders and
followers have one class per kind over a base holding what every kind shares
(`LEADER_SPECS`, `FOLLOWER_SPECS`). Arrays are read-only, so a loaded scene can be shared
freely.
"""

from __future__ import annotations

import functools
import math
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from sandbox.errors import ConfigError
from sandbox.registry import LEADERS, ROBOTS
from sandbox.safety.config import SafetyConfig
from sandbox.scene.keys import (
    Adaptation,
    Choice,
    Color,
    Flag,
    FormatVersion,
    Integer,
    Items,
    Kind,
    Number,
    Point,
    Safety,
    Section,
    Text,
    Variant,
    Vector,
    key,
)
from sandbox.scene.problems import show

SCENE_VERSION = 1
#: How far a first object waypoint at t = 0 may lie from the object's `position` [m]
WAYPOINT_AT_START_M = 1e-6

GripperAction = Literal["close", "open"]
Shape = Literal["box", "sphere", "zone"]
Role = Literal["obstacle", "object"]
PerceptionSource = Literal["ground_truth", "camera"]
TaskKind = Literal["reach_goal", "sort_halves"]
Axis = Literal["x", "y"]

GRIPPER_ACTIONS: tuple[str, ...] = typing.get_args(GripperAction)
SHAPES: tuple[str, ...] = typing.get_args(Shape)
ROLES: tuple[str, ...] = typing.get_args(Role)
PERCEPTION_SOURCES: tuple[str, ...] = typing.get_args(PerceptionSource)
TASK_KINDS: tuple[str, ...] = typing.get_args(TaskKind)
AXES: tuple[str, ...] = typing.get_args(Axis)


def frozen(values: Any) -> np.ndarray:
    """A read-only float array of `values`."""
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


def positive(unit: str = "") -> Number:
    """A number > 0 [unit]."""
    return Number(unit=unit, low=0.0, low_open=True)


def non_negative(unit: str = "") -> Number:
    """A number >= 0 [unit]."""
    return Number(unit=unit, low=0.0)


# --- followers -----------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class FollowerSpec:
    """The `follower:` section; one subclass per robot (`FOLLOWER_SPECS`).

    Attributes:
        planar: The robot lives in the x-y plane: the z of every point is stored as 0.
    """

    planar: ClassVar[bool] = False


class _Names(Sequence[str]):
    """Names read from a registry when first needed (the robots: `sandbox.registry.ROBOTS`)."""

    def __init__(self, names: Callable[[], Iterable[str]]) -> None:
        self._names = names

    def _all(self) -> tuple[str, ...]:
        return tuple(self._names())

    def __getitem__(self, i: Any) -> Any:
        return self._all()[i]

    def __len__(self) -> int:
        return len(self._all())

    __hash__ = object.__hash__
    __eq__ = object.__eq__


class _Specs(Mapping[str, type]):
    """kind -> its spec dataclass, read from a registry's entries (`spec`) when needed."""

    def __init__(self, registry: Mapping[str, Any]) -> None:
        self._registry = registry

    def __getitem__(self, kind: str) -> type:
        return self._registry[kind].spec

    def __iter__(self) -> Iterator[str]:
        return iter(self._registry)

    def __len__(self) -> int:
        return len(self._registry)

    __hash__ = object.__hash__
    __eq__ = object.__eq__


#: robot -> its follower spec (`sandbox.follower.robots`); the `robot` key's allowed values.
FOLLOWER_SPECS: Mapping[str, type] = _Specs(ROBOTS)
ROBOT_NAMES: Sequence[str] = _Names(lambda: ROBOTS)
PLANAR_ROBOTS: Sequence[str] = _Names(lambda: (r for r, e in ROBOTS.items() if e.planar))
POINT = Point(planar_for=PLANAR_ROBOTS)


# --- leaders -------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Waypoint:
    """One point of the leader's path."""

    t: float = key(non_negative("s"), doc="Time; strictly after the previous waypoint's")
    p: np.ndarray = key(POINT, doc="Tool-point reference, world frame")
    yaw_deg: float | None = key(
        Number(unit="deg", low=-180.0, high=180.0, nullable=True),
        default=None,
        doc="The gripper's yaw about world z, interpolated like p; absent: the previous "
        "waypoint's (the first's: follower.gripper_yaw_deg)",
    )


@dataclass(frozen=True, kw_only=True)
class GripperEvent:
    """The scripted leader closes or opens the gripper at time t."""

    t: float = key(non_negative("s"), doc="Time; strictly after the previous event's")
    action: GripperAction = key(Choice(GRIPPER_ACTIONS), doc="What the gripper does")


WAYPOINTS = Items(Waypoint, non_empty=True, times="t")


@dataclass(frozen=True, kw_only=True)
class OperatorSpec:
    """What a human hand adds to the reference (`sandbox.leader.operator`); the defaults
    change nothing."""

    tremor_mm: float = key(
        non_negative("mm"), default=0.0, doc="RMS per axis of band-limited tremor"
    )
    tremor_hz: float = key(
        positive("Hz"),
        default=9.0,
        doc="Centre of the tremor band (8-12 Hz is typical); below half the tick rate",
    )
    latency_s: float = key(non_negative("s"), default=0.0, doc="The reference arrives this late")
    speed_scale: float = key(
        positive(),
        default=1.0,
        doc="Scripted leaders: waypoint and gripper times divided by this",
    )
    seed: int = key(Integer(low=0), default=0, doc="The tremor's random stream")

    @property
    def wraps(self) -> bool:
        """Whether the leader needs wrapping (tremor or latency; the speed is the script's)."""
        return self.tremor_mm > 0.0 or self.latency_s > 0.0


@dataclass(frozen=True, kw_only=True)
class LeaderSpec:
    """The `leader:` section: what every kind shares; one subclass per kind (`LEADER_SPECS`).

    Every kind may give waypoints: the first one is where a run starts.
    """

    kind: str = key(Kind(), default="scripted", discriminator=True, doc="What drives the reference")
    waypoints: tuple[Waypoint, ...] = key(
        WAYPOINTS, default=(), doc="Optional; the first waypoint is where the run starts"
    )
    feedback_scale: float = key(
        non_negative(),
        default=1.0,
        doc="Haptic force [N] per newton the safety layer takes away; 0: off",
    )
    feedback_limit: float = key(positive("N"), default=5.0, doc="Largest haptic force")
    operator: OperatorSpec = key(
        Section(OperatorSpec),
        default_factory=OperatorSpec,
        doc="What a human hand adds to the reference: tremor, latency, speed",
    )

    @functools.cached_property
    def times(self) -> np.ndarray:
        """(k,) waypoint times [s], strictly increasing."""
        return frozen([w.t for w in self.waypoints])

    @functools.cached_property
    def points(self) -> np.ndarray:
        """(k, 3) waypoints [m]."""
        return frozen([w.p for w in self.waypoints]) if self.waypoints else frozen(np.zeros((0, 3)))

    def yaws(self, initial: float) -> np.ndarray | None:
        """(k,) the waypoints' gripper yaw [rad], a waypoint without `yaw_deg` taking the
        previous one's (the first: `initial` [rad]); None when no waypoint gives one."""
        if all(w.yaw_deg is None for w in self.waypoints):
            return None
        yaws, yaw = [], initial
        for w in self.waypoints:
            yaw = yaw if w.yaw_deg is None else math.radians(w.yaw_deg)
            yaws.append(yaw)
        return frozen(yaws)


START = key(
    POINT,
    default=None,
    doc="The tool point at t = 0, when no waypoint gives it; absent: the project's default",
)


#: kind -> its leader spec (`sandbox.leader.kinds`, plugins' included); the `leader.kind`
#: key's allowed values.
LEADER_SPECS: Mapping[str, type] = _Specs(LEADERS)


# --- objects, perception, task -------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ObjectWaypoint:
    """One point of an object's path."""

    t: float = key(non_negative("s"), doc="Time; strictly after the previous waypoint's")
    p: np.ndarray = key(POINT, doc="Centre of the object, world frame")


@dataclass(frozen=True, kw_only=True)
class ObjectSpec:
    """One object on the table; with a `boundary_radius`, inside a safety sphere. A `zone`
    has no body in the simulation: it is a keep-out sphere, its safety boundary alone
    (judged on the tool point)."""

    name: str = key(Text(), doc="Unique name (--set objects.NAME.KEY=VALUE)")
    shape: Shape = key(Choice(SHAPES), discriminator=True, doc="Geometry")
    size: np.ndarray | None = key(
        Vector(unit="m", low=0.0, low_open=True),
        default=None,
        required=True,
        only_for={"shape": ("box",)},
        doc="Full extents of a box",
    )
    radius: float | None = key(
        positive("m"),
        default=None,
        required=True,
        only_for={"shape": ("sphere",)},
        doc="Radius of a sphere",
    )
    position: np.ndarray = key(POINT, doc="Centre, world frame; a ball on the ground has z = r")
    color: tuple[float, float, float] = key(
        Color(), default=(0.5, 0.5, 0.5), doc="A CSS colour name or [r, g, b] in 0..1"
    )
    role: Role = key(
        Choice(ROLES),
        default="obstacle",
        doc="For judging and display only, never seen by the safety layer",
    )
    boundary_radius: float | None = key(
        Number(unit="m", low=0.0, low_open=True, nullable=True),
        default=None,
        doc="Initial radius r0 of the object's safety sphere; null: no safety boundary",
    )
    movable: bool = key(
        Flag(),
        default=False,
        default_for={"sphere": True},
        only_for={"shape": ("box", "sphere")},
        doc="Can be grasped and pushed; default: true for spheres, false for boxes",
    )
    mass: float = key(positive("kg"), default=0.05, doc="Mass of a movable object")
    adaptation: dict[str, float | None] = key(
        Adaptation(),
        default_factory=dict,
        only_with=("boundary_radius", "objects with a safety boundary"),
        doc="This boundary's own intention and adaptation parameters (safety keys)",
    )
    waypoints: tuple[ObjectWaypoint, ...] = key(
        Items(ObjectWaypoint, non_empty=True, times="t"),
        default=(),
        only_for={"shape": ("box", "sphere"), "robot": ("panda",)},
        doc="A moving obstacle: from `position` at t = 0 its centre goes through these, "
        "piecewise-linear in time, held after the last; a first one at t = 0 must be "
        "`position`; it needs movable: false",
    )

    def __post_init__(self) -> None:
        if self.waypoints and self.waypoints[0].t == 0.0:
            first = self.waypoints[0].p
            if not np.allclose(first, self.position, rtol=0.0, atol=WAYPOINT_AT_START_M):
                raise ConfigError(
                    "waypoints must start where the object is placed: a first one at t = 0 s "
                    f"must be its position {self.position.tolist()}, got {first.tolist()} "
                    "(give the start as `position`, or start the waypoints later)"
                )
        if self.waypoints and self.movable:
            raise ConfigError(
                "movable must be false for an object that follows waypoints: its path moves "
                "it, the physics does not (set movable: false)"
            )

    @functools.cached_property
    def path(self) -> tuple[np.ndarray, np.ndarray]:
        """The centre's path: (k,) times [s] and (k, 3) points [m], from `position` at t = 0
        through the waypoints; one point for an object that stays put."""
        waypoints = self.waypoints
        if waypoints and waypoints[0].t == 0.0:  # the same point as `position`
            waypoints = waypoints[1:]
        times = frozen([0.0, *(w.t for w in waypoints)])
        return times, frozen([self.position, *(w.p for w in waypoints)])


@dataclass(frozen=True, kw_only=True)
class CameraSpec:
    """The simulated RGB-D camera of `perception.source: camera`."""

    position: np.ndarray = key(
        Vector(), default_factory=lambda: frozen([1.0, 0.0, 0.8]), doc="Camera position"
    )
    target: np.ndarray = key(
        Vector(),
        default_factory=lambda: frozen([0.45, 0.0, 0.0]),
        doc="The point the camera looks at; not its position",
    )
    width: int = key(Integer(unit="px", low=0, low_open=True), default=320, doc="Image width")
    height: int = key(Integer(unit="px", low=0, low_open=True), default=240, doc="Image height")
    fov_deg: float = key(
        Number(unit="deg", low=0.0, high=180.0, low_open=True, high_open=True),
        default=60.0,
        doc="Vertical field of view",
    )
    rate_hz: float = key(positive("Hz"), default=15.0, doc="Frames per second")

    def __post_init__(self) -> None:
        if np.array_equal(self.position, self.target):
            raise ConfigError(
                "target must be a point other than the camera position, "
                f"got {show(self.target.tolist())}"
            )


@dataclass(frozen=True, kw_only=True)
class PerceptionSpec:
    """Where the safety boundaries' centres come from."""

    source: PerceptionSource = key(
        Choice(PERCEPTION_SOURCES),
        default="ground_truth",
        doc="ground_truth: the objects' true positions; camera: the simulated camera's detections",
    )
    camera: CameraSpec = key(Section(CameraSpec), default_factory=CameraSpec, doc="The camera")


@dataclass(frozen=True, kw_only=True)
class TaskSpec:
    """What a run is judged by at its end."""

    kind: TaskKind = key(Choice(TASK_KINDS), discriminator=True, doc="The task")
    goal: np.ndarray | None = key(
        POINT,
        default=None,
        required=True,
        only_for={"kind": ("reach_goal",)},
        doc="The tool point must end within tolerance of it",
    )
    tolerance: float = key(
        positive("m"),
        default=0.01,
        only_for={"kind": ("reach_goal",)},
        doc="Largest final distance of the tool point from the goal",
    )
    axis: Axis = key(
        Choice(AXES),
        default="y",
        only_for={"kind": ("sort_halves",)},
        doc="The axis across which the workspace is split",
    )
    split: float = key(
        Number(unit="m"),
        default=0.0,
        only_for={"kind": ("sort_halves",)},
        doc="Where the workspace is split along the axis; each side must end up one colour",
    )


# --- the scene -----------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Scene:
    """A scene file: the robot, the leader, the objects, the safety layer's configuration.

    Attributes:
        source: The file it came from (named in messages); not a key.
    """

    version: int = key(FormatVersion(SCENE_VERSION), doc="The scene format")
    name: str = key(Text(), doc="Name of the scene (out/NAME of a run)")
    description: str = key(Text(allow_empty=True), default="", doc="What the scene shows")
    robot: str = key(
        Choice(ROBOT_NAMES),
        default="panda",
        doc="panda: the PyBullet Franka Panda; point2d: the 2-D double integrator (Sim 1); "
        "point3d: a 3-D tool point (Sims 2-3 as the paper gives them); franka: a Franka arm "
        "over libfranka's network protocol (follower.host)",
    )
    rate_hz: float = key(positive("Hz"), default=500.0, doc="Safety and follower rate")
    duration_s: float = key(positive("s"), default=8.0, doc="Length of a headless run")
    safety: SafetyConfig = key(
        Safety(),
        default_factory=SafetyConfig,
        doc="The safety layer's parameters (SafetyConfig); every key optional",
    )
    follower: FollowerSpec = key(
        Variant(FOLLOWER_SPECS, by="robot"),
        default_factory=lambda: FOLLOWER_SPECS["panda"](),
        doc="The robot's own parameters; the keys depend on the robot",
    )
    leader: LeaderSpec = key(
        Variant(LEADER_SPECS, by="kind"), doc="What drives the reference; the keys depend on kind"
    )
    objects: tuple[ObjectSpec, ...] = key(
        Items(ObjectSpec, unique="name"), default=(), doc="Objects on the table"
    )
    perception: PerceptionSpec = key(
        Section(PerceptionSpec),
        default_factory=PerceptionSpec,
        doc="Where the boundaries' centres come from",
    )
    task: TaskSpec | None = key(
        Section(TaskSpec), default=None, doc="What the run is judged by at its end"
    )
    source: str

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz
