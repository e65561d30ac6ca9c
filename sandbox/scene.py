"""Scene files (CONTRACT section 1): YAML -> frozen dataclasses, validation, `--set` overrides.

`load_scene` reads a file, applies `--set KEY=VALUE` overrides and validates the whole schema;
`scene_from_dict` validates an already parsed mapping; `apply_overrides` only applies overrides.
Arrays are read-only numpy arrays so a loaded scene can be shared freely.

Every problem raises `SceneError(source, key, message)`, printed as
`<source>: <key path>: <message>`, the key path in `objects[2].radius` form. One wording per
kind of problem:

- wrong type or out of range: `must be <what is allowed>, got <found>`, e.g.
  `must be a number > 0 [m], got -0.01` or `must be true or false, got 'yes' (a string)`
  (found values other than numbers and null carry their type);
- not one of a set: `'cube' is not allowed; allowed: box, sphere`;
- unknown key: `unknown key; allowed: <every key of that mapping>`;
- missing key: `required key missing`, or `required key missing for kind 'scripted'`;
- a key of another variant: `not allowed for robot 'point2d'; only for robot 'panda'`;
- `duplicate name 'b1' (also objects[0])`;
- `times must be strictly increasing, got 3.0 after 3.0`;
- a `--set` path that does not exist: `no item 'o9' in objects; allowed: o1, o2 or an index
  0..1`;
- files: `no such file`, `invalid YAML at line 3, column 7: <the parser's problem>`.

Range errors of the safety parameters come from `SafetyConfig` itself (its `ConfigError`,
re-keyed to `safety.<field>`), so the ranges live in one place.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import re
import typing
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NoReturn

import numpy as np
import yaml

from sandbox.errors import ConfigError, SceneError
from sandbox.safety import config
from sandbox.safety.config import SafetyConfig

Robot = Literal["panda", "point2d"]
LeaderKind = Literal["scripted", "gizmo", "serial", "haption", "replay"]


@dataclass(frozen=True)
class Payload:
    """Unmodelled swinging payload hung from the Panda's hand (Experiment 1)."""

    mass: float  # [kg]
    length: float  # pendulum length below the hand [m]


@dataclass(frozen=True)
class Disturbance:
    """point2d external force f_ext = amplitude * sin(omega * t) on each axis (Simulation 1)."""

    amplitude: float  # [N]
    omega: float  # [rad/s]


@dataclass(frozen=True)
class FollowerSpec:
    payload: Payload | None = None  # panda only
    gripper_yaw_deg: float = 0.0  # panda only: turn of the downward gripper about world z [deg]
    mass_error: float = 0.0  # point2d only: delta m added to the nominal mass 1 [kg]
    disturbance: Disturbance | None = None  # point2d only


@dataclass(frozen=True)
class GripperEvent:
    t: float  # [s]
    action: Literal["open", "close"]


@dataclass(frozen=True)
class LeaderSpec:
    kind: LeaderKind = "scripted"
    times: np.ndarray = field(
        default_factory=lambda: _frozen(np.zeros(0))
    )  # (k,) [s], strictly increasing
    points: np.ndarray = field(default_factory=lambda: _frozen(np.zeros((0, 3))))  # (k, 3) [m]
    gripper: tuple[GripperEvent, ...] = ()
    port: str | None = None  # serial
    baud: int = 115200  # serial
    scale: float = 1.0  # serial, haption: world = offset + scale * device
    offset: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(3)))  # devices [m]
    timeout_s: float = 0.1  # devices: no valid sample for this long makes the leader stale
    library: str | None = None  # haption: VirtuoseAPI shared library; None: $SANDBOX_VIRTUOSE_LIB
    address: str = "127.0.0.1#53210"  # haption: virtOpen's controller address (ip#port)
    gripper_button: int = 1  # haption: the device button that closes the gripper
    feedback_scale: float = 1.0  # haptic force [N] per newton the safety layer takes away
    feedback_limit: float = 5.0  # largest haptic force [N]
    file: str | None = None  # replay: path of the recording


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    shape: Literal["box", "sphere"]
    position: np.ndarray  # (3,) centre [m]
    size: np.ndarray | None = None  # box: (3,) full extents [m]
    radius: float | None = None  # sphere [m]
    color: tuple[float, float, float] = (0.5, 0.5, 0.5)  # rgb in 0..1
    role: Literal["obstacle", "object"] = "obstacle"
    boundary_radius: float | None = None  # r0 of its safety sphere [m]; None: no boundary
    movable: bool = False
    mass: float = 0.05  # [kg]
    adaptation: dict[str, float | None] = field(default_factory=dict)  # per-boundary overrides


@dataclass(frozen=True)
class CameraSpec:
    position: np.ndarray = field(default_factory=lambda: _frozen([1.0, 0.0, 0.8]))
    target: np.ndarray = field(default_factory=lambda: _frozen([0.45, 0.0, 0.0]))
    width: int = 320
    height: int = 240
    fov_deg: float = 60.0
    rate_hz: float = 15.0


