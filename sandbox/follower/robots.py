"""The robots a scene can name (`robot`): each one's spec, checks and builder.

A `Robot` is everything the rest of the sandbox knows of a robot: the dataclass of its
`follower:` keys, what a scene must satisfy before a run (the Panda's reach, a Franka's
workspace box), how to build its follower (and the simulated world it lives in), and, for a
real arm, how a headless run watches it and reports it. `sandbox.registry.ROBOTS` holds them; the simulator
and franky are imported by the builders, so a point robot's run never loads PyBullet.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from sandbox.errors import SandboxError, SceneError
from sandbox.follower.base import Follower
from sandbox.safety.config import workspace_box
from sandbox.safety.physical import CollisionModel, Limits
from sandbox.scene.keys import Flag, Number, Section, Text, Vector, key
from sandbox.scene.model import FollowerSpec, Scene, frozen, non_negative, positive

if TYPE_CHECKING:
    from sandbox.sim.world import World

PANDA_SUBSTEPS = 1  # physics steps per control tick (the physics at the 500 Hz control rate)


# --- the robots' `follower:` keys ----------------------------------------------------------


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


@dataclass(frozen=True)
class Robot:
    """One robot.

    Attributes:
        name: Its `robot` name.
        spec: The dataclass of its `follower:` keys.
        build: build(scene) -> (follower, the world it lives in or None).
        check: check(scene) raises SceneError for what a scene file cannot say for itself.
        real: A real arm: always paced to the wall clock, no true geometry of its links (the
            judges that need it report null), and watched by `halted` and `failure`.
        halted: halted(follower, scene) -> whether a headless run ends at this tick.
        report: report(follower) -> what `metrics.json` says of it (`follower`).
        failure: failure(follower, scene, t) -> the error a run that ended at t [s] raises,
            or None.
        urdf: urdf() -> the model the page draws it with (its visual meshes); None: a
            point, drawn as the tool point alone.
        simulated: It lives in the simulated world with the objects' bodies (which the
            loop can move).
        yaw: yaw(scene) -> the gripper's yaw about world z at the start [rad].
        collision: collision() -> its collision spheres for the physical barriers; None: a
            point.
        limits: limits(scene) -> its table and workspace (`safety.workspace` overrides the
            workspace box).
    """

    name: str
    spec: type[FollowerSpec]
    build: Callable[[Scene], tuple[Follower, World | None]]
    check: Callable[[Scene], None] = lambda scene: None
    real: bool = False
    halted: Callable[[Any, Scene], bool] | None = None
    report: Callable[[Any], dict[str, Any]] | None = None
    failure: Callable[[Any, Scene, float], Exception | None] | None = None
    urdf: Callable[[], str] | None = None
    simulated: bool = False
    yaw: Callable[[Scene], float] = lambda scene: 0.0
    collision: Callable[[], CollisionModel] | None = None
    limits: Callable[[Scene], Limits] = lambda scene: _workspace(scene, Limits())

    @property
    def planar(self) -> bool:
        """It lives in the x-y plane."""
        return self.spec.planar


# --- the Panda -------------------------------------------------------------------------------


def _workspace(scene: Scene, limits: Limits) -> Limits:
    """`limits` with the scene's `safety.workspace` box, if it gives one."""
    if scene.safety.workspace is None:
        return limits
    low, high = workspace_box(scene.safety.workspace)
    return dataclasses.replace(limits, low=np.array(low), high=np.array(high))


#: The Panda's workspace for the tool point with the gripper down (`safety.workspace`'s
#: default): a box the arm reaches everywhere within the reach sphere (tests/test_hand.py),
#: and that sphere, fitted to the reach measured from the shoulder (0.85 m at 8 cm above
#: the ground, 0.78 m at the shoulder's height, 0.70 m 21 cm above it).
PANDA_WORKSPACE = (np.array([0.3, -0.5, 0.0]), np.array([0.7, 0.5, 0.6]))
PANDA_REACH = (np.array([0.0, 0.0, 0.11]), 0.79)


def _panda_limits(scene: Scene) -> Limits:
    low, high = PANDA_WORKSPACE
    centre, radius = PANDA_REACH
    return _workspace(
        scene, Limits(table=0.0, low=low, high=high, reach_center=centre, reach_radius=radius)
    )


def _panda_collision() -> CollisionModel:
    from sandbox.follower.hand import collision_model

    return collision_model()


def check_reach(scene: Scene) -> None:
    """Refuse a Panda scene whose scripted path leaves the arm's reach (gripper down), when
    the physical barriers are off (on, they keep the proxy within the workspace).

    Raises:
        SceneError: Naming the first waypoint out of reach.
    """
    if scene.safety.physical_barriers:
        return
    from sandbox.follower.panda import reachable
    from sandbox.registry import LEADERS

    spec = scene.follower
    assert isinstance(spec, PandaFollowerSpec)
    yaw = math.radians(spec.gripper_yaw_deg)
    path = LEADERS[scene.leader.kind].path
    points = path(scene)[1] if path is not None else scene.leader.points
    planned = not np.array_equal(points, scene.leader.points)  # not the scene's waypoints
    for i, point in enumerate(points):
        if not reachable(point, yaw=yaw):
            shown = ", ".join(f"{x:g}" for x in point)
            where = f"the planned path's waypoint {i}, " if planned else ""
            raise SceneError(
                scene.source,
                "leader.moves" if planned else f"leader.waypoints[{i}].p",
                f"{where}[{shown}] is out of the Panda's reach with the gripper pointing down; "
                "reachable points lie within about 0.85 m of the shoulder (0, 0, 0.333) and "
                "0.15 m or more from the base axis, above the ground (with "
                "safety.physical_barriers: true the proxy stays in the workspace instead)",
            )


