"""Safety methods: the registry, the kernels' methods, and a Python method through the layer
(installed as a plugin is: `method_plugin`)."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from method_plugin import install, uninstall

from sandbox.errors import ConfigError
from sandbox.registry import METHODS
from sandbox.safety import Boundary, FilterInput, SafetyConfig, SafetyLayer
from sandbox.safety.kernel import KERNEL_METHODS

needs_kernel = pytest.mark.needs_kernel("safety")  # tests/conftest.py


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """The demo methods installed (`method_plugin`), uninstalled after the test."""
    yield install(tmp_path, monkeypatch)
    uninstall(monkeypatch)


BOUNDARIES = [
    Boundary("a", np.array([0.4, 0.0, 0.2]), 0.05),
    Boundary("b", np.array([0.5, 0.1, 0.2]), 0.04),
]


def references(steps=600):
    """Into boundary a, through its surface, then away."""
    t = np.arange(steps) * 0.002
    x = 0.4 + 0.0 * t
    y = -0.15 + 0.25 * np.minimum(t, 0.8)
    return np.stack([x, y, np.full_like(t, 0.2)], axis=1)


def test_the_builtin_methods_are_the_kernels():
    builtin = [name for name in METHODS if METHODS.is_builtin(name)]
    assert builtin == [m for m in KERNEL_METHODS if m != "external"]
    assert all(METHODS[name].in_kernel for name in builtin)
    assert [name for name in builtin if METHODS[name].adapts] == ["ia-acbf"]


@needs_kernel
def test_the_c_kernel_says_which_methods_it_implements():
    assert importlib.import_module("sandbox.safety._kernel").METHODS == KERNEL_METHODS


def test_an_unknown_method_names_the_ones_there_are():
    with pytest.raises(
        ConfigError, match="method must be one of ia-acbf, cbf, apf, none, got 'mpc'"
    ):
        SafetyConfig(method="mpc")


def test_a_plugin_cannot_take_a_builtin_name_and_a_broken_one_breaks_nothing(plugin):
    infos = {p.name: p for p in METHODS.plugins}
    assert infos["passthrough"].error is None and infos["passthrough"].package == "demo-methods"
    assert infos["passthrough"].version == "1.2"
    assert infos["cbf"].error == "refused: 'cbf' is a built-in's name"
    assert METHODS["cbf"].in_kernel and METHODS["cbf"].plugin is None
    assert infos["broken"].error.startswith("failed to load: ModuleNotFoundError")
    assert "broken" not in METHODS and "passthrough" in METHODS


@pytest.mark.parametrize("kernel", ["python", pytest.param("c", marks=needs_kernel)])
def test_a_python_method_that_hands_u_no_through_is_the_none_method(plugin, kernel):
    refs = references()
    builtin = SafetyLayer(SafetyConfig(method="none"), BOUNDARIES, refs[0], kernel=kernel)
    python = SafetyLayer(SafetyConfig(method="passthrough"), BOUNDARIES, refs[0], kernel=kernel)
    for k, ref in enumerate(refs):
        a, b = builtin.step(ref), python.step(ref)
        for name in ("u_nominal", "u_safe", "position", "velocity", "h_tilde", "confidence"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (k, name)
        assert np.array_equal(a.delta_h, b.delta_h) and not np.any(b.delta_h)
        assert a.events == b.events
        assert b.solve_path == "method" and b.qp_ok
    assert len(plugin.SEEN) == len(refs)


def test_the_filter_input_is_the_tick_as_the_layer_has_it(plugin):
    refs = references(50)
    layer = SafetyLayer(SafetyConfig(method="passthrough"), BOUNDARIES, refs[0], dt=0.002)
    layer.set_boundary_margin("a", 0.01)
    layer.set_boundary_enabled("b", False)
    velocities = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    layer.set_boundary_centers([b.center for b in BOUNDARIES], velocities)
    for k, ref in enumerate(refs):
        before_p, before_v = layer.position, layer.velocity
        out = layer.step(ref)
        x: FilterInput = plugin.SEEN[-1]
        assert x.t == pytest.approx(k * 0.002, abs=1e-12) and x.dt == 0.002 and x.mass == 1.0
        assert np.array_equal(x.position, before_p) and np.array_equal(x.velocity, before_v)
        assert np.array_equal(x.reference, ref) and np.array_equal(x.nominal, out.u_nominal)
        assert x.names == ("a",)  # b is off
        assert np.array_equal(x.centers, [BOUNDARIES[0].center])
        assert np.array_equal(x.velocities, velocities[:1])
        assert np.array_equal(x.radii, [0.05 + 0.01])  # r0 + margin


@pytest.mark.parametrize("value", ["raise", "nan", "shape"])
def test_a_method_that_fails_brakes_the_proxy_and_is_named_once(plugin, value):
    refs = references(200)
    config = SafetyConfig(method="failing", options={"after": 0.1, "value": value})
    layer = SafetyLayer(config, BOUNDARIES, refs[0])
    failed_at = None
    for k, ref in enumerate(refs):
        velocity = layer.velocity
        out = layer.step(ref)
        if failed_at is None and not out.qp_ok:
            failed_at = k
        if failed_at is not None:  # the input that stops the proxy within the tick
            assert out.solve_path == "fallback"
            assert np.allclose(out.u_safe, -velocity / 0.002, rtol=1e-12, atol=1e-12)
            assert np.allclose(out.velocity, 0.0, atol=1e-12)
    assert failed_at == 50  # t = 0.1 s
    calls = len([x for x in plugin.SEEN if x.t >= 0.0])
    assert calls == 51  # never called again after it failed
    assert layer.method_error.startswith("method 'failing' (plugin demo-methods 1.2): ")
    assert layer.qp_failures == len(refs) - 50
    layer.update_config(layer.config.replace(method="cbf"))  # what serve does
    assert layer.method_error is None and layer.step(refs[-1]).qp_ok


def test_options_go_to_the_factory_and_its_refusal_is_a_config_error(plugin):
    with pytest.raises(ConfigError, match=r"unknown options \['speed'\]; allowed: gain"):
        SafetyLayer(SafetyConfig(method="passthrough", options={"speed": 1}), BOUNDARIES)
    SafetyLayer(SafetyConfig(method="passthrough", options={"gain": 2}), BOUNDARIES)


def test_a_method_registered_in_the_interpreter_runs_and_a_taken_name_is_refused(plugin):
    from sandbox.safety.methods import Method

    METHODS.register(Method("halved", "u_no halved", make=lambda options: Halved()))
    layer = SafetyLayer(SafetyConfig(method="halved"), BOUNDARIES, references(1)[0])
    out = layer.step(references(2)[1])
    assert np.array_equal(out.u_safe, 0.5 * out.u_nominal) and out.solve_path == "method"
    with pytest.raises(ConfigError, match="method 'cbf' is taken; taken: ia-acbf, cbf"):
        METHODS.register(Method("cbf", "not the kernel's", make=lambda options: Halved()))


class Halved:
    def filter(self, x: FilterInput) -> np.ndarray:
        return 0.5 * x.nominal


def test_a_python_method_is_kept_through_other_parameters_and_rebuilt_for_its_own(plugin):
    layer = SafetyLayer(SafetyConfig(method="passthrough"), BOUNDARIES, references(1)[0])
    first = layer._method
    layer.update_config(layer.config.replace(stiffness=300.0))
    assert layer._method is first  # its state survives a slider
    layer.update_config(layer.config.replace(options={"gain": 2}))
    assert layer._method is not first
