"""Simulation 3: separated boxes (paper Sec. V-B, Fig. 3b, Fig. 5).

The two boxes' safety spheres stand apart on either side of the operator's line: every
method reaches the goal, and IA-ACBF strays least from the line. The scene,
`scenes/sim3_separated.yaml`, and `docs/studies.md` say where it differs from the paper and
why. The study itself is `boxes`.
"""

from __future__ import annotations

from pathlib import Path

from sandbox.studies.boxes import BoxStudy, reproduce_boxes

STUDY = BoxStudy(
    name="sim3",
    title="Simulation 3: separated boxes",
    scene_file="sim3_separated.yaml",
    paper={"ia-acbf": 0.041, "cbf": 0.048, "apf": 0.070},
    paper_reached={"ia-acbf": True, "cbf": True, "apf": True},
    paper_scene_file="sim3_paper.yaml",
    figure="Fig. 5",
    notes=(
        "Paper: all three methods complete the task; IA-ACBF's maximum error is 14.6% below "
        "the CBF's and 41.4% below the APF's.",
        "The Panda's layout (sim3_separated.yaml): the paper's box centres and line; boxes "
        "6 cm tall, r0 = 0.065 m, delta_h_max = 1.5 mm, fingers closed (docs/studies.md).",
    ),
)


#: The shipped scenes it runs.
SCENES = (STUDY.scene_file, STUDY.paper_scene_file)


def reproduce(out: Path) -> dict:
    """Run Simulation 3 with IA-ACBF, CBF and APF; print, write results and plots to `out`."""
    return reproduce_boxes(STUDY, out)
