"""The recovery figures of docs/safety.md ("Recovery"): `safe` against `paper`.

    python tools/recovery.py

Two runs each: a release-and-leave script on the safety layer alone (the reference dives
into a boundary, holds until it has shrunk, then leaves at 2 cm/s, slower than a boundary
grows back at 4 cm/s) and the ball task of Experiment 2 on the Panda. Printed: the deepest
h~ below zero of a boundary while it grows back (the proxy inside it), and the largest push
the barrier adds to the operator's input, |u_p - u_no|, on the ticks where one grows back.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sandbox.paths import SCENES_DIR  # noqa: E402
from sandbox.run.runner import run_scene  # noqa: E402
from sandbox.safety import Boundary, SafetyConfig, SafetyLayer  # noqa: E402
from sandbox.scene import load_scene  # noqa: E402


def release_and_leave(recovery: str) -> tuple[float, float]:
    center = np.array([0.45, 0.0, 0.2])
    layer = SafetyLayer(
        SafetyConfig(recovery=recovery),
        [Boundary(name="ball", center=center, radius=0.05)],
        center + [0, -0.1, 0],
    )
    dt, deepest, jolt, last_dh = 0.002, 0.0, 0.0, 0.0
    for k in range(int(12.0 / dt)):
        t = k * dt
        if t < 1.0:  # dive to the centre
            ref = center + [0.0, -0.1 * (1.0 - t), 0.0]
        elif t < 5.0:  # hold: the boundary shrinks to a point
            ref = center
        else:  # leave slowly
            ref = center + [0.0, 0.02 * (t - 5.0), 0.0]
        out = layer.step(ref)
        dh = out.raw("delta_h")[0]
        deepest = min(deepest, out.raw("h_tilde")[0])
        if dh < last_dh:
            jolt = max(jolt, float(np.linalg.norm(out.u_safe - out.u_nominal)))
        last_dh = dh
    return deepest, jolt


def ball_task(recovery: str) -> tuple[float, float]:
    result = run_scene(
        load_scene(SCENES_DIR / "ball_classification.yaml", [f"safety.recovery={recovery}"])
    )
    a = result.trace.arrays()
    growing = np.zeros_like(a["delta_h"], dtype=bool)  # (k, n) the boundary grows back
    growing[1:] = np.diff(a["delta_h"], axis=0) < 0.0
    growing &= a["enabled"]
    h = np.where(growing, a["h_tilde"], np.inf)
    push = np.linalg.norm(a["u_safe"] - a["u_nominal"], axis=1)
    recovering = growing.any(axis=1)
    return float(min(h.min(), 0.0)), float(push[recovering].max(initial=0.0))


def main() -> None:
    for name, run in (("release and leave", release_and_leave), ("ball task", ball_task)):
        for recovery in ("paper", "safe"):
            deepest, jolt = run(recovery)
            print(
                f"{name:18} {recovery:5}: deepest h~ {deepest * 1e3:7.3f} mm, "
                f"largest |u_p - u_no| while recovering {jolt:6.2f} N"
            )


if __name__ == "__main__":
    main()
