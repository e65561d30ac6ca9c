"""The two safety kernels (sandbox/safety/kernel.py): one interface, the same floats.

`PyKernel` on its own (its interface, its misuse), and the C kernel (`_kernel.c`) against
it: both run side by side on the same inputs and must agree on every field of every tick to
the bit: the benchmark traces with 1, 4 and 16 boundaries under every method, with the
follower known on some ticks, boundaries that move, switch off and on, grow by a margin and
change radius, and the configuration changed mid-run; and the braking fallback of an
infeasible QP. With the physical barriers (physical.py) on: the Panda hand's spheres and
random ones among moving sphere and box objects, the table, the workspace and the reach
sphere, the yaw turning (and blocked) and the gripper opening, under every method, with
pending() compared whenever a tick waits for the caller. Without the C kernel (not built,
or SANDBOX_PURE_PYTHON set) the comparisons are skipped and the rest runs on the Python
kernel.
"""

from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from sandbox._extensions import PURE_PYTHON_ENV, pure_python
from sandbox.bench import safety_trace
from sandbox.errors import ConfigError
from sandbox.safety import Boundary, SafetyConfig, SafetyLayer, StepResult, physical
from sandbox.safety import kernel as kernels
from sandbox.safety.config import field_names
from sandbox.safety.intention import Events
from sandbox.safety.kernel import (
    CONFIG_FIELDS,
    KERNEL_AVAILABLE,
    KERNEL_METHODS,
    RESULT_FIELDS,
    PyKernel,
)
from sandbox.safety.qp import QPFailure, SafetyQP

ARRAY_FIELDS = (
    "u_nominal",
    "u_safe",
    "position",
    "velocity",
    "h_tilde",
    "confidence",
    "delta_h",
    "interaction",
)

needs_kernel = pytest.mark.needs_kernel("safety")  # tests/conftest.py
#: Every kernel class this run has: the Python one, and the C one when available.
KERNEL_TYPES = [PyKernel] + ([kernels.CKernel] if KERNEL_AVAILABLE else [])
LAYER_KERNELS = ["python"] + (["c"] if KERNEL_AVAILABLE else [])


@pytest.mark.skipif(pure_python(), reason="SANDBOX_PURE_PYTHON is set: C extensions disabled")
def test_the_extension_is_built():
    """`pip install` compiles it here: fail loudly if the build silently stopped."""
    module = importlib.import_module("sandbox.safety._kernel")
    assert kernels.Kernel is module.Kernel is kernels.CKernel
    layer = SafetyLayer(SafetyConfig(), [Boundary("b", np.zeros(3), 0.1)], [0.3, 0.0, 0.0])
    assert layer.kernel == "c"  # the default


def test_the_environment_variable_turns_every_extension_off():
    """In a fresh interpreter: SANDBOX_PURE_PYTHON=1 selects the Python code everywhere."""
    code = (
        "from sandbox.safety import SafetyConfig, SafetyLayer\n"
        "from sandbox.safety import kernel\n"
        "from sandbox.follower import kernel as follower\n"
        "assert kernel.Kernel is kernel.PyKernel and not kernel.KERNEL_AVAILABLE\n"
        "assert follower.Chain is follower.PyChain and not follower.KERNEL_AVAILABLE\n"
        "assert follower.stable_pd is follower.py_stable_pd\n"
        "assert follower.Dynamics is follower.PyDynamics and follower.rate is follower.py_rate\n"
        "assert SafetyLayer(SafetyConfig()).kernel == 'python'\n"
        "try:\n"
        "    SafetyLayer(SafetyConfig(), kernel='c')\n"
        "except Exception as e:\n"
        "    print(type(e).__name__, e)\n"
    )
    env = {**os.environ, PURE_PYTHON_ENV: "1"}
    root = Path(__file__).resolve().parents[1]  # this checkout's sandbox, not an installed one
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True, check=True
    )
    assert out.stdout.startswith("ConfigError kernel='c' but the C kernel is not available")
    assert "SANDBOX_PURE_PYTHON is set; use 'auto' or 'python'" in out.stdout


def test_kernel_choice():
    boundaries = [Boundary("b", np.zeros(3), 0.1)]
    assert SafetyLayer(SafetyConfig(), boundaries, kernel="python").kernel == "python"
    with pytest.raises(ConfigError, match="kernel must be one of auto, python, c"):
        SafetyLayer(SafetyConfig(), boundaries, kernel="fortran")
    if not KERNEL_AVAILABLE:
        with pytest.raises(ConfigError, match="kernel='c' but the C kernel is not available"):
            SafetyLayer(SafetyConfig(), boundaries, kernel="c")


def test_result_and_config_fields_have_one_definition():
    """StepResult reads the result tuple by RESULT_FIELDS' names; configure takes
    SafetyConfig's own field names."""
    events = list(Events._fields)
    first = RESULT_FIELDS.index(events[0])
    assert list(RESULT_FIELDS[first : first + len(events)]) == events
    fields = [name for name in RESULT_FIELDS if name not in events] + ["events"]
    layer = SafetyLayer(
        SafetyConfig(), [Boundary("b", np.zeros(3), 0.1)], [0.3, 0.0, 0.0], kernel="python"
    )
    out = layer.step([0.2, 0.0, 0.0])
    for name in fields:  # each field is the item of that name
        if name == "events":
            assert out.events == Events(*out._raw[first : first + len(events)])
        else:
            assert np.array_equal(getattr(out, name), out._raw[RESULT_FIELDS.index(name)])
    items = {name: out._raw[RESULT_FIELDS.index(name)] for name in fields if name != "events"}
    assert StepResult(**items, events=out.events)._raw == out._raw  # the same order
    declared = field_names()
    assert set(CONFIG_FIELDS) <= set(declared)
    assert list(CONFIG_FIELDS) == [name for name in declared if name in CONFIG_FIELDS]


