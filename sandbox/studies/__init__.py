"""The paper's studies, one module each; `python -m sandbox reproduce STUDY` runs them."""

from __future__ import annotations

import importlib
from pathlib import Path


def run_study(name: str, out_root: str | Path) -> dict:
    """Run study `name` (sim1, ...), print its table and write its results under out_root."""
    module = importlib.import_module(f"sandbox.studies.{name}")
    return module.reproduce(Path(out_root) / name)