@dataclass(frozen=True)
class PerceptionSpec:
    source: Literal["ground_truth", "camera"] = "ground_truth"
    camera: CameraSpec = field(default_factory=CameraSpec)


@dataclass(frozen=True)
class TaskSpec:
    kind: Literal["reach_goal", "sort_halves"]
    goal: np.ndarray | None = None  # reach_goal (3,) [m]
    tolerance: float = 0.01  # reach_goal [m]
    axis: Literal["x", "y"] = "y"  # sort_halves
    split: float = 0.0  # sort_halves [m]


@dataclass(frozen=True)
class Scene:
    version: int
    name: str
    robot: Robot
    source: str  # the file it came from (for messages)
    description: str = ""
    rate_hz: float = 500.0
    duration_s: float = 8.0
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    follower: FollowerSpec = field(default_factory=FollowerSpec)
    leader: LeaderSpec = field(default_factory=LeaderSpec)
    objects: tuple[ObjectSpec, ...] = ()
    perception: PerceptionSpec = field(default_factory=PerceptionSpec)
    task: TaskSpec | None = None

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz


# --------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------

SCENE_VERSION = 1
ROBOTS: tuple[str, ...] = typing.get_args(Robot)
LEADER_KINDS: tuple[str, ...] = typing.get_args(LeaderKind)
GRIPPER_ACTIONS: tuple[str, ...] = ("close", "open")
SHAPES: tuple[str, ...] = ("box", "sphere")
ROLES: tuple[str, ...] = ("obstacle", "object")
PERCEPTION_SOURCES: tuple[str, ...] = ("ground_truth", "camera")
TASK_KINDS: tuple[str, ...] = ("reach_goal", "sort_halves")
AXES: tuple[str, ...] = ("x", "y")

# The keys each mapping of the scene may hold, in the order CONTRACT section 1 lists them.
_SCENE_KEYS = (
    "version", "name", "description", "robot", "rate_hz", "duration_s",
    "safety", "follower", "leader", "objects", "perception", "task",
)  # fmt: skip
_FOLLOWER_KEYS = ("payload", "gripper_yaw_deg", "mass_error", "disturbance")
_PAYLOAD_KEYS = ("mass", "length")
_DISTURBANCE_KEYS = ("amplitude", "omega")
_SERIAL_KEYS = ("port", "baud")
_DEVICE_KEYS = ("scale", "offset", "timeout_s")  # every device leader: serial, haption
_DEVICE_KINDS = ("serial", "haption")
_HAPTION_KEYS = ("library", "address", "gripper_button")
_FEEDBACK_KEYS = ("feedback_scale", "feedback_limit")  # any kind: the browser draws it too
_LEADER_KEYS = (
    "kind", "waypoints", "gripper", *_SERIAL_KEYS, *_DEVICE_KEYS, *_HAPTION_KEYS, "file",
    *_FEEDBACK_KEYS,
)  # fmt: skip
_WAYPOINT_KEYS = ("t", "p")
_GRIPPER_KEYS = ("t", "action")
_OBJECT_KEYS = (
    "name", "shape", "size", "radius", "position", "color", "role", "boundary_radius",
    "movable", "mass", "adaptation",
)  # fmt: skip
_SHAPE_DIMENSION = {"box": "size", "sphere": "radius"}
_PERCEPTION_KEYS = ("source", "camera")
_CAMERA_KEYS = ("position", "target", "width", "height", "fov_deg", "rate_hz")
_TASK_KEYS = ("kind", "goal", "tolerance", "axis", "split")
_TASK_KEY_OWNER = {
    "goal": "reach_goal",
    "tolerance": "reach_goal",
    "axis": "sort_halves",
    "split": "sort_halves",
}

OVERRIDE_SOURCE = "--set"

_ABSENT: Any = object()  # a key the scene leaves out: the dataclass default applies


def load_scene(path: str | Path, overrides: Sequence[str] = ()) -> Scene:
    """Read, override and validate a scene file.

    Args:
        path: The scene's YAML file. A relative `leader.file` of a replay leader is read from
            the scene file's folder.
        overrides: `KEY=VALUE` strings of `--set` (see `apply_overrides`), applied in order
            before validation.

    Returns:
        The validated scene.

    Raises:
        SceneError: The file is missing, unreadable or not YAML, an override is malformed or
            names a path that does not exist, or the result does not validate. An invalid
            value that an override put there is reported with source `--set`.
    """
    source = str(path)
    data = _read_yaml(Path(path), source)
    if data is None:
        raise SceneError(
            source, "", "the file is empty; a scene needs at least version, name and leader"
        )
    _mapping(_At(source), data, _SCENE_KEYS)
    data, touched = _apply_overrides(data, overrides, OVERRIDE_SOURCE)
    try:
        return _resolve_replay_file(scene_from_dict(data, source), Path(path).parent)
    except SceneError as e:
        if any(_is_within(e.key, key) for key in touched):
            raise SceneError(OVERRIDE_SOURCE, e.key, e.message) from None
        raise


