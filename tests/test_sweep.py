"""Sweeps as a user runs them: real worker processes, a real local Ray instance, Ctrl-C,
resume, failed runs, bad specs; the statistics against their definitions."""

from __future__ import annotations

import csv
import math
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_cli import ROOT, sandbox

from sandbox.sweep import RATES, SweepSpec, rate_figure, run_seed, wilson

SCENE = """\
version: 1
name: sweep-tiny
robot: point2d
duration_s: {duration}
safety: {{method: ia-acbf}}
leader:
  waypoints:
    - {{t: 0.0, p: [0.0, 0.0, 0.0]}}
    - {{t: 0.6, p: [0.3, 0.0, 0.0]}}
objects:
  - {{name: o1, shape: sphere, radius: 0.03, position: [0.15, 0.01, 0.0], boundary_radius: 0.04,
      role: obstacle}}
  - {{name: b1, shape: sphere, radius: 0.02, position: [0.3, 0.06, 0.0], boundary_radius: 0.04,
      role: object}}
task: {{kind: reach_goal, goal: [0.3, 0.0, 0.0], tolerance: 0.01}}
"""

SPEC = """\
version: 1
name: tiny
scene: scene.yaml
runs: {runs}
seed: 4
grid:
  safety.method: [ia-acbf, cbf]
  leader.operator.tremor_mm: [0.0, 1.0]
random:
  objects.o1.position: {{jitter: [0.005, 0.005, 0.0]}}
  leader.operator.speed_scale: {{uniform: [0.9, 1.1]}}
"""

WALL_CLOCK = ("timing.", "wall_time_s", "late_ticks", "task_s")


def setup(tmp_path: Path, *, runs: int = 2, duration: float = 1.0) -> Path:
    (tmp_path / "scene.yaml").write_text(SCENE.format(duration=duration))
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC.format(runs=runs))
    return spec


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return sorted(csv.DictReader(f), key=lambda r: (int(r["config"]), int(r.get("run", 0))))


def outcome(row: dict[str, str]) -> dict[str, str]:
    """A row without its wall-clock columns."""
    return {k: v for k, v in row.items() if not k.startswith(WALL_CLOCK)}


def test_wilson_against_its_closed_form():
    z = 1.959963984540054
    for k, n in [(0, 1), (0, 10), (3, 10), (10, 10), (1, 1), (57, 200), (200, 200)]:
        p = k / n
        center = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        low, high = wilson(k, n)
        assert low == pytest.approx(max(center - half, 0.0), abs=1e-12)
        assert high == pytest.approx(min(center + half, 1.0), abs=1e-12)
        assert 0.0 <= low <= p <= high <= 1.0
    assert wilson(0, 20)[0] == 0.0 and wilson(20, 20)[1] == 1.0  # exact at the ends
    assert wilson(0, 20)[1] == pytest.approx(z * z / (20 + z * z), abs=1e-12)  # k = 0: closed
    assert all(math.isnan(v) for v in wilson(0, 0))


def test_run_seeds_depend_on_the_seed_the_configuration_and_the_run_alone():
    seeds = {run_seed(1, c, r) for c in range(5) for r in range(5)}
    assert len(seeds) == 25
    assert run_seed(1, 2, 3) == run_seed(1, 2, 3) != run_seed(2, 2, 3)


def grid_summary(grid: tuple) -> tuple[SweepSpec, list[dict]]:
    """A spec of `grid` and its summary with every rate 1 in 4 runs out of 4: all the
    configurations' points fall on the same values."""
    spec = SweepSpec("spec.yaml", "plot", Path("scene.yaml"), 4, 0, grid, (), {})
    summary = [
        {
            "config": c,
            **values,
            "runs": 4,
            "failed": 0,
            **{rate: 1.0 for rate in RATES},
            **{f"{rate}_low": 0.51 for rate in RATES},
            **{f"{rate}_high": 1.0 for rate in RATES},
        }
        for c, values in enumerate(spec.configurations())
    ]
    return spec, summary


