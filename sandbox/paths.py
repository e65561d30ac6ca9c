"""Where the shipped files are."""

from __future__ import annotations

from pathlib import Path

#: The shipped scene files (`scenes/` of the project).
SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"
DEFAULT_SCENE = SCENES_DIR / "ball_classification.yaml"
