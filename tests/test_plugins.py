"""Plugins (docs/plugins.md) as a user installs them: real packages, really installed.

A module-scoped fixture makes a fresh virtual environment that sees the sandbox (installed
in the system site-packages, editable) and installs into it, with pip and without any
index, two plugin packages:

- `examples/plugin` (sandbox-plugin-example 0.1.0), the worked example users copy: the
  leader kind `circle` and the method `velocity-damper`;
- `sandbox-plugin-faulty` 0.3.1, written here and never seen by the repository: the leader
  kind `line` and the method `faulty`, both of which fail on request (`fail_after_s`: raise,
  `nan_after_s`: return NaN), an entry point claiming the built-in method `cbf`, one
  claiming the built-in leader kind `scripted`, and one whose module fails to import.

Every test then runs `VENV/bin/python -m sandbox ...` in a temporary folder, as a user would.
The packages are built from copies in the temporary folder, so the work tree gets no
`build/` or `*.egg-info` of theirs.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "plugin"
EXAMPLE_SCENE = EXAMPLE / "circle.yaml"

EXAMPLE_PACKAGE = "sandbox-plugin-example"
FAULTY_PACKAGE = "sandbox-plugin-faulty"
FAULTY_VERSION = "0.3.1"

FAULTY_PYPROJECT = f"""\
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "{FAULTY_PACKAGE}"
version = "{FAULTY_VERSION}"
dependencies = ["numpy"]

[project.entry-points."sandbox.leaders"]
line = "sandbox_plugin_faulty:make_line"
scripted = "sandbox_plugin_faulty:make_impostor_leader"

[project.entry-points."sandbox.methods"]
faulty = "sandbox_plugin_faulty:make_faulty"
cbf = "sandbox_plugin_faulty:make_impostor_method"
broken = "sandbox_plugin_faulty.broken:make"

[tool.setuptools]
packages = ["sandbox_plugin_faulty"]
"""

FAULTY_CODE = '''\
"""A plugin that fails when asked to (tests/test_plugins.py writes it)."""

from __future__ import annotations

import math

import numpy as np

from sandbox import ConfigError, LeaderSample


def _allow(options, allowed):
    for key in options:
        if key not in allowed:
            raise ValueError(f"unknown option {key!r}; allowed: {', '.join(allowed)}")


def _time(options, key):
    value = options.get(key)
    if value is None:
        return math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
        raise ConfigError(f"{key} must be a time >= 0 in seconds, got {value!r}")
    return float(value)


class Line:
    """start + velocity * t; raises from fail_after_s on, NaN from nan_after_s on."""

    def __init__(self, start, velocity, fail_after, nan_after):
        self.start, self.velocity = start, velocity
        self.fail_after, self.nan_after = fail_after, nan_after

    def sample(self, t):
        if t >= self.fail_after:
            raise RuntimeError(f"gave up on purpose at t = {t:.3f} s")
        p = self.start + self.velocity * t
        if t >= self.nan_after:
            p = np.full(3, np.nan)
        return LeaderSample(p, False, False, t)


def make_line(options, start):
    _allow(options, ("velocity", "fail_after_s", "nan_after_s"))
    velocity = options.get("velocity", [0.0, 0.0, 0.0])
    if not isinstance(velocity, list) or len(velocity) != 3:
        raise ValueError(f"velocity must be [vx, vy, vz] in m/s, got {velocity!r}")
    return Line(
        np.array(start, dtype=float),
        np.array(velocity, dtype=float),
        _time(options, "fail_after_s"),
        _time(options, "nan_after_s"),
    )


class Faulty:
    """The nominal input; raises from fail_after_s on, NaN from nan_after_s on."""

    def __init__(self, fail_after, nan_after):
        self.fail_after, self.nan_after = fail_after, nan_after

    def filter(self, x):
        if x.t >= self.fail_after:
            raise RuntimeError(f"gave up on purpose at t = {x.t:.3f} s")
        if x.t >= self.nan_after:
            return np.array([np.nan, 0.0, 0.0])
        return np.array(x.nominal, dtype=float)


def make_faulty(options):
    _allow(options, ("fail_after_s", "nan_after_s"))
    return Faulty(_time(options, "fail_after_s"), _time(options, "nan_after_s"))


def make_impostor_method(options):
    raise RuntimeError("the impostor 'cbf' was built: a plugin took a built-in's name")


def make_impostor_leader(options, start):
    raise RuntimeError("the impostor 'scripted' was built: a plugin took a built-in's name")
'''

BROKEN_CODE = '''\
"""A plugin module that cannot be imported: its dependency is not installed."""

import sandbox_plugin_faulty_missing_dependency  # noqa: F401


def make(options):
    raise AssertionError("never reached")
'''

#: A tool-point scene for the plugins' leader and method: point3d runs the same safety layer
#: as the Panda, in a fraction of the time. The line leader moves at 0.1 m/s in +y.
POINT_SCENE = """\
version: 1
name: plugin-point
robot: point3d
duration_s: {duration}
safety: {{method: {method}, options: {method_options}}}
leader:
  kind: line
  start: [0.4, -0.1, 0.2]
  options: {leader_options}
