"""A boundary that grows back (Δh decaying) never puts the proxy inside it with
`recovery: safe`; the paper's recovery (`paper`) does. Random references with dives into the
boundaries (IA-ACBF shrinks them), teleports, departures and holds, against 4 boundaries."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox.safety import Boundary, SafetyConfig, SafetyLayer

CENTERS = np.array([[0.45, -0.1, 0.2], [0.45, 0.1, 0.2], [0.35, 0.0, 0.25], [0.55, 0.0, 0.15]])
RADII = (0.05, 0.04, 0.06, 0.03)
FLOOR = -1e-6  # [m] the tolerance of "never inside": rounding, far below a millimetre
HOME = np.array([0.45, 0.0, 0.45])


def fuzz(recovery: str, ticks: int, seed: int) -> tuple[np.ndarray, int, float]:
    """Run `ticks` ticks of random legs; the deepest h~ per boundary [m], the solver
    fallbacks, and the largest Δh reached (that boundaries did adapt) [m]."""
    rng = np.random.default_rng(seed)
    boundaries = [
        Boundary(name=f"b{i}", center=c, radius=r)
        for i, (c, r) in enumerate(zip(CENTERS, RADII, strict=True))
    ]
    layer = SafetyLayer(SafetyConfig(method="ia-acbf", recovery=recovery), boundaries, HOME)
    worst, largest = np.full(len(RADII), np.inf), 0.0
    reference, k = HOME.copy(), 0
    while k < ticks:
        kind = int(rng.integers(4))
        n = int(rng.integers(50, 800))
        if kind == 0:  # dive into a boundary and hold there: it shrinks
            target = CENTERS[rng.integers(len(CENTERS))] + rng.normal(0.0, 0.005, 3)
        elif kind == 1:  # teleport
            target = np.array([0.45, 0.0, 0.2]) + rng.uniform(-0.25, 0.25, 3)
        elif kind == 2:  # leave: the boundaries recover behind the proxy
            target = HOME + rng.uniform(-0.1, 0.1, 3)
        else:  # hold
            target = reference
        start = reference.copy()
        for i in range(min(n, ticks - k)):
            s = (i + 1) / n if kind in (0, 2) else 1.0
            out = layer.step(start + (target - start) * s)
            worst = np.minimum(worst, out.raw("h_tilde"))
            largest = max(largest, max(out.raw("delta_h")))
        k += n
        reference = target
    return worst, layer.qp_failures, largest


def test_a_million_ticks_never_inside_a_recovering_boundary():
    worst, fallbacks, largest = fuzz("safe", 1_000_000, seed=11)
    assert np.all(worst >= FLOOR), worst
    assert fallbacks == 0
    assert largest > 0.02  # the boundaries did shrink (and so recover) along the way


def test_the_papers_recovery_lets_a_growing_boundary_swallow_the_proxy():
    worst, _, _ = fuzz("paper", 200_000, seed=11)
    assert worst.min() < -2e-4  # measured -1.1 mm on the same stream


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_safe_recovery_keeps_every_boundary_on_random_streams(seed):
    worst, fallbacks, _ = fuzz("safe", 6000, seed=seed)
    assert np.all(worst >= FLOOR), worst
    assert fallbacks == 0