def _panda(scene: Scene) -> tuple[Follower, World | None]:
    from sandbox.follower.panda import PandaFollower
    from sandbox.sim.world import World

    spec = scene.follower
    assert isinstance(spec, PandaFollowerSpec)
    check_reach(scene)
    world = World(scene.objects, dt_physics=scene.dt / PANDA_SUBSTEPS)
    follower = PandaFollower(
        world,
        rate_hz=scene.rate_hz,
        substeps=PANDA_SUBSTEPS,
        payload=spec.payload,
        yaw=math.radians(spec.gripper_yaw_deg),
    )
    return follower, world


# --- the point robots ------------------------------------------------------------------------


def _point(scene: Scene) -> tuple[Follower, World | None]:
    from sandbox.follower.point import PointFollower

    spec = scene.follower
    assert isinstance(spec, Point2DFollowerSpec)
    disturbance = spec.disturbance
    follower = PointFollower(
        dt=scene.dt,
        mass_error=spec.mass_error,
        amplitude=disturbance.amplitude if disturbance else 0.0,
        omega=disturbance.omega if disturbance else 1.0,
        stiffness=spec.stiffness,
        damping=spec.damping,
        planar=spec.planar,
    )
    return follower, None


# --- a real Franka -------------------------------------------------------------------------


def check_workspace(scene: Scene) -> None:
    """Refuse a Franka workspace whose low corner is not below its high corner on every axis.

    Raises:
        SceneError: Naming `follower.workspace_high`.
    """
    spec = scene.follower
    assert isinstance(spec, FrankaFollowerSpec)
    if not np.all(spec.workspace_low < spec.workspace_high):
        raise SceneError(
            scene.source,
            "follower.workspace_high",
            f"{spec.workspace_high.tolist()} must exceed workspace_low "
            f"{spec.workspace_low.tolist()} on every axis",
        )


def _franka_limits(scene: Scene) -> Limits:
    """The table at the base's height and the follower's workspace box."""
    spec = scene.follower
    assert isinstance(spec, FrankaFollowerSpec)
    limits = Limits(table=0.0, low=spec.workspace_low, high=spec.workspace_high)
    return _workspace(scene, limits)


def _franka(scene: Scene) -> tuple[Follower, World | None]:
    from sandbox.follower.franka import ArmLimits, FrankaFollower

    spec = scene.follower
    assert isinstance(spec, FrankaFollowerSpec)
    check_workspace(scene)
    limits = ArmLimits(
        low=spec.workspace_low,
        high=spec.workspace_high,
        max_speed=spec.max_speed,
        max_acceleration=spec.max_acceleration,
        gain=spec.gain,
    )
    try:
        return FrankaFollower(spec.host, dt=scene.dt, limits=limits), None
    except SandboxError as e:  # the arm does not answer: name the file it came from
        raise SandboxError(f"{scene.source}: {e}") from e


def arm_halted(arm: Any, scene: Scene) -> bool:
    """Whether a headless run of a real arm ends here: the arm is lost, or stopped (a reflex)
    and the scene does not ask to recover (then recovery is asked, and the run goes on)."""
    if arm.status == "lost":
        return True
    if arm.status == "stopped":
        spec = scene.follower
        if not (isinstance(spec, FrankaFollowerSpec) and spec.auto_recover):
            return True
        arm.recover()
    return False


def _arm_report(arm: Any) -> dict[str, Any]:
    return {"kind": "franka", "host": arm.host, **arm.link_stats()}


def _arm_failure(arm: Any, scene: Scene, t: float) -> Exception | None:
    if arm.status == "ok":
        return None
    from sandbox.follower.franka import ArmError

    return ArmError(
        f"{scene.source}: franka at {arm.host} {arm.status} at t = {t:.3f} s: {arm.error}"
    )


def _panda_yaw(scene: Scene) -> float:
    spec = scene.follower
    assert isinstance(spec, PandaFollowerSpec)
    return math.radians(spec.gripper_yaw_deg)


def _panda_urdf() -> str:
    from sandbox.follower.panda import urdf_path

    return urdf_path()


BUILTIN: tuple[Robot, ...] = (
    Robot(
        "panda",
        PandaFollowerSpec,
        _panda,
        check=check_reach,
        urdf=_panda_urdf,
        simulated=True,
        yaw=_panda_yaw,
        collision=_panda_collision,
        limits=_panda_limits,
    ),
    Robot("point2d", Point2DFollowerSpec, _point),
    Robot("point3d", Point3DFollowerSpec, _point),
    Robot(
        "franka",
        FrankaFollowerSpec,
        _franka,
        check=check_workspace,
        real=True,
        halted=arm_halted,
        report=_arm_report,
        failure=_arm_failure,
        urdf=_panda_urdf,  # a Franka is drawn with the Panda's meshes
        collision=_panda_collision,
        limits=_franka_limits,
    ),
)