def scene_from_dict(data: object, source: str) -> Scene:
    """Validate an already parsed scene (the mapping a scene file holds).

    For `point2d` scenes the z of every point (waypoints, object positions, the goal, the
    serial offset) is stored as 0: the robot lives in the x-y plane.

    Args:
        data: The parsed YAML, normally a `dict`.
        source: Where it came from, named in every error (a file path, `--set`, a test name).

    Returns:
        The frozen scene.

    Raises:
        SceneError: The first value that does not validate, with its key path.
    """
    at = _At(source)
    top = _Section(at, data, _SCENE_KEYS, required=("version", "name", "leader"))
    version = top.get("version", _version)
    name = top.get("name", _string)
    description = top.get("description", _string, allow_empty=True)
    robot = top.get("robot", _choice, default="panda", allowed=ROBOTS)
    rate_hz = top.get("rate_hz", _number, unit="Hz", low=0.0, low_open=True)
    duration_s = top.get("duration_s", _number, unit="s", low=0.0, low_open=True)
    safety = top.section("safety", _safety)
    follower = top.section("follower", _follower, robot=robot)
    leader = top.get("leader", _leader, robot=robot)
    objects = top.section(
        "objects", _objects, safety=SafetyConfig() if safety is _ABSENT else safety, robot=robot
    )
    perception = top.section("perception", _perception)
    task = top.section("task", _task, robot=robot)
    return Scene(
        **_present(
            version=version,
            name=name,
            robot=robot,
            source=source,
            description=description,
            rate_hz=rate_hz,
            duration_s=duration_s,
            safety=safety,
            follower=follower,
            leader=leader,
            objects=objects,
            perception=perception,
            task=task,
        )
    )


def apply_overrides(
    data: Mapping[str, Any], overrides: Sequence[str], source: str = OVERRIDE_SOURCE
) -> dict[str, Any]:
    """Apply `--set KEY=VALUE` overrides to a parsed scene, without validating the result.

    KEY is a dotted path: `safety.proxy_mass`, `duration_s`, `objects.o1.boundary_radius`
    (a list item by its `name`), `objects.0.radius` or `leader.waypoints.1.t` (by index;
    a name wins over an index). Missing mapping keys are created, so `safety.proxy_mass=2`
    works on a scene without a `safety` section; list items must exist. VALUE is parsed as
    YAML: `2`, `true`, `red`, `[0.4, 0, 0.2]`, `{mass: 0.5, length: 0.1}`, `null`.

    Args:
        data: The parsed scene; not modified.
        overrides: `KEY=VALUE` strings, applied in order.
        source: Named in the errors.

    Returns:
        A deep copy of `data` with the overrides applied.

    Raises:
        SceneError: An override is not `KEY=VALUE`, its VALUE is not YAML, or its KEY goes
            through a list item or into a value that does not exist.
    """
    return _apply_overrides(data, overrides, source)[0]


# --- reading YAML ---------------------------------------------------------------------------


