"""Scene files (`docs/scenes.md`): YAML -> frozen dataclasses.

`load_scene` reads a file, applies `--set KEY=VALUE` overrides and validates the whole scene;
`scene_from_dict` validates an already parsed mapping; `apply_overrides` only applies
overrides; `scene_schema` is the JSON Schema of scene files (`python -m sandbox schema`).

- `model.py`: the frozen dataclasses, one field per key; the leader and follower kinds'
  own classes are their registries' (`sandbox.leader.kinds`, `sandbox.follower.robots`);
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
    FOLLOWER_SPECS,
    GRIPPER_ACTIONS,
    LEADER_SPECS,
    PERCEPTION_SOURCES,
    ROBOT_NAMES,
    ROLES,
    SCENE_VERSION,
    SHAPES,
    TASK_KINDS,
    CameraSpec,
    FollowerSpec,
    GripperEvent,
    LeaderSpec,
    ObjectSpec,
    OperatorSpec,
    PerceptionSpec,
    Scene,
    TaskSpec,
    Waypoint,
)
from sandbox.scene.overrides import OVERRIDE_SOURCE, apply_overrides, value_at
from sandbox.scene.schema import scene_schema
from sandbox.scene.validate import scene_from_dict

__all__ = [
    "AXES",
    "FOLLOWER_SPECS",
    "GRIPPER_ACTIONS",
    "LEADER_SPECS",
    "OVERRIDE_SOURCE",
    "PERCEPTION_SOURCES",
    "ROBOT_NAMES",
    "ROLES",
    "SCENE_VERSION",
    "SHAPES",
    "TASK_KINDS",
    "CameraSpec",
    "FollowerSpec",
    "GripperEvent",
    "LeaderSpec",
    "ObjectSpec",
    "OperatorSpec",
    "PerceptionSpec",
    "Scene",
    "TaskSpec",
    "Waypoint",
    "apply_overrides",
    "load_scene",
    "read_scene_data",
    "scene_from_dict",
    "scene_schema",
    "value_at",
]