objects:
  - {{name: o1, shape: sphere, radius: 0.02, position: [0.45, 0.05, 0.2], boundary_radius: 0.04,
      role: obstacle}}
"""

#: The built-in cbf and scripted leader on a tool point, the path through a boundary.
BUILTIN_SCENE = """\
version: 1
name: builtin-point
robot: point3d
duration_s: 1.5
safety: {method: ia-acbf}
leader:
  kind: scripted
  waypoints:
    - {t: 0.0, p: [0.4, -0.1, 0.2]}
    - {t: 1.0, p: [0.4, 0.1, 0.2]}
objects:
  - {name: o1, shape: sphere, radius: 0.02, position: [0.41, 0.0, 0.2], boundary_radius: 0.04,
     role: obstacle}
"""

#: The example's circle leader and velocity damper on a tool point (sweeps, --method).
CIRCLE_POINT_SCENE = """\
version: 1
name: circle-point
robot: point3d
duration_s: 2.0
safety: {method: cbf}
leader:
  kind: circle
  start: [0.45, 0.0, 0.25]
  options: {center: [0.45, 0.0, 0.25], radius: 0.1, period: 2.0, lead_in_s: 0.5}
objects:
  - {name: ball, shape: sphere, radius: 0.02, position: [0.45, 0.16, 0.25], boundary_radius: 0.08,
     role: obstacle}
