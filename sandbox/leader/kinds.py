"""The leader kinds a scene can name (`leader.kind`): each one's spec, start and builder.

A `LeaderKind` is everything the rest of the sandbox knows of a kind: the dataclass of its
scene keys (`spec`, which the validator and the JSON Schema read), where a run starts when
the scene gives no waypoint, its scripted path if it has one, whether it streams in real
time, and how to build it. `sandbox.registry.LEADERS` holds the built-in kinds (`BUILTIN`
here, and `replay` from the recordings' folder) and the installed plugins' (entry-point group
`sandbox.leaders`: `make(options, start) -> leader`, with the keys of `PluginLeaderSpec`).
The device modules are imported by their builders, so pyserial and ctypes load only then.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sandbox.errors import ConfigError, SceneError
from sandbox.leader.base import Leader, LeaderSample
from sandbox.registry import LEADERS, ROBOTS, PluginInfo
from sandbox.scene.keys import Integer, Items, Options, Text, key
from sandbox.scene.model import (
    POINT,
    START,
    WAYPOINTS,
    GripperEvent,
    LeaderSpec,
    Scene,
    Waypoint,
    frozen,
    positive,
)

#: (k,) times [s], (k, 3) points [m], (t [s], closed) gripper events of a scripted path.
ScriptedPath = tuple[np.ndarray, np.ndarray, list[tuple[float, bool]]]

DEFAULT_START = (0.45, 0.0, 0.3)  # [m] tool point when a scene's leader says nothing


@dataclass(frozen=True)
class LeaderKind:
    """One leader kind.

    Attributes:
        name: Its `leader.kind`.
        spec: The dataclass of its scene keys.
        build: build(scene, start) -> the leader, its device opened; None: only `serve`
            can drive it (the gizmo).
        start: start(scene) -> (3,) where a run starts when the scene's leader has no
            waypoint and no `start` [m]; None: `DEFAULT_START`.
        path: path(scene) -> its scripted path; None: not scripted (the reference path a
            run's path error is measured to is then its waypoints).
        realtime: It streams in real time: a headless run is paced to the wall clock.
        plugin: The plugin that provides it; None: built in.
    """

    name: str
    spec: type[LeaderSpec]
    build: Callable[[Scene, np.ndarray], Leader] | None
    start: Callable[[Scene], np.ndarray] | None = None
    path: Callable[[Scene], ScriptedPath] | None = None
    realtime: bool = False
    plugin: PluginInfo | None = None


# --- the built-in kinds' scene keys ---------------------------------------------------------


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
    start: np.ndarray | None = START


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
    start: np.ndarray | None = START


@dataclass(frozen=True, kw_only=True)
class SerialLeaderSpec(DeviceLeaderSpec):
    """A device speaking the `$LDR`/`$FBK` protocol on a serial port (`docs/devices.md`)."""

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


@dataclass(frozen=True, kw_only=True)
class PluginLeaderSpec(LeaderSpec):
    """A leader kind an installed plugin adds (`python -m sandbox plugins`)."""

    options: dict[str, Any] = key(
        Options(), default_factory=dict, doc="The plugin's own parameters, handed to its factory"
    )
    start: np.ndarray | None = START


def start_of(scene: Scene) -> np.ndarray:
    """(3,) where a run of `scene` starts [m]: the leader's first waypoint, else its `start`,
    else where its kind starts, else `DEFAULT_START`."""
    spec = scene.leader
    if len(spec.points):
        return np.array(spec.points[0], dtype=float)
    given = getattr(spec, "start", None)
    if given is not None:
        return np.array(given, dtype=float)
    kind = LEADERS[spec.kind]
    return kind.start(scene) if kind.start is not None else np.array(DEFAULT_START)


# --- the built-in kinds ----------------------------------------------------------------------


def scripted_path(scene: Scene) -> ScriptedPath:
    """The path of a scripted leader: its waypoints and gripper events."""
    spec = scene.leader
    assert isinstance(spec, ScriptedLeaderSpec)
    return spec.times, spec.points, [(e.t, e.action == "close") for e in spec.gripper]


def planned_path(scene: Scene) -> ScriptedPath:
    """The path of a pick-and-place operator, planned from the objects where the scene puts
    them (`sandbox.leader.planner`).

    Raises:
        SceneError: A move names no movable sphere of the scene.
    """
    script = _plan(scene)
    times = np.array([w["t"] for w in script.waypoints])
    points = np.array([w["p"] for w in script.waypoints])
    return times, points, [(g["t"], g["action"] == "close") for g in script.gripper]


def planned_yaws(scene: Scene) -> np.ndarray:
    """(k,) the pick-and-place operator's gripper yaw at its waypoints [rad] (a waypoint
    without one keeping the previous one's)."""
    yaws, yaw = [], 0.0
    for w in _plan(scene).waypoints:
        yaw = math.radians(w["yaw_deg"]) if "yaw_deg" in w else yaw
        yaws.append(yaw)
    return np.array(yaws)


def _plan(scene: Scene):  # -> planner.Plan
    from sandbox.leader.planner import START, Ball, plan

    spec = scene.leader
    assert isinstance(spec, PickPlaceLeaderSpec)
    balls = {o.name: o for o in scene.objects if o.shape == "sphere" and o.movable}
    for i, move in enumerate(spec.moves):
        for role in ("ball", "over"):
            name = getattr(move, role)
            if name not in balls:
                raise SceneError(
                    scene.source,
                    f"leader.moves[{i}].{role}",
                    f"{name!r} is not a movable sphere of the scene; movable "
                    f"spheres: {', '.join(balls) or 'none'}",
                )
    return plan(
        [
            Ball(o.name, float(o.position[0]), float(o.position[1]), float(o.radius or 0.0))
            for o in balls.values()
        ],
        [(m.ball, m.over) for m in spec.moves],
        start=spec.points[0] if len(spec.points) else START,
        yaw=ROBOTS[scene.robot].yaw(scene),
    )


def _scripted(scene: Scene, start: np.ndarray) -> Leader:
    from sandbox.leader.scripted import ScriptedLeader

    path = LEADERS[scene.leader.kind].path
    assert path is not None
    times, points, events = path(scene)
    speed = scene.leader.operator.speed_scale  # times divided by it (exactly 1: unchanged)
    if path is scripted_path:
        yaws = scene.leader.yaws(ROBOTS[scene.robot].yaw(scene))
    else:
        yaws = planned_yaws(scene) if path is planned_path else None
    return ScriptedLeader(times / speed, points, [(t / speed, c) for t, c in events], yaws)


def _planner_start(scene: Scene) -> np.ndarray:
    from sandbox.leader.planner import START

    return np.array(START, dtype=float)


def _device_mapping(scene: Scene, start: np.ndarray) -> dict[str, Any]:
    """What every device leader takes: the held start, world = offset + scale * device, and
    the scene's gripper yaw a device's own is added to."""
    spec = scene.leader
    assert isinstance(spec, DeviceLeaderSpec)
    return {
        "start": start.tolist(),
        "scale": spec.scale,
        "offset": spec.offset.tolist(),
        "timeout_s": spec.timeout_s,
        "yaw_offset": ROBOTS[scene.robot].yaw(scene),
    }


def _serial(scene: Scene, start: np.ndarray) -> Leader:
    from sandbox.leader.serial import SerialLeader

    spec = scene.leader
    assert isinstance(spec, SerialLeaderSpec)
    device = SerialLeader(spec.port, baud=spec.baud, **_device_mapping(scene, start))
    device.start()
    return device


def _haption(scene: Scene, start: np.ndarray) -> Leader:
    from sandbox.leader.haption import HaptionLeader, library_path

    spec = scene.leader
    assert isinstance(spec, HaptionLeaderSpec)
    device = HaptionLeader(
        library=library_path(spec.library),
        address=spec.address,
        time_step=scene.dt,
        gripper_button=spec.gripper_button,
        **_device_mapping(scene, start),
    )
    device.start()
    return device


BUILTIN: tuple[LeaderKind, ...] = (
    LeaderKind("scripted", ScriptedLeaderSpec, _scripted, path=scripted_path),
    LeaderKind("gizmo", GizmoLeaderSpec, None),
    LeaderKind("serial", SerialLeaderSpec, _serial, realtime=True),
    LeaderKind("haption", HaptionLeaderSpec, _haption, realtime=True),
    LeaderKind(
        "pick_and_place", PickPlaceLeaderSpec, _scripted, start=_planner_start, path=planned_path
    ),
)
assert all(issubclass(k.spec, DeviceLeaderSpec) == k.realtime for k in BUILTIN)


# --- the plugins' kinds ----------------------------------------------------------------------


class PluginLeader:
    """A plugin's leader as the loop sees it: what it returns is checked, and a failure
    (an exception, a sample that is not a position of 3 finite numbers) holds the reference
    from then on, is `error` and goes to `on_error`: the proxy brakes, a headless run ends
    and `serve` shows it.

    Args:
        name: The kind.
        leader: The plugin's leader.
        start: (3,) the reference held before its first good sample [m].
        label: How messages name it.
    """

    def __init__(self, name: str, leader: Any, start: np.ndarray, *, label: str = "") -> None:
        self.name = name
        self.label = label or f"leader kind {name!r}"
        self.leader = leader
        self.error: str | None = None
        #: Called with `error` when it fails, before the tick's safety step (the session
        #: brakes the proxy: `SafetyLayer.halt`).
        self.on_error: Callable[[str], None] | None = None
        self._held = LeaderSample(position=np.array(start, dtype=float), stale=True)

    def sample(self, t: float) -> LeaderSample:
        if self.error is None:
            try:
                sample = self.leader.sample(t)
                position = np.asarray(sample.position, dtype=float)
                if position.shape != (3,) or not np.all(np.isfinite(position)):
                    raise ValueError(
                        f"sample().position must be 3 finite numbers, got {position!r}"
                    )
                yaw = sample.yaw
                if yaw is not None and not math.isfinite(yaw):
                    raise ValueError(f"sample().yaw must be finite or None, got {yaw!r}")
                self._held = sample._replace(position=position, stale=False)
                return sample._replace(position=position)
            except Exception as e:  # a plugin's failure: hold the reference, say so once
                self.error = f"{self.label}: {type(e).__name__}: {e}"
                if self.on_error is not None:
                    self.on_error(self.error)
        return self._held._replace(stale=True)

    def close(self) -> None:
        close = getattr(self.leader, "close", None)
        if close is not None:
            close()


def plugin_kind(name: str, factory: Any, info: PluginInfo) -> LeaderKind:
    """The kind of a plugin's leader factory, make(options, start) -> leader."""
    spec = dataclasses.make_dataclass(
        f"PluginLeaderSpec_{name}",
        [("kind", str, dataclasses.field(default=name, init=False))],
        bases=(PluginLeaderSpec,),
        frozen=True,
        kw_only=True,
    )
    spec.__doc__ = PluginLeaderSpec.__doc__

    def build(scene: Scene, start: np.ndarray) -> Leader:
        options = getattr(scene.leader, "options", {})
        try:
            leader = factory(dict(options), start.copy())
        except (ConfigError, ValueError) as e:
            raise SceneError(scene.source, "leader.options", str(e)) from e
        if not callable(getattr(leader, "sample", None)):
            raise SceneError(
                scene.source, "leader.options", f"{name}: make() returned {leader!r}, no sample()"
            )
        label = f"leader kind {name!r} (plugin {info.package} {info.version})"
        return PluginLeader(name, leader, start, label=label)

    return LeaderKind(name, spec, build, plugin=info)
