"""The safety QP against closed forms, and the closed form and the active set against OSQP."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from sandbox.bench import safety_trace
from sandbox.safety import SafetyConfig, SafetyLayer, barrier_rows
from sandbox.safety.qp import QPFailure, SafetyQP, project_few, solve_active_set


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
    osqp = qp.solve([0.0, 0.0, 0.0], as_rows([[1, 0, 0], [0, 1, 0]]), [1.0, 2.0], force_osqp=True)
    assert osqp.u == pytest.approx((1.0, 2.0, 0.0), abs=1e-7)
    assert osqp.path == "osqp"


def test_a_safe_nominal_input_is_returned_untouched():
    qp = SafetyQP(2)
    solution = qp.solve([3.0, 1.0, -2.0], as_rows([[1, 0, 0], [0, 1, 0]]), [1.0, 0.5])
    assert solution.path == "free"
    assert solution.u == (3.0, 1.0, -2.0)


def test_three_active_rows_take_the_active_set():
    qp = SafetyQP(3)
    A = as_rows(np.eye(3))
    solution = qp.solve([0.0, 0.0, 0.0], A, [1.0, 2.0, 3.0])
    assert solution.path == "active-set"
    assert solution.u == (1.0, 2.0, 3.0)
    assert project_few([0.0, 0.0, 0.0], A, [1.0, 2.0, 3.0]) is None
    osqp = qp.solve([0.0, 0.0, 0.0], A, [1.0, 2.0, 3.0], force_osqp=True)
    assert osqp.path == "osqp"
    assert osqp.u == pytest.approx((1.0, 2.0, 3.0), abs=1e-7)


def test_the_active_set_drops_a_row_that_stops_binding():
    """Row 0 is the most violated at u_no but not active at the answer: a partial step drops
    it once rows 1 to 3 (a corner) hold."""
    A = as_rows([[1, 1, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    b = [3.0, 2.0, 2.0, 2.0]
    status, u = solve_active_set([0.0, 0.0, 0.0], A, b)
    assert status == "solved"
    assert u == pytest.approx((2.0, 2.0, 2.0), abs=1e-12)


def test_the_active_set_reports_infeasible_and_dependent_rows():
    # opposite half-spaces with a gap between them
    assert solve_active_set([0.0, 0.0, 0.0], as_rows([[1, 0, 0], [-1, 0, 0]]), [1.0, 1.0]) == (
        "infeasible",
        None,
    )
    # three rows in a plane bounding nothing around the origin, and a fourth outside them
    A = as_rows([[1, 0, 0], [0, 1, 0], [-1, -1, 0]])
    assert solve_active_set([0.0, 0.0, 0.0], A, [1.0, 1.0, -1.0])[0] == "infeasible"
    # a row repeated: dependent but consistent
    status, u = solve_active_set([0.0, 0.0, 0.0], as_rows([[1, 0, 0], [2, 0, 0]]), [1.0, 2.0])
    assert status == "solved"
    assert u == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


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
        rows = barrier_rows(
            layer.position.tolist(),
            layer.velocity.tolist(),
            layer.centers.tolist(),
            zeros,
            zeros,
            layer.radii.tolist(),
            mass=config.model_mass,
            alpha1=config.alpha1,
            alpha2=config.alpha2,
            dt=trace.dt,
        )
        out = layer.step(p_ref)
        assert out.qp_ok
        if out.solve_path == "free":
            continue
        active += 1
        exact = reference_qp.solve(out.u_nominal.tolist(), rows.A, rows.b, force_osqp=True).u
        assert out.u_safe == pytest.approx(np.array(exact), abs=1e-6)
    assert 0.3 < active / len(trace.references) < 0.8


def assert_agrees_with_osqp(u_no, A, b):
    """solve_active_set against OSQP on the rows A u >= b: the same answer within 1e-6 with
    floors (1 N, or the bounds' size), and infeasible exactly when OSQP finds no solution."""
    status, u = solve_active_set(u_no, A, b)
    event(status)
    event(f"{project_few(u_no, A, b) is None and 'not ' or ''}in closed form")
    try:
        exact = SafetyQP(len(A), fast_path=False).solve(u_no, A, b, force_osqp=True).u
    except QPFailure:
        # OSQP ran out of iterations, or called a set infeasible that holds within its
        # tolerance (nearly parallel rows): the active set's answer must satisfy every row
        if status == "solved":
            assert u is not None
            scale = max(1.0, max(abs(bi) for bi in b))
            assert min(np.asarray(A) @ np.asarray(u) - np.asarray(b)) >= -1e-9 * scale
        return status
    assert status != "infeasible", exact
    if status == "solved":
        assert u is not None
        floor = max(1.0, float(np.max(np.abs(exact))), float(np.max(np.abs(b))))
        assert np.asarray(u) == pytest.approx(np.asarray(exact), abs=1e-6 * floor)
    return status


@settings(max_examples=300)
@given(
    n=st.integers(1, 16),
    seed=st.integers(0, 2**32 - 1),
    feasible=st.booleans(),
)
def test_active_set_equals_osqp_on_random_rows(n, seed, feasible):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, 3))
    # feasible: a point satisfies every row
    b = A @ rng.normal(size=3) - rng.uniform(0.0, 1.0, n) if feasible else rng.normal(size=n) * 3
    assert_agrees_with_osqp((rng.normal(size=3) * 3).tolist(), as_rows(A), b.tolist())


