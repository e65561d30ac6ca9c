"""`load_scene`: a scene file read, its `--set` overrides applied, the result validated."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sandbox.errors import SceneError
from sandbox.scene.model import ReplayLeaderSpec, Scene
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
        return _resolve_replay_file(scene_from_dict(data, source), Path(path).parent)
    except SceneError as e:
        if any(is_within(e.key, key) for key in touched):
            raise SceneError(OVERRIDE_SOURCE, e.key, e.message) from None
        raise


def _resolve_replay_file(scene: Scene, folder: Path) -> Scene:
    """The scene with a replay leader's relative `file` made relative to `folder`; must exist."""
    if not isinstance(scene.leader, ReplayLeaderSpec):
        return scene
    file = Path(scene.leader.file)
    if not file.is_absolute():
        file = folder / file
    if not file.is_file():
        raise SceneError(scene.source, "leader.file", f"no such file: {file}")
    return dataclasses.replace(scene, leader=dataclasses.replace(scene.leader, file=str(file)))
