"""The 3-D topics of the recordings: Foxglove's well-known message schemas, as JSON.

Foxglove recognises a channel by its schema name (`foxglove.FrameTransforms`,
`foxglove.SceneUpdate`) and draws it in its 3-D panel. The schemas here are written from
Foxglove's published definitions (https://docs.foxglove.dev/docs/visualization/message-schemas,
the `schemas/jsonschema` folder of github.com/foxglove/schemas), limited to the fields these
messages carry: Foxglove fills the ones a message leaves out (an entity without `arrows` has
none), so every message is valid under the full definitions too.

Topics, at `SCENE_HZ` (every `every` ticks of the loop, from tick 0), frame `world` (the
simulation's, z up, metres):

- `/tf` (`foxglove.FrameTransforms`): the Panda's base and links (`panda_link0`, ... as the
  URDF names them, parent `world`, the PyBullet link frames after the tick's physics step)
  and `tool` (the tool point, the loop's `p_follower`: at the start of the tick).
- `/scene` (`foxglove.SceneUpdate`): one entity per object (`object/NAME`: a sphere or a
  box where PyBullet has it; a zone has none), per safety boundary (`boundary/NAME`: a
  translucent sphere of the boundary's current radius r0 + margin - Delta h at its current
  centre), `proxy`, `reference`, and for the Panda `arm` (a line through the link origins).

The page's recording player (`sandbox.ui.replay`) reads the same messages back
(`decode_frames`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

if TYPE_CHECKING:
    from sandbox.follower.base import Follower
    from sandbox.run.tick import Tick
    from sandbox.safety import SafetyLayer
    from sandbox.scene import Scene
    from sandbox.sim.world import World

TF_TOPIC, SCENE_TOPIC = "/tf", "/scene"
SCENE_HZ = 50.0  # rate of the 3-D topics [Hz]
WORLD = "world"
TOOL = "tool"
BOUNDARY_RGBA = (90 / 255, 140 / 255, 220 / 255, 0.22)  # the page's idle boundary colour
PROXY_RGBA, PROXY_DIAMETER = (230 / 255, 30 / 255, 200 / 255, 1.0), 0.016
REFERENCE_RGBA, REFERENCE_DIAMETER = (40 / 255, 40 / 255, 40 / 255, 0.6), 0.012
ARM_RGBA, ARM_THICKNESS = (0.55, 0.55, 0.55, 1.0), 0.02

# --- the schemas, from Foxglove's definitions ---------------------------------------------


def _numbers(title: str, description: str, names: str) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": {n: {"type": "number"} for n in names},
    }


def _time(description: str) -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
    }


def _vector3(description: str) -> dict[str, Any]:
    return _numbers("foxglove.Vector3", description, "xyz")


def _quaternion(description: str) -> dict[str, Any]:
    return _numbers("foxglove.Quaternion", description, "xyzw")


def _color(description: str) -> dict[str, Any]:
    return _numbers("foxglove.Color", description, "rgba")


def _pose(description: str) -> dict[str, Any]:
    return {
        "title": "foxglove.Pose",
        "description": description,
        "type": "object",
        "properties": {
            "position": _vector3("Point denoting position in 3D space"),
            "orientation": _quaternion("Quaternion denoting orientation in 3D space"),
        },
    }


def _solid(title: str, what: str) -> dict[str, Any]:
    """SpherePrimitive or CubePrimitive: pose, size, colour."""
    return {
        "title": title,
        "description": f"A primitive representing a {what}",
        "type": "object",
        "properties": {
            "pose": _pose(f"Position of the center of the {what} and its orientation"),
            "size": _vector3(f"Size of the {what} along each axis"),
            "color": _color(f"Color of the {what}"),
        },
    }


FRAME_TRANSFORMS_SCHEMA: dict[str, Any] = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "description": "Array of transforms",
            "items": {
                "title": "foxglove.FrameTransform",
                "description": "A transform between two reference frames in 3D space",
                "type": "object",
                "properties": {
                    "timestamp": _time("Timestamp of transform"),
                    "parent_frame_id": {
                        "type": "string",
                        "description": "Name of the parent frame",
                    },
                    "child_frame_id": {"type": "string", "description": "Name of the child frame"},
                    "translation": _vector3("Translation component of the transform"),
                    "rotation": _quaternion("Rotation component of the transform"),
                },
            },
        }
    },
}

_LINE = {
    "title": "foxglove.LinePrimitive",
    "description": "A primitive representing a series of points connected by lines",
    "type": "object",
    "properties": {
        "type": {
            "title": "foxglove.LineType",
            "description": "Drawing primitive to use for lines",
            "oneOf": [
                {"title": "LINE_STRIP", "const": 0},
                {"title": "LINE_LOOP", "const": 1},
                {"title": "LINE_LIST", "const": 2},
            ],
        },
        "pose": _pose("Origin of lines relative to reference frame"),
        "thickness": {"type": "number", "description": "Line thickness"},
        "scale_invariant": {
            "type": "boolean",
            "description": "Whether `thickness` is in screen "
            "pixels (true) or world coordinates (false)",
        },
        "points": {
            "type": "array",
            "description": "Points along the line",
            "items": _numbers(
                "foxglove.Point3", "A point representing a position in 3D space", "xyz"
            ),
        },
        "color": _color("Solid color to use for the whole line"),
    },
}

SCENE_UPDATE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": {
            "type": "array",
            "description": "Scene entities to delete",
            "items": {
                "title": "foxglove.SceneEntityDeletion",
                "description": "Command to remove previously published entities",
                "type": "object",
                "properties": {
                    "timestamp": _time(
                        "Timestamp of the deletion. Only matching entities earlier "
                        "than this timestamp will be deleted."
                    ),
                    "type": {
                        "title": "foxglove.SceneEntityDeletionType",
                        "description": "Type of deletion action to perform",
                        "oneOf": [
                            {"title": "MATCHING_ID", "const": 0},
                            {"title": "ALL", "const": 1},
                        ],
                    },
                    "id": {
                        "type": "string",
                        "description": "Identifier which must match if `type` is `MATCHING_ID`.",
                    },
                },
            },
        },
        "entities": {
            "type": "array",
            "description": "Scene entities to add or replace",
            "items": {
                "title": "foxglove.SceneEntity",
                "description": "A visual element in a 3D scene. An "
                "entity may be composed of multiple primitives which all share the same frame of "
                "reference.",
                "type": "object",
                "properties": {
                    "timestamp": _time("Timestamp of the entity"),
                    "frame_id": {"type": "string", "description": "Frame of reference"},
                    "id": {
                        "type": "string",
                        "description": "Identifier for the entity. A entity "
                        "will replace any prior entity on the same topic with the same `id`.",
                    },
                    "lifetime": {
                        "type": "object",
                        "title": "duration",
                        "description": "Length of "
                        "time (relative to `timestamp`) after which the entity should be "
                        "automatically removed. Zero value indicates the entity should "
                        "remain visible until it is replaced or deleted.",
                        "properties": {
                            "sec": {"type": "integer"},
                            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
                        },
                    },
                    "frame_locked": {
                        "type": "boolean",
                        "description": "Whether the entity should "
                        "keep its location in the fixed frame (false) or follow the "
                        "frame specified in `frame_id` as it moves relative to the "
                        "fixed frame (true)",
                    },
                    "cubes": {
                        "type": "array",
                        "description": "Cube primitives",
                        "items": _solid("foxglove.CubePrimitive", "cube"),
                    },
                    "spheres": {
                        "type": "array",
                        "description": "Sphere primitives",
                        "items": _solid("foxglove.SpherePrimitive", "sphere or ellipsoid"),
                    },
                    "lines": {"type": "array", "description": "Line primitives", "items": _LINE},
                },
            },
        },
    },
}

# --- writing ------------------------------------------------------------------------------

Values = Sequence[float] | np.ndarray
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_ZERO = {"sec": 0, "nsec": 0}


def _xyz(v: Values) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _xyzw(q: Values) -> dict[str, float]:
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _rgba(c: Values) -> dict[str, float]:
    return {"r": float(c[0]), "g": float(c[1]), "b": float(c[2]), "a": float(c[3])}


def _entity(stamp: dict[str, int], entity_id: str, **primitives: list) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "frame_id": WORLD,
        "id": entity_id,
        "lifetime": _ZERO,
        "frame_locked": False,
        **primitives,
    }


def _solid_of(pose: Values, size: Values, rgba: Values) -> dict:
    return {
        "pose": {"position": _xyz(pose[:3]), "orientation": _xyzw(pose[3:7])},
        "size": _xyz(size),
        "color": _rgba(rgba),
    }


class SceneWriter:
    """Builds a tick's `/tf` and `/scene` messages from the live session.

    Args:
        scene: The scene that runs.
        safety: Its safety layer (boundary centres and current radii).
        follower: The robot (its PyBullet body, if it has one).
        world: The PyBullet world of a Panda scene, else None.
    """

    def __init__(
        self, scene: Scene, safety: SafetyLayer, follower: Follower, world: World | None
    ) -> None:
        self.scene, self.safety, self.world = scene, safety, world
        self.every = max(1, int(round(scene.rate_hz / SCENE_HZ)))
        self.robot = follower.body if world is not None else None
        self.links: tuple[str, ...] = (
            world.link_names(self.robot.body_id)
            if (world is not None and self.robot is not None)
            else ()
        )
        self.solids = [(o, i) for i, o in enumerate(scene.objects) if o.shape != "zone"]
        self.bounded = [o.name for o in scene.objects if o.boundary_radius is not None]

    @property
    def frames(self) -> tuple[str, ...]:
        """The child frames of `/tf`, in message order."""
        return (*self.links, TOOL)

    def messages(self, tick: Tick, stamp: dict[str, int]) -> tuple[bytes, bytes]:
        """(`/tf`, `/scene`) of this tick, JSON."""
        links = objects = None
        if self.world is not None and self.robot is not None:
            links, objects = self.world.poses(
                self.robot.body_id, len(self.links), self.scene.objects
            )
        tool = tick.p_follower
        transforms = [
            {
                "timestamp": stamp,
                "parent_frame_id": WORLD,
                "child_frame_id": name,
                "translation": _xyz(pose[:3]),
                "rotation": _xyzw(pose[3:]),
            }
            for name, pose in zip(self.links, links if links is not None else (), strict=False)
        ]
        transforms.append(
            {
                "timestamp": stamp,
                "parent_frame_id": WORLD,
                "child_frame_id": TOOL,
                "translation": _xyz(tool),
                "rotation": _IDENTITY,
            }
        )
        entities = []
        for o, i in self.solids:
            pose = objects[i] if objects is not None else (*o.position, 0.0, 0.0, 0.0, 1.0)
            rgba = (*o.color, 1.0)
            if o.shape == "sphere":
                d = 2.0 * float(o.radius or 0.0)
                entities.append(
                    _entity(stamp, f"object/{o.name}", spheres=[_solid_of(pose, (d, d, d), rgba)])
                )
            else:
                assert o.size is not None  # the scene loader requires it of a box
                entities.append(
                    _entity(stamp, f"object/{o.name}", cubes=[_solid_of(pose, o.size, rgba)])
                )
        safety = self.safety
        if self.bounded:
            centers, radii = safety.centers, safety.radii
            for name, center, radius in zip(self.bounded, centers, radii, strict=True):
                d = 2.0 * max(float(radius), 0.0)
                entities.append(
                    _entity(
                        stamp,
                        f"boundary/{name}",
                        spheres=[
                            _solid_of((*center, 0.0, 0.0, 0.0, 1.0), (d, d, d), BOUNDARY_RGBA)
                        ],
                    )
                )
        for name, point, d, rgba in (
            ("proxy", tick.step.raw("position"), PROXY_DIAMETER, PROXY_RGBA),
            ("reference", tick.p_reference, REFERENCE_DIAMETER, REFERENCE_RGBA),
        ):
            entities.append(
                _entity(
                    stamp, name, spheres=[_solid_of((*point, 0.0, 0.0, 0.0, 1.0), (d, d, d), rgba)]
                )
            )
        if links is not None:
            entities.append(
                _entity(
                    stamp,
                    "arm",
                    lines=[
                        {
                            "type": 0,
                            "pose": {"position": _xyz((0, 0, 0)), "orientation": _IDENTITY},
                            "thickness": ARM_THICKNESS,
                            "scale_invariant": False,
                            "points": [_xyz(p[:3]) for p in links],
                            "color": _rgba(ARM_RGBA),
                        }
                    ],
                )
            )
        encode = msgspec.json.encode  # a third of json.dumps's time, the same JSON
        return encode({"transforms": transforms}), encode({"deletions": [], "entities": entities})


# --- reading back -------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneFrames:
    """The 3-D topics of a recording read back; row j is the j-th `/scene` message.

    Attributes:
        t: (j,) tick times [s].
        links: (j, len(frames) - 1, 7) link poses, position and quaternion (x, y, z, w).
        objects: (j, m, 7) object poses (the scene's objects; a zone where the scene has it).
        centers: (j, n, 3) boundary centres [m].
        radii: (j, n) current boundary radii [m].
    """

    t: np.ndarray
    links: np.ndarray
    objects: np.ndarray
    centers: np.ndarray
    radii: np.ndarray

    def at(self, t: float) -> int:
        """The row in force at time t: the last one at or before it (the first before any)."""
        return max(int(np.searchsorted(self.t, t + 1e-9, side="right")) - 1, 0)


def _pose_of(p: dict[str, Any]) -> list[float]:
    q, o = p["position"], p["orientation"]
    return [q["x"], q["y"], q["z"], o["x"], o["y"], o["z"], o["w"]]


def decode_frames(
    tf: list[dict[str, Any]],
    scene_messages: list[dict[str, Any]],
    links: Sequence[str],
    scene: Scene,
) -> SceneFrames:
    """The arrays of `SceneFrames` from the decoded `/tf` and `/scene` messages of a
    recording of `scene`, in time order (the first one is tick 0's); `links` the child
    frames of `/tf` but the tool."""
    k, m = len(scene_messages), len(scene.objects)
    bounded = [o.name for o in scene.objects if o.boundary_radius is not None]
    link_poses = np.zeros((k, len(links), 7))
    link_poses[..., 6] = 1.0
    objects = np.zeros((k, m, 7))
    objects[..., 6] = 1.0
    objects[..., :3] = [o.position for o in scene.objects] if m else np.zeros((0, 3))
    centers = np.zeros((k, len(bounded), 3))
    radii = np.zeros((k, len(bounded)))
    row_of_link = {name: i for i, name in enumerate(links)}
    row_of_object = {f"object/{o.name}": i for i, o in enumerate(scene.objects)}
    row_of_boundary = {f"boundary/{name}": i for i, name in enumerate(bounded)}
    for j, (frames, update) in enumerate(zip(tf, scene_messages, strict=True)):
        for transform in frames["transforms"]:
            row = row_of_link.get(transform["child_frame_id"])
            if row is not None:
                r, q = transform["translation"], transform["rotation"]
                link_poses[j, row] = (r["x"], r["y"], r["z"], q["x"], q["y"], q["z"], q["w"])
        for entity in update["entities"]:
            solid = (entity.get("spheres") or entity.get("cubes") or [None])[0]
            if solid is None:
                continue
            if (row := row_of_object.get(entity["id"])) is not None:
                objects[j, row] = _pose_of(solid["pose"])
            elif (row := row_of_boundary.get(entity["id"])) is not None:
                centers[j, row] = _pose_of(solid["pose"])[:3]
                radii[j, row] = 0.5 * solid["size"]["x"]
    stamps = [m["transforms"][0]["timestamp"] for m in tf]
    ns = np.array([s["sec"] * 1_000_000_000 + s["nsec"] for s in stamps], dtype=np.int64)
    times = (ns - ns[0]) * 1e-9 if len(ns) else np.zeros(0)
    return SceneFrames(times, link_poses, objects, centers, radii)