@settings(max_examples=300)
@given(
    n=st.integers(2, 9),
    n_directions=st.integers(1, 3),
    log_noise=st.floats(-9.0, -2.0),
    flip=st.booleans(),
    feasible=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_active_set_on_nearly_dependent_rows(n, n_directions, log_noise, flip, feasible, seed):
    """Rows that are small perturbations of one to three directions (and their opposites):
    the dependent and nearly dependent active sets the method must detect."""
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(n_directions, 3))
    A = directions[rng.integers(0, n_directions, n)] + rng.normal(size=(n, 3)) * 10.0**log_noise
    if flip:
        A[rng.random(n) < 0.3] *= -1.0
    b = A @ rng.normal(size=3) - rng.uniform(0.0, 1.0, n) if feasible else rng.normal(size=n) * 3
    status = assert_agrees_with_osqp((rng.normal(size=3) * 3).tolist(), as_rows(A), b.tolist())
    if feasible:
        assert status != "infeasible"


unit = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: math.hypot(*v) > 0.1)


@settings(max_examples=300)
@given(
    spheres=st.lists(
        st.tuples(unit, st.floats(0.0, 1.2), st.floats(0.02, 0.1)), min_size=1, max_size=16
    ),
    nested=st.booleans(),
    velocity=st.tuples(*[st.floats(-0.5, 0.5)] * 3),
    u_no=st.tuples(*[st.floats(-200.0, 200.0)] * 3),
)
def test_active_set_equals_osqp_on_barrier_rows(spheres, nested, velocity, u_no):
    """Barrier rows of spheres around the proxy at the origin, which is on (distance factor
    1), inside (< 1) or outside (> 1) each of them; overlapping, and nested when asked (every
    sphere's centre at the first's, inside it)."""
    centers, radii = [], []
    for direction, factor, radius in spheres:
        d = np.asarray(direction) / math.hypot(*direction)
        if nested and centers:
            centers.append(centers[0])
            radii.append(radius * 0.5)
        else:
            centers.append((d * factor * radius).tolist())
            radii.append(radius)
    assume(all(math.dist(c, (0.0, 0.0, 0.0)) > 1e-3 for c in centers))  # a defined normal
    zeros = [(0.0, 0.0, 0.0)] * len(centers)
    rows = barrier_rows(
        [0.0, 0.0, 0.0],
        list(velocity),
        centers,
        zeros,
        zeros,
        radii,
        mass=1.0,
        alpha1=30.0,
        alpha2=30.0,
        dt=0.001,
    )
    assert_agrees_with_osqp(list(u_no), list(rows.A), list(rows.b))
