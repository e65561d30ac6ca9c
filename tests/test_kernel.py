"""The C kernel (sandbox/safety/_kernel.c) against the pure-Python tick it transcribes.

Both paths run side by side on the same inputs and must agree on every field of every tick:
the benchmark traces with 1, 4 and 16 boundaries under every method, with the follower
known on some ticks, boundaries that move, switch off and on, and the configuration changed
mid-run; and the braking fallback of an infeasible QP.
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from sandbox.bench import safety_trace
from sandbox.errors import ConfigError
from sandbox.safety import Boundary, SafetyConfig, SafetyLayer
from sandbox.safety.layer import KERNEL_AVAILABLE

TOL = 1e-12
ARRAY_FIELDS = ("u_nominal", "u_safe", "position", "velocity", "h_tilde", "confidence",
                "delta_h", "interaction")  # fmt: skip

needs_kernel = pytest.mark.skipif(not KERNEL_AVAILABLE, reason="C kernel not built")


def test_the_extension_is_built():
    """`pip install` compiles it here: fail loudly if the build silently stopped."""
    module = importlib.import_module("sandbox.safety._kernel")
    assert hasattr(module, "Kernel")
    layer = SafetyLayer(SafetyConfig(), [Boundary("b", np.zeros(3), 0.1)], [0.3, 0.0, 0.0])
    assert layer.kernel == "c"  # the default


def test_kernel_choice():
    boundaries = [Boundary("b", np.zeros(3), 0.1)]
    assert SafetyLayer(SafetyConfig(), boundaries, kernel="python").kernel == "python"
    with pytest.raises(ConfigError, match="kernel must be one of auto, python, c"):
        SafetyLayer(SafetyConfig(), boundaries, kernel="fortran")


def pair(config, boundaries, start, dt=0.002):
    return (SafetyLayer(config, boundaries, start, dt=dt, kernel="python"),
            SafetyLayer(config, boundaries, start, dt=dt, kernel="c"))  # fmt: skip


def same(x, y) -> bool:
    """Equal shapes and dtypes, values within TOL (NaN where the other is NaN)."""
    x, y = np.asarray(x), np.asarray(y)
    return (x.shape == y.shape and x.dtype == y.dtype
            and np.allclose(x.astype(float), y.astype(float), rtol=0.0, atol=TOL,
                            equal_nan=True))  # fmt: skip


def same_raw(x, y) -> bool:
    """The raw tuples of two StepResults: equal types, floats within TOL (NaN as NaN)."""
    if type(x) is not type(y):
        return False
    if isinstance(x, tuple):
        return len(x) == len(y) and all(map(same_raw, x, y))
    if isinstance(x, float):
        return abs(x - y) <= TOL or (math.isnan(x) and math.isnan(y))
    return x == y


def assert_same_result(a, b, where, public=True):
    """Every field of two StepResults; `public=False`: their raw tuples only (faster)."""
    assert same_raw(a._raw, b._raw), (where, a._raw, b._raw)
    if not public:
        return
    for name in ARRAY_FIELDS:
        assert same(getattr(a, name), getattr(b, name)), (where, name)
    ea, eb = a.events, b.events
    assert (ea.e1, ea.e2, ea.e3, ea.e4) == (eb.e1, eb.e2, eb.e3, eb.e4), (where, ea, eb)
    assert same(ea.rho, eb.rho), (where, ea.rho, eb.rho)
    assert ea.interaction == eb.interaction
    assert a.qp_ok is b.qp_ok and a.solve_path == b.solve_path, (where, a.solve_path)


def assert_same_state(a, b):
    for name in ("position", "velocity", "centers", "radii", "enabled"):
        assert same(getattr(a, name), getattr(b, name)), name
    ia, ib = a.intention, b.intention
    for name in ("growing", "c0", "t", "confidence", "delta_h"):
        assert same(getattr(ia, name), getattr(ib, name)), name
    assert a.params == b.params
    assert (a.qp_failures, a.ticks, a.qp.osqp_calls) == (b.qp_failures, b.ticks, b.qp.osqp_calls)


def scenario_references(trace):
    """The benchmark trace with the reference held 1.4 s inside the first boundary in the
    middle, long enough for IA-ACBF to shrink it (its legs alone are too short)."""
    refs = trace.references
    hold = np.repeat(trace.boundaries[0].center[None, :], 700, axis=0)
    return np.concatenate([refs[:900], hold, refs[900:2200]])


def moving_centers(base, k, dt):
    """Centres on small circles: positions, velocities and accelerations at tick k."""
    w, amp = 2.0 * math.pi * 0.8, 0.01
    t = k * dt
    phase = np.arange(len(base))[:, None] * np.array([0.0, 0.7, 1.4])
    pos = base + amp * np.sin(w * t + phase)
    vel = amp * w * np.cos(w * t + phase)
    acc = -amp * w * w * np.sin(w * t + phase)
    return pos, vel, acc


@needs_kernel
@pytest.mark.parametrize("method", ["ia-acbf", "cbf", "apf", "none"])
@pytest.mark.parametrize("n_boundaries", [1, 4, 16])
def test_c_and_python_agree_on_every_tick(n_boundaries, method):
    trace = safety_trace(n_boundaries, steps=2200)
    refs = scenario_references(trace)
    config = SafetyConfig(method=method)
    py, c = pair(config, trace.boundaries, refs[0], trace.dt)
    base = np.array([b.center for b in trace.boundaries])
    names = [b.name for b in trace.boundaries]
    paths: dict[str, int] = {}
    max_delta_h = 0.0
    for k, p_ref in enumerate(refs):
        # the follower: unknown on some ticks, near the proxy (E1) or far from it on others
        if k % 7 in (0, 1):
            p_follower = None
        else:  # E1 fails on a few ticks in a hundred: 3 cm off
            offset = 0.03 if k % 97 < 3 else 0.002 * (k % 5)
            p_follower = py.position + np.array([offset, -0.5 * offset, 0.0])
        if 2000 <= k < 2600:  # the boundaries move (a carried object, perception)
            pos, vel, acc = moving_centers(base, k, trace.dt)
            for layer in (py, c):
                layer.set_boundary_centers(pos, vel, None if k % 2 else acc)
        elif k == 2600:
            for layer in (py, c):
                layer.set_boundary_centers(base)
        if k in (300, 1900):
            for layer in (py, c):
                layer.set_boundary_enabled(names[-1], False)
        if k in (700, 2300):
            for layer in (py, c):
                layer.set_boundary_enabled(names[-1], True)
        if k == 1200:  # a box on u: OSQP whenever the projection leaves it
            for layer in (py, c):
                layer.update_config(config.replace(u_max=25.0, stiffness=300.0))
        if k == 2700:
            for layer in (py, c):
                layer.update_config(config.replace(alpha1=15.0, fast_path=k % 2 == 0,
                                                   reference_acceleration=False))  # fmt: skip
        if k == 2800:  # a barrier that assumes another mass than the proxy's
            for layer in (py, c):
                layer.update_config(layer.config.replace(proxy_mass=3.0, barrier_mass=1.0))
        out_py, out_c = py.step(p_ref, p_follower), c.step(p_ref, p_follower)
        assert_same_result(out_py, out_c, (k, method), public=k % 10 == 0)
        paths[out_py.solve_path] = paths.get(out_py.solve_path, 0) + 1
        max_delta_h = max(max_delta_h, out_c.delta_h[0])
    assert_same_state(py, c)
    if method in ("ia-acbf", "cbf"):  # every way of solving the QP was taken
        assert paths.get("free", 0) and paths.get("closed-form", 0) and paths.get("osqp", 0)
    if method == "ia-acbf":  # the adaptation happened
        assert max_delta_h > 0.004  # 50+ ticks of shrinking


@needs_kernel
def test_method_switches_mid_run_agree():
    trace = safety_trace(4, steps=1500)
    refs = scenario_references(trace)
    py, c = pair(SafetyConfig(), trace.boundaries, refs[0], trace.dt)
    for k, p_ref in enumerate(refs):
        if k % 400 == 399:
            method = ("cbf", "apf", "none", "ia-acbf")[(k // 400) % 4]
            for layer in (py, c):
                layer.update_config(layer.config.replace(method=method))
            assert_same_state(py, c)
        assert_same_result(py.step(p_ref), c.step(p_ref), k, public=k % 10 == 0)
    assert_same_state(py, c)


@needs_kernel
def test_state_setters_agree():
    trace = safety_trace(4, steps=600)
    py, c = pair(SafetyConfig(framework="direct"), trace.boundaries, trace.references[0])
    for k, p_ref in enumerate(trace.references):
        if k % 50 == 10:  # the direct framework: the robot's own state
            for layer in (py, c):
                layer.set_state(layer.position + 0.001, layer.velocity * 0.5)
        if k == 300:
            for layer in (py, c):
                layer.reset(trace.references[k])
        assert_same_result(py.step(p_ref), c.step(p_ref), k)
    assert_same_state(py, c)


@needs_kernel
def test_a_disabled_boundary_is_not_interacted_with_in_either():
    center = np.array([0.4, 0.0, 0.2])
    boundaries = [Boundary("a", center, 0.05), Boundary("b", center + [0.0, 0.02, 0.0], 0.05)]
    py, c = pair(SafetyConfig(), boundaries, [0.4, -0.15, 0.2])
    for layer in (py, c):
        layer.set_boundary_enabled("a", False)
    for k in range(1000):
        out_py, out_c = py.step(center), c.step(center)
        assert_same_result(out_py, out_c, k, public=k % 10 == 0)
        assert not out_c.interaction[0]
    assert out_c.events.e2[0] and max(c.intention.delta_h) > 0  # b shrank, a did not
    assert c.intention.delta_h[0] == 0.0
    assert_same_state(py, c)


@needs_kernel
def test_infeasible_qp_takes_the_same_fallback_in_both():
    """tests/test_layer.py's two overlapping boundaries pushing opposite ways."""
    boundaries = [Boundary("left", np.array([-0.01, 0.0, 0.0]), 0.05),
                  Boundary("right", np.array([0.01, 0.0, 0.0]), 0.05)]  # fmt: skip
    for u_max, then in ((None, "closed-form"), (50.0, "osqp")):  # 50 N: the brake is clipped
        py, c = pair(SafetyConfig(method="cbf", u_max=u_max), boundaries, np.zeros(3))
        for layer in (py, c):
            layer.set_state(np.zeros(3), np.array([0.3, 0.0, 0.0]))
        for k in range(25):
            if k == 20:  # one boundary: feasible again
                for layer in (py, c):
                    layer.set_boundary_enabled("left", False)
            out_py, out_c = py.step([0.0, 0.2, 0.0]), c.step(np.array([0.0, 0.2, 0.0]))
            assert_same_result(out_py, out_c, k)
            assert out_c.solve_path == ("fallback" if k < 20 else then if k == 20 else
                                        out_c.solve_path)  # fmt: skip
            assert out_c.qp_ok is (k >= 20)
        assert py.qp_failures == c.qp_failures == 20
        assert_same_state(py, c)