@needs_kernel
def test_the_c_kernel_exports_the_python_kernels_names():
    module = importlib.import_module("sandbox.safety._kernel")
    assert module.RESULT_FIELDS == RESULT_FIELDS
    assert module.CONFIG_FIELDS == CONFIG_FIELDS


def pair(config, boundaries, start, dt=0.002):
    return (
        SafetyLayer(config, boundaries, start, dt=dt, kernel="python"),
        SafetyLayer(config, boundaries, start, dt=dt, kernel="c"),
    )


def same(x, y) -> bool:
    """Equal shapes, dtypes and values, to the bit (NaN where the other is NaN)."""
    x, y = np.asarray(x), np.asarray(y)
    if x.shape != y.shape or x.dtype != y.dtype:
        return False
    if x.dtype.kind != "f":
        return bool(np.array_equal(x, y))
    return bool(
        np.array_equal(x, y, equal_nan=True) and np.array_equal(np.signbit(x), np.signbit(y))
    )


def same_raw(x, y) -> bool:
    """The raw tuples of two StepResults: equal types and values, floats to the bit (a NaN
    where the other has one)."""
    if type(x) is not type(y):
        return False
    if isinstance(x, tuple):
        return len(x) == len(y) and all(map(same_raw, x, y))
    if isinstance(x, float):
        return (
            x == y
            and math.copysign(1.0, x) == math.copysign(1.0, y)
            or (math.isnan(x) and math.isnan(y))
        )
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
    for name in ("position", "velocity", "centers", "radii", "margins", "enabled"):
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


def tremor(refs, rms=0.002, seed=5):
    """The references with 9-Hz tremor of `rms` per axis [m] added (sandbox/leader/operator.py)."""
    from sandbox.leader.operator import Tremor

    shake = Tremor(rms, 9.0, 0.002, seed=seed)
    return refs + np.array([shake.next() for _ in refs])


@needs_kernel
@pytest.mark.parametrize("intention_filter", ["lowpass-hysteresis", "none"])
@pytest.mark.parametrize(
    "method, recovery",  # recovery acts only where boundaries adapt
    [("ia-acbf", "safe"), ("ia-acbf", "paper"), ("cbf", "safe"), ("apf", "safe"), ("none", "safe")],
)
@pytest.mark.parametrize("n_boundaries", [1, 4, 16])
def test_c_and_python_agree_on_every_tick(n_boundaries, method, recovery, intention_filter):
    trace = safety_trace(n_boundaries, steps=2200)
    refs = scenario_references(trace)
    if intention_filter != "none":  # the filter has something to filter
        refs = tremor(refs)
    config = SafetyConfig(method=method, intention_filter=intention_filter, recovery=recovery)
    py, c = pair(config, trace.boundaries, refs[0], trace.dt)
    base = np.array([b.center for b in trace.boundaries])
    names = [b.name for b in trace.boundaries]
    paths: dict[str, int] = {}
    max_delta_h, held = 0.0, 0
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
                layer.update_config(
                    config.replace(alpha1=15.0, fast_path=k % 2 == 0, reference_acceleration=False)
                )
        if k == 2800:  # a barrier that assumes another mass than the proxy's
            for layer in (py, c):
                layer.update_config(layer.config.replace(proxy_mass=3.0, barrier_mass=1.0))
        if k == 2450:  # the intention filter's parameters, and switched mid-run
            for layer in (py, c):
                layer.update_config(
                    layer.config.replace(
                        intention_filter_hz=3.0,
                        h_ref_hysteresis=0.001,
                        intention_filter="none"
                        if intention_filter != "none"
                        else "lowpass-hysteresis",
                    )
                )
        if k == 2750:  # forgets the filters' state
            for layer in (py, c):
                layer.reset(layer.position)
        if k in (500, 1500):  # every boundary but the first grows (a held ball), then not
            for layer in (py, c):
                for name in names[1:]:
                    layer.set_boundary_margin(name, 0.012 if k == 500 else 0.0)
        if k in (1000, 2900):  # the first boundary is re-measured
            for layer in (py, c):
                layer.set_boundary_radius(names[0], 0.035 if k == 1000 else 0.05)
        out_py, out_c = py.step(p_ref, p_follower), c.step(p_ref, p_follower)
        assert_same_result(out_py, out_c, (k, method), public=k % 10 == 0)
        paths[out_py.solve_path] = paths.get(out_py.solve_path, 0) + 1
        max_delta_h = max(max_delta_h, out_c.delta_h[0])
        # Event 2 held past h_ref by the hysteresis (h~ is reported after Delta h moved by k)
        held += int(
            any(
                e and h > config.h_ref + 2e-4
                for e, h in zip(out_c.events.e2, out_c.h_tilde, strict=True)
            )
        )
    assert_same_state(py, c)
    if intention_filter != "none" and method in ("ia-acbf", "cbf"):
        assert held > 10  # the hysteresis acted
    if method in ("ia-acbf", "cbf"):  # every way of solving the QP was taken
        assert paths.get("free", 0) and paths.get("closed-form", 0) and paths.get("osqp", 0)
        if n_boundaries == 16:  # three or more active rows, without OSQP
            assert paths.get("active-set", 0)
    if method == "ia-acbf":  # the adaptation happened
        assert max_delta_h > 0.004  # 50+ ticks of shrinking


