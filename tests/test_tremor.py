"""Intention detection under tremor (`SafetyConfig.intention_filter`, docs/safety.md).

The filter's pieces against their definitions: the first-order low-pass filter's step
response against its closed form, Event 2's hysteresis against a two-threshold state machine
on random sequences, the configuration's checks; then the shipped ball task with 2 mm of
tremor, which the paper's events fail and `lowpass-hysteresis` completes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox.errors import ConfigError
from sandbox.run.runner import run_scene
from sandbox.safety import Boundary, SafetyConfig, SafetyLayer
from sandbox.safety.intention import detect, lowpass3, lowpass_gain
from sandbox.safety.kernel import KERNEL_AVAILABLE
from sandbox.scene import load_scene
from sandbox.studies.report import scene_path

THRESHOLDS = dict(p_ref=0.02, h_ref=0.0025, u_ref1=0.5, u_ref2=0.4)
KERNELS = ["python", "c"] if KERNEL_AVAILABLE else ["python"]


@settings(max_examples=60, deadline=None)
@given(
    cutoff=st.floats(0.05, 50.0),
    dt=st.sampled_from([0.001, 0.002, 0.01]),
    step=st.floats(-30.0, 30.0),
)
def test_lowpass_step_response_is_its_closed_form(cutoff, dt, step):
    """From rest, a step x gives y_k = x (1 - exp(-2 pi f_c k dt)) on every axis."""
    g = lowpass_gain(cutoff, dt)
    assert 0.0 < g < 1.0
    y = (0.0, 0.0, 0.0)
    for k in range(1, 400):
        y = lowpass3(y, (step, -step, 0.5 * step), g)
        expected = step * (1.0 - math.exp(-2.0 * math.pi * cutoff * k * dt))
        tol = 1e-12 * abs(step) * k + 1e-15
        assert y[0] == pytest.approx(expected, rel=0, abs=tol)
        assert y[1] == pytest.approx(-expected, rel=0, abs=tol)
        assert y[2] == pytest.approx(0.5 * expected, rel=0, abs=tol)


def test_lowpass_attenuates_tremor_as_a_first_order_filter():
    """A 9-Hz sine through the 1-Hz filter: steady amplitude 1 / sqrt(1 + (9/1)^2), within the
    tick's discretisation."""
    dt, f, g = 0.002, 9.0, lowpass_gain(1.0, 0.002)
    y, peak = (0.0, 0.0, 0.0), 0.0
    for k in range(5000):
        x = math.sin(2.0 * math.pi * f * k * dt)
        y = lowpass3(y, (x, 0.0, 0.0), g)
        if k > 2500:  # settled: 10 time constants
            peak = max(peak, abs(y[0]))
    assert peak == pytest.approx(1.0 / math.sqrt(1.0 + 81.0), rel=0.02, abs=1e-3)


def e2_machine(h_values, h_ref, h_release):
    """Event 2 with hysteresis, written as a state machine: enters at h <= h_ref, leaves
    at h > h_release."""
    held, out = False, []
    for h in h_values:
        held = h <= h_release if held else h <= h_ref
        out.append(held)
    return out


def e2_of(h_values, *, h_release=None):
    held, out = [False], []
    for h in h_values:
        events = detect(
            p_proxy=(0, 0, 0),
            p_follower=None,
            h_tilde=(h,),
            u_nominal=(1.0, 0, 0),
            u_safe=(0.1, 0, 0),
            **THRESHOLDS,
            e2_held=None if h_release is None else held,
            h_release=0.0 if h_release is None else h_release,
        )
        held = list(events.e2)
        out.append(events.e2[0])
    return out


@settings(max_examples=80, deadline=None)
@given(
    h_values=st.lists(st.floats(-0.002, 0.012), min_size=1, max_size=80), band=st.floats(0.0, 0.008)
)
def test_event_2_hysteresis_is_the_two_threshold_state_machine(h_values, band):
    h_ref = THRESHOLDS["h_ref"]
    assert e2_of(h_values, h_release=h_ref + band) == e2_machine(h_values, h_ref, h_ref + band)
    # no band: the paper's eq. (15)
    assert e2_of(h_values, h_release=h_ref) == [h <= h_ref for h in h_values]
    assert e2_of(h_values) == [h <= h_ref for h in h_values]