@needs_kernel
def test_non_finite_reference_takes_the_same_fallback():
    boundaries = [Boundary("b", np.array([0.4, 0.0, 0.2]), 0.05)]
    py, c = pair(SafetyConfig(method="cbf"), boundaries, [0.4, -0.15, 0.2])
    for p_ref in ([0.4, 0.0, 0.2], [math.nan, 0.0, 0.2], [0.4, 0.0, 0.2], [0.4, 0.0, 0.2]):
        out_py, out_c = py.step(p_ref), c.step(p_ref)
        assert out_py.solve_path == out_c.solve_path
        assert_same_result(out_py, out_c, p_ref)
    assert py.qp_failures == c.qp_failures >= 1


@needs_kernel
def test_inputs_of_any_numeric_kind_are_read_alike():
    boundaries = [Boundary("b", np.array([0.4, 0.0, 0.2]), 0.05)]
    py, c = pair(SafetyConfig(), boundaries, [0.4, -0.15, 0.2])
    grid = np.array([[0.4, 0.0, 0.2, 0.3, 0.1, 0.1]])
    references = [
        np.array([0.4, -0.1, 0.2]),  # float64 array
        np.array([0.4, -0.1, 0.2], dtype=np.float32),  # another dtype: read as a sequence
        grid[0, ::2],  # a strided view
        (0.4, -0.05, 0.2),
        [0, 0, 0],  # ints
        np.array([1, 0, 0]),
    ]
    for p_ref in references:
        assert_same_result(py.step(p_ref, p_ref), c.step(p_ref, p_ref), p_ref)