@needs_kernel
@settings(max_examples=60)
@given(
    offsets=st.lists(st.tuples(*[st.floats(-0.06, 0.06)] * 3), min_size=3, max_size=8),
    radii=st.lists(st.floats(0.02, 0.06), min_size=8, max_size=8),
    u_max=st.sampled_from([None, 40.0]),
    method=st.sampled_from(["ia-acbf", "cbf"]),
)
def test_c_and_python_agree_in_a_cluster_of_spheres(offsets, radii, u_max, method):
    """The proxy driven through the middle of overlapping (and nested) spheres, where three
    rows are often active at once: the active set, OSQP when it gives up or leaves the box,
    and the braking fallback when the rows are infeasible, alike in both kernels."""
    center = np.array([0.0, 0.0, 0.2])
    boundaries = [
        Boundary(f"b{i}", center + np.array(o), r)
        for i, (o, r) in enumerate(zip(offsets, radii, strict=False))
    ]
    start = center + np.array([0.0, 0.0, 0.25])
    py, c = pair(SafetyConfig(method=method, u_max=u_max), boundaries, start)
    paths = set()
    for k in range(300):
        s = min(1.0, k / 150.0)  # into the cluster and held there
        p_ref = start + s * (center - start) + 0.02 * math.sin(0.1 * k) * np.array([1, 0, 0])
        out_py, out_c = py.step(p_ref), c.step(p_ref)
        assert_same_result(out_py, out_c, k, public=False)
        paths.add(out_c.solve_path)
    for path in sorted(paths):
        event(path)
    assert_same_state(py, c)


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
    boundaries = [
        Boundary("left", np.array([-0.01, 0.0, 0.0]), 0.05),
        Boundary("right", np.array([0.01, 0.0, 0.0]), 0.05),
    ]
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
            assert out_py.solve_path == out_c.solve_path
            if k <= 20:
                assert out_c.solve_path == ("fallback" if k < 20 else then)
            else:  # feasible from now on: the closed form or OSQP, then free once braked
                assert out_c.solve_path != "fallback"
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


@pytest.mark.parametrize("kernel", LAYER_KERNELS)
def test_bad_inputs_are_refused_and_leave_the_state_alone(kernel):
    boundaries = [Boundary("b", np.array([0.4, 0.0, 0.2]), 0.05)]
    layer = SafetyLayer(SafetyConfig(), boundaries, [0.4, -0.15, 0.2], kernel=kernel)
    layer.step([0.4, 0.0, 0.2])
    before = (layer.position, layer.velocity, layer.ticks)
    for bad in ([0.4, 0.0], np.zeros((1, 3)), "abc", None, [0.4, "x", 0.2]):
        with pytest.raises((TypeError, ValueError)):
            layer.step(bad)
    with pytest.raises(ValueError):
        layer.step([0.4, 0.0, 0.2], [1.0, 2.0])
    assert np.array_equal(layer.position, before[0]) and np.array_equal(layer.velocity, before[1])
    assert layer.ticks == before[2]


def configured(kernel_type, r0=(0.05, 0.1), dt=0.002, **changes):
    """A kernel configured with SafetyConfig's defaults (and `changes`)."""
    config = SafetyConfig(**changes)
    kernel = kernel_type(list(r0), dt)
    kernel.configure(**{name: getattr(config, name) for name in CONFIG_FIELDS})
    return kernel


@pytest.mark.parametrize("kernel_type", KERNEL_TYPES)
def test_kernel_misuse_raises(kernel_type):
    kernel = kernel_type([0.05, 0.1], 0.002)
    assert (kernel.n, kernel.dt) == (2, 0.002)
    with pytest.raises(RuntimeError, match="configure"):
        kernel.step((0.0, 0.0, 0.0))
    with pytest.raises(RuntimeError, match="no tick is waiting"):
        kernel.finish(0.0, 0.0, 0.0, "osqp", True)
    with pytest.raises(RuntimeError, match="no tick is waiting"):
        kernel.pending()
    with pytest.raises(ValueError, match="centers must have 2 rows, got 1"):
        kernel.set_centers([(0, 0, 0)], [(0, 0, 0)] * 2, [(0, 0, 0)] * 2)
    with pytest.raises(ValueError, match="flags must have 2 values, got 1"):
        kernel.set_enabled([True])
    with pytest.raises(ValueError, match="margins must have 2 numbers, got 3"):
        kernel.set_margins([0.0, 0.0, 0.0])
    with pytest.raises(TypeError):
        kernel.set_r0([0.05, "x"])
    with pytest.raises(TypeError):
        kernel.set_params(*[(1.0, 1.0)] * 6)
    with pytest.raises(TypeError):
        kernel_type([0.05, "x"], 0.002)
    with pytest.raises(ValueError, match="dt must be a positive number"):
        kernel_type([0.05], 0.0)
    assert kernel.margins == (0.0, 0.0) and kernel.r0 == (0.05, 0.1)  # left as they were


@pytest.mark.parametrize("kernel_type", KERNEL_TYPES)
def test_configure_takes_exactly_the_config_fields(kernel_type):
    kernel = kernel_type([0.05], 0.002)
    config = {name: getattr(SafetyConfig(), name) for name in CONFIG_FIELDS}
    with pytest.raises(TypeError, match="configure\\(\\) missing keyword argument 'alpha1'"):
        kernel.configure(**{k: v for k, v in config.items() if k != "alpha1"})
    with pytest.raises(TypeError, match="unexpected keyword argument 'model_mass'"):
        kernel.configure(**config, model_mass=1.0)
    with pytest.raises(
        ValueError, match="method must be one of ia-acbf, cbf, apf, none, external, got .mpc."
    ):
        kernel.configure(**{**config, "method": "mpc"})
    with pytest.raises(ValueError, match="proxy_mass and barrier_mass must be positive"):
        kernel.configure(**{**config, "barrier_mass": 0.0})
    with pytest.raises(RuntimeError, match="configure"):  # nothing was configured
        kernel.step((0.0, 0.0, 0.0))
    kernel.configure(**config)
    assert kernel.step((0.1, 0.0, 0.0)) is not None


