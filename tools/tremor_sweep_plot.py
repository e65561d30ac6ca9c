"""The tremor-robustness sweep's rates against tremor, one line per intention filter.

    python -m sandbox sweep sweeps/tremor_robustness.yaml --workers 2
    python tools/tremor_sweep_plot.py results/sweeps/tremor-robustness [--out docs]

Reads the sweep's `summary.csv` (docs/sweeps.md) and writes `tremor_sweep.png` to --out:
task success, obstacles kept and objects reached, each with its Wilson 95 % interval, against
the tremor RMS per axis, for `intention_filter: none` and `lowpass-hysteresis`.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FILTER_KEY, TREMOR_KEY = "safety.intention_filter", "leader.operator.tremor_mm"
RATES = ("task_success", "obstacles_kept", "objects_reached")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(args.folder / "summary.csv", newline="") as f:
        summary = list(csv.DictReader(f))
    filters = list(dict.fromkeys(s[FILTER_KEY] for s in summary))
    fig, axes = plt.subplots(1, len(RATES), figsize=(9.0, 2.8), sharey=True)
    for ax, rate in zip(axes, RATES, strict=True):
        for j, flt in enumerate(filters):
            group = sorted(
                (s for s in summary if s[FILTER_KEY] == flt), key=lambda s: float(s[TREMOR_KEY])
            )
            x = [float(s[TREMOR_KEY]) + 0.04 * (j - 0.5) for s in group]
            p = [float(s[rate]) for s in group]
            low = [pi - float(s[f"{rate}_low"]) for pi, s in zip(p, group, strict=True)]
            high = [float(s[f"{rate}_high"]) - pi for pi, s in zip(p, group, strict=True)]
            ax.errorbar(x, p, yerr=[low, high], marker="o", capsize=3, label=flt)
        ax.set_title(rate.replace("_", " "), fontsize=9)
        ax.set_xlabel("tremor RMS per axis [mm]")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("rate (Wilson 95 %)")
    axes[0].legend(title="intention_filter", fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out / "tremor_sweep.png", dpi=80)


if __name__ == "__main__":
    main()
