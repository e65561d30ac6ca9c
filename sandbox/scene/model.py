"""The scene model (CONTRACT section 1): frozen dataclasses, one field per scene key.

Each field is declared once with `key(...)` (`sandbox.scene.keys`): its name, default, value
kind (unit, range or allowed values), where it is allowed and what it means. Leaders and
followers have one class per kind over a base holding what every kind shares
(`LEADER_SPECS`, `FOLLOWER_SPECS`). Arrays are read-only, so a loaded scene can be shared
freely.
"""

from __future__ import annotations

import functools
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from sandbox.errors import ConfigError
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
class Payload:
    """Unmodelled swinging payload hung from the Panda's hand (Experiment 1)."""

    mass: float = key(positive("kg"), doc="Mass of the payload")
    length: float = key(positive("m"), doc="Pendulum length below the hand")


@dataclass(frozen=True, kw_only=True)
class Disturbance:
    """point2d external force f_ext = amplitude * sin(omega * t) on each axis (Simulation 1)."""

    amplitude: float = key(non_negative("N"), doc="Amplitude of f_ext on each axis")
    omega: float = key(non_negative("rad/s"), doc="Angular frequency of f_ext")


@dataclass(frozen=True, kw_only=True)
class FollowerSpec:
    """The `follower:` section; one subclass per robot (`FOLLOWER_SPECS`).

    Attributes:
        planar: The robot lives in the x-y plane: the z of every point is stored as 0.
    """

    planar: ClassVar[bool] = False


@dataclass(frozen=True, kw_only=True)
class PandaFollowerSpec(FollowerSpec):
    """The PyBullet Franka Panda."""

    payload: Payload | None = key(
        Section(Payload), default=None, doc="Unmodelled swinging payload hung from the hand"
    )
    gripper_yaw_deg: float = key(
        Number(unit="deg", low=-180.0, high=180.0),
        default=0.0,
        doc="Turn of the downward gripper about world z; 0 opens the fingers along world y",
    )


@dataclass(frozen=True, kw_only=True)
class Point2DFollowerSpec(FollowerSpec):
    """The 2-D double integrator of Simulation 1 (nominal mass 1 kg)."""

    planar: ClassVar[bool] = True
    mass_error: float = key(
        Number(unit="kg", low=-1.0, low_open=True),
        default=0.0,
        doc="Delta m added to the nominal mass 1",
    )
    disturbance: Disturbance | None = key(
        Section(Disturbance),
        default=None,
        doc="External force f_ext = amplitude * sin(omega * t) on each axis",
    )
    stiffness: float = key(
        positive("N/m"),
        default=2500.0,
        doc="K_f of the PD that tracks the proxy (nominal mass 1 kg); 2500: 50 rad/s",
    )
    damping: float = key(
        non_negative("N s/m"),
        default=100.0,
        doc="D_f of the PD that tracks the proxy; 100: critical damping with 2500 N/m",
    )


@dataclass(frozen=True, kw_only=True)
class Point3DFollowerSpec(Point2DFollowerSpec):
    """A tool point in space behind the proxy (the paper's Simulations 2-3 as it gives them):
    the double integrator of Simulation 1 in 3-D, its collisions judged between the tool
    point and the objects' true geometry."""

    planar: ClassVar[bool] = False


@dataclass(frozen=True, kw_only=True)
class FrankaFollowerSpec(FollowerSpec):
    """A Franka arm over libfranka's network protocol (`sandbox.follower.franka`), tool point
    at its end effector, orientation held downward. Its limits are applied before anything is
    sent to the arm, and lie below Franka's own (1.7 m/s, 13 m/s^2)."""

    host: str = key(
        Text(),
        default="127.0.0.1",
        doc="The arm's address (its FCI); the default 127.0.0.1 is a local franky-sim",
    )
    workspace_low: np.ndarray = key(
        Vector(),
        default_factory=lambda: frozen([0.2, -0.5, 0.05]),
        doc="Low corner of the box the tool point is kept in, arm base frame",
    )
    workspace_high: np.ndarray = key(
        Vector(),
        default_factory=lambda: frozen([0.8, 0.5, 0.8]),
        doc="High corner of the box the tool point is kept in, arm base frame",
    )
    max_speed: float = key(
        Number(unit="m/s", low=0.0, low_open=True, high=1.0),
        default=0.5,
        doc="Largest tool-point speed sent to the arm",
    )
    max_acceleration: float = key(
        Number(unit="m/s^2", low=0.0, low_open=True, high=8.0),
        default=4.0,
        doc="Largest change of the sent tool-point velocity per second",
    )
    gain: float = key(
        Number(unit="1/s", low=0.0, low_open=True, high=80.0),
        default=40.0,
        doc="Position feedback of the velocity sent: v = v_proxy + gain (p_proxy - p_f)",
    )
    auto_recover: bool = key(
        Flag(),
        default=False,
        doc="Headless runs: recover from the arm's reflex and go on, instead of ending the run",
    )


#: robot -> its follower spec; the `robot` key's allowed values.
FOLLOWER_SPECS: dict[str, type[FollowerSpec]] = {
    "panda": PandaFollowerSpec,
    "point2d": Point2DFollowerSpec,
    "point3d": Point3DFollowerSpec,
    "franka": FrankaFollowerSpec,
}
ROBOTS: tuple[str, ...] = tuple(FOLLOWER_SPECS)
PLANAR_ROBOTS: tuple[str, ...] = tuple(r for r, spec in FOLLOWER_SPECS.items() if spec.planar)
POINT = Point(planar_for=PLANAR_ROBOTS)


