"""Scene files (CONTRACT section 1): YAML -> frozen dataclasses.

`load_scene` reads a file, applies `--set KEY=VALUE` overrides and validates the whole scene;
`scene_from_dict` validates an already parsed mapping; `apply_overrides` only applies
overrides; `scene_schema` is the JSON Schema of scene files (`python -m sandbox schema`).

- `model.py`: the frozen dataclasses, one field per key, one class per leader and follower
  kind;
- `keys.py`: how a key is defined (`key(...)`: value kind, unit, range, default, where it is
  allowed, description), once, and resolved per mapping;
- `reading.py`, `loading.py`: YAML with line-aware errors; `load_scene`;
- `overrides.py`: `--set` by dotted path;
- `validate.py`: the checks, read from the key definitions;
- `schema.py`: the JSON Schema, read from the same definitions;
- `problems.py`: key paths and the wording of every message.
"""

from __future__ import annotations

from sandbox.scene.loading import load_scene, read_scene_data
from sandbox.scene.model import (
    AXES,
    DEVICE_KINDS,
    FOLLOWER_SPECS,
    GRIPPER_ACTIONS,
    LEADER_KINDS,
    LEADER_SPECS,
    PERCEPTION_SOURCES,
    ROBOTS,
    ROLES,
    SCENE_VERSION,
    SHAPES,
    TASK_KINDS,
    CameraSpec,
    DeviceLeaderSpec,
    Disturbance,
    FollowerSpec,
    FrankaFollowerSpec,
    GizmoLeaderSpec,
    GripperEvent,
    HaptionLeaderSpec,
    LeaderSpec,
    MoveSpec,
    ObjectSpec,
    OperatorSpec,
    PandaFollowerSpec,
    Payload,
    PerceptionSpec,
    PickPlaceLeaderSpec,
    Point2DFollowerSpec,
    Point3DFollowerSpec,
    ReplayLeaderSpec,
    Scene,
    ScriptedLeaderSpec,
    SerialLeaderSpec,
    TaskSpec,
    Waypoint,
)
from sandbox.scene.overrides import OVERRIDE_SOURCE, apply_overrides, value_at
from sandbox.scene.schema import scene_schema
from sandbox.scene.validate import scene_from_dict

__all__ = [
    "AXES",
    "DEVICE_KINDS",
    "FOLLOWER_SPECS",
    "GRIPPER_ACTIONS",
    "LEADER_KINDS",
    "LEADER_SPECS",
    "OVERRIDE_SOURCE",
    "PERCEPTION_SOURCES",
    "ROBOTS",
    "ROLES",
    "SCENE_VERSION",
    "SHAPES",
    "TASK_KINDS",
    "CameraSpec",
    "DeviceLeaderSpec",
    "Disturbance",
    "FollowerSpec",
    "FrankaFollowerSpec",
    "GizmoLeaderSpec",
    "GripperEvent",
    "HaptionLeaderSpec",
    "LeaderSpec",
    "MoveSpec",
    "ObjectSpec",
    "OperatorSpec",
    "PandaFollowerSpec",
    "PickPlaceLeaderSpec",
    "Payload",
    "PerceptionSpec",
    "Point2DFollowerSpec",
    "Point3DFollowerSpec",
    "ReplayLeaderSpec",
    "Scene",
    "ScriptedLeaderSpec",
    "SerialLeaderSpec",
    "TaskSpec",
    "Waypoint",
    "apply_overrides",
    "load_scene",
    "read_scene_data",
    "scene_from_dict",
    "scene_schema",
    "value_at",
]
