"""The safety layer as a whole: the public API, the intention behaviour, the baselines and the
solver fallback."""

from __future__ import annotations

import numpy as np
import pytest

from sandbox.errors import ConfigError
from sandbox.safety import Boundary, SafetyConfig, SafetyLayer
from sandbox.safety.layer import KERNEL_AVAILABLE

DT = 0.002
CENTER = np.array([0.4, 0.0, 0.2])
#: The kernels this run has (the C one: built and SANDBOX_PURE_PYTHON not set).
KERNELS = ["python", "c"] if KERNEL_AVAILABLE else ["python"]


def one_boundary_layer(method="ia-acbf", start=(0.4, -0.15, 0.2), **config):
    return SafetyLayer(
        SafetyConfig(method=method, **config),
        boundaries=[Boundary(name="b1", center=CENTER, radius=0.05)],
        initial_position=np.array(start),
    )


def test_contract_api():
    layer = one_boundary_layer()
    out = layer.step(p_reference=np.array([0.4, 0.0, 0.2]), p_follower=None)
    for name in ("u_nominal", "u_safe", "position", "velocity"):
        assert getattr(out, name).shape == (3,)
    for name in ("h_tilde", "confidence", "delta_h", "interaction"):
        assert getattr(out, name).shape == (1,)
    assert out.interaction.dtype == bool
    assert out.qp_ok is True
    layer.set_boundary_centers(np.array([[0.4, 0.0, 0.2]]))
    # the nominal input is the PD of eq. (10) on the first tick (no reference motion yet)
    assert out.u_nominal == pytest.approx(400.0 * np.array([0.0, 0.15, 0.0]), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("kernel", KERNELS)
def test_proxy_state_is_the_position_and_velocity_as_floats(kernel):
    layer = SafetyLayer(
        SafetyConfig(),
        [Boundary(name="b1", center=CENTER, radius=0.05)],
        np.array([0.4, -0.15, 0.2]),
        kernel=kernel,
    )
    for _ in range(3):
        out = layer.step(np.array([0.4, 0.0, 0.2]))
    position, velocity = out.proxy_state()
    assert all(type(x) is float for x in (*position, *velocity))
    assert np.array_equal(position, out.position) and np.array_equal(velocity, out.velocity)
    assert velocity[1] > 0.0  # moving towards the reference


def run(layer, reference, seconds):
    """Step with reference(t) for `seconds`; returns the per-tick results."""
    return [layer.step(reference(k * DT)) for k in range(int(round(seconds / DT)))]


def test_reference_held_inside_a_boundary_shrinks_it_after_about_a_second():
    layer = one_boundary_layer()
    outs = run(layer, lambda t: CENTER, 3.0)
    contact = next(k for k, o in enumerate(outs) if o.h_tilde[0] <= 0.0025) * DT
    first_shrink = next(k for k, o in enumerate(outs) if o.delta_h[0] > 0) * DT
    assert 0.3 < first_shrink - contact < 1.2
    assert all(o.delta_h[0] == 0 for o in outs[: int((contact + 0.3) / DT)])
    # it keeps pushing: the proxy gets through to within 1 cm of the centre by 3 s
    assert np.linalg.norm(outs[-1].position - CENTER) < 0.01
    assert max(o.delta_h[0] for o in outs) > 0.04


def test_reference_crossing_a_boundary_in_under_half_a_second_leaves_it_alone():
    """A reference that passes through the boundary (a chord 1 cm off the centre) at a speed
    that keeps it inside for 0.45 s never shrinks it, and the proxy goes around."""
    layer = one_boundary_layer(start=(0.41, -0.15, 0.2))
    chord = 2 * np.sqrt(0.05**2 - 0.01**2)
    speed = chord / 0.45
    start, end = np.array([0.41, -0.15, 0.2]), np.array([0.41, 0.15, 0.2])
    duration = 0.3 / speed
    outs = run(layer, lambda t: start + min(t / duration, 1.0) * (end - start), duration + 2.0)
    assert max(o.delta_h[0] for o in outs) == 0.0
    assert min(o.h_tilde[0] for o in outs) >= -1e-7
    assert max(o.confidence[0] for o in outs) > 0.2  # it did see interaction, briefly
    assert np.linalg.norm(outs[-1].position - end) < 0.01  # and got around


def test_cbf_never_adapts_and_reports_confidence():
    layer = one_boundary_layer(method="cbf")
    outs = run(layer, lambda t: CENTER, 3.0)
    assert max(o.delta_h[0] for o in outs) == 0.0
    assert max(o.confidence[0] for o in outs) > 0.95
    assert min(o.h_tilde[0] for o in outs) >= -1e-7


def test_none_passes_the_nominal_input_through():
    layer = one_boundary_layer(method="none")
    outs = run(layer, lambda t: CENTER, 1.0)
    assert all(np.array_equal(o.u_safe, o.u_nominal) for o in outs)
    assert np.linalg.norm(outs[-1].position - CENTER) < 1e-3


def test_apf_repels_outside_the_boundary_and_not_far_away():
    layer = one_boundary_layer(method="apf")
    far = layer.step(np.array([0.4, -0.15, 0.2]))
    assert np.array_equal(far.u_safe, far.u_nominal)  # 10 cm out: beyond the influence
    outs = run(layer, lambda t: CENTER, 2.0)
    settled = outs[-1]
    assert 0.0 < settled.h_tilde[0] < 0.05  # stopped outside, where repulsion meets u_no
    assert settled.u_safe[1] - settled.u_nominal[1] < 0  # the push points away (-y)


def test_solver_failure_takes_the_braking_fallback_and_the_layer_goes_on():
    """Inside two overlapping boundaries that push opposite ways the QP is infeasible."""
    boundaries = [
        Boundary("left", np.array([-0.01, 0.0, 0.0]), 0.05),
        Boundary("right", np.array([0.01, 0.0, 0.0]), 0.05),
    ]
    layer = SafetyLayer(SafetyConfig(method="cbf"), boundaries, np.zeros(3))
    layer.set_state(np.zeros(3), np.array([0.3, 0.0, 0.0]))
    out = layer.step(np.array([0.0, 0.2, 0.0]))
    assert not out.qp_ok and out.solve_path == "fallback"
    assert np.allclose(out.velocity, 0.0, rtol=0.0, atol=1e-12)  # braked to rest in the tick
    assert np.allclose(out.position, 0.0, rtol=0.0, atol=1e-12)
    assert layer.qp_failures == 1
    for _ in range(20):
        out = layer.step(np.array([0.0, 0.2, 0.0]))
    assert layer.qp_failures == 21 and np.all(np.isfinite(out.position))
    layer.set_boundary_enabled("left", False)  # one boundary: feasible again
    out = layer.step(np.array([0.0, 0.2, 0.0]))
    assert out.qp_ok and layer.qp_failures == 21


def test_non_finite_reference_takes_the_fallback():
    layer = one_boundary_layer(method="cbf")
    out = layer.step(np.array([np.nan, 0.0, 0.2]))
    assert not out.qp_ok
    assert np.all(np.isfinite(out.position))


def test_disabled_boundary_does_not_constrain_or_adapt():
    layer = one_boundary_layer()
    layer.set_boundary_enabled("b1", False)
    outs = run(layer, lambda t: CENTER, 1.5)
    assert np.linalg.norm(outs[-1].position - CENTER) < 1e-3
    assert not any(o.interaction[0] for o in outs)
    with pytest.raises(ConfigError, match="no boundary named 'b9'; boundaries: b1"):
        layer.set_boundary_enabled("b9", False)


def test_update_config_live_switches_method_and_resets_delta_h():
    layer = one_boundary_layer()
    run(layer, lambda t: CENTER, 2.0)
    assert layer.radii[0] < 0.05
    layer.update_config(layer.config.replace(method="cbf"))
    assert layer.radii[0] == 0.05
    layer.update_config(layer.config.replace(proxy_mass=3.0, u_max=50.0))
    out = layer.step(CENTER)
    assert np.all(np.abs(out.u_safe) <= 50.0 + 1e-9)


def test_per_boundary_adaptation_overrides():
    boundaries = [
        Boundary("a", CENTER, 0.05, adaptation={"delta_h_max": 0.01}),
        Boundary("b", CENTER + [0.0, 0.5, 0.0], 0.05),
    ]
    layer = SafetyLayer(SafetyConfig(), boundaries, [0.4, -0.15, 0.2])
    run(layer, lambda t: CENTER, 3.0)
    assert layer.radii[0] == pytest.approx(0.04, rel=1e-12, abs=1e-12)
    assert layer.params.delta_h_max == (0.01, 0.05)  # None default: the boundary's own r0


def test_bad_arguments_are_refused_with_the_allowed_range():
    with pytest.raises(ConfigError, match="method must be one of ia-acbf, cbf, apf, none"):
        SafetyConfig(method="mpc")
    with pytest.raises(ConfigError, match="proxy_mass must be > 0, got 0"):
        SafetyConfig(proxy_mass=0)
    with pytest.raises(ConfigError, match="c1 must be below c2"):
        SafetyConfig(c1=0.9, c2=0.5)
    with pytest.raises(ConfigError, match="alpha2 \\* dt must be below 1"):
        SafetyLayer(SafetyConfig(alpha2=600.0), [], [0, 0, 0])
    with pytest.raises(ConfigError, match="boundary names must be unique"):
        SafetyLayer(SafetyConfig(), [Boundary("a", CENTER, 0.1), Boundary("a", CENTER, 0.1)])
    with pytest.raises(ConfigError, match="unknown adaptation keys"):
        Boundary("a", CENTER, 0.1, adaptation={"speed": 1.0})


def test_direct_framework_acts_on_the_given_state():
    layer = one_boundary_layer(method="cbf", framework="direct")
    layer.set_state(np.array([0.4, -0.0505, 0.2]), np.array([0.0, 0.5, 0.0]))
    out = layer.step(CENTER)
    assert out.u_safe[1] < -10.0  # brakes hard: the state is about to cross


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_boundary_margin_grows_the_radius_and_keeps_delta_h_relative_to_r0(kernel):
    boundaries = [Boundary(name="b", center=np.array([0.4, 0.0, 0.2]), radius=0.05)]
    layer = SafetyLayer(SafetyConfig(method="cbf"), boundaries, [0.4, -0.15, 0.2], kernel=kernel)
    layer.set_boundary_margin("b", 0.025)
    assert layer.radii[0] == 0.05 + 0.025 and layer.margins[0] == 0.025
    for _ in range(2000):
        out = layer.step([0.4, 0.0, 0.2])
    assert out.position[1] == pytest.approx(-0.075, abs=1e-3)  # held at the grown boundary
    assert out.h_tilde[0] == pytest.approx(0.0, abs=1e-4)  # measured from r0 + margin
    assert out.delta_h[0] == 0.0 and layer.intention.delta_h[0] == 0.0
    layer.set_boundary_margin("b", 0.0)
    assert layer.radii[0] == 0.05 and layer.margins[0] == 0.0
    with pytest.raises(ConfigError, match="margin must be a finite number >= 0 m, got -0.01"):
        layer.set_boundary_margin("b", -0.01)
    with pytest.raises(ConfigError, match="no boundary named 'x'; boundaries: b"):
        layer.set_boundary_margin("x", 0.01)


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_margin_leaves_the_adaptation_relative_to_r0(kernel):
    """b shrinks while it has a margin: Delta h is reported from r0, saturated at r0."""
    boundaries = [
        Boundary(name="b", center=np.array([0.4, 0.0, 0.2]), radius=0.05),
        Boundary(name="c", center=np.array([0.4, 0.3, 0.2]), radius=0.05),
    ]
    layer = SafetyLayer(SafetyConfig(), boundaries, [0.4, -0.15, 0.2], kernel=kernel)
    for k in range(2500):
        if k == 400:
            layer.set_boundary_margin("b", 0.025)
        if k == 1800:
            layer.set_boundary_margin("b", 0.0)
        out = layer.step([0.4, 0.0, 0.2])
        if k == 1799:
            with_margin = out.delta_h[0], layer.radii[0]
    delta_h, radius = with_margin
    assert delta_h > 0.02  # b shrank despite the margin
    assert radius == 0.05 + 0.025 - delta_h
    assert out.delta_h[0] <= 0.05 == layer.params.delta_h_max[0]  # its own r0, not shifted
    assert layer.radii[0] == 0.05 - out.delta_h[0]


@pytest.mark.parametrize("kernel", KERNELS)
def test_set_boundary_radius_changes_r0_and_the_default_saturation(kernel):
    boundaries = [
        Boundary("a", CENTER, 0.05),
        Boundary("b", CENTER + [0.0, 0.5, 0.0], 0.05, adaptation={"delta_h_max": 0.01}),
    ]
    layer = SafetyLayer(SafetyConfig(), boundaries, [0.4, -0.15, 0.2], kernel=kernel)
    run(layer, lambda t: CENTER, 3.0)  # a shrinks towards its centre
    shrunk = layer.intention.delta_h[0]
    assert shrunk > 0.04
    layer.set_boundary_radius("a", 0.03)  # Delta h_max follows r0: Delta h is saturated to it
    assert layer.params.delta_h_max == (0.03, 0.01)
    assert layer.intention.delta_h[0] == 0.03 and layer.radii[0] == 0.0
    assert layer.boundaries[0].radius == 0.03
    layer.set_boundary_radius("b", 0.08)  # b's override stays
    assert layer.params.delta_h_max == (0.03, 0.01) and layer.radii[1] == 0.08
    layer.update_config(layer.config.replace(method="cbf"))
    assert list(layer.radii) == [0.03, 0.08]
    out = layer.step(CENTER)
    assert out.h_tilde[1] == pytest.approx(
        np.linalg.norm(out.position - layer.centers[1]) - 0.08, rel=1e-12, abs=1e-12
    )
    with pytest.raises(ConfigError, match="radius must be a finite number > 0 m, got 0.0"):
        layer.set_boundary_radius("a", 0.0)
    low = SafetyLayer(SafetyConfig(delta_h_min=0.02), boundaries[:1], kernel=kernel)
    with pytest.raises(ConfigError, match="boundary 'a': delta_h_max must be >= delta_h_min"):
        low.set_boundary_radius("a", 0.01)
    assert low.radii[0] == 0.05 - 0.0 and low.boundaries[0].radius == 0.05  # unchanged
