"""The package's layers: no module imports from a folder above its own (docs/architecture.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import sandbox

PACKAGE = Path(sandbox.__file__).parent

#: Top-level module or folder -> its layer; a module may import from its own layer and below.
LAYERS = {
    **dict.fromkeys(("registry", "errors", "_extensions", "pacing", "mailbox", "paths"), 0),
    "safety": 1,
    "scene": 2,
    **dict.fromkeys(("leader", "sim"), 3),
    "follower": 4,
    "perception": 5,
    "run": 6,
    **dict.fromkeys(("ui", "studies"), 7),
    "sweep": 8,
    "bench": 9,
    **dict.fromkeys(("cli", "__main__"), 10),
}


def _top(module: str) -> str:
    return module.split(".")[1]


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, imported sandbox module) of every import in the file, at any depth."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("sandbox."):
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("sandbox.")]
    return found


def test_every_folder_is_in_a_layer() -> None:
    tops = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()}
    tops = {t for t in tops if (PACKAGE / t).is_dir() or (PACKAGE / f"{t}.py").exists()}
    assert tops - {"__init__", "__pycache__"} <= set(LAYERS)


def test_no_import_runs_back_up() -> None:
    upward = []
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        if parts == ("__init__",):  # the package's own names: errors and LeaderSample
            continue
        own = LAYERS[parts[0]]
        for line, module in _imports(path):
            if LAYERS[_top(module)] > own:
                upward.append(f"{path.relative_to(PACKAGE)}:{line} imports {module}")
    assert upward == []


def test_the_recording_reads_only_the_tick_of_the_run() -> None:
    recording = PACKAGE / "run" / "recording"
    used = {
        module
        for path in recording.rglob("*.py")
        for _, module in _imports(path)
        if module.startswith("sandbox.run.") and not module.startswith("sandbox.run.recording")
    }
    assert used <= {"sandbox.run.tick"}
