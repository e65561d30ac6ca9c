"""The paper's studies, one module each; `python -m sandbox reproduce STUDY` runs them."""

from __future__ import annotations

import importlib
from pathlib import Path


def run_study(name: str, out_root: str | Path) -> dict:
    """Run study `name` (sim1, ...), print its table and write its results under out_root.

    The studies' scenes leave `safety.intention_filter` at its default; the first line
    printed says which detection that is (the paper's events, or the tremor-tolerant
    extension of `docs/safety.md`). The next say which layer each of its scenes runs: the
    paper's alone (`safety.physical_barriers: false`) or with the physical barriers.
    """
    from sandbox.safety import SafetyConfig
    from sandbox.scene import load_scene
    from sandbox.studies.report import scene_path

    detection = SafetyConfig().intention_filter
    paper = " (the paper's events, eqs. 14-17)" if detection == "none" else " (docs/safety.md)"
    print(f"intention detection: {detection}{paper}")
    module = importlib.import_module(f"sandbox.studies.{name}")
    for file in module.SCENES:
        physical = load_scene(scene_path(file)).safety.physical_barriers
        layer = (
            "the paper's layer with the physical barriers (docs/safety.md)"
            if physical
            else "the paper's layer alone (safety.physical_barriers: false)"
        )
        print(f"safety layer of scenes/{file}: {layer}")
    return module.reproduce(Path(out_root) / name)
