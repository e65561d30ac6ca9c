"""The paper's studies, one module each; `python -m sandbox reproduce STUDY` runs them."""

from __future__ import annotations

import importlib
from pathlib import Path

#: The studies with IA-ACBF cases; each runs them with both intention detections.
IA_ACBF_STUDIES = ("sim2", "sim3", "exp2")


def run_study(name: str, out_root: str | Path) -> dict:
    """Run study `name` (sim1, ...), print its table and write its results under out_root.

    The first line printed says which intention detection the study uses: its IA-ACBF cases
    run twice, with the default (`SafetyConfig.intention_filter`, the tremor-tolerant
    extension of `docs/safety.md`) and with the paper's events (`none`, eqs. 14-17); a study
    without IA-ACBF (sim1, exp1) uses no detection. The next say which layer each of its scenes
    runs: the paper's alone (`safety.physical_barriers: false`) or with the physical barriers.
    """
    from sandbox.safety import SafetyConfig
    from sandbox.scene import load_scene
    from sandbox.studies.report import scene_path

    if name in IA_ACBF_STUDIES:
        default = SafetyConfig().intention_filter
        print(
            f"intention detection of IA-ACBF: both, {default} (the default, docs/safety.md) "
            "and none (the paper's events, eqs. 14-17)"
        )
    else:
        print("intention detection: not used (no IA-ACBF case)")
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
