"""Tables and files shared by the studies: results.json, table.md, plots."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt  # noqa: E402

from sandbox.paths import SCENES_DIR  # noqa: E402
from sandbox.scene import Scene  # noqa: E402


def scene_path(name: str) -> Path:
    """Path of a shipped scene file, e.g. `scene_path("sim1.yaml")`."""
    return SCENES_DIR / name


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def text_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A fixed-width table for the terminal."""
    cells = [list(map(str, header))] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*cells[0]), "  ".join("-" * w for w in widths)]
    lines += [fmt.format(*r) for r in cells[1:]]
    return "\n".join(lines)


def write_results(out: Path, results: dict, table_md: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "table.md").write_text(table_md + "\n")


def save_figure(fig: plt.Figure, path: Path) -> None:
    """Lay out, write (PNG, 120 dpi) and close a study's figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_objects_xy(ax: plt.Axes, scene: Scene, *, boundaries: bool = True) -> None:
    """Objects (and their initial safety boundaries, dashed) in the x-y plane."""
    for o in scene.objects:
        x, y = float(o.position[0]), float(o.position[1])
        if o.shape == "sphere":
            assert o.radius is not None  # the scene loader requires it of a sphere
            ax.add_patch(plt.Circle((x, y), float(o.radius), color=o.color, alpha=0.6))
        elif o.shape == "box":
            assert o.size is not None  # the scene loader requires it of a box
            sx, sy = float(o.size[0]), float(o.size[1])
            ax.add_patch(plt.Rectangle((x - sx / 2, y - sy / 2), sx, sy, color=o.color, alpha=0.6))
        if boundaries and o.boundary_radius is not None:
            ax.add_patch(plt.Circle((x, y), o.boundary_radius, fill=False, ls="--", color=o.color))
