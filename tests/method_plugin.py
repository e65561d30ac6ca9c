"""A plugin of safety methods, installed the way pip leaves one: a distribution's metadata
with entry points of the group `sandbox.methods`, in a folder on `sys.path` (a spawned loop
process of `serve` inherits it)."""

from __future__ import annotations

import importlib
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import pytest

from sandbox.registry import METHODS

PLUGIN = '''
import math
import numpy as np
from sandbox import ConfigError

SEEN = []  # every FilterInput the methods were given


class Passthrough:
    def filter(self, x):
        SEEN.append(x)
        return x.nominal * 1.0


class Failing:
    def __init__(self, after, value):
        self.after, self.value, self.calls = after, value, 0

    def filter(self, x):
        self.calls += 1
        SEEN.append(x)
        if x.t >= self.after:
            if self.value == "raise":
                raise RuntimeError("the solver diverged")
            return np.array([math.nan, 0.0, 0.0]) if self.value == "nan" else np.zeros(2)
        return x.nominal


def make_passthrough(options):
    """Hands u_no through: the built-in `none`, in Python."""
    if set(options) - {"gain"}:
        raise ConfigError(f"unknown options {sorted(set(options) - {'gain'})}; allowed: gain")
    return Passthrough()


def make_failing(options):
    return Failing(options.get("after", 0.1), options.get("value", "raise"))
'''

ENTRY_POINTS = """
[sandbox.methods]
passthrough = demo_methods:make_passthrough
failing = demo_methods:make_failing
cbf = demo_methods:make_passthrough
broken = demo_methods_missing:make
"""


def install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    """The demo methods installed as the distribution demo-methods 1.2, the registry reloaded;
    `uninstall` undoes it."""
    (tmp_path / "demo_methods.py").write_text(PLUGIN)
    info = tmp_path / "demo_methods-1.2.dist-info"
    info.mkdir()
    metadata = "Metadata-Version: 2.1\nName: demo-methods\nVersion: 1.2\n"
    (info / "METADATA").write_text(metadata)
    (info / "entry_points.txt").write_text(textwrap.dedent(ENTRY_POINTS))
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    METHODS.reload()
    return importlib.import_module("demo_methods")


def uninstall(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.undo()
    sys.modules.pop("demo_methods", None)
    METHODS.reload()
