"""The human-operator model: tremor RMS and band as specified, latency exact, defaults inert."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox.errors import ConfigError
from sandbox.leader.base import LeaderSample
from sandbox.leader.operator import (
    TREMOR_BANDWIDTH_HZ,
    HumanOperator,
    Tremor,
    resonator,
    stationary_variance,
)
from sandbox.leader.scripted import ScriptedLeader
from sandbox.scene import OperatorSpec

DT = 0.002


def tremor_samples(rms_mm: float, f0: float, n: int, seed: int = 3) -> np.ndarray:
    tremor = Tremor(rms_mm * 1e-3, f0, DT, seed=seed)
    return np.array([tremor.next() for _ in range(n)])  # (n, 3) [m]


@given(a1=st.floats(-1.9, 1.9), a2=st.floats(-0.95, -0.05))
@settings(max_examples=50)
def test_the_stationary_variance_is_the_ar2_processes(a1, a2):
    """The closed form against the autocovariance recursion it comes from (Yule-Walker):
    g0 = a1 g1 + a2 g2 + 1, g1 = a1 g0 + a2 g1, g2 = a1 g1 + a2 g0."""
    if abs(a1) >= 1.0 - a2:  # outside the stationary triangle
        return
    g = np.linalg.solve(
        np.array([[1.0, -a1, -a2], [-a1, 1.0 - a2, 0.0], [-a2, -a1, 1.0]]), [1.0, 0.0, 0.0]
    )
    assert stationary_variance(a1, a2) == pytest.approx(g[0], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("rms_mm, f0", [(2.0, 9.0), (0.5, 10.0), (5.0, 8.0)])
def test_the_tremor_has_its_rms_and_band(rms_mm, f0):
    x = tremor_samples(rms_mm, f0, 200_000)  # 400 s
    rms = np.sqrt(np.mean(x**2, axis=0)) * 1e3
    np.testing.assert_allclose(rms, rms_mm, rtol=0.05, atol=1e-9)
    freqs = np.fft.rfftfreq(len(x), DT)
    power = np.mean(np.abs(np.fft.rfft(x, axis=0)) ** 2, axis=1)  # (f,) over the axes
    smooth = np.convolve(power, np.ones(401) / 401, mode="same")  # over 1 Hz
    assert abs(freqs[np.argmax(smooth)] - f0) < 0.5  # the peak at the centre frequency
    # the share of the power in bands around f0, measured against the resonator's spectrum
    a1, a2 = resonator(f0, TREMOR_BANDWIDTH_HZ, DT)
    z = np.exp(-2j * np.pi * freqs * DT)
    model = 1.0 / np.abs(1.0 - a1 * z - a2 * z * z) ** 2
    for half_width in (TREMOR_BANDWIDTH_HZ / 2, TREMOR_BANDWIDTH_HZ, 2 * TREMOR_BANDWIDTH_HZ):
        band = np.abs(freqs - f0) <= half_width
        measured, expected = power[band].sum() / power.sum(), model[band].sum() / model.sum()
        assert measured == pytest.approx(expected, abs=0.02)
    assert model[np.abs(freqs - f0) <= TREMOR_BANDWIDTH_HZ / 2].sum() / model.sum() > 0.4


def test_the_axes_are_independent_and_a_planar_hand_keeps_z():
    x = tremor_samples(2.0, 9.0, 100_000)
    corr = np.corrcoef(x.T)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 0.05)
    flat = Tremor(2e-3, 9.0, DT, seed=1, axes=(True, True, False))
    assert all(flat.next()[2] == 0.0 for _ in range(100))


def test_the_resonator_poles_are_at_the_centre_frequency():
    a1, a2 = resonator(9.0, 4.0, DT)
    poles = np.roots([1.0, -a1, -a2])
    assert np.abs(np.angle(poles)).max() / (2 * math.pi * DT) == pytest.approx(9.0, abs=1e-9)
    assert np.abs(poles).max() == pytest.approx(math.exp(-math.pi * 4.0 * DT), abs=1e-12)


def test_tremor_is_seeded():
    a, b, c = (tremor_samples(1.0, 9.0, 500, seed=s) for s in (7, 7, 8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


class Ramp:
    """A leader whose sample at tick k is at x = k mm, gripper closed from tick 10."""

    def sample(self, t: float) -> LeaderSample:
        k = round(t / DT)
        return LeaderSample(position=np.array([k * 1e-3, 0.0, 0.0]), gripper_closed=k >= 10, t=t)


def test_latency_delays_the_whole_sample_by_whole_ticks():
    op = HumanOperator(Ramp(), OperatorSpec(latency_s=0.01), DT)  # 5 ticks
    samples = [op.sample(k * DT) for k in range(30)]
    x = [s.position[0] * 1e3 for s in samples]
    np.testing.assert_allclose(x, [0.0] * 5 + list(range(25)), atol=1e-9)
    assert [s.gripper_closed for s in samples].index(True) == 15
    assert op.sample(29 * DT) is samples[29]  # asked twice in a tick: the same sample


def test_tremor_is_added_to_the_reference():
    leader = ScriptedLeader([0.0], [[0.4, 0.0, 0.2]])
    op = HumanOperator(leader, OperatorSpec(tremor_mm=2.0, seed=5), DT)
    tremor = Tremor(2e-3, 9.0, DT, seed=5)
    for k in range(50):
        np.testing.assert_allclose(
            op.sample(k * DT).position - [0.4, 0.0, 0.2], tremor.next(), rtol=0, atol=1e-15
        )


def test_bad_models_are_refused():
    with pytest.raises(ConfigError, match=r"tremor_hz must be in \(0, 250\) Hz"):
        Tremor(1e-3, 300.0, DT, seed=0)
    with pytest.raises(ConfigError, match="latency_s must be >= 0 s"):
        HumanOperator(Ramp(), OperatorSpec(latency_s=-1.0), DT)
    assert not OperatorSpec().wraps and OperatorSpec(tremor_mm=0.1).wraps


def test_the_operator_at_its_defaults_changes_nothing_bitwise():
    """Every `leader.operator` key given at its default: the same trace, to the bit, as the
    scene without the section (Simulation 1's scene, shortened)."""
    from sandbox.paths import SCENES_DIR
    from sandbox.run.runner import run_scene
    from sandbox.scene import load_scene

    short = ["duration_s=2.0"]
    plain = run_scene(load_scene(SCENES_DIR / "sim1.yaml", short)).trace.arrays()
    defaults = [
        f"leader.operator.{k}={v}"
        for k, v in (
            ("tremor_mm", 0.0),
            ("tremor_hz", 9.0),
            ("latency_s", 0.0),
            ("speed_scale", 1.0),
            ("seed", 123),
        )
    ]
    same = run_scene(load_scene(SCENES_DIR / "sim1.yaml", [*short, *defaults])).trace.arrays()
    for name in plain:
        if name not in ("tick_us", "safety_us"):
            np.testing.assert_array_equal(same[name], plain[name], err_msg=name)
    shaken = run_scene(
        load_scene(SCENES_DIR / "sim1.yaml", [*short, "leader.operator.tremor_mm=1"])
    )
    assert not np.array_equal(shaken.trace.arrays()["p_reference"], plain["p_reference"])