# --- leaders -------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Waypoint:
    """One point of the leader's path."""

    t: float = key(non_negative("s"), doc="Time; strictly after the previous waypoint's")
    p: np.ndarray = key(POINT, doc="Tool-point reference, world frame")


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


@dataclass(frozen=True, kw_only=True)
class ScriptedLeaderSpec(LeaderSpec):
    """Piecewise-linear waypoints in time, held after the last; gripper events (Panda)."""

    kind: str = field(default="scripted", init=False)
    waypoints: tuple[Waypoint, ...] = key(
        WAYPOINTS, doc="The path: piecewise-linear in time, held after the last waypoint"
    )
    gripper: tuple[GripperEvent, ...] = key(
        Items(GripperEvent, times="t"),
        default=(),
        only_for={"robot": ("panda", "franka")},
        doc="Gripper events, in time order",
    )


@dataclass(frozen=True, kw_only=True)
class GizmoLeaderSpec(LeaderSpec):
    """The browser's transform gizmo (`serve`)."""

    kind: str = field(default="gizmo", init=False)


@dataclass(frozen=True, kw_only=True)
class DeviceLeaderSpec(LeaderSpec):
    """A leader device streaming in real time: world = offset + scale * device."""

    scale: float = key(positive(), default=1.0, doc="world = offset + scale * device")
    offset: np.ndarray = key(
        POINT, default_factory=lambda: frozen(np.zeros(3)), doc="world = offset + scale * device"
    )
    timeout_s: float = key(
        positive("s"), default=0.1, doc="No valid sample for this long makes the leader stale"
    )


@dataclass(frozen=True, kw_only=True)
class SerialLeaderSpec(DeviceLeaderSpec):
    """A device speaking the `$LDR`/`$FBK` protocol on a serial port (CONTRACT section 5)."""

    kind: str = field(default="serial", init=False)
    port: str = key(
        Text(), doc="Serial device (/dev/ttyACM0, COM3) or a pyserial URL (socket://host:port)"
    )
    baud: int = key(Integer(unit="bit/s", low=0, low_open=True), default=115200, doc="Bit rate")


@dataclass(frozen=True, kw_only=True)
class HaptionLeaderSpec(DeviceLeaderSpec):
    """A Haption Virtuose arm through its VirtuoseAPI library, with force feedback."""

    kind: str = field(default="haption", init=False)
    library: str | None = key(
        Text(),
        default=None,
        doc="The VirtuoseAPI shared library; absent: $SANDBOX_VIRTUOSE_LIB",
    )
    address: str = key(
        Text(), default="127.0.0.1#53210", doc="The controller, ip#port as virtOpen takes it"
    )
    gripper_button: int = key(
        Integer(low=0), default=1, doc="The button that closes the gripper while pressed"
    )


@dataclass(frozen=True, kw_only=True)
class ReplayLeaderSpec(LeaderSpec):
    """The leader samples of a recording (`run --record`), played back."""

    kind: str = field(default="replay", init=False)
    file: str = key(Text(), doc="The recording (MCAP), relative to the scene file")


@dataclass(frozen=True, kw_only=True)
class MoveSpec:
    """One move of the pick-and-place operator."""

    ball: str = key(Text(), doc="The ball to pick (a movable sphere)")
    over: str = key(Text(), doc="The ball to carry it over; it is put down beyond it")


@dataclass(frozen=True, kw_only=True)
class PickPlaceLeaderSpec(LeaderSpec):
    """A scripted operator that plans its path from where the balls are
    (`sandbox.leader.planner`): for each move, pick the ball, carry it low over the other
    and put it down beyond it. The first waypoint, if any, is where it starts."""

    kind: str = field(default="pick_and_place", init=False)
    moves: tuple[MoveSpec, ...] = key(
        Items(MoveSpec, non_empty=True),
        only_for={"robot": ("panda",)},
        doc="The moves, in order",
    )


#: kind -> its leader spec; the `leader.kind` key's allowed values.
LEADER_SPECS: dict[str, type[LeaderSpec]] = {
    spec.kind: spec
    for spec in (
        ScriptedLeaderSpec,
        GizmoLeaderSpec,
        SerialLeaderSpec,
        HaptionLeaderSpec,
        ReplayLeaderSpec,
        PickPlaceLeaderSpec,
    )
}
LEADER_KINDS: tuple[str, ...] = tuple(LEADER_SPECS)
DEVICE_KINDS: tuple[str, ...] = tuple(
    kind for kind, spec in LEADER_SPECS.items() if issubclass(spec, DeviceLeaderSpec)
)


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
        "piecewise-linear in time, held after the last; it needs movable: false",
    )

    def __post_init__(self) -> None:
        if self.waypoints and not self.waypoints[0].t > 0.0:
            raise ConfigError(
                "waypoints must start after t = 0 s: the object is at its `position` at t = 0, "
                f"got a first waypoint at t = {show(self.waypoints[0].t)}"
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
        times = frozen([0.0, *(w.t for w in self.waypoints)])
        return times, frozen([self.position, *(w.p for w in self.waypoints)])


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
        Choice(ROBOTS),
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
        default_factory=PandaFollowerSpec,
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
