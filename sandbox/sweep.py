"""`python -m sandbox sweep SPEC`: many headless runs of one scene, and their statistics.

A sweep (`docs/sweeps.md`) is a grid of `--set` values times `runs` random draws per
configuration. Every run is a `run` of the scene with a list of `--set` overrides, and its
seed is derived from the spec's seed, the configuration index and the run index alone, so
any single run can be run again by itself: `python -m sandbox run SCENE --set ...` with the
overrides its row lists (`runs.csv`, column `overrides`).

Outputs in `DIR/NAME/`:
- `runs.csv`: one row per run (`config`, `run`, `seed`, `failed`, `error`, the value of every
  grid and random key, the overrides, then every `metrics.json` field flattened with dots),
  appended as each run ends, so an interrupted sweep loses only the runs in flight and
  `--resume` goes on from it;
- `summary.csv`, `summary.md`: per configuration, the rates with their Wilson 95 % intervals
  and the medians of the numeric metrics;
- `spec.yaml`: the spec as run, with the package version;
- `RATE_vs_KEY.png`: each rate against each grid axis, one line per value of the other grid
  key (the method first), each with its own marker and shifted a little sideways, one panel
  per combination of any further keys, the Wilson intervals as error bars.

Backends: `local` (a process pool over the machine's cores) and `ray` (Ray Core tasks, on a
running cluster with `--address` or a local instance), both running `execute`.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import re
import shlex
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sandbox.errors import SandboxError, SceneError
from sandbox.run.metrics import ADAPTED_M

SPEC_VERSION = 1
SPEC_KEYS = ("version", "name", "scene", "runs", "seed", "grid", "random")
DISTRIBUTIONS = ("jitter", "uniform", "normal")
OPERATOR_SEED = "leader.operator.seed"
METHOD_KEY = "safety.method"
RATES = (
    "reached_goal",
    "task_success",
    "collision_free",
    "boundary_kept",
    "obstacles_kept",
    "objects_reached",
)
FALSE_INTENTION_M = 1e-3  # an obstacle whose boundary shrank by more was (falsely) entered [m]
WILSON_Z = 1.959963984540054  # the standard normal's 97.5 % quantile: a 95 % interval
FIXED_COLUMNS = ("config", "run", "seed", "failed", "error")


class SweepError(SandboxError):
    """A sweep spec that cannot be run: names the file and the key."""

    def __init__(self, source: str, key: str, message: str) -> None:
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")


@dataclass(frozen=True)
class Draw:
    """A `random` key: drawn per run, after the grid.

    Attributes:
        key: The `--set` path.
        kind: `jitter` (uniform +- per axis on the scene's value), `uniform` (in [a, b]) or
            `normal` (mean, standard deviation).
        params: Its numbers: the half-widths, [a, b] or [mean, sd].
    """

    key: str
    kind: str
    params: tuple[float, ...]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (`docs/sweeps.md`, "The spec file")."""

    source: str
    name: str
    scene: Path
    runs: int
    seed: int
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    random: tuple[Draw, ...]
    data: dict[str, Any] = field(repr=False)

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(key for key, _ in self.grid)

    @property
    def random_keys(self) -> tuple[str, ...]:
        return tuple(d.key for d in self.random)

    def configurations(self) -> list[dict[str, Any]]:
        """Every combination of the grid's values, the first key varying slowest."""
        values = [v for _, v in self.grid]
        return [
            dict(zip(self.grid_keys, combo, strict=True)) for combo in itertools.product(*values)
        ]


def _fail(source: str, key: str, message: str) -> SweepError:
    return SweepError(source, key, message)


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec, the scene it names and every grid value against it.

    Raises:
        SweepError: A missing or unreadable file, an unknown or malformed key, a missing
            scene, a grid value the scene rejects: before any run.
    """
    source = str(path)
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as e:
        raise _fail(source, "", f"cannot read it ({e.strerror or e})") from None
    except yaml.YAMLError as e:
        raise _fail(source, "", f"not YAML ({e})") from None
    if not isinstance(data, dict):
        raise _fail(source, "", "a sweep spec is a mapping with version, name and scene")
    for key in data:
        if key not in SPEC_KEYS:
            raise _fail(source, str(key), f"unknown key; allowed: {', '.join(SPEC_KEYS)}")
    for key in ("version", "name", "scene"):
        if key not in data:
            raise _fail(source, key, "required")
    if data["version"] != SPEC_VERSION or isinstance(data["version"], bool):
        raise _fail(source, "version", f"must be {SPEC_VERSION}, got {data['version']!r}")
    name = data["name"]
    if not (isinstance(name, str) and name.strip() and "/" not in name and name not in (".", "..")):
        raise _fail(source, "name", f"must be a folder name (no /), got {name!r}")
    runs, seed = data.get("runs", 1), data.get("seed", 0)
    if not (isinstance(runs, int) and not isinstance(runs, bool) and runs >= 1):
        raise _fail(source, "runs", f"must be an integer >= 1, got {runs!r}")
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise _fail(source, "seed", f"must be an integer >= 0, got {seed!r}")
    scene = data["scene"]
    if not isinstance(scene, str):
        raise _fail(source, "scene", f"must be a path to a scene file, got {scene!r}")
    scene_path = (Path(path).parent / scene).resolve()
    if not scene_path.is_file():
        raise _fail(source, "scene", f"no such file: {scene_path}")
    grid = _grid(source, data.get("grid") or {})
    random = _random(source, data.get("random") or {})
    spec = SweepSpec(
        source=source,
        name=name,
        scene=scene_path,
        runs=runs,
        seed=seed,
        grid=grid,
        random=random,
        data=data,
    )
    _check_against_scene(spec)
    return spec


def _grid(source: str, grid: object) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    if not isinstance(grid, dict):
        raise _fail(source, "grid", "must map --set keys to lists of values")
    out = []
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise _fail(
                source, f"grid.{key}", f"must be a non-empty list of values, got {values!r}"
            )
        out.append((str(key), tuple(values)))
    return tuple(out)


def _random(source: str, random: object) -> tuple[Draw, ...]:
    if not isinstance(random, dict):
        raise _fail(source, "random", "must map --set keys to distributions")
    out = []
    for key, dist in random.items():
        at = f"random.{key}"
        if not (isinstance(dist, dict) and len(dist) == 1 and next(iter(dist)) in DISTRIBUTIONS):
            raise _fail(
                source,
                at,
                "must be one of {jitter: [dx, dy, dz]}, {uniform: [a, b]}, "
                f"{{normal: [mean, sd]}}, got {dist!r}",
            )
        kind, params = next(iter(dist.items()))
        if not (isinstance(params, list) and params and all(_is_number(p) for p in params)):
            raise _fail(source, f"{at}.{kind}", f"must be a list of numbers, got {params!r}")
        numbers = tuple(float(p) for p in params)
        if kind in ("uniform", "normal") and len(numbers) != 2:
            raise _fail(source, f"{at}.{kind}", f"takes 2 numbers, got {len(numbers)}")
        if kind == "uniform" and not numbers[0] <= numbers[1]:
            raise _fail(source, f"{at}.uniform", f"needs a <= b, got {list(numbers)}")
        if (kind == "normal" and numbers[1] < 0) or (kind == "jitter" and min(numbers) < 0):
            raise _fail(source, f"{at}.{kind}", f"widths must be >= 0, got {list(numbers)}")
        out.append(Draw(str(key), kind, numbers))
    return tuple(out)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


# --- runs -----------------------------------------------------------------------------------


def run_seed(seed: int, config: int, run: int) -> int:
    """The seed of run `run` of configuration `config`: a function of the three alone."""
    return int(np.random.SeedSequence([seed, config, run]).generate_state(1)[0])


def _scene_data(spec: SweepSpec) -> dict[str, Any]:
    from sandbox.scene import read_scene_data

    return read_scene_data(spec.scene)


def draw(spec: SweepSpec, scene_data: dict[str, Any], seed: int) -> dict[str, Any]:
    """The `random` keys' values of the run with `seed`, in the spec's order."""
    from sandbox.scene import value_at

    rng = np.random.default_rng(seed)
    values: dict[str, Any] = {}
    for d in spec.random:
        if d.kind == "uniform":
            values[d.key] = float(rng.uniform(d.params[0], d.params[1]))
        elif d.kind == "normal":
            values[d.key] = float(rng.normal(d.params[0], d.params[1]))
        else:
            base = value_at(scene_data, d.key, source=spec.source)
            values[d.key] = _jittered(spec.source, d, base, rng)
    return values


def _jittered(source: str, d: Draw, base: Any, rng: np.random.Generator) -> Any:
    at = f"random.{d.key}.jitter"
    if _is_number(base):
        if len(d.params) != 1:
            raise _fail(
                source, at, f"the scene's value is a number: give 1 width, not {len(d.params)}"
            )
        return float(base + rng.uniform(-d.params[0], d.params[0]))
    if isinstance(base, list) and all(_is_number(b) for b in base):
        if len(d.params) != len(base):
            raise _fail(
                source, at, f"the scene's value has {len(base)} numbers, the jitter {len(d.params)}"
            )
        return [float(b + rng.uniform(-w, w)) for b, w in zip(base, d.params, strict=True)]
    raise _fail(source, at, f"jitters a number or a list of numbers; the scene has {base!r}")


def overrides_of(values: dict[str, Any]) -> list[str]:
    """`--set` strings for `values`, exact: floats as their shortest round-trip repr."""
    return [f"{key}={_yaml_value(value)}" for key, value in values.items()]


def _yaml_value(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ",".join(_yaml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return value
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


@dataclass(frozen=True)
class Task:
    """One run of a sweep: what `execute` needs, picklable."""

    config: int
    run: int
    seed: int
    scene: str
    values: dict[str, Any]  # the grid's and the draws' values, by key
    overrides: tuple[str, ...]


def tasks(spec: SweepSpec) -> list[Task]:
    """Every run of the sweep, configuration by configuration."""
    scene_data = _scene_data(spec)
    out = []
    for c, grid_values in enumerate(spec.configurations()):
        for r in range(spec.runs):
            seed = run_seed(spec.seed, c, r)
            values = {**grid_values, **draw(spec, scene_data, seed)}
            if OPERATOR_SEED not in values:
                values[OPERATOR_SEED] = seed
            out.append(Task(c, r, seed, str(spec.scene), values, tuple(overrides_of(values))))
    return out


def _check_against_scene(spec: SweepSpec) -> None:
    """Every grid value and every random key applied to the scene: rejected ones end the
    sweep before it starts, naming the spec's key."""
    from sandbox.scene import load_scene, read_scene_data, value_at

    scene_data = read_scene_data(spec.scene)
    for key, values in spec.grid:
        for i, value in enumerate(values):
            try:
                load_scene(spec.scene, overrides_of({key: value}))
            except SceneError as e:
                raise _fail(
                    spec.source, f"grid.{key}[{i}]", f"{value!r} is rejected by the scene: {e}"
                ) from None
    rng = np.random.default_rng(0)
    for d in spec.random:
        if d.kind == "jitter":
            try:
                base = value_at(scene_data, d.key, source=spec.source)
            except SceneError as e:
                raise _fail(spec.source, f"random.{d.key}", f"no value to jitter: {e}") from None
            value = _jittered(spec.source, d, base, rng)
        else:
            value = d.params[0]
        try:
            load_scene(spec.scene, overrides_of({d.key: value}))
        except SceneError as e:
            raise _fail(spec.source, f"random.{d.key}", f"rejected by the scene: {e}") from None


def execute(task: Task) -> dict[str, Any]:
    """Run one task and return its row; a run that raises is a row with its error.

    The task function of both backends.
    """
    from sandbox.run.runner import run_scene
    from sandbox.scene import load_scene

    row: dict[str, Any] = {
        "config": task.config,
        "run": task.run,
        "seed": task.seed,
        "failed": False,
        "error": "",
    }
    row.update({key: _cell(value) for key, value in task.values.items()})
    row["overrides"] = " ".join(f"--set {shlex.quote(o)}" for o in task.overrides)
    t0 = time.perf_counter()
    try:
        metrics = run_scene(load_scene(task.scene, task.overrides)).metrics
    except Exception as e:  # noqa: BLE001 - a failed run is a row, the sweep goes on
        row["failed"], row["error"] = True, f"{type(e).__name__}: {e}".replace("\n", " ")
        return row
    row.update(flatten(metrics))
    row["task_s"] = time.perf_counter() - t0  # the whole run in its worker, wall clock [s]
    return row


def flatten(metrics: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts flattened with dots: {"timing": {"tick_us": {"median": 1}}} ->
    {"timing.tick_us.median": 1}."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _cell(value: Any) -> Any:
    return _yaml_value(value) if isinstance(value, list) else value


# --- statistics -----------------------------------------------------------------------------


def wilson(successes: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default).

    Returns:
        (low, high) in [0, 1]; (nan, nan) for n = 0.
    """
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    z2n = z * z / n
    center = (p + z2n / 2.0) / (1.0 + z2n)
    half = z * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n)) / (1.0 + z2n)
    low = 0.0 if successes == 0 else max(0.0, center - half)
    high = 1.0 if successes == n else min(1.0, center + half)
    return low, high


def run_outcomes(
    row: dict[str, Any], obstacles: Sequence[str], objects: Sequence[str]
) -> dict[str, bool | None]:
    """The rates' outcomes of one successful run (None: the scene has no such thing)."""

    def flag(name: str) -> bool | None:
        value = row.get(name)
        return None if value in (None, "") else _truth(value)

    def number(name: str) -> float:
        return float(row[name])

    return {
        "reached_goal": flag("reached_goal"),
        "task_success": flag("task_success"),
        "collision_free": number("collisions") == 0,
        "boundary_kept": number("boundary_violations") == 0,
        "obstacles_kept": (
            all(number(f"max_delta_h_m.{o}") <= FALSE_INTENTION_M for o in obstacles)
            if obstacles
            else None
        ),
        "objects_reached": (
            all(number(f"max_delta_h_m.{o}") >= ADAPTED_M for o in objects) if objects else None
        ),
    }


def _truth(value: Any) -> bool:
    if isinstance(value, str):
        return value.strip().lower() == "true"
    return bool(value)


def summarize(
    spec: SweepSpec,
    rows: Sequence[dict[str, Any]],
    metric_columns: Sequence[str],
    obstacles: Sequence[str],
    objects: Sequence[str],
) -> list[dict[str, Any]]:
    """One summary row per configuration (`docs/metrics.md`, "A sweep's outputs")."""
    out = []
    for c, grid_values in enumerate(spec.configurations()):
        mine = [r for r in rows if int(r["config"]) == c]
        ok = [r for r in mine if not _truth(r["failed"])]
        summary: dict[str, Any] = {
            "config": c,
            **{k: _cell(v) for k, v in grid_values.items()},
            "runs": len(mine),
            "failed": len(mine) - len(ok),
        }
        outcomes = [run_outcomes(r, obstacles, objects) for r in ok]
        for rate in RATES:
            flags = [bool(o[rate]) for o in outcomes if o[rate] is not None]
            if flags:
                k = sum(flags)
                low, high = wilson(k, len(flags))
                summary[rate], summary[f"{rate}_low"], summary[f"{rate}_high"] = (
                    k / len(flags),
                    low,
                    high,
                )
            else:
                summary[rate] = summary[f"{rate}_low"] = summary[f"{rate}_high"] = ""
        for column in metric_columns:
            values = [_float(r.get(column)) for r in ok]
            numbers = [v for v in values if v is not None]
            if numbers:
                summary[f"median.{column}"] = float(np.median(numbers))
        out.append(summary)
    return out


def _float(value: Any) -> float | None:
    if isinstance(value, bool) or value in (None, ""):
        return None
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


# --- output ---------------------------------------------------------------------------------


class RunsFile:
    """`runs.csv`, appended a row at a time; rewritten whole only when new columns appear."""

    def __init__(self, path: Path, leading: Sequence[str]) -> None:
        self.path, self.leading = path, list(leading)
        self.rows: list[dict[str, Any]] = []
        self.columns: list[str] = list(leading)

    def load(self) -> None:
        """Read the rows an earlier, interrupted sweep wrote."""
        if not self.path.is_file():
            return
        with self.path.open(newline="") as f:
            reader = csv.DictReader(f)
            self.columns = list(reader.fieldnames or self.leading)
            self.rows = [dict(row) for row in reader]

    def done(self) -> set[tuple[int, int]]:
        return {(int(r["config"]), int(r["run"])) for r in self.rows}

    def append(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        new = [key for key in row if key not in self.columns]
        if new or not self.path.is_file():
            self.columns += new
            self._rewrite()
            return
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.columns, restval="").writerow(row)

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(".tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.columns, restval="")
            writer.writeheader()
            writer.writerows(self.rows)
        tmp.replace(self.path)

    def metric_columns(self) -> list[str]:
        skip = set(self.leading) | {"overrides"}
        return [c for c in self.columns if c not in skip]


def _write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, columns, restval="")
        writer.writeheader()
        writer.writerows(rows)


def _markdown(spec: SweepSpec, summary: Sequence[dict[str, Any]]) -> str:
    header = ["config", *spec.grid_keys, "runs", "failed", *RATES]
    lines = [
        f"# Sweep {spec.name}",
        "",
        f"Scene `{spec.scene.name}`, {spec.runs} runs per configuration, seed {spec.seed}. "
        "Rates with their Wilson 95 % intervals; empty where the scene has no such thing.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for s in summary:
        cells = [
            str(s["config"]),
            *(str(s[k]) for k in spec.grid_keys),
            str(s["runs"]),
            str(s["failed"]),
        ]
        for rate in RATES:
            cells.append(
                ""
                if s[rate] == ""
                else f"{s[rate]:.2f} [{s[f'{rate}_low']:.2f}, {s[f'{rate}_high']:.2f}]"
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


#: Markers of a panel's lines, in order (their colours follow matplotlib's cycle).
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">")
#: A panel's lines spread over this fraction of the x axis' smallest step, so that equal
#: rates at the same grid value lie side by side instead of on top of each other.
DODGE = 0.4
PANEL_COLUMNS = 3  # panels per row, at most


def _label(keys: Sequence[str], values: Sequence[Any]) -> str:
    return ", ".join(f"{key.rsplit('.', 1)[-1]}={v}" for key, v in zip(keys, values, strict=True))


def rate_figure(spec: SweepSpec, summary: Sequence[dict[str, Any]], rate: str, axis: str) -> Any:
    """One rate against one grid axis, as a matplotlib figure (`_plots` writes it).

    The other grid keys (the method first) split the configurations: the first gives the
    lines of a panel, each with its own marker and colour, shifted sideways around the grid
    value by up to `DODGE` of the axis' smallest step; every combination of the rest gets a
    panel of its own. Every configuration is a point with its Wilson interval as error bar.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    others = sorted((k for k in spec.grid_keys if k != axis), key=lambda k: k != METHOD_KEY)
    line_keys, panel_keys = others[:1], others[1:]
    xs = list(dict.fromkeys(s[axis] for s in summary))
    numeric = all(_float(x) is not None for x in xs)
    positions = [float(x) for x in xs] if numeric else [float(i) for i in range(len(xs))]
    distinct = sorted(set(positions))
    step = min(np.diff(distinct)) if len(distinct) > 1 else 1.0
    lines = list(dict.fromkeys(tuple(s[k] for k in line_keys) for s in summary))
    panels = list(dict.fromkeys(tuple(s[k] for k in panel_keys) for s in summary))
    shifts = (
        (np.arange(len(lines)) / (len(lines) - 1) - 0.5) * DODGE * step
        if len(lines) > 1
        else np.zeros(1)
    )
    columns = min(PANEL_COLUMNS, len(panels))
    rows = math.ceil(len(panels) / columns)
    fig, grid = plt.subplots(
        rows, columns, figsize=(1.6 + 3.6 * columns, 0.9 + 2.8 * rows), squeeze=False
    )
    for p, (ax, panel) in enumerate(zip(grid.flat, panels, strict=False)):
        for i, line in enumerate(lines):
            ys, lows, highs = [], [], []
            for x in xs:
                match = [
                    s
                    for s in summary
                    if s[axis] == x
                    and s[rate] != ""
                    and tuple(s[k] for k in line_keys) == line
                    and tuple(s[k] for k in panel_keys) == panel
                ]
                n = sum(s["runs"] - s["failed"] for s in match)
                k = sum(round(s[rate] * (s["runs"] - s["failed"])) for s in match)
                low, high = wilson(k, n)
                y = k / n if n else math.nan
                ys.append(y)
                lows.append(y - low if n else 0.0)
                highs.append(high - y if n else 0.0)
            ax.errorbar(
                [x + shifts[i] for x in positions],
                ys,
                yerr=[lows, highs],
                marker=MARKERS[i % len(MARKERS)],
                color=f"C{i % 10}",
                markersize=5,
                capsize=2,
                linewidth=1.2,
                label=_label(line_keys, line) or None,
            )
        ax.set_xticks(positions, [str(x) for x in xs])
        ax.set_xlim(distinct[0] - 0.5 * step, distinct[-1] + 0.5 * step)
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        if panel_keys:
            ax.set_title(_label(panel_keys, panel), fontsize=8)
        if p % columns == 0:
            ax.set_ylabel(rate.replace("_", " ") + " rate")
        if p + columns >= len(panels):  # nothing below it
            ax.set_xlabel(axis)
    for ax in grid.flat[len(panels) :]:
        ax.remove()
    if line_keys:
        grid.flat[columns - 1].legend(
            fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0
        )
    fig.suptitle(f"{spec.name}: {rate.replace('_', ' ')} (Wilson 95 %)", fontsize=9)
    return fig


def _plots(spec: SweepSpec, summary: Sequence[dict[str, Any]], out: Path) -> list[str]:
    """Each rate against each grid axis (but the method's), drawn by `rate_figure`. With the
    method the only grid axis, each rate against it; with no grid, none."""
    from sandbox.studies.report import save_figure

    axes = [k for k in spec.grid_keys if k != METHOD_KEY] or [
        k for k in spec.grid_keys if k == METHOD_KEY
    ]
    written = []
    for rate in RATES:
        if all(s[rate] == "" for s in summary):
            continue
        for axis in axes:
            name = f"{rate}_vs_{re.sub(r'[^A-Za-z0-9]+', '_', axis).strip('_')}.png"
            save_figure(rate_figure(spec, summary, rate, axis), out / name)
            written.append(name)
    return written


def roles(spec: SweepSpec) -> tuple[list[str], list[str]]:
    """The scene's obstacles and objects that have a boundary (for the rates)."""
    from sandbox.scene import load_scene

    scene = load_scene(spec.scene)
    with_boundary = [o for o in scene.objects if o.boundary_radius is not None]
    return (
        [o.name for o in with_boundary if o.role == "obstacle"],
        [o.name for o in with_boundary if o.role == "object"],
    )


# --- backends -------------------------------------------------------------------------------


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_local(todo: Sequence[Task], workers: int) -> Iterator[dict[str, Any]]:
    """The rows of `todo` as they finish, from a pool of `workers` processes."""
    import multiprocessing as mp

    pool = mp.get_context("spawn").Pool(workers, initializer=_ignore_sigint)
    try:
        yield from pool.imap_unordered(execute, todo, chunksize=1)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def run_ray(
    todo: Sequence[Task], address: str | None, workers: int | None = None
) -> Iterator[dict[str, Any]]:
    """The rows of `todo` as they finish, as Ray tasks (on the cluster at `address`, or a
    local Ray instance with `workers` CPUs, default all)."""
    try:
        import ray
    except ImportError:
        raise SandboxError(
            '--backend ray needs Ray: pip install -e ".[cluster]" (or pip install ray)'
        ) from None
    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            num_cpus=workers if address is None else None,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )
    remote = ray.remote(num_cpus=1)(execute)
    pending = [remote.remote(task) for task in todo]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


# --- the command ----------------------------------------------------------------------------


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ia-acbf-sandbox")
    except PackageNotFoundError:
        return "unknown"


class Progress:
    """A one-line progress bar on stderr: runs done, failures, ETA."""

    def __init__(self, total: int, *, enabled: bool) -> None:
        self.total, self.enabled = total, enabled
        self.done = self.failed = 0
        self.t0 = time.monotonic()

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        width = 30
        filled = width * self.done // max(self.total, 1)
        sys.stderr.write(
            f"\r  [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}"
            f" runs, {self.failed} failed, ETA {_duration(eta)}  "
        )
        if self.done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return (
        f"{seconds // 60}:{seconds % 60:02d}"
        if seconds < 3600
        else f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
    )


@dataclass
class SweepResult:
    """A finished (or interrupted) sweep."""

    out: Path
    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    interrupted: bool
    seconds: float
    ran: int


def sweep(
    spec_path: str | Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    out_dir: str | Path = "results/sweeps",
    resume: bool = False,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> SweepResult:
    """Run a sweep (module docstring).

    Raises:
        SweepError: An invalid spec (before any run).
        SandboxError: `--backend ray` without Ray; an output folder that holds another
            sweep's rows without `--resume`.
    """
    spec = load_spec(spec_path)
    if backend not in ("local", "ray"):
        raise SandboxError(f"--backend must be local or ray, got {backend!r}")
    if workers is not None and workers < 1:
        raise SandboxError(f"--workers must be >= 1, got {workers}")
    out = Path(out_dir) / spec.name
    out.mkdir(parents=True, exist_ok=True)
    leading = [
        *FIXED_COLUMNS,
        *spec.grid_keys,
        *(k for k in spec.random_keys if k not in spec.grid_keys),
    ]
    if OPERATOR_SEED not in leading:
        leading.append(OPERATOR_SEED)
    runs = RunsFile(out / "runs.csv", leading)
    if resume:
        runs.load()
    elif runs.path.exists():
        runs.path.unlink()
    spec_text = yaml.safe_dump({**spec.data, "package_version": _version()}, sort_keys=False)
    (out / "spec.yaml").write_text(spec_text)
    done = runs.done()
    todo = [t for t in tasks(spec) if (t.config, t.run) not in done]
    bar = Progress(len(todo), enabled=progress)
    source: Iterable[dict[str, Any]] = (
        run_local(todo, workers or os.cpu_count() or 1)
        if backend == "local"
        else run_ray(todo, address, workers)
    )
    t0, interrupted, ran = time.monotonic(), False, 0
    try:
        for row in source:
            runs.append(row)
            ran += 1
            bar.update(bool(row["failed"]))
    except KeyboardInterrupt:
        interrupted = True
        if progress:
            sys.stderr.write("\n")
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()
    seconds = time.monotonic() - t0
    obstacles, objects = roles(spec)
    summary = summarize(spec, runs.rows, runs.metric_columns(), obstacles, objects)
    _write_csv(out / "summary.csv", summary)
    (out / "summary.md").write_text(_markdown(spec, summary))
    plots = _plots(spec, summary, out) if summary else []
    if log is not None:
        failed = sum(_truth(r["failed"]) for r in runs.rows)
        log(
            f"sweep {spec.name}: {len(runs.rows)} runs ({failed} failed), {ran} now in "
            f"{seconds:.1f} s" + (" (interrupted)" if interrupted else "")
        )
        log(
            f"  wrote {out}/runs.csv, summary.csv, summary.md, spec.yaml"
            + (f", {len(plots)} plots" if plots else "")
        )
    return SweepResult(
        out=out, rows=runs.rows, summary=summary, interrupted=interrupted, seconds=seconds, ran=ran
    )
