"""Simulation 2: crowded boxes (paper Sec. V-B, Fig. 3a, Fig. 4).

The two boxes' safety spheres overlap across the operator's line: the classical CBF is
trapped in the pocket between them, the APF gets through with a larger deviation, and
IA-ACBF shrinks the spheres (never below what keeps the gripper off the boxes) and passes
with the smallest error. The scene, `scenes/sim2_crowded.yaml`, and `docs/studies.md` say
where its layout differs from the paper's and why. The study itself is `boxes`.
"""

from __future__ import annotations

from pathlib import Path

from sandbox.studies.boxes import BoxStudy, reproduce_boxes

STUDY = BoxStudy(
    name="sim2",
    title="Simulation 2: crowded boxes",
    scene_file="sim2_crowded.yaml",
    paper={"ia-acbf": 0.049, "apf": 0.095, "cbf": 0.189},
    paper_reached={"ia-acbf": True, "apf": True, "cbf": False},
    paper_scene_file="sim2_paper.yaml",
    figure="Fig. 4",
    notes=(
        "Paper: the classical CBF is trapped in a local minimum; IA-ACBF's maximum error is "
        "48.4% below the APF's and 74.1% below the CBF's.",
        "The Panda's layout (sim2_crowded.yaml): the paper's boxes spread along their "
        "diagonal by 1.2 cm in x and y each, boxes 6 cm tall, r0 = 0.07 m, delta_h_max = "
        "6.5 mm, fingers closed, APF gain 1e-7 (docs/studies.md).",
    ),
)


#: The shipped scenes it runs.
SCENES = (STUDY.scene_file, STUDY.paper_scene_file)


def reproduce(out: Path) -> dict:
    """Run Simulation 2 with IA-ACBF, CBF and APF; print, write results and plots to `out`."""
    return reproduce_boxes(STUDY, out)
