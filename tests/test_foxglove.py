"""The recordings' 3-D topics: the Foxglove SDK's own messages and schemas, every message
parsed by its file's schema, and what they draw is the recorded run (the tool, the shrinking
safety sphere); recordings made before, with the same topics as JSON, read alike."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
from mcap.reader import make_reader
from test_recording import PANDA

from sandbox.run.recording.foxglove import SCENE_HZ, ProtobufDecoder, decode_frames
from sandbox.run.recording.recorder import LOOP_TOPIC, read_messages
from sandbox.run.runner import run_scene
from sandbox.scene import scene_from_dict

BOX = {
    "name": "crate",
    "shape": "box",
    "size": [0.1, 0.08, 0.06],
    "position": [0.6, 0.2, 0.03],
    "color": [0.2, 0.6, 0.3],
}
ZONE = {"name": "keep_out", "shape": "zone", "position": [0.3, -0.3, 0.2], "boundary_radius": 0.04}


PRIMITIVES = {"cubes", "spheres", "lines"}  # an entity has the kinds it draws


def strict(schema: Any) -> Any:
    """The schema with every listed property required (an entity's primitive lists aside)
    and no other allowed: a message that leaves out or misspells a field fails (Foxglove's
    definitions require nothing)."""
    if isinstance(schema, dict):
        out = {k: strict(v) for k, v in schema.items()}
        if schema.get("type") == "object" and "properties" in schema:
            out["required"] = sorted(set(schema["properties"]) - PRIMITIVES)
            out["additionalProperties"] = False
        return out
    if isinstance(schema, list):
        return [strict(v) for v in schema]
    return schema


FIXTURE = Path(__file__).parent / "data" / "recording_json_3d.mcap"  # format 1: JSON /tf, /scene


def read(path: Path) -> tuple[dict, dict[str, dict], dict[str, list[tuple[int, dict]]]]:
    """(metadata, JSON schema of each JSON topic, (log time, message) by topic), the
    protobuf topics decoded with the schema their file carries."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = next(dict(m.metadata) for m in reader.iter_metadata())
        schemas, decoders = {}, {}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            if channel.topic in ("/tf", "/scene"):
                assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf")
                decoders[channel.topic] = ProtobufDecoder(schema.name, schema.data)
                schemas[channel.topic] = {"name": schema.name}
            else:
                assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
                schemas[channel.topic] = {"name": schema.name, **json.loads(schema.data)}
        messages: dict[str, list[tuple[int, dict]]] = {topic: [] for topic in schemas}
        for _, channel, message in reader.iter_messages():
            decode = decoders.get(channel.topic, json.loads)
            messages[channel.topic].append((message.log_time, decode(message.data)))
    return metadata, schemas, messages


def validate_all(schemas: dict[str, dict], messages: dict[str, list[tuple[int, dict]]]) -> int:
    """Every JSON message valid under its schema, strictly; the protobuf ones were parsed."""
    count = 0
    for topic, schema in schemas.items():
        if topic in ("/tf", "/scene"):
            count += len(messages[topic])
            continue
        body = {k: v for k, v in schema.items() if k != "name"}
        validators = [jsonschema.Draft202012Validator(s) for s in (body, strict(body))]
        for validator in validators:
            jsonschema.Draft202012Validator.check_schema(validator.schema)
        for _, message in messages[topic]:
            for validator in validators:
                validator.validate(message)
            count += 1
    return count


def test_a_panda_recording_carries_the_scene_in_foxglove_schemas(tmp_path):
    recording = tmp_path / "run.mcap"
    scene = {**PANDA, "duration_s": 2.4, "objects": [*PANDA["objects"], BOX, ZONE]}
    run_scene(scene_from_dict(scene, "inline"), record=recording)
    metadata, schemas, messages = read(recording)
    names = {topic: s["name"] for topic, s in schemas.items()}
    assert names == {
        "/leader": "sandbox.LeaderSample",
        "/loop": "sandbox.LoopState",
        "/tf": "foxglove.FrameTransforms",
        "/scene": "foxglove.SceneUpdate",
    }
    assert validate_all(schemas, messages) == 1200 + 1200 + 2 * 120
    every = round(500 / SCENE_HZ)
    loop = {t: m for t, m in messages["/loop"]}
    frames = json.loads(metadata["frames"])
    assert frames[0] == "panda_link0" and frames[-1] == "tool" and len(frames) == 14
    assert len(messages["/tf"]) == len(messages["/scene"]) == 1200 // every
    shrunk = 0.0
    for (t_tf, tf), (t_scene, update) in zip(messages["/tf"], messages["/scene"], strict=True):
        assert t_tf == t_scene
        state = loop[t_tf]
        assert round(state["t"] * 500) % every == 0
        stamp = tf["transforms"][0]["timestamp"]
        assert stamp["sec"] * 1_000_000_000 + stamp["nsec"] == t_tf
        by_frame = {x["child_frame_id"]: x for x in tf["transforms"]}
        assert list(by_frame) == frames
        tool = by_frame["tool"]["translation"]
        assert [tool["x"], tool["y"], tool["z"]] == state["p_follower"]
        hand = by_frame["panda_grasptarget"]["translation"]  # the tool point's link
        assert (
            np.linalg.norm(np.subtract([hand["x"], hand["y"], hand["z"]], state["p_follower"]))
            < 0.02
        )
        base = by_frame["panda_link0"]["translation"]
        assert [base["x"], base["y"], base["z"]] == [0.0, 0.0, 0.0]
        entities = {e["id"]: e for e in update["entities"]}
        assert set(entities) == {
            "object/ball",
            "object/crate",
            "boundary/ball",
            "boundary/keep_out",
            "proxy",
            "reference",
            "arm",
        }
        sphere = entities["boundary/ball"]["spheres"][0]
        r0 = PANDA["objects"][0]["boundary_radius"]
        np.testing.assert_allclose(sphere["size"]["x"] / 2, r0 - state["delta_h"][0], atol=1e-12)
        shrunk = max(shrunk, r0 - sphere["size"]["x"] / 2)
        proxy = entities["proxy"]["spheres"][0]["pose"]["position"]
        assert [proxy["x"], proxy["y"], proxy["z"]] == state["p_proxy"]
        crate = entities["object/crate"]["cubes"][0]
        assert [crate["size"][a] for a in "xyz"] == BOX["size"]
        np.testing.assert_allclose(
            [crate["pose"]["position"][a] for a in "xyz"], BOX["position"], atol=2e-3
        )
        arm = entities["arm"]["lines"][0]["points"]
        assert len(arm) == 13 and arm[0] == {"x": 0.0, "y": 0.0, "z": 0.0}
    assert shrunk > 0.002  # the drawn sphere followed the boundary as IA-ACBF shrank it


def test_a_point_robot_recording_has_the_tool_frame_and_the_boundaries(tmp_path):
    recording = tmp_path / "run.mcap"
    scene = {
        **PANDA,
        "robot": "point2d",
        "duration_s": 0.4,
        "leader": {"waypoints": [{"t": 0, "p": [0.0, 0.0, 0.0]}, {"t": 0.4, "p": [0.1, 0, 0]}]},
        "objects": [
            {
                "name": "wall",
                "shape": "sphere",
                "radius": 0.04,
                "position": [0.2, 0.0, 0.0],
                "boundary_radius": 0.05,
            }
        ],
    }
    run_scene(scene_from_dict(scene, "inline"), record=recording)
    metadata, schemas, messages = read(recording)
    assert validate_all(schemas, messages) == 200 + 200 + 2 * 20
    assert json.loads(metadata["frames"]) == ["tool"]
    _, update = messages["/scene"][-1]
    assert {e["id"] for e in update["entities"]} == {
        "object/wall",
        "boundary/wall",
        "proxy",
        "reference",
    }


def test_the_decoder_gives_every_field_of_an_sdk_message():
    """A message built with the SDK, encoded and decoded with its schema: every field, the
    defaults included (proto3 leaves them out of the bytes), the timestamp as {sec, nsec}."""
    message = FrameTransforms(
        transforms=[
            FrameTransform(
                timestamp=Timestamp(12, 345),
                parent_frame_id="world",
                child_frame_id="tool",
                translation=Vector3(x=0.25, y=0.0, z=-1.5),
                rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            )
        ]
    )
    decoded = ProtobufDecoder("foxglove.FrameTransforms", FrameTransforms.get_schema().data)
    assert decoded(message.encode()) == {
        "transforms": [
            {
                "timestamp": {"sec": 12, "nsec": 345},
                "parent_frame_id": "world",
                "child_frame_id": "tool",
                "translation": {"x": 0.25, "y": 0.0, "z": -1.5},
                "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            }
        ]
    }


def test_a_recording_made_before_with_json_3d_topics_reads_alike():
    """The fixture, recorded with the 3-D topics as JSON (format 1): the player's frames come
    out of it, and they are the run its /loop topic recorded (the boundary's drawn radius is
    r0 - Delta h at the same tick, the tool frame the follower's point)."""
    from sandbox.paths import SCENES_DIR
    from sandbox.scene import load_scene

    metadata, messages = read_messages(FIXTURE, [LOOP_TOPIC, "/tf", "/scene"])
    assert metadata["format_version"] == "1"
    scene = load_scene(SCENES_DIR / "ball_classification.yaml")
    frames = decode_frames(
        messages["/tf"], messages["/scene"], json.loads(metadata["frames"])[:-1], scene
    )
    loop = {round(m["t"] * 500): m for m in messages[LOOP_TOPIC]}
    assert len(frames.t) == len(messages["/tf"]) >= 50
    every = round(500 / SCENE_HZ)
    r0 = [o.boundary_radius for o in scene.objects]
    for j, t in enumerate(frames.t):
        state = loop[round(t * 500)]
        assert round(t * 500) == j * every
        np.testing.assert_allclose(frames.radii[j], np.subtract(r0, state["delta_h"]), atol=1e-12)
    tool = [x for x in messages["/tf"][-1]["transforms"] if x["child_frame_id"] == "tool"][0]
    last = loop[round(frames.t[-1] * 500)]["p_follower"]
    assert [tool["translation"][a] for a in "xyz"] == last
    assert np.all(np.abs(frames.links[:, 0, :3]) < 1e-9)  # panda_link0 at the origin


def test_the_layout_plots_recorded_fields_and_shows_the_3d_topics():
    import re

    from sandbox.run.recording.recorder import LOOP_SCHEMA

    layout = json.loads(
        (Path(__file__).resolve().parents[1] / "assets/foxglove_layout.json").read_text()
    )
    panels = layout["configById"]
    three_d = next(c for k, c in panels.items() if k.startswith("3D!"))
    assert {t for t, c in three_d["topics"].items() if c["visible"]} == {"/tf", "/scene"}
    plotted = set()
    for key, config in panels.items():
        if key.startswith("Plot!"):
            for path in config["paths"]:
                topic, field, _ = re.fullmatch(r"(/\w+)\.(\w+)\[(\d+)\]", path["value"]).groups()
                assert topic == "/loop" and field in LOOP_SCHEMA["properties"]
                plotted.add(field)
    assert plotted == {"confidence", "delta_h"}
    assert set(re.findall(r"(?:3D|Plot)![a-z_]+", json.dumps(layout["layout"]))) == set(panels)