class _SceneLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` with two fixes for hand-written scene files.

    It reads `1e-3` as a number, as YAML 1.2 does (PyYAML's YAML 1.1 reads it as a string and
    wants `1.0e-3`), and it rejects a key given twice in one mapping instead of silently
    keeping the last.
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        first_line: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # `<<: *anchor` may legitimately be overridden
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, Hashable):
                continue  # the base class reports it
            if key in first_line:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"duplicate key {key!r} (first at line {first_line[key]})",
                    key_node.start_mark,
                )
            first_line[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


_SceneLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _read_yaml(path: Path, source: str) -> Any:
    """The parsed content of the file at `path`; any failure raises `SceneError`."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as e:
        raise SceneError(source, "", "no such file") from e
    except IsADirectoryError as e:
        raise SceneError(source, "", "is a directory, not a scene file") from e
    except UnicodeDecodeError as e:
        raise SceneError(source, "", f"not UTF-8 text ({e.reason} at byte {e.start})") from e
    except OSError as e:
        raise SceneError(source, "", f"cannot read the file: {e.strerror or e}") from e
    return _parse_yaml(text, _At(source), "")


def _parse_yaml(text: str, at: _At, where: str) -> Any:
    """`text` parsed by `_SceneLoader`; a syntax error raises `SceneError` at `at`."""
    try:
        return yaml.load(text, Loader=_SceneLoader)  # a SafeLoader subclass
    except yaml.YAMLError as e:
        problem = getattr(e, "problem", None) or str(e)
        mark = getattr(e, "problem_mark", None)
        if mark is not None:
            where += f" at line {mark.line + 1}, column {mark.column + 1}"
        context, context_mark = getattr(e, "context", None), getattr(e, "context_mark", None)
        if context and context_mark is not None:
            problem += f" ({context} at line {context_mark.line + 1})"
        raise SceneError(at.source, at.key, f"invalid YAML{where}: {problem}") from e


# --- overrides ------------------------------------------------------------------------------


def _apply_overrides(
    data: Mapping[str, Any], overrides: Sequence[str], source: str
) -> tuple[dict[str, Any], list[str]]:
    """The overridden copy and the key path (`objects[0].radius` form) each override set."""
    result = copy.deepcopy(dict(data))
    touched = []
    for text in overrides:
        segments, value = _parse_override(text, source)
        touched.append(_assign(result, segments, value, _At(source, ".".join(segments))))
    return result, touched


def _parse_override(text: str, source: str) -> tuple[list[str], Any]:
    """`KEY=VALUE` -> (KEY split at the dots, VALUE parsed as YAML)."""
    dotted, equals, raw = text.partition("=")
    segments = [segment.strip() for segment in dotted.split(".")]
    at = _At(source, ".".join(segments) if equals else text.strip())
    if not equals or not all(segments):
        at.fail(f"must be KEY=VALUE with a dotted KEY (e.g. safety.proxy_mass=2), got {text!r}")
    return segments, _parse_yaml(raw, at, f" in value {raw!r}")


def _assign(data: dict[str, Any], segments: list[str], value: Any, at: _At) -> str:
    """Set `value` at `segments` inside `data`; returns its key path in `a[0].b` form."""
    node: Any = data
    path = _At(at.source)
    for depth, segment in enumerate(segments):
        last = depth == len(segments) - 1
        if isinstance(node, dict):
            path = path.child(segment)
            if last:
                node[segment] = value
                return path.key
            if node.get(segment) is None:
                if _INDEX.fullmatch(segments[depth + 1]):
                    at.fail(f"no item {segments[depth + 1]!r} in {path.key}; it has no items")
                node[segment] = {}
        elif isinstance(node, list):
            index = _find_item(node, segment)
            if index is None:
                at.fail(f"no item {segment!r} in {path.key}; {_items_allowed(node)}")
            path = path.item(index)
            if last:
                node[index] = value
                return path.key
            segment = index
        else:
            at.fail(
                f"no item {segment!r} in {path.key}; it is {_found(node)}, not a mapping or a list"
            )
        node = node[segment]
    raise AssertionError("unreachable: segments is never empty")


_INDEX = re.compile(r"[0-9]+")


def _find_item(items: list[Any], segment: str) -> int | None:
    """Index of the item named `segment`, else of index `segment`, else None."""
    for index, item in enumerate(items):
        if isinstance(item, dict) and item.get("name") == segment:
            return index
    if _INDEX.fullmatch(segment) and int(segment) < len(items):
        return int(segment)
    return None


def _items_allowed(items: list[Any]) -> str:
    """What may name an item of `items`: `allowed: o1, o2 or an index 0..1`."""
    if not items:
        return "it has no items"
    names = [item["name"] for item in items if isinstance(item, dict) and "name" in item]
    indexes = "an index 0" if len(items) == 1 else f"an index 0..{len(items) - 1}"
    return "allowed: " + (f"{', '.join(map(str, names))} or {indexes}" if names else indexes)


def _is_within(key: str, prefix: str) -> bool:
    """Whether key path `key` is `prefix` or lies inside it."""
    return key == prefix or key.startswith((prefix + ".", prefix + "["))


def _resolve_replay_file(scene: Scene, folder: Path) -> Scene:
    """The scene with a replay leader's relative `file` made relative to `folder`; must exist."""
    if scene.leader.kind != "replay" or scene.leader.file is None:
        return scene
    file = Path(scene.leader.file)
    if not file.is_absolute():
        file = folder / file
    if not file.is_file():
        raise SceneError(scene.source, "leader.file", f"no such file: {file}")
    return dataclasses.replace(scene, leader=dataclasses.replace(scene.leader, file=str(file)))


# --- where a value is, what it looks like ---------------------------------------------------


@dataclass(frozen=True)
class _At:
    """Where a value sits: the source it came from and its key path (`objects[2].radius`)."""

    source: str
    key: str = ""

    def child(self, name: object) -> _At:
        return _At(self.source, f"{self.key}.{name}" if self.key else str(name))

    def item(self, index: int) -> _At:
        return _At(self.source, f"{self.key}[{index}]")

    def fail(self, message: str) -> NoReturn:
        raise SceneError(self.source, self.key, message)


def _show(value: object) -> str:
    """A value as the user wrote it (YAML spellings of null and booleans), cut to 60 chars."""
    if value is None:
        text = "null"
    elif isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(_show(item) for item in value) + "]"
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{_show(k)}: {_show(v)}" for k, v in value.items()) + "}"
    else:
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_TYPE_NAMES = {
    bool: "a boolean",
    str: "a string",
    list: "a list",
    tuple: "a list",
    dict: "a mapping",
}


def _found(value: object) -> str:
    """A found value for `got ...`: numbers and null as they are, anything else with its type."""
    if value is None or _is_number(value):
        return _show(value)
    return f"{_show(value)} ({_TYPE_NAMES.get(type(value), 'a ' + type(value).__name__)})"


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _range_text(
    low: float | None, high: float | None, low_open: bool, high_open: bool, unit: str
) -> str:
    """` > 0 [m]`, ` in [0, 1]`, ` in (0, 180) [deg]` or ``."""
    if low is not None and high is not None:
        text = f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        text = f" {'>' if low_open else '>='} {low:g}"
    elif high is not None:
        text = f" {'<' if high_open else '<='} {high:g}"
    else:
        text = ""
    return text + (f" [{unit}]" if unit else "")


def _within(
    value: float, low: float | None, high: float | None, low_open: bool, high_open: bool
) -> bool:
    if low is not None and (value <= low if low_open else value < low):
        return False
    return high is None or (value < high if high_open else value <= high)


def _frozen(values: Any) -> np.ndarray:
    """A read-only float array of `values`."""
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


# --- value checks: each takes (at, value, options) and returns the clean value --------------


def _number(
    at: _At,
    value: object,
    *,
    unit: str = "",
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    nullable: bool = False,
) -> float | None:
    """A finite number within the range, as a float (None for null when `nullable`)."""
    if nullable and value is None:
        return None
    number = None
    if _is_number(value):
        try:
            number = float(value)  # type: ignore[arg-type]
        except OverflowError:  # an integer beyond the float range
            number = math.inf
    if (
        number is not None
        and math.isfinite(number)
        and _within(number, low, high, low_open, high_open)
    ):
        return number
    kind = "a finite number" if number is not None and not math.isfinite(number) else "a number"
    expected = kind + _range_text(low, high, low_open, high_open, unit)
    at.fail(f"must be {expected}{' or null' if nullable else ''}, got {_found(value)}")


def _integer(
    at: _At, value: object, *, unit: str = "", low: float | None = None, low_open: bool = False
) -> int:
    if _is_number(value) and isinstance(value, int) and _within(value, low, None, low_open, False):
        return value
    at.fail(
        f"must be an integer{_range_text(low, None, low_open, False, unit)}, got {_found(value)}"
    )


def _string(at: _At, value: object, *, allow_empty: bool = False) -> str:
    if isinstance(value, str) and (allow_empty or value.strip()):
        return value
    at.fail(f"must be {'a' if allow_empty else 'a non-empty'} string, got {_found(value)}")


def _boolean(at: _At, value: object) -> bool:
    if isinstance(value, bool):
        return value
    at.fail(f"must be true or false, got {_found(value)}")


def _choice(at: _At, value: object, *, allowed: Sequence[str]) -> str:
    if isinstance(value, str) and value in allowed:
        return value
    at.fail(f"{_show(value)} is not allowed; allowed: {', '.join(allowed)}")


def _version(at: _At, value: object) -> int:
    if _is_number(value) and isinstance(value, int) and value == SCENE_VERSION:
        return value
    at.fail(f"must be {SCENE_VERSION} (the scene format this sandbox reads), got {_found(value)}")


def _list(at: _At, value: object, *, non_empty: bool = False) -> list[Any]:
    if isinstance(value, list | tuple) and (value or not non_empty):
        return list(value)
    at.fail(f"must be {'a non-empty' if non_empty else 'a'} list, got {_found(value)}")


def _mapping(
    at: _At, value: object, allowed: Sequence[str], required: Sequence[str] = ()
) -> dict[str, Any]:
    """`value` as a mapping; an unknown or a missing required key raises."""
    if not isinstance(value, dict):
        at.fail(f"must be a mapping (keys: {', '.join(allowed)}), got {_found(value)}")
    for name in value:
        if name not in allowed:
            at.child(name).fail(f"unknown key; allowed: {', '.join(allowed)}")
    for name in required:
        if name not in value:
            at.child(name).fail("required key missing")
    return value


def _vector3(
    at: _At, value: object, *, unit: str = "m", low: float | None = None, low_open: bool = False
) -> np.ndarray:
    """Three finite numbers as a read-only (3,) array."""
    if not isinstance(value, list | tuple) or len(value) != 3:
        expected = "a list of 3 numbers" + _range_text(low, None, low_open, False, unit)
        at.fail(f"must be {expected}, got {_found(value)}")
    return _frozen(
        [_number(at.item(i), v, unit=unit, low=low, low_open=low_open) for i, v in enumerate(value)]
    )


def _point(at: _At, value: object, *, robot: str) -> np.ndarray:
    """A point [m], (3,); z is set to 0 for the planar `point2d` robot."""
    point = _vector3(at, value, unit="m")
    return _frozen([point[0], point[1], 0.0]) if robot == "point2d" else point


def _color(at: _At, value: object) -> tuple[float, float, float]:
    """A CSS colour name (any case) or [r, g, b] in 0..1, as an rgb tuple in 0..1."""
    if isinstance(value, str) and value.strip().lower() in _css_colors():
        return _css_colors()[value.strip().lower()]
    if isinstance(value, list | tuple) and len(value) == 3 and all(map(_is_number, value)):
        r, g, b = (_number(at.item(i), v, low=0.0, high=1.0) for i, v in enumerate(value))
        return (r, g, b)  # type: ignore[return-value]
    at.fail(f"must be a CSS colour name or [r, g, b] in 0..1, got {_found(value)}")


@functools.cache
def _css_colors() -> dict[str, tuple[float, float, float]]:
    """The 148 CSS named colours, lower case -> rgb in 0..1."""
    import matplotlib.colors  # lazily: importing matplotlib costs ~0.3 s

    return {
        name: matplotlib.colors.to_rgb(hex_) for name, hex_ in matplotlib.colors.CSS4_COLORS.items()
    }


def _typed(at: _At, value: object, hint: Any) -> Any:
    """`value` checked against a `SafetyConfig` field's type annotation."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is Literal:
        return _choice(at, value, allowed=args)
    if hint is bool:
        return _boolean(at, value)
    if hint is int:
        return _integer(at, value)
    if hint is float:
        return _number(at, value)
    if hint is str:
        return _string(at, value)
    if type(None) in args:
        rest = [arg for arg in args if arg is not type(None)]
        if value is None:
            return None
        if rest == [float]:
            return _number(at, value, nullable=True)
        if len(rest) == 1:
            return _typed(at, value, rest[0])
    return value  # a type this loader does not know: SafetyConfig checks it


# --- sections -------------------------------------------------------------------------------


class _Section:
    """A mapping of the scene at a key path, read key by key.

    Args:
        at: Where the mapping is.
        value: The parsed value, checked to be a mapping with only `allowed` keys and
            every `required` key.
    """

    def __init__(
        self, at: _At, value: object, allowed: Sequence[str], *, required: Sequence[str] = ()
    ) -> None:
        self.at = at
        self.data = _mapping(at, value, allowed, required)

    def get(
        self, name: str, check: Callable[..., Any], *, default: Any = _ABSENT, **options: Any
    ) -> Any:
        """`check(at, value, **options)` of key `name`, or `default` when it is absent."""
        if name not in self.data:
            return default
        return check(self.at.child(name), self.data[name], **options)

    def section(self, name: str, check: Callable[..., Any], **options: Any) -> Any:
        """Like `get` for an optional mapping or list: null is the same as absent."""
        if self.data.get(name) is None:
            return _ABSENT
        return check(self.at.child(name), self.data[name], **options)

    def only_for(self, name: str, field_: str, value: str, owner: str | tuple[str, ...]) -> None:
        """Key `name` is allowed only when `field_` (e.g. robot) is `owner` (or one of
        several); it is `value`."""
        owners = (owner,) if isinstance(owner, str) else owner
        if name in self.data and value not in owners:
            allowed = " or ".join(repr(o) for o in owners)
            self.at.child(name).fail(
                f"not allowed for {field_} {value!r}; only for {field_} {allowed}"
            )

    def require_for(self, name: str, field_: str, value: str) -> None:
        """Key `name` is required because `field_` (e.g. kind) is `value`."""
        if name not in self.data:
            self.at.child(name).fail(f"required key missing for {field_} {value!r}")


def _present(**values: Any) -> dict[str, Any]:
    """The keyword arguments that are not `_ABSENT`."""
    return {name: value for name, value in values.items() if value is not _ABSENT}


def _config_error(at: _At, error: ConfigError, given: Mapping[str, Any]) -> SceneError:
    """A `ConfigError` ("<field> must be ...") as a `SceneError` at `at.<field>`."""
    text = str(error)
    name, _, rest = text.partition(" ")
    if name in given and rest:
        return SceneError(at.source, at.child(name).key, rest)
    return SceneError(at.source, at.key, text)


@functools.cache
def _safety_types() -> dict[str, Any]:
    """The type annotation of every `SafetyConfig` field, by name."""
    return typing.get_type_hints(SafetyConfig)


def _safety(at: _At, value: object) -> SafetyConfig:
    section = _Section(at, value, config.field_names())
    hints = _safety_types()
    given = {name: _typed(at.child(name), raw, hints[name]) for name, raw in section.data.items()}
    try:
        return SafetyConfig(**given)
    except ConfigError as e:
        raise _config_error(at, e, given) from e


def _follower(at: _At, value: object, *, robot: str) -> FollowerSpec:
    follower = _Section(at, value, _FOLLOWER_KEYS)
    follower.only_for("payload", "robot", robot, "panda")
    follower.only_for("gripper_yaw_deg", "robot", robot, "panda")
    follower.only_for("mass_error", "robot", robot, "point2d")
    follower.only_for("disturbance", "robot", robot, "point2d")
    return FollowerSpec(
        **_present(
            payload=follower.section("payload", _payload),
            gripper_yaw_deg=follower.get(
                "gripper_yaw_deg", _number, unit="deg", low=-180.0, high=180.0
            ),  # fmt: skip
            mass_error=follower.get("mass_error", _number, unit="kg", low=-1.0, low_open=True),
            disturbance=follower.section("disturbance", _disturbance),
        )
    )


def _payload(at: _At, value: object) -> Payload:
    payload = _Section(at, value, _PAYLOAD_KEYS, required=_PAYLOAD_KEYS)
    positive = {"low": 0.0, "low_open": True}
    return Payload(
        mass=payload.get("mass", _number, unit="kg", **positive),
        length=payload.get("length", _number, unit="m", **positive),
    )


def _disturbance(at: _At, value: object) -> Disturbance:
    disturbance = _Section(at, value, _DISTURBANCE_KEYS, required=_DISTURBANCE_KEYS)
    return Disturbance(
        amplitude=disturbance.get("amplitude", _number, unit="N", low=0.0),
        omega=disturbance.get("omega", _number, unit="rad/s", low=0.0),
    )


def _leader(at: _At, value: object, *, robot: str) -> LeaderSpec:
    leader = _Section(at, value, _LEADER_KEYS)
    kind = leader.get("kind", _choice, default="scripted", allowed=LEADER_KINDS)
    for name in _SERIAL_KEYS:
        leader.only_for(name, "kind", kind, "serial")
    for name in _DEVICE_KEYS:
        leader.only_for(name, "kind", kind, _DEVICE_KINDS)
    for name in _HAPTION_KEYS:
        leader.only_for(name, "kind", kind, "haption")
    leader.only_for("file", "kind", kind, "replay")
    leader.only_for("gripper", "robot", robot, "panda")
    leader.only_for("gripper", "kind", kind, "scripted")
    needed = {"scripted": "waypoints", "serial": "port", "replay": "file"}.get(kind)
    if needed is not None:
        leader.require_for(needed, "kind", kind)
    if kind == "scripted":
        waypoints = leader.get("waypoints", _waypoints, robot=robot)
    else:  # optional: the first waypoint is where the run starts
        waypoints = leader.section("waypoints", _waypoints, robot=robot)
    times, points = (_ABSENT, _ABSENT) if waypoints is _ABSENT else waypoints
    positive = {"low": 0.0, "low_open": True}
    return LeaderSpec(
        **_present(
            kind=kind,
            times=times,
            points=points,
            gripper=leader.section("gripper", _gripper),
            port=leader.get("port", _string),
            baud=leader.get("baud", _integer, unit="bit/s", **positive),
            scale=leader.get("scale", _number, **positive),
            offset=leader.get("offset", _point, robot=robot),
            timeout_s=leader.get("timeout_s", _number, unit="s", **positive),
            library=leader.get("library", _string),
            address=leader.get("address", _string),
            gripper_button=leader.get("gripper_button", _integer, low=0),
            feedback_scale=leader.get("feedback_scale", _number, low=0.0),
            feedback_limit=leader.get("feedback_limit", _number, unit="N", **positive),
            file=leader.get("file", _string),
        )
    )


def _time(at: _At, value: object, *, previous: float | None) -> float:
    """A time >= 0 [s] after `previous`."""
    t = _number(at, value, unit="s", low=0.0)
    if previous is not None and t <= previous:
        at.fail(f"times must be strictly increasing, got {t!r} after {previous!r}")
    return t  # type: ignore[return-value]


def _waypoints(at: _At, value: object, *, robot: str) -> tuple[np.ndarray, np.ndarray]:
    """Times (k,) [s] and points (k, 3) [m] of the scripted leader."""
    times: list[float] = []
    points: list[np.ndarray] = []
    for i, raw in enumerate(_list(at, value, non_empty=True)):
        waypoint = _Section(at.item(i), raw, _WAYPOINT_KEYS, required=_WAYPOINT_KEYS)
        times.append(waypoint.get("t", _time, previous=times[-1] if times else None))
        points.append(waypoint.get("p", _point, robot=robot))
    return _frozen(times), _frozen(points)  # (k,), (k, 3)


def _gripper(at: _At, value: object) -> tuple[GripperEvent, ...]:
    events: list[GripperEvent] = []
    for i, raw in enumerate(_list(at, value)):
        event = _Section(at.item(i), raw, _GRIPPER_KEYS, required=_GRIPPER_KEYS)
        t = event.get("t", _time, previous=events[-1].t if events else None)
        events.append(
            GripperEvent(t=t, action=event.get("action", _choice, allowed=GRIPPER_ACTIONS))
        )
    return tuple(events)


def _objects(at: _At, value: object, *, robot: str, safety: SafetyConfig) -> tuple[ObjectSpec, ...]:
    first_with_name: dict[str, str] = {}
    return tuple(
        _object(at.item(i), raw, robot=robot, safety=safety, first_with_name=first_with_name)
        for i, raw in enumerate(_list(at, value))
    )


def _object(
    at: _At, value: object, *, robot: str, safety: SafetyConfig, first_with_name: dict[str, str]
) -> ObjectSpec:
    obj = _Section(at, value, _OBJECT_KEYS, required=("name", "shape", "position"))
    name = obj.get("name", _string)
    if name in first_with_name:
        at.child("name").fail(f"duplicate name {name!r} (also {first_with_name[name]})")
    first_with_name[name] = at.key
    shape = obj.get("shape", _choice, allowed=SHAPES)
    for owner, dimension in _SHAPE_DIMENSION.items():
        obj.only_for(dimension, "shape", shape, owner)
    obj.require_for(_SHAPE_DIMENSION[shape], "shape", shape)
    positive = {"low": 0.0, "low_open": True}
    boundary_radius = obj.get("boundary_radius", _number, unit="m", nullable=True, **positive)
    if "adaptation" in obj.data and (boundary_radius is None or boundary_radius is _ABSENT):
        at.child("adaptation").fail(
            "not allowed without a boundary_radius; only for objects with a safety boundary"
        )
    return ObjectSpec(
        **_present(
            name=name,
            shape=shape,
            position=obj.get("position", _point, robot=robot),
            size=obj.get("size", _vector3, unit="m", **positive),
            radius=obj.get("radius", _number, unit="m", **positive),
            color=obj.get("color", _color),
            role=obj.get("role", _choice, allowed=ROLES),
            boundary_radius=boundary_radius,
            movable=obj.get("movable", _boolean, default=shape == "sphere"),
            mass=obj.get("mass", _number, unit="kg", **positive),
            adaptation=obj.get("adaptation", _adaptation, safety=safety),
        )
    )


def _adaptation(at: _At, value: object, *, safety: SafetyConfig) -> dict[str, float | None]:
    """Per-boundary overrides of SPEC section 5, valid once merged into `safety`."""
    section = _Section(at, value, config.ADAPTATION_FIELDS)
    hints = _safety_types()
    given = {name: _typed(at.child(name), raw, hints[name]) for name, raw in section.data.items()}
    try:
        safety.replace(**given)
    except ConfigError as e:
        raise _config_error(at, e, given) from e
    return given


def _perception(at: _At, value: object) -> PerceptionSpec:
    perception = _Section(at, value, _PERCEPTION_KEYS)
    return PerceptionSpec(
        **_present(
            source=perception.get("source", _choice, allowed=PERCEPTION_SOURCES),
            camera=perception.section("camera", _camera),
        )
    )


def _camera(at: _At, value: object) -> CameraSpec:
    camera_section = _Section(at, value, _CAMERA_KEYS)
    positive = {"low": 0.0, "low_open": True}
    camera = CameraSpec(
        **_present(
            position=camera_section.get("position", _vector3),
            target=camera_section.get("target", _vector3),
            width=camera_section.get("width", _integer, unit="px", **positive),
            height=camera_section.get("height", _integer, unit="px", **positive),
            fov_deg=camera_section.get(
                "fov_deg", _number, unit="deg", low=0.0, high=180.0, low_open=True, high_open=True
            ),
            rate_hz=camera_section.get("rate_hz", _number, unit="Hz", **positive),
        )
    )
    if np.array_equal(camera.position, camera.target):
        at.child("target").fail(
            f"must be a point other than the camera position, got {_show(camera.target.tolist())}"
        )
    return camera


def _task(at: _At, value: object, *, robot: str) -> TaskSpec:
    task = _Section(at, value, _TASK_KEYS, required=("kind",))
    kind = task.get("kind", _choice, allowed=TASK_KINDS)
    for name, owner in _TASK_KEY_OWNER.items():
        task.only_for(name, "kind", kind, owner)
    if kind == "reach_goal":
        task.require_for("goal", "kind", kind)
    return TaskSpec(
        **_present(
            kind=kind,
            goal=task.get("goal", _point, robot=robot),
            tolerance=task.get("tolerance", _number, unit="m", low=0.0, low_open=True),
            axis=task.get("axis", _choice, allowed=AXES),
            split=task.get("split", _number, unit="m"),
        )
    )
