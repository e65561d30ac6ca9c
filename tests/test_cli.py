"""The command line as a user meets it: real subprocesses, exit statuses, exact messages."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

GOOD = """\
version: 1
name: tiny
robot: point2d
duration_s: 1.0
leader:
  waypoints:
    - {t: 0.0, p: [0.0, 0.0, 0.0]}
    - {t: 0.8, p: [0.4, 0.0, 0.0]}
objects:
  - {name: o1, shape: sphere, radius: 0.05, position: [0.2, 0.02, 0.0], boundary_radius: 0.05}
task: {kind: reach_goal, goal: [0.4, 0.0, 0.0], tolerance: 0.01}
"""


def sandbox(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "sandbox", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def write(tmp_path: Path, text: str, name: str = "scene.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_check_accepts_a_good_scene(tmp_path):
    path = write(tmp_path, GOOD)
    result = sandbox("check", str(path))
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"{path}: ok")


@pytest.mark.parametrize(
    "edit,message",
    [
        (
            ("robot: point2d", "robot: ur5"),
            "robot: 'ur5' is not allowed; allowed: panda, point2d, point3d, franka",
        ),
        (
            ("duration_s: 1.0", "duration_s: 1.0\nspeed: 3"),
            "speed: unknown key; allowed: version, name, description, robot, rate_hz, duration_s, "
            "safety, follower, leader, objects, perception, task",
        ),
        (
            ("radius: 0.05,", "radius: -0.05,"),
            "objects[0].radius: must be a number > 0 [m], got -0.05",
        ),
        (
            ("{t: 0.8,", "{t: 0.0,"),
            "leader.waypoints[1].t: times must be strictly increasing, got 0.0 after 0.0",
        ),
        (
            ("duration_s: 1.0", "duration_s: 1.0\nsafety: {proxy_mass: -1}"),
            "safety.proxy_mass: must be > 0, got -1.0",
        ),
        (
            ("shape: sphere", "shape: cube"),
            "objects[0].shape: 'cube' is not allowed; allowed: box, sphere, zone",
        ),
    ],
)
def test_bad_scenes_exit_2_with_one_exact_message(tmp_path, edit, message):
    path = write(tmp_path, GOOD.replace(*edit))
    for command in ("check", "run"):
        extra = ["--out", str(tmp_path / "out")] if command == "run" else []
        result = sandbox(command, str(path), *extra)
        assert result.returncode == 2
        assert result.stderr == f"error: {path}: {message}\n"
        assert "Traceback" not in result.stderr
        assert not (tmp_path / "out").exists()  # nothing half-written


def test_missing_file_and_yaml_error(tmp_path):
    result = sandbox("check", str(tmp_path / "nope.yaml"))
    assert result.returncode == 2
    assert result.stderr == f"error: {tmp_path / 'nope.yaml'}: no such file\n"
    path = write(tmp_path, "version: 1\nname: [unclosed\n")
    result = sandbox("check", str(path))
    assert result.returncode == 2
    assert result.stderr.startswith(f"error: {path}: invalid YAML at line 3, column 1")


def test_bad_override_and_bad_usage(tmp_path):
    path = write(tmp_path, GOOD)
    for command in ("run", "check", "serve"):  # serve refuses it before binding a port
        result = sandbox(command, str(path), "--set", "objects.o7.radius=1")
        assert result.returncode == 2, command
        assert result.stderr == (
            "error: --set: objects.o7.radius: no item 'o7' in objects; allowed: o1 or an index 0\n"
        ), command
    result = sandbox("reproduce", "sim9")
    assert result.returncode == 2
    assert result.stderr.startswith("error: sandbox reproduce: argument study: invalid choice")


def test_run_writes_metrics_with_the_contract_keys(tmp_path):
    path = write(tmp_path, GOOD)
    out = tmp_path / "out"
    result = sandbox(
        "run", str(path), "--method", "cbf", "--set", "safety.proxy_mass=1.5", "--out", str(out)
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    contract_keys = {
        "scene",
        "robot",
        "method",
        "framework",
        "duration_s",
        "steps",
        "reached_goal",
        "task_success",
        "max_path_error_m",
        "mean_path_error_m",
        "min_clearance_m",
        "collisions",
        "min_boundary_margin_m",
        "boundary_violations",
        "qp_failures",
        "max_delta_h_m",
        "final_delta_h_m",
        "timing",
        "wall_time_s",
    }
    assert contract_keys <= set(metrics)
    assert metrics["method"] == "cbf" and metrics["steps"] == 500
    assert metrics["reached_goal"] is True and metrics["task_success"] is None
    assert set(metrics["min_clearance_m"]) == {"o1"} and metrics["collisions"] == 0
    assert set(metrics["timing"]) == {"tick_us", "safety_us"}
    assert set(metrics["timing"]["tick_us"]) == {"median", "p99"}
    assert (out / "trace.npz").exists()
    assert "reached goal: yes" in result.stdout


def test_bench_json_prints_the_json_alone():
    """`bench serve --json`: stdout is one JSON document (the page server's banner goes to
    stderr), so `bench ... --json | jq` works."""
    done = sandbox("bench", "serve", "--json", "--seconds", "2")
    assert done.returncode == 0, done.stderr
    results = json.loads(done.stdout)
    assert results["serve"]["ticks"] > 0
    assert "viser" in done.stderr  # its banner, moved out of the way
    short = sandbox("bench", "serve", "--seconds", "1")  # the first second is left out
    assert short.returncode == 2
    assert "--seconds: more than 1 s (the first is left out), got '1'" in short.stderr