def test_a_rate_plot_shows_every_configuration_apart():
    """Equal rates at one grid value do not hide each other: each line of a panel has its
    own marker and x positions (a small shift around the grid value), keeps its error bars,
    and the further grid keys get panels of their own."""
    import matplotlib.pyplot as plt

    tremor = ("leader.operator.tremor_mm", (0.0, 1.0, 2.0))
    spec, summary = grid_summary((("safety.method", ("ia-acbf", "cbf", "none")), tremor))
    fig = rate_figure(spec, summary, "reached_goal", tremor[0])
    try:
        [ax] = fig.axes
        bars = ax.containers
        assert len(bars) == 3  # a line per method
        xs = [bar.lines[0].get_xdata() for bar in bars]
        assert len({x for line in xs for x in line}) == 9  # no point on another's
        for line in xs:
            assert np.abs(np.asarray(line) - [0.0, 1.0, 2.0]).max() < 0.25  # at its value
        assert len({bar.lines[0].get_marker() for bar in bars}) == 3
        assert all(bar.has_yerr for bar in bars)
        assert all(np.allclose(bar.lines[0].get_ydata(), 1.0) for bar in bars)
    finally:
        plt.close(fig)
    c2 = ("safety.options.c2", (0.8, 0.9))
    spec, summary = grid_summary((("safety.method", ("ia-acbf", "cbf")), c2, tremor))
    fig = rate_figure(spec, summary, "collision_free", tremor[0])
    try:
        assert [ax.get_title() for ax in fig.axes] == ["c2=0.8", "c2=0.9"]
        assert [len(ax.containers) for ax in fig.axes] == [2, 2]  # the methods in each
    finally:
        plt.close(fig)


def test_a_sweep_is_deterministic_over_worker_counts_and_reruns_alone(tmp_path):
    spec = setup(tmp_path)
    one = sandbox("sweep", str(spec), "--workers", "1", "--out", str(tmp_path / "a"))
    assert one.returncode == 0, one.stderr
    two = sandbox("sweep", str(spec), "--workers", "2", "--out", str(tmp_path / "b"))
    assert two.returncode == 0, two.stderr
    a, b = rows(tmp_path / "a/tiny/runs.csv"), rows(tmp_path / "b/tiny/runs.csv")
    assert len(a) == 8 and [outcome(r) for r in a] == [outcome(r) for r in b]
    assert not any(r["failed"] == "True" for r in a)
    assert len({r["objects.o1.position"] for r in a}) == 8  # every run its own draw
    assert {r["leader.operator.seed"] for r in a} == {r["seed"] for r in a}
    # any run again, alone, with `run` and its printed overrides
    row = a[5]
    again = sandbox(
        "run",
        str(tmp_path / "scene.yaml"),
        *shlex.split(row["overrides"]),
        "--out",
        str(tmp_path / "again"),
    )
    assert again.returncode == 0, again.stderr
    import json

    metrics = json.loads((tmp_path / "again/metrics.json").read_text())
    assert float(row["max_path_error_m"]) == metrics["max_path_error_m"]
    assert float(row["max_delta_h_m.b1"]) == metrics["max_delta_h_m"]["b1"]
    summary = rows(tmp_path / "a/tiny/summary.csv")
    assert [s["runs"] for s in summary] == ["2"] * 4
    for s in summary:  # every rate this scene has, with its interval around it
        for rate in (
            "reached_goal",
            "collision_free",
            "boundary_kept",
            "obstacles_kept",
            "objects_reached",
        ):
            assert float(s[f"{rate}_low"]) <= float(s[rate]) <= float(s[f"{rate}_high"])
        assert s["task_success"] == ""  # no such task in the scene
    out = tmp_path / "a/tiny"
    assert (out / "summary.md").read_text().startswith("# Sweep tiny")
    assert "package_version" in (out / "spec.yaml").read_text()
    assert sorted(p.name for p in out.glob("*.png")) == sorted(
        f"{rate}_vs_leader_operator_tremor_mm.png" for rate in RATES if rate != "task_success"
    )