def test_event_2_is_held_through_an_excursion_and_ends_past_the_release():
    h = [0.004, 0.002, 0.005, 0.0074, 0.0076, 0.006, 0.0024]
    assert e2_of(h, h_release=0.0075) == [False, True, True, True, False, False, True]


def e2_lowpass_machine(h_values, lows, h_ref, h_release):
    """Event 2 released only when h and its low-passed value are both above h_release."""
    held, out = False, []
    for h, low in zip(h_values, lows, strict=True):
        held = h <= h_ref or (held and (h <= h_release or low <= h_release))
        out.append(held)
    return out


@settings(max_examples=80, deadline=None)
@given(
    h_values=st.lists(st.floats(-0.002, 0.02), min_size=1, max_size=80),
    lows=st.lists(st.floats(-0.002, 0.02), min_size=80, max_size=80),
    band=st.floats(0.0, 0.012),
)
def test_event_2_release_on_the_low_passed_h_is_its_state_machine(h_values, lows, band):
    h_ref = THRESHOLDS["h_ref"]
    lows = lows[: len(h_values)]
    held, got = [False], []
    for h, low in zip(h_values, lows, strict=True):
        events = detect(
            p_proxy=(0, 0, 0),
            p_follower=None,
            h_tilde=(h,),
            u_nominal=(1.0, 0, 0),
            u_safe=(0.1, 0, 0),
            **THRESHOLDS,
            e2_held=held,
            h_release=h_ref + band,
            h_lowpass=(low,),
        )
        held = list(events.e2)
        got.append(events.e2[0])
    assert got == e2_lowpass_machine(h_values, lows, h_ref, h_ref + band)


@pytest.mark.parametrize("kernel", ["python", "c"] if KERNEL_AVAILABLE else ["python"])
def test_event_2_outlasts_a_tremor_excursion_and_ends_with_a_departure(kernel):
    """A proxy held at a boundary (E2 on) and then shaken outward past h_release at 9 Hz
    keeps Event 2, its low-passed h~ staying below; released from there to move away, Event
    2 ends once the low-passed h~ has followed it out, after the raw h~ (the filter's lag).
    The reference's acceleration is fed forward, which makes the proxy resonate past
    h_release."""
    config = SafetyConfig(
        method="cbf", intention_filter="lowpass-hysteresis", reference_acceleration=True
    )
    h_release = config.h_ref + config.h_ref_hysteresis
    layer = SafetyLayer(
        config,
        [Boundary(name="b", center=(0.0, 0.0, 0.0), radius=0.05)],
        (0.0502, 0.0, 0.0),
        dt=0.002,
        kernel=kernel,
    )
    for _ in range(250):  # rest against the boundary: h~ 0.2 mm
        layer.step((0.0502, 0.0, 0.0))
    assert layer.step((0.0502, 0.0, 0.0)).events.e2[0]
    shaken_past, held = False, []
    for k in range(500):  # 9-Hz excursions of the reference (the proxy resonates: ~2x)
        x = 0.0502 + 0.25 * h_release * (1.0 - math.cos(2 * math.pi * 9.0 * k * 0.002))
        out = layer.step((x, 0.0, 0.0))
        shaken_past = shaken_past or float(out.h_tilde[0]) > h_release
        held.append(out.events.e2[0])
    assert shaken_past and all(held)
    raw_out = ended = None
    for k in range(500):  # away to 5 cm outside
        out = layer.step((0.1, 0.0, 0.0))
        if raw_out is None and float(out.h_tilde[0]) > h_release:
            raw_out = k
        if not out.events.e2[0]:
            ended = k
            break
    assert raw_out is not None and ended is not None and ended > raw_out
    assert ended * 0.002 < 0.5  # a lag of the 1-Hz filter's order, not a hold


