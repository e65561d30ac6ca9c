"""`load_scene`: a scene file read, its `--set` overrides applied, the result validated."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sandbox.errors import SceneError
from sandbox.scene.model import Scene
from sandbox.scene.overrides import OVERRIDE_SOURCE, apply_overrides_traced
from sandbox.scene.problems import is_within
from sandbox.scene.reading import read_yaml
from sandbox.scene.validate import check_keys, scene_from_dict


def read_scene_data(path: str | Path) -> dict[str, Any]:
    """A scene file's mapping as parsed, before overrides and validation.

    Raises:
        SceneError: The file is missing, unreadable, not YAML, empty, or not a mapping.
    """
    source = str(path)
    data = read_yaml(Path(path), source)
    if data is None:
        raise SceneError(
            source, "", "the file is empty; a scene needs at least version, name and leader"
        )
    check_keys(data, source)
    return data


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
    data, touched = apply_overrides_traced(read_scene_data(path), overrides, OVERRIDE_SOURCE)
    try:
        return _relative_to(scene_from_dict(data, source), Path(path).parent)
    except SceneError as e:
        if any(is_within(e.key, key) for key in touched):
            raise SceneError(OVERRIDE_SOURCE, e.key, e.message) from None
        raise


def _relative_to(scene: Scene, folder: Path) -> Scene:
    """The scene with its leader's files made relative to `folder` (the scene file's), by
    the leader's own `relative_to` (a replay's recording); checked there."""
    relative_to = getattr(scene.leader, "relative_to", None)
    if relative_to is None:
        return scene
    return dataclasses.replace(scene, leader=relative_to(folder, scene.source))