@needs_kernel
def test_bad_inputs_are_refused_and_leave_the_state_alone():
    boundaries = [Boundary("b", np.array([0.4, 0.0, 0.2]), 0.05)]
    layer = SafetyLayer(SafetyConfig(), boundaries, [0.4, -0.15, 0.2], kernel="c")
    layer.step([0.4, 0.0, 0.2])
    before = (layer.position, layer.velocity, layer.ticks)
    for bad in ([0.4, 0.0], np.zeros((1, 3)), "abc", None, [0.4, "x", 0.2]):
        with pytest.raises((TypeError, ValueError)):
            layer.step(bad)
    with pytest.raises(ValueError):
        layer.step([0.4, 0.0, 0.2], [1.0, 2.0])
    assert np.array_equal(layer.position, before[0]) and np.array_equal(layer.velocity, before[1])
    assert layer.ticks == before[2]


@needs_kernel
def test_kernel_misuse_raises():
    from sandbox.safety._kernel import Kernel

    kernel = Kernel([0.05, 0.1])
    assert kernel.n == 2
    with pytest.raises(RuntimeError, match="configure"):
        kernel.step((0.0, 0.0, 0.0))
    with pytest.raises(RuntimeError, match="no tick is waiting"):
        kernel.finish(0.0, 0.0, 0.0, "osqp", True)
    with pytest.raises(RuntimeError, match="no tick is waiting"):
        kernel.pending()
    with pytest.raises(ValueError, match="3 rows, got 2|2 rows"):
        kernel.set_centers([(0, 0, 0)], [(0, 0, 0)] * 2, [(0, 0, 0)] * 2)
    with pytest.raises(ValueError):
        kernel.set_enabled([True])
    with pytest.raises(TypeError):
        kernel.set_params(*[(1.0, 1.0)] * 6)
    with pytest.raises(TypeError):
        Kernel([0.05, "x"])


@needs_kernel
def test_intention_read_from_the_kernel_is_a_copy():
    layer = SafetyLayer(
        SafetyConfig(), [Boundary("b", np.array([0.4, 0.0, 0.2]), 0.05)], [0.4, -0.15, 0.2],
        kernel="c",
    )  # fmt: skip
    for _ in range(1500):
        layer.step([0.4, 0.0, 0.2])
    delta_h = layer.intention.delta_h[0]
    assert delta_h > 0 and layer.radii[0] == pytest.approx(0.05 - delta_h)
    layer.intention.delta_h[0] = 0.0  # a copy: the layer is unchanged
    assert layer.intention.delta_h[0] == delta_h
