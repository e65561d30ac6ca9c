"""The safety QP against closed forms, and the closed-form fast path against OSQP."""

from __future__ import annotations

import numpy as np
import pytest

from sandbox.bench import safety_trace
from sandbox.safety import SafetyConfig, SafetyLayer, barrier_rows
from sandbox.safety.qp import QPFailure, SafetyQP, project_few


def as_rows(A):
    return [tuple(map(float, a)) for a in np.asarray(A, dtype=float)]


@pytest.mark.parametrize("force_osqp", [False, True])
def test_one_half_space_is_the_orthogonal_projection(force_osqp):
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, u_no = rng.normal(size=3), rng.normal(size=3) * 5
        b = a @ u_no + rng.uniform(0.1, 3.0)  # violated by u_no
        qp = SafetyQP(1)
        u = np.array(qp.solve(u_no.tolist(), as_rows([a]), [b], force_osqp=force_osqp).u)
        expected = u_no + (b - a @ u_no) / (a @ a) * a
        assert u == pytest.approx(expected, abs=1e-6)


def test_two_orthogonal_half_spaces_meet_at_the_corner():
    qp = SafetyQP(2)
    solution = qp.solve([0.0, 0.0, 0.0], as_rows([[1, 0, 0], [0, 1, 0]]), [1.0, 2.0])
    assert solution.u == pytest.approx((1.0, 2.0, 0.0))
    assert solution.path == "closed-form"
    osqp = qp.solve([0.0, 0.0, 0.0], as_rows([[1, 0, 0], [0, 1, 0]]), [1.0, 2.0],
                    force_osqp=True)  # fmt: skip
    assert osqp.u == pytest.approx((1.0, 2.0, 0.0), abs=1e-7)
    assert osqp.path == "osqp"


def test_a_safe_nominal_input_is_returned_untouched():
    qp = SafetyQP(2)
    solution = qp.solve([3.0, 1.0, -2.0], as_rows([[1, 0, 0], [0, 1, 0]]), [1.0, 0.5])
    assert solution.path == "free"
    assert solution.u == (3.0, 1.0, -2.0)


def test_three_active_rows_go_to_osqp():
    qp = SafetyQP(3)
    A = as_rows(np.eye(3))
    solution = qp.solve([0.0, 0.0, 0.0], A, [1.0, 2.0, 3.0])
    assert solution.path == "osqp"
    assert solution.u == pytest.approx((1.0, 2.0, 3.0), abs=1e-7)
    assert project_few([0.0, 0.0, 0.0], A, [1.0, 2.0, 3.0]) is None


def test_disabled_rows_do_not_constrain():
    qp = SafetyQP(2)
    A = as_rows([[1, 0, 0], [0, 1, 0]])
    for force in (False, True):
        u = qp.solve([0.0, 0.0, 0.0], A, [1.0, 2.0], [True, False], force_osqp=force).u
        assert u == pytest.approx((1.0, 0.0, 0.0), abs=1e-7)


def test_box_bound_is_respected():
    qp = SafetyQP(1, u_max=2.0)
    solution = qp.solve([0.0, 0.0, 0.0], as_rows([[1, 1, 0]]), [3.0])
    assert solution.u == pytest.approx((1.5, 1.5, 0.0), abs=1e-6)
    solution = qp.solve([5.0, 0.0, 0.0], as_rows([[0, 0, 1]]), [-1.0])
    assert solution.u == pytest.approx((2.0, 0.0, 0.0), abs=1e-6)


def test_infeasible_rows_raise():
    qp = SafetyQP(2)
    with pytest.raises(QPFailure, match="infeasible"):
        qp.solve([0.0, 0.0, 0.0], as_rows([[1, 0, 0], [-1, 0, 0]]), [1.0, 1.0])


def test_fast_path_equals_osqp_on_random_problems():
    rng = np.random.default_rng(5)
    solved = 0
    for _ in range(400):
        n = int(rng.integers(1, 7))
        A = rng.normal(size=(n, 3))
        x0 = rng.normal(size=3)
        b = A @ x0 - rng.uniform(0.0, 1.0, n)  # feasible: x0 satisfies every row
        u_no = rng.normal(size=3) * 3
        fast = project_few(u_no.tolist(), as_rows(A), b.tolist())
        if fast is None:
            continue
        solved += 1
        exact = SafetyQP(n).solve(u_no.tolist(), as_rows(A), b.tolist(), force_osqp=True).u
        assert fast == pytest.approx(exact, abs=1e-6)
    assert solved > 200  # most random problems have at most two active rows


@pytest.mark.parametrize("n_boundaries", [1, 4, 16])
def test_fast_path_equals_osqp_on_every_tick_of_the_benchmark_trace(n_boundaries):
    """The benchmark trace: the filter is active in about half the ticks."""
    trace = safety_trace(n_boundaries, steps=2500)
    config = SafetyConfig(method="ia-acbf")
    layer = SafetyLayer(config, trace.boundaries, trace.references[0], dt=trace.dt)
    reference_qp = SafetyQP(n_boundaries, eps=1e-8, fast_path=False)
    zeros = [(0.0, 0.0, 0.0)] * n_boundaries
    active = 0
    for p_ref in trace.references:
        rows = barrier_rows(layer.position.tolist(), layer.velocity.tolist(),
                            layer.centers.tolist(), zeros, zeros, layer.radii.tolist(),
                            mass=config.model_mass, alpha1=config.alpha1, alpha2=config.alpha2,
                            dt=trace.dt)  # fmt: skip
        out = layer.step(p_ref)
        assert out.qp_ok
        if out.solve_path == "free":
            continue
        active += 1
        exact = reference_qp.solve(out.u_nominal.tolist(), rows.A, rows.b, force_osqp=True).u
        assert out.u_safe == pytest.approx(np.array(exact), abs=1e-6)
    assert 0.3 < active / len(trace.references) < 0.8
