"""The JSON Schema of scene files: valid, current, complete, and agreeing with the loader."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from test_cli import ROOT, sandbox
from test_scene import FULL_SCENE, box, scene, sphere, waypoints

from sandbox.errors import SceneError
from sandbox.safety import config
from sandbox.scene import Scene, scene_from_dict, scene_schema
from sandbox.scene.keys import (
    Adaptation,
    Choice,
    Items,
    Layout,
    Safety,
    Section,
    Variant,
    layout_of,
    variant_layout,
)
from sandbox.scene.problems import At, is_within
from sandbox.scene.reading import parse_yaml
from sandbox.scene.schema import schema_text

SCHEMA_FILE = ROOT / "assets" / "scene.schema.json"
HEADER = "# yaml-language-server: $schema=../assets/scene.schema.json"
SCENES = sorted((ROOT / "scenes").glob("*.yaml"))
VALIDATOR = jsonschema.Draft202012Validator(scene_schema())


def schema_errors(data: object) -> list[str]:
    return [f"{e.json_path}: {e.message}" for e in VALIDATOR.iter_errors(data)]


def schema_error_paths(data: object) -> list[str]:
    """Where the schema finds errors, as key paths (`objects[0]`; `` for the top level)."""
    return [e.json_path.removeprefix("$").removeprefix(".") for e in VALIDATOR.iter_errors(data)]


def test_schema_is_a_valid_draft_2020_12_schema() -> None:
    assert scene_schema()["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(scene_schema())


def test_draft_07_reads_the_schema_the_same() -> None:
    """YAML language servers validate with a draft-07 engine: the schema keeps to keywords
    that mean the same there, so both drafts judge every scene of these tests alike."""
    schema = {k: v for k, v in scene_schema().items() if k != "$schema"}
    jsonschema.Draft7Validator.check_schema(schema)
    draft7 = jsonschema.Draft7Validator(schema)
    shipped = [parse_yaml(p.read_text(encoding="utf-8"), At(str(p)), "") for p in SCENES]
    for data in [*shipped, *ACCEPTED.values(), *REJECTED.values()]:
        assert draft7.is_valid(data) == VALIDATOR.is_valid(data), data


def test_the_shipped_schema_file_is_current() -> None:
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), (
        "assets/scene.schema.json is out of date with the scene's key definitions; "
        "regenerate it with: python -m sandbox schema > assets/scene.schema.json"
    )


def test_schema_command_prints_the_schema() -> None:
    result = sandbox("schema")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == scene_schema()
    assert result.stdout == schema_text()


@pytest.mark.parametrize("path", SCENES, ids=[p.name for p in SCENES])
def test_every_shipped_scene_names_the_schema_and_validates(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.splitlines()[0] == HEADER
    assert (path.parent / "../assets/scene.schema.json").resolve() == SCHEMA_FILE
    assert schema_errors(parse_yaml(text, At(str(path)), "")) == []


# --- the schema's keys are the loader's keys ------------------------------------------------


def loader_keys(layout: Layout, prefix: str = "") -> dict[str, dict[str, Any]]:
    """Key path (`objects[].radius`) -> where the key is allowed and required, and its
    allowed values, read from the key definitions."""
    keys: dict[str, dict[str, Any]] = {}
    for rule in layout.rules:
        path = f"{prefix}.{rule.name}" if prefix else rule.name
        value = rule.key.value
        allowed = layout.kinds if rule.name == layout.by and layout.own_discriminator else None
        if isinstance(value, Choice):
            allowed = value.allowed
        keys[path] = {
            "only_for": {by: set(values) for by, values in rule.only_for.items()},
            "required": rule.required,
            "required_for": set(rule.required_for),
            "allowed": set(allowed) if allowed is not None else None,
        }
        if isinstance(value, Section):
            keys |= loader_keys(layout_of(value.spec), path)
        elif isinstance(value, Variant):
            keys |= loader_keys(variant_layout(value), path)
        elif isinstance(value, Items):
            keys |= loader_keys(layout_of(value.spec), path + "[]")
        elif isinstance(value, Safety | Adaptation):
            names = config.field_names() if isinstance(value, Safety) else config.ADAPTATION_FIELDS
            hints = config.SafetyConfig.__annotations__
            for name in names:
                methods = {
                    "method": config.METHODS,
                    "framework": config.FRAMEWORKS,
                    "intention_filter": config.INTENTION_FILTERS,
                    "recovery": config.RECOVERIES,
                }
                keys[f"{path}.{name}"] = {
                    "only_for": {},
                    "required": False,
                    "required_for": set(),
                    "allowed": set(methods[name]) if name in methods else None,
                }
                assert name in hints
    return keys


def schema_keys(node: dict[str, Any], prefix: str = "") -> dict[str, dict[str, Any]]:
    """The same, read from the schema tree: `properties`, `items`, `required`, `enum`, and
    every `if` {discriminator: const} `then` {keys: false, required}."""
    keys: dict[str, dict[str, Any]] = {}
    properties = node.get("properties", {})
    for name, sub in properties.items():
        path = f"{prefix}.{name}" if prefix else name
        keys[path] = {
            "only_for": {},
            "required": name in node.get("required", []),
            "required_for": set(),
            "allowed": set(sub["enum"]) if "enum" in sub else None,
        }
        if "properties" in sub:
            keys |= schema_keys(sub, path)
        elif isinstance(sub.get("items"), dict) and "properties" in sub["items"]:
            keys |= schema_keys(sub["items"], path + "[]")
    for branch in node.get("allOf", []):
        condition = branch["if"].get("properties", {})
        if len(condition) != 1 or "const" not in next(iter(condition.values())):
            continue  # not a discriminator (adaptation needs a boundary_radius)
        ((by, const),) = condition.items()
        for path in forbidden(branch["then"], prefix):
            restricted = keys[path]["only_for"].setdefault(by, set(properties[by]["enum"]))
            restricted.discard(const["const"])
        for name in branch["then"].get("required", []):
            keys[f"{prefix}.{name}" if prefix else name]["required_for"].add(const["const"])
    return keys


def forbidden(node: dict[str, Any], prefix: str) -> list[str]:
    """Key paths a `then` schema sets to false."""
    paths = []
    for name, sub in node.get("properties", {}).items():
        path = f"{prefix}.{name}" if prefix else name
        if sub is False:
            paths.append(path)
        else:
            paths += forbidden(sub, path)
    if "items" in node:
        paths += forbidden(node["items"], prefix + "[]")
    return paths


def test_every_key_the_loader_accepts_is_in_the_schema_and_back() -> None:
    loader, schema = loader_keys(layout_of(Scene)), schema_keys(scene_schema())
    assert set(loader) == set(schema)
    assert loader == schema
    # a few that the comparison covers, spelled out
    assert loader["leader.port"]["only_for"] == {"kind": {"serial"}}
    assert loader["leader.scale"]["only_for"] == {"kind": {"serial", "haption"}}
    assert loader["leader.gripper"]["only_for"] == {
        "robot": {"panda", "franka"},
        "kind": {"scripted"},
    }
    assert loader["leader.waypoints"]["required_for"] == {"scripted"}
    assert loader["follower.mass_error"]["only_for"] == {"robot": {"point2d", "point3d"}}
    assert loader["objects[].radius"]["only_for"] == {"shape": {"sphere"}}
    assert loader["objects[].adaptation.c1"]["required"] is False
    assert {"safety.proxy_mass", "leader.waypoints[].p", "task.split"} <= set(loader)


# --- invalid scenes: both say no; valid ones: both say yes ----------------------------------

REJECTED = {
    "robot": scene(robot="ur5"),
    "unknown key": scene(colour="red"),
    "version": scene(version=2),
    "blank name": scene(name="  "),
    "leader kind": scene(leader={"kind": "joystick"}),
    "scripted without waypoints": scene(leader={}),
    "scripted with null waypoints": scene(leader={"waypoints": None}),
    "no waypoint": scene(leader={"waypoints": []}),
    "port for scripted": scene(leader={**waypoints(0), "port": "COM3"}),
    "serial without port": scene(leader={"kind": "serial"}),
    "library for serial": scene(leader={"kind": "serial", "port": "COM3", "library": "v.so"}),
    "baud": scene(leader={"kind": "serial", "port": "COM3", "baud": 0}),
    "gripper for gizmo": scene(leader={"kind": "gizmo", "gripper": []}),
    "gripper for point2d": scene(robot="point2d", leader={**waypoints(0), "gripper": []}),
    "gripper action": scene(leader={**waypoints(0), "gripper": [{"t": 1, "action": "grab"}]}),
    "payload for point2d": scene(robot="point2d", follower={"payload": {"mass": 1, "length": 1}}),
    "mass_error for panda": scene(follower={"mass_error": 1.0}),
    "yaw": scene(follower={"gripper_yaw_deg": 270}),
    "radius of a box": scene(objects=[box(radius=0.02)]),
    "box without size": scene(objects=[{"name": "b", "shape": "box", "position": [0, 0, 0]}]),
    "negative radius": scene(objects=[sphere(radius=-0.01)]),
    "colour name": scene(objects=[box(color="redd")]),
    "colour range": scene(objects=[box(color=[255, 0, 0])]),
    "adaptation without boundary": scene(objects=[sphere(adaptation={"c1": 0.1})]),
    "adaptation key": scene(objects=[sphere(boundary_radius=0.05, adaptation={"gain": 1})]),
    "safety method": scene(safety={"method": "ia_acbf"}),
    "safety range": scene(safety={"proxy_mass": -1}),
    "safety key": scene(safety={"metod": "cbf"}),
    "fov": scene(perception={"camera": {"fov_deg": 180}}),
    "width": scene(perception={"camera": {"width": 320.5}}),
    "goal for sort_halves": scene(task={"kind": "sort_halves", "goal": [0, 0, 0]}),
    "reach_goal without goal": scene(task={"kind": "reach_goal"}),
}


@pytest.mark.parametrize("data", REJECTED.values(), ids=REJECTED.keys())
def test_invalid_scene_is_rejected_by_the_loader_and_the_schema(data: dict[str, Any]) -> None:
    with pytest.raises(SceneError) as info:
        scene_from_dict(data, "t")
    where = schema_error_paths(data)
    assert where, "the schema accepts it"
    assert any(is_within(info.value.key, path) or not path for path in where), where


def test_check_and_the_schema_reject_the_same_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("version: 1\nname: t\nleader: {kind: serial, port: COM3, gripper: []}\n")
    result = sandbox("check", str(path))
    assert result.returncode == 2
    assert result.stderr == (
        f"error: {path}: leader.gripper: not allowed for kind 'serial'; only for kind 'scripted'\n"
    )
    assert schema_errors(parse_yaml(path.read_text(), At(str(path)), ""))


ACCEPTED = {
    "full": parse_yaml(FULL_SCENE, At("full"), ""),
    "smallest": scene(),
    "null sections": scene(safety=None, follower=None, objects=None, perception=None, task=None),
    "point2d": scene(
        robot="point2d",
        follower={"mass_error": 1, "disturbance": {"amplitude": 1.5, "omega": 1.0}},
        task={"kind": "sort_halves", "axis": "x", "split": 0.45},
    ),
    "serial": scene(
        leader={
            "kind": "serial",
            "port": "/dev/ttyUSB0",
            "baud": 9600,
            "offset": [0.4, 0, 0.2],
            "timeout_s": 0.25,
        }
    ),
    "haption": scene(
        leader={
            "kind": "haption",
            "address": "10.0.0.2#53210",
            "scale": 2.0,
            "gripper_button": 0,
            "feedback_limit": 8,
        }
    ),
    "replay": scene(leader={"kind": "replay", "file": "run.mcap", "feedback_scale": 0}),
    "gizmo with a start": scene(leader={"kind": "gizmo", **waypoints(0)}),
    "objects": scene(
        objects=[
            sphere(color=" SteelBlue ", boundary_radius=None, movable=False),
            box(
                color=[0, 0.5, 1], boundary_radius=0.1, adaptation={"c2": 0.9, "delta_h_max": None}
            ),
        ]
    ),
}


@pytest.mark.parametrize("data", ACCEPTED.values(), ids=ACCEPTED.keys())
def test_valid_scene_is_accepted_by_the_loader_and_the_schema(data: dict[str, Any]) -> None:
    scene_from_dict(data, "t")
    assert schema_errors(data) == []
