"""How tremor reaches the intention detection: event flips, confidence and adaptation time.

    python tools/tremor_intention.py [--seeds 3] [--levels 0 1 2] [--out docs]

Runs the shipped ball task (`scenes/ball_classification.yaml`) with 9-Hz tremor of each RMS
level per axis (`leader.operator.tremor_mm`), with the paper's events (`intention_filter:
none`) and with `lowpass-hysteresis`, and measures, during each hold against an object ball
(the scripted operator's waypoints that stay at an object's position):

- flips per second of E1, E2 (of that ball), E3, E4 and of the transient interaction;
- the share of the hold with interaction f, the confidence's mean, and the equilibrium
  c* = r f / (r f + D (1 - f)) that eqs. (18)-(19) settle to when the indicator flickers
  faster than 1/r and 1/D (both exponentials are memoryless: a phase restart from c_t
  changes nothing, only the share of time in each phase counts);
- the adaptation time: from the start of the hold to Delta h reaching 90 % of its largest
  value in the hold, and to 90 % of the noise-free run's.

Prints a markdown table and writes `tremor_flips.png` and `tremor_confidence.png` to --out.
Run it from a checkout; it imports the `sandbox` beside this folder.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

FILTERS = ("none", "lowpass-hysteresis")
EVENTS = ("e1", "e2", "e3", "e4", "interaction")


def holds(scene) -> list[tuple[str, float, float]]:
    """(object, start, end) [s] of every hold of the scripted leader at an object ball, up to
    the gripper's closing (then the ball is held and its boundary off)."""
    from sandbox.run.session import scripted_path

    objects = [o for o in scene.objects if o.role == "object"]
    times, points, events = scripted_path(scene)  # the planned path of pick_and_place too
    out = []
    for i in range(len(times) - 1):
        ta, pa, tb, pb = times[i], points[i], times[i + 1], points[i + 1]
        if np.allclose(pa, pb) and tb > ta:
            for o in objects:
                if np.linalg.norm(np.asarray(pa) - np.asarray(o.position)) < 0.01:
                    if out and out[-1][0] == o.name and abs(out[-1][2] - ta) < 1e-9:
                        out[-1] = (o.name, out[-1][1], tb)  # consecutive holds: one
                    else:
                        out.append((o.name, ta, tb))
    closes = [t for t, closed in events if closed]
    return [
        (name, start, min([end] + [c for c in closes if start < c <= end]))
        for name, start, end in out
    ]


def run(level: float, seed: int, intention_filter: str):
    from sandbox.run.runner import run_scene
    from sandbox.scene import load_scene

    scene = load_scene(
        ROOT / "scenes" / "ball_classification.yaml",
        [
            f"leader.operator.tremor_mm={level}",
            f"leader.operator.seed={seed}",
            f"safety.intention_filter={intention_filter}",
        ],
    )
    return scene, run_scene(scene)