@settings(max_examples=12, deadline=None)
@given(
    depth=st.floats(0.005, 0.045),
    tremor=st.floats(0.0, 0.0028),  # 2 mm RMS
    hz=st.floats(7.0, 12.0),
    kernel=st.sampled_from(KERNELS),
)
def test_a_boundary_shrinks_only_while_the_operator_points_into_it(depth, tremor, hz, kernel):
    """With `lowpass-hysteresis`, the interaction holds on a tick only if the operator's
    reference lies inside the plane that touches the boundary (radius r = r0 - Delta h)
    where the line from its centre to the proxy meets it: (p_r - c) . n < r, n the unit
    vector from c to the proxy. So Delta h ends near r0 - |p_r - c| for a reference held
    on the axis, however it shakes: past it by at most the steps k taken while the
    confidence falls from 1 to c2 (ln(1 / c2) / D = 22 ms, 12 ticks)."""
    r0, center = 0.05, (0.0, 0.0, 0.0)
    config = SafetyConfig(intention_filter="lowpass-hysteresis")
    layer = SafetyLayer(
        config,
        [Boundary(name="b", center=center, radius=r0)],
        (0.0, 0.0, 0.12),
        dt=0.002,
        kernel=kernel,
    )
    grew, delta_h = 0, 0.0
    for k in range(2000):  # down onto the boundary in 0.6 s, then held `depth` inside it
        t = k * 0.002
        z = max(0.12 - (0.12 - (r0 - depth)) * t / 0.6, r0 - depth)
        shake = tremor * math.sin(2 * math.pi * hz * t)
        p_r = (shake, 0.7 * shake, z + shake)
        out = layer.step(p_r)
        if out.interaction[0]:
            grew += 1
            n = np.subtract(out.position, center)
            n /= np.linalg.norm(n)
            assert float(np.subtract(p_r, center) @ n) < r0 - delta_h
        delta_h = float(out.delta_h[0])
    if tremor <= 0.001:  # (a shallow push shaken harder may not be taken for one)
        assert grew > 0
    reach = math.hypot(1.0, 0.7, 1.0) * tremor  # the reference's largest excursion
    assert delta_h <= depth + reach + 12 * config.learning_gain


def test_event_3_with_u_effective_needs_both_inputs():
    def e3(u_nominal, u_effective):
        return detect(
            p_proxy=(0, 0, 0),
            p_follower=None,
            h_tilde=(0.0,),
            u_nominal=u_nominal,
            u_safe=(0.0, 0, 0),
            **THRESHOLDS,
            u_effective=u_effective,
        ).e3

    assert e3((0.5, 0, 0), None) and not e3((0.49, 0, 0), None)
    assert e3((0.0, 0.5, 0), (0.0, 0.0, -0.5))  # inclusive, any direction
    assert not e3((3.0, 0, 0), (0.3, 0.3, 0.0))  # the raw pull satisfied: no interaction
    assert not e3((0.3, 0.3, 0.0), (3.0, 0, 0))  # the low-passed one below: neither


def descend_into(intention_filter: str, kernel: str, steps: int = 2500) -> float:
    """Largest Delta h of a boundary (r0 = 5 cm) whose centre is the reference, noise-free:
    the ball task's hold (the operator descends to the ball's centre and holds there)."""
    center = (0.42, -0.15, 0.025)
    layer = SafetyLayer(
        SafetyConfig(intention_filter=intention_filter),
        [Boundary(name="ball", center=center, radius=0.05)],
        (0.42, -0.15, 0.15),
        dt=0.002,
        kernel=kernel,
    )
    largest = 0.0
    for k in range(steps):  # 0.6 s down to the centre, then held there
        z = max(0.15 - (0.15 - 0.025) * k / 300, 0.025)
        largest = max(largest, float(layer.step((0.42, -0.15, z)).delta_h[0]))
    return largest


@pytest.mark.parametrize("kernel", ["python", "c"] if KERNEL_AVAILABLE else ["python"])
def test_the_adaptation_ends_with_the_operators_pull(kernel):
    """With the reference at the boundary's centre, the paper's Event 3 ends once the proxy is
    within u_ref1 / K_p = 1.25 mm of it, and the boundary stops short of a point. The
    low-passed u_no alone would keep Event 3 for ~0.4 s more and shrink it to nothing (the
    proxy then runs into the reference at the shrinking speed, 1.4 mm deeper than the
    paper's events let it: on jittered ball layouts the open gripper touched the ball beside
    in 16/30 runs instead of 5/30); with Event 3 also on this tick's u_no it stops alike."""
    r0 = 0.05
    paper = descend_into("none", kernel)
    filtered = descend_into("lowpass-hysteresis", kernel)
    assert 0.04 < paper < r0 - 2e-4
    assert 0.04 < filtered < r0 - 2e-4  # without Event 3 on this tick's u_no: r0
    assert abs(filtered - paper) < 1e-3