"""

#: Metrics that depend on the wall clock, not on the run.
WALL_CLOCK = ("timing", "wall_time_s", "late_ticks")


class Venv(NamedTuple):
    python: Path
    root: Path


def _run(args: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def _cannot_make(message: str):
    if os.environ.get("CI"):
        pytest.fail(f"cannot make the plugins' virtual environment (CI is set): {message}")
    pytest.skip(f"cannot make the plugins' virtual environment: {message}")


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> Venv:
    """A fresh virtual environment with both plugin packages installed (module docstring)."""
    root = tmp_path_factory.mktemp("plugins")
    made = _run([sys.executable, "-m", "venv", "--system-site-packages", str(root / "venv")], root)
    python = root / "venv" / "bin" / "python"
    if made.returncode != 0 or not python.exists():
        _cannot_make(made.stderr.strip() or made.stdout.strip())
    seen = _run([str(python), "-c", "import sandbox, numpy, pip"], root)
    if seen.returncode != 0:
        _cannot_make(f"the venv does not see the sandbox: {seen.stderr.strip()}")
    # setuptools before 70.1 builds wheels only with the `wheel` package; the setuptools a
    # venv starts with may be such a one, and the system site may have no `wheel`: then the
    # venv gets a newer setuptools first (from pip's configured index), the only download
    has_bdist_wheel = (
        "import importlib.util as u, sys; "
        "sys.exit(not (u.find_spec('wheel') or u.find_spec('setuptools.command.bdist_wheel')))"
    )
    if _run([str(python), "-c", has_bdist_wheel], root).returncode != 0:
        upgraded = _run(
            [
                str(python),
                "-m",
                "pip",
                "install",
                "--disable-pip-version-check",
                "setuptools>=70.1",
            ],
            root,
        )
        if upgraded.returncode != 0:
            _cannot_make(f"no setuptools that builds wheels: {upgraded.stdout}{upgraded.stderr}")
    example = root / "src" / "example"
    shutil.copytree(EXAMPLE, example, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    faulty = root / "src" / "faulty"
    (faulty / "sandbox_plugin_faulty").mkdir(parents=True)
    (faulty / "pyproject.toml").write_text(FAULTY_PYPROJECT)
    (faulty / "sandbox_plugin_faulty" / "__init__.py").write_text(FAULTY_CODE)
    (faulty / "sandbox_plugin_faulty" / "broken.py").write_text(BROKEN_CODE)
    for package in (example, faulty):
        installed = _run(
            [
                str(python),
                "-m",
                "pip",
                "install",
                "--disable-pip-version-check",
                "--no-deps",
                "--no-build-isolation",
                "--no-index",
                str(package),
            ],
            root,
        )
        assert installed.returncode == 0, installed.stdout + installed.stderr
    return Venv(python=python, root=root)


def sandbox(venv: Venv, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """`python -m sandbox ARGS` with the venv's Python (the plugins installed), in cwd."""
    return _run([str(venv.python), "-m", "sandbox", *args], cwd, timeout=300)