def measure(scene, result, reference: dict[str, float] | None = None) -> dict[str, dict]:
    """Per hold: flips/s of each event, interaction share, confidence, adaptation times."""
    trace, config = result.trace, scene.safety
    t = trace.t
    out = {}
    for name, start, end in holds(scene):
        i = trace.names.index(name)
        m = (t >= start) & (t < end)
        series = {
            "e1": trace.e1[m],
            "e2": trace.e2[m, i],
            "e3": trace.e3[m],
            "e4": trace.e4[m],
            "interaction": trace.interaction[m, i],
        }
        flips = {
            k: np.count_nonzero(np.diff(v.astype(int))) / (end - start) for k, v in series.items()
        }
        f = float(series["interaction"].mean())
        r, d = config.growth_rate, config.decay_rate
        delta_h = trace.delta_h[m, i]
        final = float(delta_h.max())
        since = t[m] - start

        def time_to(level: float, delta_h=delta_h, since=since) -> float:
            reached = delta_h >= level
            return float(since[np.argmax(reached)]) if level > 0 and reached.any() else np.nan

        out[name] = {
            "flips": flips,
            "share": f,
            "c_mean": float(trace.confidence[m, i].mean()),
            "c_star": r * f / (r * f + d * (1.0 - f)) if f < 1.0 else 1.0,
            "delta_h": final,
            "t90_own": time_to(0.9 * final),
            "t90_clean": time_to(0.9 * reference[name]) if reference else np.nan,
            "success": bool(result.metrics["task_success"]),
            "t": since,
            "c": trace.confidence[m, i],
            "dh": delta_h,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--levels", type=float, nargs="+", default=[0.0, 1.0, 2.0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, curves = {}, {}
    for flt in FILTERS:
        reference = None
        for level in args.levels:
            for seed in range(1, args.seeds + 1):
                scene, result = run(level, seed, flt)
                got = measure(scene, result, reference)
                if level == 0.0 and reference is None:
                    reference = {name: v["delta_h"] for name, v in got.items()}
                rows.setdefault((flt, level), []).append(got)
                if seed == 1:
                    curves[(flt, level)] = got
                print(f"{flt} {level} mm seed {seed} done", file=sys.stderr, flush=True)

    print(
        "| filter | tremor [mm] | runs | flips/s E1, E2, E3, E4, interaction | interaction "
        "share | mean c | c* | max Δh [mm] | t to 90 % of own Δh [s] | t to 90 % of "
        "noise-free Δh [s] | success |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for (flt, level), runs in rows.items():
        holds_ = [h for got in runs for h in got.values()]

        def mean(key, holds_=holds_):
            return float(np.nanmean([h[key] for h in holds_]))

        flips = ", ".join(f"{np.mean([h['flips'][e] for h in holds_]):.1f}" for e in EVENTS)
        reached = [h["t90_clean"] for h in holds_]
        n_reached = sum(np.isfinite(reached))
        t_clean = f"{np.nanmean(reached):.2f} ({n_reached}/{len(reached)})" if n_reached else "-"
        print(
            f"| {flt} | {level:g} | {len(runs)} | {flips} | {mean('share'):.2f} | "
            f"{mean('c_mean'):.3f} | {mean('c_star'):.3f} | {1e3 * mean('delta_h'):.1f} | "
            f"{mean('t90_own'):.2f} | {t_clean} | "
            f"{sum(got[next(iter(got))]['success'] for got in runs)}/{len(runs)} |"
        )

    fig, axes = plt.subplots(1, len(FILTERS), figsize=(8.0, 3.0), sharey=True)
    width = 0.8 / len(args.levels)
    for ax, flt in zip(axes, FILTERS, strict=True):
        for j, level in enumerate(args.levels):
            holds_ = [h for got in rows[(flt, level)] for h in got.values()]
            values = [np.mean([h["flips"][e] for h in holds_]) for e in EVENTS]
            ax.bar(np.arange(len(EVENTS)) + j * width, values, width, label=f"{level:g} mm")
        ax.set_xticks(np.arange(len(EVENTS)) + 0.4 - width / 2, ["E1", "E2", "E3", "E4", "int."])
        ax.set_title(f"intention_filter: {flt}", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_ylabel("flips per second in the holds")
    axes[-1].legend(title="tremor RMS", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "tremor_flips.png", dpi=80)

    fig, axes = plt.subplots(2, 1, figsize=(7.0, 4.2), sharex=True)
    for (flt, level), got in curves.items():
        hold = got[next(iter(got))]  # the first object ball
        style = "-" if flt != "none" else "--"
        label = f"{flt}, {level:g} mm"
        axes[0].plot(hold["t"], hold["c"], style, lw=1, label=label)
        axes[1].plot(hold["t"], 1e3 * hold["dh"], style, lw=1, label=label)
    axes[0].axhline(scene.safety.c2, color="k", lw=0.6)
    axes[0].set_ylabel("confidence c")
    axes[1].set_ylabel("Δh [mm]")
    axes[1].set_xlabel("time since the start of the hold on red1 [s]")
    axes[1].legend(fontsize=7, ncol=2)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out / "tremor_confidence.png", dpi=80)


if __name__ == "__main__":
    main()