def test_configuration_checks_the_filter():
    with pytest.raises(
        ConfigError, match="intention_filter must be one of none, lowpass-hysteresis, got 'median'"
    ):
        SafetyConfig(intention_filter="median")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="intention_filter_hz must be > 0, got 0.0"):
        SafetyConfig(intention_filter_hz=0.0)
    with pytest.raises(ConfigError, match="h_ref_hysteresis must be >= 0, got -0.001"):
        SafetyConfig(h_ref_hysteresis=-0.001)


def test_the_shipped_default_is_the_tremor_robust_detection(tmp_path):
    """The shipped ball task, its scene file unchanged, under 3 mm RMS of tremor: the default
    detection sorts the balls with no obstacle shrinking; the same file with
    `intention_filter: none` in its safety section runs the paper's events, which under
    that tremor never shrink an object's boundary far enough to grasp it."""
    assert SafetyConfig().intention_filter == "lowpass-hysteresis"
    shipped = scene_path("ball_classification.yaml")
    text = shipped.read_text()
    assert "intention_filter" not in text  # the scene takes the default
    papers = tmp_path / "ball_classification_paper_events.yaml"
    papers.write_text(text.replace("\nsafety:\n", "\nsafety:\n  intention_filter: none\n", 1))
    shaking = ["leader.operator.tremor_mm=3", "leader.operator.seed=1"]
    runs = {}
    for path in (shipped, papers):
        scene = load_scene(path, shaking)
        runs[scene.safety.intention_filter] = run_scene(scene).metrics
    assert set(runs) == {"lowpass-hysteresis", "none"}
    default, paper = runs["lowpass-hysteresis"], runs["none"]
    assert default["task_success"] is True and default["collisions"] == 0
    assert all(default["max_delta_h_m"][b] <= 1e-3 for b in ("pink1", "red2"))
    assert paper["task_success"] is False
    assert min(paper["max_delta_h_m"][b] for b in ("red1", "pink2")) < 0.02


def test_tremor_does_not_slow_the_default_adaptation():
    """How long the operator presses on an object's boundary before it shrinks by 1 cm
    (`adaptation_time_s`) on the shipped ball task: with 2 mm of tremor it stays within 20 %
    of the noise-free time."""
    shipped = scene_path("ball_classification.yaml")
    still = run_scene(load_scene(shipped)).metrics["adaptation_time_s"]
    shaking = run_scene(load_scene(shipped, ["leader.operator.tremor_mm=2"])).metrics
    for ball in ("red1", "pink2"):
        assert still[ball] is not None and still[ball] > 0.2  # a press, not a touch
        assert abs(shaking["adaptation_time_s"][ball] - still[ball]) <= 0.2 * still[ball]
    assert shaking["task_success"] is True


@pytest.mark.parametrize("intention_filter", ["none", "lowpass-hysteresis"])
def test_the_ball_task_under_2_mm_of_tremor(intention_filter):
    """The shipped ball task with 2 mm RMS of 9-Hz tremor (seed 3), with the paper's eq.
    (10) feeding the reference's acceleration forward: the paper's events never let the
    objects' boundaries shrink enough to grasp; with the filter the task is done and no
    obstacle's boundary shrinks."""
    scene = load_scene(
        scene_path("ball_classification.yaml"),
        [
            "leader.operator.tremor_mm=2",
            "leader.operator.seed=3",
            f"safety.intention_filter={intention_filter}",
            "safety.reference_acceleration=true",
        ],
    )
    m = run_scene(scene).metrics
    obstacles = [m["max_delta_h_m"][name] for name in ("pink1", "red2")]
    objects = [m["max_delta_h_m"][name] for name in ("red1", "pink2")]
    if intention_filter == "none":
        assert m["task_success"] is False
        assert max(objects) < 0.01
    else:
        assert m["task_success"] is True
        assert min(objects) > 0.03
    assert max(obstacles) <= 1e-3