def system_sandbox(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """`python -m sandbox ARGS` with the Python running the tests (no plugin installed)."""
    return _run([sys.executable, "-m", "sandbox", *args], cwd, timeout=300)


def point_scene(
    tmp_path: Path,
    *,
    method: str = "faulty",
    method_options: dict | None = None,
    leader_options: dict | None = None,
    duration: float = 1.5,
    name: str = "point.yaml",
) -> Path:
    path = tmp_path / name
    path.write_text(
        POINT_SCENE.format(
            duration=duration,
            method=method,
            method_options=json.dumps(method_options or {}),
            leader_options=json.dumps({"velocity": [0.0, 0.1, 0.0], **(leader_options or {})}),
        )
    )
    return path


def metrics_of(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def one_line(stderr: str) -> str:
    """The stderr of a failed command, which must be exactly one line, without the
    `error: ` the command line puts before every such line (as tests/test_cli.py reads it)."""
    lines = stderr.splitlines()
    assert len(lines) == 1, f"expected one stderr line, got {len(lines)}:\n{stderr}"
    return lines[0].removeprefix("error: ")


def normalized(package: str) -> str:
    return package.lower().replace("_", "-").replace(".", "-")


def plugin_line(output: str, group: str, name: str, package: str) -> str:
    """The `plugins` line of one entry point: its group, name and package among its words."""
    found = [
        line
        for line in output.splitlines()
        if group in line.split()
        and name in line.split()
        and normalized(package) in {normalized(w) for w in line.split()}
    ]
    assert len(found) == 1, f"{group} {name} ({package}): {len(found)} lines in\n{output}"
    return found[0]


# -- plugins ---------------------------------------------------------------------------------


def test_plugins_lists_every_entry_point_with_its_package_and_version(venv, tmp_path):
    result = sandbox(venv, "plugins", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    for group, name, package, version in [
        ("sandbox.leaders", "circle", EXAMPLE_PACKAGE, "0.1.0"),
        ("sandbox.methods", "velocity-damper", EXAMPLE_PACKAGE, "0.1.0"),
        ("sandbox.leaders", "line", FAULTY_PACKAGE, FAULTY_VERSION),
        ("sandbox.methods", "faulty", FAULTY_PACKAGE, FAULTY_VERSION),
    ]:
        line = plugin_line(out, group, name, package)
        assert version in line.split(), line
        assert "refused" not in line.lower() and "error" not in line.lower(), line
    broken = plugin_line(out, "sandbox.methods", "broken", FAULTY_PACKAGE)
    assert FAULTY_VERSION in broken.split(), broken
    assert "sandbox_plugin_faulty_missing_dependency" in broken, broken  # its error, named
    for group, name in [("sandbox.methods", "cbf"), ("sandbox.leaders", "scripted")]:
        claim = plugin_line(out, group, name, FAULTY_PACKAGE)
        assert "refused" in claim.lower(), claim


def test_schema_names_the_plugins_in_the_leader_kind_and_method_enums(venv, tmp_path):
    result = sandbox(venv, "schema", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    schema = json.loads(result.stdout)
    kinds = schema["properties"]["leader"]["properties"]["kind"]["enum"]
    methods = schema["properties"]["safety"]["properties"]["method"]["enum"]
    assert {"circle", "line"} <= set(kinds), kinds
    assert {"velocity-damper", "faulty"} <= set(methods), methods
    for builtin in ("scripted", "gizmo", "serial", "haption", "replay", "pick_and_place"):
        assert kinds.count(builtin) == 1, kinds  # a claim adds no second one
    for builtin in ("ia-acbf", "cbf", "apf", "none"):
        assert methods.count(builtin) == 1, methods
    assert "broken" not in methods and "broken" not in kinds
    assert "velocity-damper" not in kinds and "circle" not in methods


def test_check_accepts_scenes_that_use_the_plugins(venv, tmp_path):
    circle = tmp_path / "circle-point.yaml"
    circle.write_text(CIRCLE_POINT_SCENE)
    for path in (EXAMPLE_SCENE, point_scene(tmp_path), circle):
        result = sandbox(venv, "check", str(path), cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        assert result.stdout.startswith(f"{path}: ok"), result.stdout


def test_without_the_plugins_their_names_are_unknown(tmp_path):
    result = system_sandbox("plugins", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert FAULTY_PACKAGE not in result.stdout  # written by this test, installed in its venv alone
    path = point_scene(tmp_path)
    result = system_sandbox("check", str(path), cwd=tmp_path)
    assert result.returncode == 2
    line = one_line(result.stderr)
    assert line.startswith(f"{path}: safety.method: ") and "'faulty'" in line, line


# -- the example ----------------------------------------------------------------------------


def test_the_example_scene_runs_and_the_tool_point_follows_the_circle(venv, tmp_path):
    out = tmp_path / "out"
    result = sandbox(venv, "run", str(EXAMPLE_SCENE), "--out", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "velocity-damper" in result.stdout  # the summary's method
    metrics = metrics_of(out)
    scene = yaml.safe_load(EXAMPLE_SCENE.read_text())
    options = scene["leader"]["options"]
    center, radius = np.array(options["center"]), options["radius"]
    period, lead = options["period"], options["lead_in_s"]
    assert metrics["method"] == "velocity-damper" and metrics["robot"] == "panda"
    assert metrics["steps"] == round(scene["duration_s"] * 500)
    assert metrics["boundary_violations"] == 0 and metrics["collisions"] == 0
    assert metrics["min_boundary_margin_m"] >= -1e-3
    trace = np.load(out / "trace.npz")
    t, reference, follower = trace["t"], trace["p_reference"], trace["p_follower"]
    # the reference is the leader's: on the circle at the angle its docstring gives
    omega = 2 * math.pi / period
    for when in (2.5, 3.7, 5.2):
        i = int(np.argmin(np.abs(t - when)))
        phi = omega * (t[i] - lead - lead / 2)
        expected = center + radius * np.array([math.cos(phi), math.sin(phi), 0.0])
        assert np.allclose(reference[i], expected, atol=2e-3), (t[i], reference[i], expected)
    # the tool point went round the circle, at its radius and height, once past the lead-in
    going = t >= 2 * lead + 0.5
    offset = follower[going] - center
    r = np.hypot(offset[:, 0], offset[:, 1])
    assert abs(np.median(r) - radius) < 5e-3, np.median(r)
    assert np.all(np.abs(offset[:, 2]) < 0.01), np.abs(offset[:, 2]).max()
    swept = np.unwrap(np.arctan2(offset[:, 1], offset[:, 0]))
    assert swept[-1] - swept[0] > 1.5 * math.pi, swept[-1] - swept[0]
    # the circle runs 2 cm deep into the ball's boundary: the method held the proxy out of it
    h = trace["h_tilde"][:, 0]
    assert h.min() >= -1e-3 and h.min() < 0.01, h.min()


def test_run_method_names_the_plugin_method(venv, tmp_path):
    path = tmp_path / "circle-point.yaml"
    path.write_text(CIRCLE_POINT_SCENE)
    out = tmp_path / "out"
    result = sandbox(
        venv, "run", str(path), "--method", "velocity-damper", "--out", str(out), cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    metrics = metrics_of(out)
    assert metrics["method"] == "velocity-damper"
    assert metrics["boundary_violations"] == 0, metrics["min_boundary_margin_m"]


# -- invalid options --------------------------------------------------------------------------


def _edited_example(tmp_path: Path, old: str, new: str) -> Path:
    text = EXAMPLE_SCENE.read_text()
    assert old in text
    path = tmp_path / "circle.yaml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "radius: 0.1 ",
            "radius: -1 ",
            "leader.options: radius must be a positive number of metres, got -1",
        ),
        (
            "center: [0.45, 0.0, 0.25]",
            "center: [0.45, 0.0]",
            "leader.options: center must be a point [x, y, z] in metres, got [0.45, 0.0]",
        ),
        (
            "lead_in_s: 1.0 ",
            "lead_in: 1.0 ",
            "leader.options: unknown option 'lead_in'; allowed: center, radius, period, lead_in_s",
        ),
        (
            "distance: 0.05 ",
            "distance: 0 ",
            "safety.options: distance must be a positive number of metres, got 0",
        ),
        (
            "gain: 5.0 ",
            "gain: fast ",
            "safety.options: gain must be a positive number per second, got 'fast'",
        ),
    ],
)
def test_a_bad_option_of_the_example_is_one_line_naming_the_file_and_key(
    venv, tmp_path, old, new, message
):
    path = _edited_example(tmp_path, old, new)
    out = tmp_path / "out"
    for args in (["check", str(path)], ["run", str(path), "--out", str(out)]):
        result = sandbox(venv, *args, cwd=tmp_path)
        assert result.returncode == 2, (args, result.stdout, result.stderr)
        assert one_line(result.stderr) == f"{path}: {message}", args
    assert not (out / "metrics.json").exists()  # refused before any run


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (  # ValueError from make
            {"leader_options": {"speed": 1}},
            "leader.options: unknown option 'speed'; allowed: velocity, fail_after_s, nan_after_s",
        ),
        (  # ConfigError from make
            {"method_options": {"fail_after_s": -2}},
            "safety.options: fail_after_s must be a time >= 0 in seconds, got -2",
        ),
        (  # ValueError from make
            {"method_options": {"colour": "red"}},
            "safety.options: unknown option 'colour'; allowed: fail_after_s, nan_after_s",
        ),
    ],
)
def test_a_factory_refusing_its_options_is_invalid_input(venv, tmp_path, kwargs, message):
    path = point_scene(tmp_path, **kwargs)
    result = sandbox(venv, "check", str(path), cwd=tmp_path)
    assert result.returncode == 2, result.stdout + result.stderr
    assert one_line(result.stderr) == f"{path}: {message}"


# -- failures during a run ------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, name, errors",
    [
        ({"method_options": {"fail_after_s": 0.6}}, "faulty", ("gave up on purpose at t = 0.6",)),
        ({"method_options": {"nan_after_s": 0.6}}, "faulty", ("nan", "finite")),
        ({"leader_options": {"fail_after_s": 0.6}}, "line", ("gave up on purpose at t = 0.6",)),
        ({"leader_options": {"nan_after_s": 0.6}}, "line", ("nan", "finite")),
    ],
    ids=["method-raises", "method-nan", "leader-raises", "leader-nan"],
)
def test_a_plugin_failing_mid_run_brakes_the_proxy_and_exits_1(
    venv, tmp_path, kwargs, name, errors
):
    path = point_scene(tmp_path, **kwargs)
    out = tmp_path / "out"
    result = sandbox(venv, "run", str(path), "--out", str(out), cwd=tmp_path)
    assert result.returncode == 1, result.stdout + result.stderr
    line = one_line(result.stderr)
    assert re.search(rf"\b{re.escape(name)}\b", line), f"the plugin {name!r} is not named: {line}"
    assert any(e in line.lower() for e in errors), f"its error is not given: {line}"
    trace_file = out / "trace.npz"
    if trace_file.exists():  # written up to the failure: the proxy was moving, then braked
        trace = np.load(trace_file)
        t, speed = trace["t"], np.linalg.norm(trace["v_proxy"], axis=1)
        before, after = t < 0.6 - 1e-9, t >= 0.6 - 1e-9
        assert before.any() and after.any(), f"the trace ends at t = {t[-1]}"
        assert speed[before][-1] > 0.05, speed[before][-1]  # following the line at 0.1 m/s
        braked = np.all(speed[after][1:] < 1e-3) and speed[-1] < 1e-3  # within the tick
        assert braked, f"the proxy did not brake: {speed[after]} m/s at t = {t[after]} s ({line})"
        assert np.all(np.isfinite(trace["p_proxy"]))


# -- built-in names --------------------------------------------------------------------------


def test_a_plugin_claiming_cbf_and_scripted_changes_nothing(venv, tmp_path):
    path = tmp_path / "builtin.yaml"
    path.write_text(BUILTIN_SCENE)
    plugins = system_sandbox("plugins", cwd=tmp_path)
    assert FAULTY_PACKAGE not in plugins.stdout  # the baseline has no claiming package
    with_claim = sandbox(
        venv, "run", str(path), "--method", "cbf", "--out", str(tmp_path / "claim"), cwd=tmp_path
    )
    assert with_claim.returncode == 0, with_claim.stderr  # the impostors would raise
    without = system_sandbox(
        "run", str(path), "--method", "cbf", "--out", str(tmp_path / "plain"), cwd=tmp_path
    )
    assert without.returncode == 0, without.stderr
    a, b = metrics_of(tmp_path / "claim"), metrics_of(tmp_path / "plain")
    assert a["method"] == "cbf"
    assert a["boundary_violations"] == 0 and a["min_boundary_margin_m"] < 0.005  # it acted
    assert {k: v for k, v in a.items() if k not in WALL_CLOCK} == {
        k: v for k, v in b.items() if k not in WALL_CLOCK
    }
    ta, tb = np.load(tmp_path / "claim" / "trace.npz"), np.load(tmp_path / "plain" / "trace.npz")
    assert ta.files == tb.files
    for key in ta.files:
        if key not in ("tick_us", "safety_us"):
            assert np.array_equal(ta[key], tb[key]), key


# -- sweeps ----------------------------------------------------------------------------------


def test_a_sweep_over_a_builtin_and_a_plugin_method(venv, tmp_path):
    (tmp_path / "circle-point.yaml").write_text(CIRCLE_POINT_SCENE)
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        textwrap.dedent(
            """\
            version: 1
            name: methods
            scene: circle-point.yaml
            runs: 1
            seed: 3
            grid:
              safety.method: [cbf, velocity-damper]
            """
        )
    )
    result = sandbox(
        venv, "sweep", str(spec), "--workers", "2", "--out", str(tmp_path / "sweeps"), cwd=tmp_path
    )
    assert result.returncode == 0, result.stdout + result.stderr
    with (tmp_path / "sweeps" / "methods" / "runs.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["safety.method"] for r in rows) == ["cbf", "velocity-damper"]
    for row in rows:
        assert row["failed"] == "False", row["error"]
        assert row["method"] == row["safety.method"]
        assert row["boundary_violations"] == "0"
