"""The 3-D topics of the recordings and of the live stream: Foxglove's well-known messages.

Foxglove recognises a channel by its schema name (`foxglove.FrameTransforms`,
`foxglove.SceneUpdate`) and draws it in its 3-D panel. The messages are the Foxglove SDK's
own (`foxglove.messages`, protobuf): a recording stores their bytes with the SDK's schema
(`schema` below), and `serve --foxglove` logs the same objects to its live channels.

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
(`decode_frames`), from recordings of either encoding: protobuf (`ProtobufDecoder`, with
the schema the file carries) or the JSON of recordings made before (the same fields).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from foxglove import Schema
from foxglove.messages import (
    Color,
    CubePrimitive,
    Duration,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message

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

#: The SDK's schema of each 3-D topic (name `foxglove.*`, encoding protobuf).
SCHEMAS: dict[str, Schema] = {
    TF_TOPIC: FrameTransforms.get_schema(),
    SCENE_TOPIC: SceneUpdate.get_schema(),
}

# --- writing ------------------------------------------------------------------------------

Values = Sequence[float] | np.ndarray
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_FOREVER = Duration(0, 0)  # an entity's lifetime: until it is replaced


def _xyz(v: Values) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _xyzw(q: Values) -> Quaternion:
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _pose(pose: Values) -> Pose:
    return Pose(position=_xyz(pose[:3]), orientation=_xyzw(pose[3:7]))


def _rgba(c: Values) -> Color:
    return Color(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3]))


def _entity(stamp: Timestamp, entity_id: str, **primitives: list) -> SceneEntity:
    return SceneEntity(
        timestamp=stamp,
        frame_id=WORLD,
        id=entity_id,
        lifetime=_FOREVER,
        frame_locked=False,
        **primitives,
    )


def _sphere(pose: Values, diameter: float, rgba: Values) -> SpherePrimitive:
    return SpherePrimitive(
        pose=_pose(pose), size=Vector3(x=diameter, y=diameter, z=diameter), color=_rgba(rgba)
    )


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

    def messages(self, tick: Tick, log_time: int) -> tuple[FrameTransforms, SceneUpdate]:
        """(`/tf`, `/scene`) of this tick, stamped `log_time` [ns since the epoch]."""
        stamp = Timestamp(log_time // 1_000_000_000, log_time % 1_000_000_000)
        links = objects = None
        if self.world is not None and self.robot is not None:
            links, objects = self.world.poses(
                self.robot.body_id, len(self.links), self.scene.objects
            )
        tool = tick.p_follower
        transforms = [
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD,
                child_frame_id=name,
                translation=_xyz(pose[:3]),
                rotation=_xyzw(pose[3:]),
            )
            for name, pose in zip(self.links, links if links is not None else (), strict=False)
        ]
        transforms.append(
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD,
                child_frame_id=TOOL,
                translation=_xyz(tool),
                rotation=_IDENTITY,
            )
        )
        entities = []
        for o, i in self.solids:
            pose = objects[i] if objects is not None else (*o.position, 0.0, 0.0, 0.0, 1.0)
            rgba = (*o.color, 1.0)
            if o.shape == "sphere":
                sphere = _sphere(pose, 2.0 * float(o.radius or 0.0), rgba)
                entities.append(_entity(stamp, f"object/{o.name}", spheres=[sphere]))
            else:
                assert o.size is not None  # the scene loader requires it of a box
                cube = CubePrimitive(pose=_pose(pose), size=_xyz(o.size), color=_rgba(rgba))
                entities.append(_entity(stamp, f"object/{o.name}", cubes=[cube]))
        safety = self.safety
        if self.bounded:
            centers, radii = safety.centers, safety.radii
            for name, center, radius in zip(self.bounded, centers, radii, strict=True):
                d = 2.0 * max(float(radius), 0.0)
                sphere = _sphere((*center, 0.0, 0.0, 0.0, 1.0), d, BOUNDARY_RGBA)
                entities.append(_entity(stamp, f"boundary/{name}", spheres=[sphere]))
        for name, point, d, rgba in (
            ("proxy", tick.step.raw("position"), PROXY_DIAMETER, PROXY_RGBA),
            ("reference", tick.p_reference, REFERENCE_DIAMETER, REFERENCE_RGBA),
        ):
            sphere = _sphere((*point, 0.0, 0.0, 0.0, 1.0), d, rgba)
            entities.append(_entity(stamp, name, spheres=[sphere]))
        if links is not None:
            line = LinePrimitive(
                type=LinePrimitiveLineType.LineStrip,
                pose=Pose(position=_xyz((0.0, 0.0, 0.0)), orientation=_IDENTITY),
                thickness=ARM_THICKNESS,
                scale_invariant=False,
                points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in links],
                color=_rgba(ARM_RGBA),
            )
            entities.append(_entity(stamp, "arm", lines=[line]))
        return FrameTransforms(transforms=transforms), SceneUpdate(deletions=[], entities=entities)


# --- reading back -------------------------------------------------------------------------

_SECONDS_NANOS = ("google.protobuf.Timestamp", "google.protobuf.Duration")


class ProtobufDecoder:
    """Decodes a recording's protobuf messages into the dicts of their JSON form (every
    field, defaults included; a timestamp or duration as {sec, nsec}), from the schema the
    file carries (a serialised FileDescriptorSet).

    Args:
        name: The schema's name, the message's full name (`foxglove.SceneUpdate`).
        data: The schema's data.
    """

    def __init__(self, name: str, data: bytes) -> None:
        pool = descriptor_pool.DescriptorPool()
        for file in descriptor_pb2.FileDescriptorSet.FromString(data).file:
            pool.Add(file)
        self._class = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))

    def __call__(self, data: bytes) -> dict[str, Any]:
        return _as_dict(self._class.FromString(data))


def _as_dict(message: Message) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for field in message.DESCRIPTOR.fields:
        value = getattr(message, field.name)
        kind = field.message_type
        if kind is not None and kind.full_name in _SECONDS_NANOS:
            convert: Any = _seconds_nanos
        elif kind is not None:
            convert = _as_dict
        else:
            convert = _plain
        out[field.name] = [convert(v) for v in value] if field.is_repeated else convert(value)
    return out


def _seconds_nanos(message: Any) -> dict[str, int]:
    return {"sec": int(message.seconds), "nsec": int(message.nanos)}


def _plain(value: Any) -> Any:
    return value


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