@pytest.mark.parametrize("kernel_type", KERNEL_TYPES)
def test_radius_is_r0_plus_margin_minus_delta_h(kernel_type):
    kernel = configured(kernel_type, method="cbf")  # cbf: Delta h is left as it is
    kernel.set_centers(
        [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], [(0.0, 0.0, 0.0)] * 2, [(0.0, 0.0, 0.0)] * 2
    )
    kernel.set_intention([False, True], [0.0, 0.5], [0.0, 0.1], [0.0, 0.6], [0.01, 0.02])
    kernel.set_margins([0.004, 0.0])
    kernel.set_r0([0.06, 0.1])
    assert kernel.r0 == (0.06, 0.1) and kernel.margins == (0.004, 0.0)
    assert kernel.radii == (0.06 + 0.004 - 0.01, 0.1 + 0.0 - 0.02)
    assert kernel.intention()[4] == (0.01, 0.02)  # Delta h is not shifted by the margin
    kernel.reset((0.2, 0.0, 0.0))
    raw = kernel.step((0.2, 0.0, 0.0))  # at rest where the reference is: it stays
    assert raw[RESULT_FIELDS.index("position")] == (0.2, 0.0, 0.0)
    h_tilde = raw[RESULT_FIELDS.index("h_tilde")]
    assert h_tilde[0] == math.sqrt(0.2 * 0.2) - (0.06 + 0.004 - 0.01)  # from that radius
    assert raw[RESULT_FIELDS.index("delta_h")] == (0.01, 0.02)


@needs_kernel
def test_the_kernels_agree_on_their_getters_and_setters():
    py, c = (configured(t, r0=(0.05, 0.1, 0.02)) for t in (PyKernel, kernels.CKernel))
    centers = [(0.4, 0.0, 0.2), (0.5, 0.1, 0.2), (0.3, -0.1, 0.25)]
    for kernel in (py, c):
        kernel.set_centers(centers, [(0.01, 0.0, 0.0)] * 3, [(0.0, 0.0, 0.1)] * 3)
        kernel.set_enabled([True, 0, 1])
        kernel.set_margins(np.array([0.0, 0.01, 0.003]))
        kernel.set_r0((0.04, 0.1, 0.025))
        kernel.set_state((0.4, -0.1, 0.2), [0.0, 0.3, 0.0])
    for name in ("n", "dt", "position", "velocity", "centers", "enabled", "r0", "margins", "radii"):
        assert getattr(py, name) == getattr(c, name), name
        assert same_raw(getattr(py, name), getattr(c, name)), name
    assert same_raw(py.intention(), c.intention())
    for p_ref in ([0.4, 0.0, 0.2], [0.4, 0.05, 0.2], [math.nan, 0.0, 0.2]):
        out_py, out_c = py.step(p_ref), c.step(p_ref)
        assert (out_py is None) == (out_c is None)
        if out_py is None:
            assert same_raw(py.pending(), c.pending())
            out_py, out_c = (k.finish(0.0, 0.0, 0.0, "fallback", False) for k in (py, c))
        assert same_raw(out_py, out_c)


@pytest.mark.parametrize("kernel", LAYER_KERNELS)
def test_intention_read_from_the_kernel_is_a_copy(kernel):
    layer = SafetyLayer(
        SafetyConfig(),
        [Boundary("b", np.array([0.4, 0.0, 0.2]), 0.05)],
        [0.4, -0.15, 0.2],
        kernel=kernel,
    )
    for _ in range(1500):
        layer.step([0.4, 0.0, 0.2])
    delta_h = layer.intention.delta_h[0]
    assert delta_h > 0 and layer.radii[0] == pytest.approx(0.05 - delta_h, rel=1e-12, abs=1e-12)
    layer.intention.delta_h[0] = 0.0  # a copy: the layer is unchanged
    assert layer.intention.delta_h[0] == delta_h


# -- the physical barriers (physical.py) ------------------------------------------------------

_MARGIN, _ACTIVE, _BLOCKED = (
    RESULT_FIELDS.index(name) for name in ("physical_margin", "physical_active", "yaw_blocked")
)
_SOLVE_PATH = RESULT_FIELDS.index("solve_path")


def physical_kernel(kernel_type, method="ia-acbf", u_max=None, r0=(0.04, 0.05)):
    """A kernel configured with SafetyConfig's defaults, the physical barriers on, and
    `method` (`external` is a kernel method, not a SafetyConfig one)."""
    config = SafetyConfig(method="cbf" if method == "external" else method, u_max=u_max)
    assert config.physical_barriers
    kernel = kernel_type(list(r0), 0.002)
    kernel.configure(
        **{**{name: getattr(config, name) for name in CONFIG_FIELDS}, "method": method}
    )
    return kernel


def physical_pair(method="ia-acbf", u_max=None, r0=(0.04, 0.05)):
    """PyKernel and the C kernel configured alike (`physical_kernel`)."""
    return [physical_kernel(t, method, u_max, r0) for t in (PyKernel, kernels.CKernel)]


class Caller:
    """What `SafetyLayer.step` does with a pending tick, for two kernels at once: the
    external method's input (u_no scaled by `gain`, or, on the ticks `fails` picks, a
    failure: the brake with qp_ok False), else OSQP on the rows in force (the brake when it
    fails). Both kernels must ask alike."""

    def __init__(self, u_max, mass=1.0, dt=0.002, gain=1.2, fails=lambda tick: False):
        self.u_max, self.mass, self.dt, self.gain, self.fails = u_max, mass, dt, gain, fails
        self.asked = self.again = 0

    def brake(self, kernel):
        k = -self.mass / self.dt
        u = [k * v for v in kernel.velocity]
        if self.u_max is not None:
            u = [min(max(x, -self.u_max), self.u_max) for x in u]
        return tuple(u), "fallback", False

    def answer(self, kernel, tick):
        target, A, b = kernel.pending()
        if kernel.awaiting_method:
            if self.fails(tick):
                return self.brake(kernel)
            return tuple(self.gain * x for x in target), "method", True
        if not (all(map(math.isfinite, target)) and all(map(math.isfinite, b))):
            return self.brake(kernel)
        try:
            solution = SafetyQP(len(A), u_max=self.u_max).solve(target, A, b, force_osqp=True)
        except QPFailure:
            return self.brake(kernel)
        return solution.u, solution.path, True

    def tick(self, py, c, p_ref, tick):
        """One tick of both kernels; their results (equal) and pending() agree to the bit."""
        raws = [py.step(p_ref), c.step(p_ref)]
        asked = 0
        while raws[0] is None or raws[1] is None:
            assert raws[0] is None and raws[1] is None, (tick, raws)
            assert py.awaiting_method is c.awaiting_method
            assert same_raw(py.pending(), c.pending()), (tick, py.pending(), c.pending())
            u, path, qp_ok = self.answer(py, tick)
            raws = [py.finish(*u, path, qp_ok), c.finish(*u, path, qp_ok)]
            asked += 1
        self.asked += asked > 0
        self.again += asked > 1
        assert raws[0] == raws[1], (tick, [(x, y) for x, y in zip(*raws, strict=True) if x != y])
        assert same_raw(raws[0], raws[1]), (tick, raws)
        return raws[0]