def test_an_interrupted_sweep_keeps_its_rows_and_resumes(tmp_path):
    # runs long enough (10 s simulated, ~0.2 s each) that the interrupt lands before the
    # last: with 2 s runs, a quiet machine finished all 12 before Ctrl-C reached the sweep
    spec = setup(tmp_path, runs=3, duration=10.0)
    out = tmp_path / "out"
    done = sandbox("sweep", str(spec), "--workers", "2", "--out", str(tmp_path / "full"))
    assert done.returncode == 0, done.stderr
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(
        [sys.executable, "-m", "sandbox", "sweep", str(spec), "--workers", "1", "--out", str(out)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    runs = out / "tiny/runs.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not runs.exists() or len(rows(runs)) < 2):
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C, as a terminal sends it to the group
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    kept = rows(runs)
    assert 2 <= len(kept) < 12
    resumed = sandbox("sweep", str(spec), "--workers", "2", "--resume", "--out", str(out))
    assert resumed.returncode == 0, resumed.stderr
    assert f"{12 - len(kept)} now" in resumed.stdout
    assert [outcome(r) for r in rows(runs)] == [
        outcome(r) for r in rows(tmp_path / "full/tiny/runs.csv")
    ]


def test_a_run_that_raises_is_a_failed_row_and_the_sweep_finishes(tmp_path):
    (tmp_path / "scene.yaml").write_text(SCENE.format(duration=0.5))
    spec = tmp_path / "spec.yaml"
    # a Panda scene, but the draws put the first waypoint beyond the arm's reach in some runs
    spec.write_text(
        "version: 1\nname: reach\nscene: arm.yaml\nruns: 4\nseed: 1\nrandom:\n"
        "  leader.waypoints.0.p: {jitter: [0.6, 0.0, 0.0]}\n"
    )
    (tmp_path / "arm.yaml").write_text(
        "version: 1\nname: arm\nrobot: panda\nduration_s: 0.2\nleader:\n  waypoints:\n"
        "    - {t: 0.0, p: [0.6, 0.0, 0.3]}\n"
    )
    result = sandbox("sweep", str(spec), "--workers", "2", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    table = rows(tmp_path / "reach/runs.csv")
    failed = [r for r in table if r["failed"] == "True"]
    assert len(table) == 4 and 1 <= len(failed) < 4
    assert all("out of the Panda's reach" in r["error"] for r in failed)
    assert all(r["max_path_error_m"] != "" for r in table if r["failed"] == "False")
    assert f"({len(failed)} failed)" in result.stdout


@pytest.mark.parametrize(
    "spec, message",
    [
        (
            "version: 1\nname: s\nscene: scene.yaml\ngird: {}\n",
            "spec.yaml: gird: unknown key; allowed: version, name, scene, runs, seed, grid, random",
        ),
        ("version: 1\nname: s\nscene: missing.yaml\n", "spec.yaml: scene: no such file: "),
        (
            "version: 1\nname: s\nscene: scene.yaml\ngrid:\n  safety.method: [cbf, fastest]\n",
            "spec.yaml: grid.safety.method[1]: 'fastest' is rejected by the scene: --set: "
            "safety.method: ",
        ),
        (
            "version: 1\nname: s\nscene: scene.yaml\ngrid:\n  safety.no_such_key: [1]\n",
            "spec.yaml: grid.safety.no_such_key[0]: 1 is rejected by the scene: --set: "
            "safety.no_such_key: unknown key",
        ),
        (
            "version: 1\nname: s\nscene: scene.yaml\nrandom:\n  objects.o1.position: {gauss: [1]}\n",
            "spec.yaml: random.objects.o1.position: must be one of {jitter: [dx, dy, dz]}",
        ),
        (
            "version: 1\nname: s\nscene: scene.yaml\nruns: 0\n",
            "spec.yaml: runs: must be an integer >= 1, got 0",
        ),
    ],
)
def test_a_bad_spec_ends_with_exit_2_and_one_message_before_any_run(tmp_path, spec, message):
    (tmp_path / "scene.yaml").write_text(SCENE.format(duration=0.5))
    (tmp_path / "spec.yaml").write_text(spec)
    result = sandbox("sweep", str(tmp_path / "spec.yaml"), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert message in result.stderr
    assert not (tmp_path / "out").exists()


def test_the_ray_backend_gives_the_local_rows(tmp_path):
    pytest.importorskip("ray", reason="the [cluster] extra (CI installs it)")
    spec = setup(tmp_path, runs=1)
    local = sandbox("sweep", str(spec), "--out", str(tmp_path / "local"))
    assert local.returncode == 0, local.stderr
    ray = sandbox("sweep", str(spec), "--backend", "ray", "--out", str(tmp_path / "ray"))
    assert ray.returncode == 0, ray.stderr
    a, b = rows(tmp_path / "local/tiny/runs.csv"), rows(tmp_path / "ray/tiny/runs.csv")
    assert len(a) == 4 and [outcome(r) for r in a] == [outcome(r) for r in b]
