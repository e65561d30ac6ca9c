"""Recording runs to MCAP and replaying them: the replayed follower retraces the recorded one."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from sandbox.errors import SandboxError
from sandbox.run.recording.recorder import read_metadata, read_recording, recording_start
from sandbox.run.runner import run_scene
from sandbox.scene import load_scene, scene_from_dict

ROOT = Path(__file__).resolve().parents[1]

# A Panda pushing into a ball's boundary long enough for IA-ACBF to shrink it, then away,
# with a grasp: every part of the loop state depends on the leader's samples.
PANDA = {
    "version": 1,
    "name": "record-panda",
    "robot": "panda",
    "duration_s": 3.0,
    "safety": {"method": "ia-acbf"},
    "leader": {
        "waypoints": [
            {"t": 0.0, "p": [0.45, -0.12, 0.15]},
            {"t": 1.0, "p": [0.45, 0.0, 0.07]},
            {"t": 2.2, "p": [0.45, 0.0, 0.07]},
            {"t": 3.0, "p": [0.45, 0.1, 0.2]},
        ],
        "gripper": [{"t": 2.0, "action": "close"}],
    },
    "objects": [
        {
            "name": "ball",
            "shape": "sphere",
            "radius": 0.025,
            "position": [0.45, 0.0, 0.025],
            "boundary_radius": 0.05,
            "role": "object",
        }
    ],
}


def replay_scene(recording: Path, tmp_path: Path, **keys) -> Path:
    """A scene file that replays `recording` with PANDA's robot and objects."""
    data = {**PANDA, "name": "replay", "leader": {"kind": "replay", "file": recording.name}, **keys}
    path = tmp_path / "replay.yaml"
    path.write_text(json.dumps(data))  # JSON is YAML
    return path


def test_a_replayed_run_retraces_the_recorded_follower_path(tmp_path):
    recording = tmp_path / "run.mcap"
    recorded = run_scene(scene_from_dict(PANDA, "inline"), record=recording)
    assert recorded.metrics["max_delta_h_m"]["ball"] > 0.002  # the boundary did shrink
    replayed = run_scene(load_scene(replay_scene(recording, tmp_path)))
    a, b = recorded.trace.arrays(), replayed.trace.arrays()
    assert len(a["t"]) == len(b["t"]) == 1500
    error = np.linalg.norm(a["p_follower"] - b["p_follower"], axis=1)
    assert error.max() < 1e-3
    np.testing.assert_array_equal(a["p_reference"], b["p_reference"])
    np.testing.assert_array_equal(a["gripper_closed"], b["gripper_closed"])
    np.testing.assert_allclose(a["delta_h"], b["delta_h"], atol=1e-9)


def test_the_recording_is_plain_mcap_with_json_and_foxglove_schemas(tmp_path):
    recording = tmp_path / "run.mcap"
    result = run_scene(scene_from_dict({**PANDA, "duration_s": 0.2}, "inline"), record=recording)
    with open(recording, "rb") as f:  # only the mcap package, as any tool would
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {
            s.name: (s.encoding, json.loads(s.data) if s.encoding == "jsonschema" else s.data)
            for s in summary.schemas.values()
        }
        topics = {c.topic: c.message_encoding for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
        messages = [
            (c.topic, m.log_time, json.loads(m.data))
            for _, c, m in reader.iter_messages()
            if c.message_encoding == "json"
        ]
    assert topics == {"/leader": "json", "/loop": "json", "/tf": "protobuf", "/scene": "protobuf"}
    assert schemas["sandbox.LeaderSample"][0] == schemas["sandbox.LoopState"][0] == "jsonschema"
    assert (
        schemas["foxglove.FrameTransforms"][0] == schemas["foxglove.SceneUpdate"][0] == "protobuf"
    )
    assert set(schemas["sandbox.LoopState"][1]["properties"]) >= {"p_proxy", "f_feedback"}
    assert sorted(counts.values()) == [10, 10, 100, 100]  # the 3-D topics at 50 Hz
    last_leader = [m for topic, _, m in messages if topic == "/leader"][-1]
    last_loop = [m for topic, _, m in messages if topic == "/loop"][-1]
    assert last_leader["t"] == pytest.approx(0.198) and last_leader["stale"] is False
    np.testing.assert_array_equal(last_loop["p_follower"], result.trace.p_follower[99])
    assert last_loop["solve_path"] in ("free", "closed-form", "active-set", "osqp", "fallback")
    times = [t for topic, t, _ in messages if topic == "/loop"]
    assert times == sorted(times) and times[-1] - times[0] == 198_000_000  # ns, tick times
    rec = read_recording(recording)
    np.testing.assert_array_equal(rec.start, PANDA["leader"]["waypoints"][0]["p"])
    np.testing.assert_array_equal(recording_start(recording), rec.start)  # metadata alone
    assert json.loads(rec.metadata["boundaries"]) == ["ball"]


def test_cli_records_and_replays(tmp_path):
    scene = tmp_path / "scene.yaml"
    scene.write_text(
        json.dumps(
            {
                **PANDA,
                "robot": "point2d",
                "duration_s": 1.0,
                "leader": {"waypoints": [{"t": 0, "p": [0, 0, 0]}, {"t": 0.8, "p": [0.3, 0.1, 0]}]},
                "objects": [],
            }
        )
    )
    recording = tmp_path / "run.mcap"
    run = [sys.executable, "-m", "sandbox", "run"]
    first = subprocess.run(
        [*run, str(scene), "--record", str(recording), "--out", str(tmp_path / "a")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert first.returncode == 0, first.stderr
    assert f"recorded {recording}" in first.stdout
    replay = tmp_path / "replay.yaml"
    replay.write_text(
        json.dumps(
            {
                "version": 1,
                "name": "r",
                "robot": "point2d",
                "duration_s": 1.0,
                "leader": {"kind": "replay", "file": "run.mcap"},
            }
        )
    )
    second = subprocess.run(
        [*run, str(replay), "--out", str(tmp_path / "b")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert second.returncode == 0, second.stderr
    a = np.load(tmp_path / "a" / "trace.npz")["p_follower"]
    b = np.load(tmp_path / "b" / "trace.npz")["p_follower"]
    assert np.abs(a - b).max() < 1e-3
    metrics = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert metrics["leader"]["kind"] == "replay" and metrics["late_ticks"] is None


def test_a_file_that_is_not_a_recording_is_a_user_error(tmp_path):
    junk = tmp_path / "run.mcap"
    for text in ("not mcap", "junk"):  # shorter than MCAP's 8 magic bytes, too
        junk.write_text(text)
        for read in (read_recording, recording_start, read_metadata):
            with pytest.raises(SandboxError) as info:
                read(junk)
            assert str(info.value).startswith(f"{junk}: not a readable MCAP recording (")