class Hand:
    """The gripper's yaw and opening as `SafetyLayer.step` hands them to the kernel: the yaw
    turns towards a reference at a bounded rate and stops where the kernel blocked it."""

    def __init__(self, yaw=0.0, opening=0.0):
        self.before = self.yaw = self.after = yaw
        self.opening, self.rate = opening, 0.0

    def send(self, kernels_, yaw_reference, rate=0.0, max_turn=0.004):
        self.rate = rate
        self.opening = min(0.04, max(0.0, self.opening + 0.002 * rate))
        self.after = self.yaw + max(-max_turn, min(max_turn, yaw_reference - self.yaw))
        for kernel in kernels_:
            kernel.set_hand(self.before, self.yaw, self.after, self.opening, self.rate)

    def commit(self, raw):
        self.before, self.yaw = self.yaw, self.yaw if raw[_BLOCKED] else self.after


@pytest.fixture
def physical_calls(monkeypatch):
    """How often the Python kernel grew U (`physical.grow`) and bounded the reach sphere's
    row (`physical.bound_reach`)."""
    calls = {"grow": 0, "bound_reach": 0}
    for name in calls:
        original = getattr(physical, name)

        def counted(*args, _original=original, _name=name):
            calls[_name] += 1
            return _original(*args)

        monkeypatch.setattr(physical, name, counted)
    return calls


PANDA_OBJECTS = (  # a ball to grasp, a box beside it, a ball in the air, one disabled
    ((0.0, 0.025, 0.0, 0.0), (0.5, 0.0, 0.025)),
    ((1.0, 0.04, 0.03, 0.05), (0.5, 0.16, 0.05)),
    ((0.0, 0.03, 0.0, 0.0), (0.5, -0.3, 0.15)),
    ((1.0, 0.05, 0.05, 0.05), (0.45, 0.05, 0.2)),
)


@needs_kernel
@pytest.mark.parametrize(
    "method, u_max",
    [("ia-acbf", None), ("cbf", 60.0), ("apf", None), ("none", None), ("external", None)],
)
def test_c_and_python_agree_with_the_panda_hand(method, u_max, physical_calls):
    """The Panda's 113 spheres (the fingers moving with the opening) down onto a ball, closing
    on it between the pads, away sideways while opening (the fingers leave it), turning
    against a box (the yaw blocked), out of the workspace and the reach sphere, and then a
    ball rolling at the resting proxy; a table, a disabled object, two boundaries."""
    from sandbox.follower.hand import collision_model

    model = collision_model()
    assert model.spheres.shape == (113, 7)
    py, c = physical_pair(method, u_max)
    shapes, centers = zip(*PANDA_OBJECTS, strict=True)
    at_rest = [(0.0, 0.0, 0.0)] * len(shapes)
    for kernel in (py, c):
        kernel.set_centers([(0.35, -0.15, 0.3), (0.65, 0.1, 0.35)], at_rest[:2], at_rest[:2])
        kernel.set_collision(model.spheres, model.gap)
        kernel.set_objects(shapes)
        kernel.set_object_centers(centers, at_rest, at_rest)
        kernel.set_object_enabled([True, True, True, False])
        kernel.set_limits(
            *physical.Limits(
                0.0, [0.2, -0.3, -np.inf], [0.72, 0.3, 0.5], [0, 0, 0.33], 0.8
            ).kernel_limits()
        )
        kernel.reset((0.5, 0.0, 0.25))
    assert py.object_centers == c.object_centers == centers
    caller, hand = Caller(u_max), Hand(opening=0.04)
    seen = {"blocked": 0, "active": 0, "between": 0, "paths": set()}
    for k in range(900):
        rate, yaw_reference = 0.0, 0.0
        if k < 200:  # down onto the ball, open
            p_ref = (0.5, 0.0, 0.25 - 0.225 * min(1.0, k / 150))
        elif k < 320:  # closing on it: between the pads, no barrier to the fingers
            p_ref, rate = (0.5, 0.0, 0.025), -0.15
        elif k < 480:  # off sideways, opening: the fingers leave the ball
            p_ref, rate = (0.5, -0.08 * min(1.0, (k - 320) / 80), 0.06), 0.1
        elif k < 650:  # up towards the box, turning
            p_ref, yaw_reference = (0.5, 0.09, 0.11), 1.2
        elif k < 780:  # out of the workspace and the reach
            p_ref, yaw_reference = (0.85, 0.0, 0.1 - 0.1 * math.sin(0.002 * k)), 0.3
        else:  # the ball in the air rolls at the resting proxy, the first one moves
            p_ref, yaw_reference = (0.55, -0.2, 0.15), 0.3
        if k == 780:
            for kernel in (py, c):
                kernel.set_object_centers(
                    [(0.75, -0.2, 0.15), *centers[1:]],
                    [(-0.4, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, 0.0, 0.0)],
                    [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.2), (0.0, 0.0, 0.0)],
                )
        hand.send((py, c), yaw_reference, rate)
        raw = caller.tick(py, c, p_ref, k)
        hand.commit(raw)
        seen["blocked"] += raw[_BLOCKED]
        seen["active"] += raw[_ACTIVE]
        seen["between"] += any(py._scene.between)
        seen["paths"].add(raw[_SOLVE_PATH])
    assert py.position == c.position and py.velocity == c.velocity
    # every part of the physical barriers acted
    assert seen["blocked"] and seen["active"] > 100 and seen["between"] > 100
    assert physical_calls["grow"] > 10
    if u_max is None:
        assert physical_calls["bound_reach"] > 10
    else:  # OSQP, and ticks where its answer needed more rows and OSQP again
        assert "osqp" in seen["paths"] and caller.again > 0
    if method == "external":
        assert caller.asked == 900 and "method" in seen["paths"]


@needs_kernel
@settings(max_examples=25, deadline=None)
@given(
    fixed=st.lists(
        st.tuples(*[st.floats(-0.04, 0.04)] * 3, st.floats(0.0, 0.02)), min_size=1, max_size=5
    ),
    fingers=st.lists(
        st.tuples(
            st.floats(-0.01, 0.01),
            st.floats(0.0, 0.01),
            st.floats(-0.03, 0.02),
            st.floats(0.003, 0.01),
        ),
        max_size=3,
    ),
    objects=st.lists(
        st.tuples(
            st.sampled_from([0.0, 1.0]),
            st.tuples(*[st.floats(0.01, 0.05)] * 3),
            st.tuples(st.floats(-0.12, 0.12), st.floats(-0.12, 0.12), st.floats(-0.05, 0.15)),
            st.tuples(*[st.floats(-0.3, 0.3)] * 3),
            st.booleans(),
        ),
        min_size=1,
        max_size=4,
    ),
    method=st.sampled_from(KERNEL_METHODS),
    u_max=st.sampled_from([None, 40.0]),
    turn=st.floats(-1.5, 1.5),
)
def test_c_and_python_agree_with_random_physical_barriers(
    fixed, fingers, objects, method, u_max, turn
):
    """Random spheres (fixed and fingers' pairs), sphere and box objects moving at random
    (with an acceleration on every other tick), some disabled, the table, the workspace and
    the reach sphere, the yaw turning and the gripper opening and closing, under every
    method: the same result on every tick, and the same pending() whenever one is asked."""
    spheres = [(0.04, 0.0, 0.02, 0.01, 0.0, 0.0, 0.0)]  # off the axis: the turn moves it
    spheres += [(x, y, z, r, 0.0, 0.0, 0.0) for x, y, z, r in fixed]
    for x, y, z, r in fingers:  # a pair, moving apart as the gripper opens
        spheres += [(x, y, z, r, 0.0, 1.0, 0.0), (x, -y, z, r, 0.0, -1.0, 0.0)]
    center = np.array([0.45, 0.0, 0.1])
    start = np.array([o[2] for o in objects]) + center
    velocities = [o[3] for o in objects]
    py, c = physical_pair(method, u_max)
    for kernel in (py, c):
        kernel.set_centers([(0.3, 0.2, 0.3), (0.6, -0.2, 0.2)], [(0.0,) * 3] * 2, [(0.0,) * 3] * 2)
        kernel.set_collision(spheres, (0.02, -0.03, 0.03))
        kernel.set_objects([(o[0], *o[1]) for o in objects])
        kernel.set_object_enabled([o[4] for o in objects])
        kernel.set_limits(0.0, (0.3, -0.16, -math.inf), (0.62, 0.16, 0.35), (0.0, 0.0, 0.3), 0.6)
        kernel.reset(tuple(center + [0.0, 0.0, 0.1]))
    caller = Caller(u_max, fails=lambda k: k % 53 == 17)
    hand = Hand(opening=0.02)
    for k in range(300):
        t = 0.002 * k
        accelerations = [(0.0, 0.0, -1.0 if k % 2 else 0.0)] * len(objects)
        for kernel in (py, c):
            kernel.set_object_centers(
                [tuple(s + t * np.array(v)) for s, v in zip(start, velocities, strict=True)],
                velocities,
                accelerations,
            )
        hand.send((py, c), turn, 0.05 * math.sin(7.0 * t))
        p_ref = center + [
            0.15 * math.sin(5.0 * t),
            0.12 * math.sin(3.0 * t),
            0.1 * math.cos(4.0 * t),
        ]
        raw = caller.tick(py, c, p_ref, k)
        hand.commit(raw)
        if raw[_BLOCKED]:
            event("yaw blocked")
        if raw[_ACTIVE]:
            event("a physical row active")
    if caller.again:
        event("pending twice in a tick")
    assert py.object_centers == c.object_centers
    assert py.position == c.position and py.velocity == c.velocity


@needs_kernel
def test_finish_may_ask_for_the_callers_solver_again(physical_calls):
    """A ball rushing at the resting proxy: its row pushes the input out of the box, OSQP's
    answer (in the box) is longer than the U the rows were chosen for, U grows and the
    projection needs OSQP again: `finish` returns None in both."""
    direction = np.array([1.0, 0.2, 0.0]) / math.hypot(1.0, 0.2)
    p0 = np.array([0.5, 0.0, 0.2])
    py, c = physical_pair("cbf", 20.0, r0=(0.04,))
    finished_twice = 0
    for speed in np.linspace(0.6, 0.85, 26):
        for kernel in (py, c):
            kernel.set_centers([(1.0, 1.0, 1.0)], [(0.0,) * 3], [(0.0,) * 3])
            kernel.set_collision([(0.0,) * 7], (0.0, 0.0, 0.0))
            kernel.set_objects([(0.0, 0.03, 0.0, 0.0), (0.0, 0.03, 0.0, 0.0)])
            kernel.set_object_centers(
                [tuple(p0 + 0.05 * direction), tuple(p0 - [0.0, 0.06, 0.0])],
                [tuple(-speed * direction), (0.0, 0.0, 0.0)],
                [(0.0, 0.0, 0.0)] * 2,
            )
            kernel.reset(tuple(p0))
        caller = Caller(20.0)
        raw = caller.tick(py, c, tuple(p0), 0)
        finished_twice += caller.again
        assert raw[_MARGIN] < math.inf
    assert finished_twice > 3


PHYSICAL_MISUSE = [  # (method, arguments, exception): 2 objects set up
    ("set_collision", ([(0.0,) * 6], (0.0, 0.0, 0.0)), ValueError),  # 6 numbers
    ("set_collision", ([(0.0,) * 7, (0.0,) * 8], (0.0, 0.0, 0.0)), ValueError),
    ("set_collision", ([(0.01,) * 7], (0.0, 0.0)), ValueError),  # a gap of 2
    ("set_collision", (5, (0.0, 0.0, 0.0)), TypeError),
    ("set_collision", ([5], (0.0, 0.0, 0.0)), TypeError),
    ("set_collision", ([[0.01] * 6 + ["x"]], (0.0, 0.0, 0.0)), TypeError),
    ("set_collision", ([(0.01,) * 7], None), TypeError),
    ("set_collision", ([(0.01,) * 7],), TypeError),  # one argument
    ("set_objects", ([(2.0, 0.1, 0.0, 0.0)],), ValueError),  # an unknown kind
    ("set_objects", ([(0.0, 0.1, 0.0, 0.0), (0.5, 0.1, 0.0, 0.0)],), ValueError),
    ("set_objects", ([(0.0, 0.1, 0.0)],), ValueError),
    ("set_objects", (None,), TypeError),
    ("set_objects", ([(0.0, "r", 0.0, 0.0)],), TypeError),
    ("set_object_centers", ([(0.1, 0.0, 0.0)], [(0.0,) * 3] * 2, [(0.0,) * 3] * 2), ValueError),
    ("set_object_centers", ([(0.1,) * 3] * 2, [(0.0, 0.0)] * 2, [(0.0,) * 3] * 2), ValueError),
    ("set_object_centers", ([(0.1,) * 3] * 2, [(0.0,) * 3] * 2, None), TypeError),
    ("set_object_centers", ([(0.1, "x", 0.0)] * 2, [(0.0,) * 3] * 2, [(0.0,) * 3] * 2), TypeError),
    ("set_object_enabled", ([True],), ValueError),
    ("set_object_enabled", ([True, False, True],), ValueError),
    ("set_object_enabled", (3,), TypeError),
    ("set_limits", (0.3, (0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 1.0), ValueError),
    ("set_limits", ("x", (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 1.0), TypeError),
    ("set_limits", (0.3, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), None), TypeError),
    ("set_limits", (0.3, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 7, 1.0), TypeError),
    ("set_hand", (0.5, 0.5, 0.6, 0.02, "fast"), TypeError),
    ("set_hand", (0.5, 0.5, 0.6, 0.02), TypeError),  # 4 arguments
]


def physical_scene(kernel):
    """A point robot with a finger pair near two objects, a table and a workspace."""
    kernel.set_centers([(1.0, 1.0, 1.0), (0.9, 1.0, 1.0)], [(0.0,) * 3] * 2, [(0.0,) * 3] * 2)
    kernel.set_collision(
        [(0.0, 0.0, 0.02, 0.01, 0.0, 0.0, 0.0), (0.0, 0.01, 0.0, 0.005, 0.0, 1.0, 0.0)],
        (0.02, -0.02, 0.02),
    )
    kernel.set_objects([(0.0, 0.03, 0.0, 0.0), (1.0, 0.02, 0.03, 0.04)])
    kernel.set_object_centers(
        [(0.45, 0.0, 0.1), (0.4, 0.05, 0.1)], [(0.0, 0.1, 0.0)] * 2, [(0.0,) * 3] * 2
    )
    kernel.set_limits(0.0, (0.2, -0.3, -math.inf), (0.7, 0.3, 0.5), (0.0, 0.0, 0.3), 0.7)
    kernel.set_hand(0.1, 0.1, 0.12, 0.01, 0.02)
    kernel.reset((0.45, 0.0, 0.15))


@pytest.mark.parametrize("kernel_type", KERNEL_TYPES)
def test_physical_setters_misuse_raises_and_leaves_the_state_alone(kernel_type):
    """Every bad call raises, changes nothing (a tick after them is a tick without them),
    and leaves a pending tick pending; every good call drops it."""
    kernel, reference = (physical_kernel(kernel_type, "cbf") for _ in range(2))
    for k in (kernel, reference):
        physical_scene(k)
    objects = kernel.object_centers
    for name, args, error in PHYSICAL_MISUSE:
        with pytest.raises(error):
            getattr(kernel, name)(*args)
    assert kernel.object_centers == objects
    for k in range(40):
        p_ref = (0.45, 0.01 * k, 0.12 - 0.004 * k)
        raws = [kernel.step(p_ref), reference.step(p_ref)]
        assert raws[0] == raws[1], (k, raws)
        if raws[0] is None:
            assert kernel.pending() == reference.pending()
            for k_ in (kernel, reference):
                k_.finish(0.0, 0.0, 0.0, "fallback", False)
    external = physical_kernel(kernel_type, "external")
    physical_scene(external)
    good = [
        ("set_collision", ([(0.0,) * 7], (0.0, 0.0, 0.0))),
        ("set_objects", ([(1.0, 0.1, 0.1, 0.1)] * 2,)),
        ("set_object_centers", ([(0.1,) * 3] * 2, [(0.0,) * 3] * 2, [(0.0,) * 3] * 2)),
        ("set_object_enabled", ([True, 0],)),
        ("set_limits", (-math.inf, (-math.inf,) * 3, (math.inf,) * 3, (0.0,) * 3, math.inf)),
        ("set_hand", (0.0, 0.0, 0.0, 0.0, 0.0)),
    ]
    for (name, args), bad in zip(good, (0, 8, 13, 17, 20, 24), strict=True):
        assert external.step((0.45, 0.0, 0.15)) is None and external.awaiting_method
        bad_name, bad_args, error = PHYSICAL_MISUSE[bad]
        assert bad_name == name
        with pytest.raises(error):
            getattr(external, name)(*bad_args)
        assert external.awaiting_method  # still pending
        getattr(external, name)(*args)
        assert not external.awaiting_method
        with pytest.raises(RuntimeError, match="no tick is waiting"):
            external.pending()
    assert external.object_centers == ((0.1, 0.1, 0.1),) * 2


@needs_kernel
def test_physical_setters_misuse_raises_alike_in_both():
    py, c = physical_pair("cbf")
    for kernel in (py, c):
        physical_scene(kernel)
    for name, args, _error in PHYSICAL_MISUSE:
        errors = []
        for kernel in (py, c):
            try:
                getattr(kernel, name)(*args)
            except (TypeError, ValueError) as e:
                errors.append(e)
        assert len(errors) == 2 and type(errors[0]) is type(errors[1]), (name, args, errors)
        # the messages too, but a 3-vector's length (the C reader adds what it got)
        if isinstance(errors[0], ValueError) and not str(errors[0]).endswith("have 3 numbers"):
            assert str(errors[0]) == str(errors[1]), (name, args)
    assert py.object_centers == c.object_centers
    assert same_raw(py.step((0.45, 0.0, 0.1)), c.step((0.45, 0.0, 0.1)))


@pytest.mark.parametrize("kernel_type", KERNEL_TYPES)
def test_a_turn_stopped_stays_stopped_when_the_callers_solver_fails(kernel_type):
    """The yaw's turn blocked by `physical.tick` on a tick the caller's OSQP then fails:
    the result says so (the scene's next yaw was set to the current one all the same)."""
    kernel = physical_kernel(kernel_type, "cbf", u_max=0.5, r0=(0.04,))
    kernel.set_centers([(1.0, 1.0, 1.0)], [(0.0,) * 3], [(0.0,) * 3])
    kernel.set_collision([(0.04, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    kernel.set_objects([(0.0, 0.02, 0.0, 0.0)])  # 5 mm from the sphere, on the turn's side
    kernel.set_object_centers([(0.54, 0.04, 0.2)], [(0.0,) * 3], [(0.0,) * 3])
    kernel.reset((0.5, 0.0, 0.2))
    kernel.set_hand(0.0, 0.0, 0.01, 0.0, 0.0)
    assert kernel.step((0.6, 0.0, 0.2)) is None  # u_no leaves the box: OSQP's
    raw = kernel.finish(0.0, 0.0, 0.0, "fallback", False)
    assert raw[_BLOCKED] is True and raw[RESULT_FIELDS.index("qp_ok")] is False
    assert kernel.step((0.6, 0.0, 0.2)) is None  # the hand as it was: no turn left to stop
    assert kernel.finish(0.0, 0.0, 0.0, "fallback", False)[_BLOCKED] is False


@pytest.mark.parametrize("method", ["apf", "none", "external"])
def test_a_non_finite_input_ends_the_tick_in_both(method):
    """No bound U holds a NaN input: the tick ends with it (U does not grow for ever), in
    both kernels alike."""
    results = []
    for kernel_type in KERNEL_TYPES:
        kernel = physical_kernel(kernel_type, method)
        physical_scene(kernel)
        raw = kernel.step((math.nan, 0.0, 0.2))
        if raw is None:
            assert kernel.awaiting_method
            raw = kernel.finish(math.nan, 0.0, 0.0, "method", True)
        assert math.isnan(raw[RESULT_FIELDS.index("u_safe")][0])
        results.append(raw)
    assert all(same_raw(results[0], raw) for raw in results)


@needs_kernel
@pytest.mark.parametrize(
    "spheres",
    [
        [(0.0,) * 7],  # a point: its lowest point is exactly 0
        [(0.0, 0.0, -0.0, 0.0, 0.0, 0.0, -0.0), (0.01, 0.0, 0.02, 0.01, 0.0, 0.0, 0.0)],
        [(0.0, 0.0, 0.01, 0.01, 0.0, 0.0, 1.0), (0.0, 0.0, 0.03, 0.01, 0.0, 0.0, 0.0)],
        [(0.02, 0.0, -0.01, 0.005, 0.0, 0.0, -1.0), (0.0, 0.01, 0.0, 0.004, 0.0, 1.0, 0.0)],
    ],
)
def test_the_table_finds_the_lowest_sphere_alike(spheres):
    """The table's row from the lowest sphere while the gripper opens and closes (spheres
    that rise or sink with it, and a lowest point of exactly +-0)."""
    py, c = physical_pair("cbf")
    for kernel in (py, c):
        kernel.set_collision(spheres, (0.0, 0.0, 0.0))
        kernel.set_limits(0.0, (-math.inf,) * 3, (math.inf,) * 3, (0.0,) * 3, math.inf)
        kernel.reset((0.4, 0.0, 0.02))
    caller, hand = Caller(None), Hand(opening=0.0)
    in_force = 0
    for k in range(200):
        hand.send((py, c), 0.0, 0.3 * math.cos(0.05 * k))
        raw = caller.tick(py, c, (0.4, 0.0, 0.02 - 0.03 * math.sin(0.03 * k)), k)
        hand.commit(raw)
        in_force += raw[_MARGIN] < math.inf
    assert in_force > 10
