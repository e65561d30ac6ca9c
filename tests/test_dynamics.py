"""The follower's rigid-body dynamics (sandbox/follower/kernel.py `PyDynamics`, C `Dynamics`).

Checked against PyBullet's own `calculateInverseDynamics` and `calculateMassMatrix` on the
loaded Panda, for both the C and the Python version, and the C version against the Python
one to the bit.
"""

from __future__ import annotations

import importlib

import numpy as np
import pybullet_data
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox._extensions import pure_python
from sandbox.follower import kernel
from sandbox.follower.panda import PandaGains
from sandbox.sim.world import GRAVITY

URDF = f"{pybullet_data.getDataPath()}/franka_panda/panda.urdf"
DOF = 9  # 7 arm joints, 2 fingers
# q a bit beyond the joint limits (the arm can overshoot them), qd up to the speed limits
BEYOND_LIMITS = 0.2  # [rad]
# Relative tolerance against PyBullet, with an absolute floor under it: two implementations
# of the same arithmetic on doubles differ by rounding (measured: <= 3e-15 relative).
RTOL, ATOL = 1e-9, 1e-12

needs_kernel = pytest.mark.needs_kernel("follower")  # tests/conftest.py, as is `panda`


@pytest.fixture(scope="module", params=[pytest.param("c", marks=needs_kernel), "python"])
def model(request, panda):
    client, body, _ = panda
    python = request.param == "python"
    return kernel.load_dynamics(client, body, URDF, (0.0, 0.0, GRAVITY), python=python)


UNIT = st.lists(st.floats(0.0, 1.0), min_size=DOF, max_size=DOF)


def joint_state(panda, position: list[float], rate: list[float]) -> tuple[list, list]:
    """q within the limits widened by BEYOND_LIMITS (fingers 0..0.04 m), qd within +-speed."""
    _, _, (lower, upper, speed) = panda
    widen = np.r_[[BEYOND_LIMITS] * 7, 0.0, 0.0]
    q = lower - widen + np.multiply(position, upper - lower + 2 * widen)
    qd = speed * (2.0 * np.array(rate) - 1.0)
    return q.tolist(), qd.tolist()


def close_to(ours, theirs) -> None:
    """Within RTOL of the largest entry PyBullet gives, plus ATOL."""
    theirs = np.array(theirs)
    scale = float(np.max(np.abs(theirs)))
    np.testing.assert_allclose(ours, theirs, rtol=0.0, atol=RTOL * scale + ATOL)


def test_the_model_has_the_movable_joints_with_the_fixed_links_folded_in(panda):
    """Nine bodies, the DoFs' order; the hand (fixed to link 7 through link 8) is link 7's."""
    client, body, _ = panda
    links = kernel.pybullet_links(client, body)
    bodies = kernel.dynamics_parameters(URDF, links)
    assert [b[0] for b in bodies] == [-1, 0, 1, 2, 3, 4, 5, 6, 6]  # the fingers hang on link 7
    assert [b[1] for b in bodies] == [False] * 7 + [True, True]
    hand = client.getDynamicsInfo(body, 8)[0]
    assert bodies[6][5] == pytest.approx(client.getDynamicsInfo(body, 6)[0] + hand, abs=1e-15)
    # PyBullet's inertias are its collision shapes', not the URDF's (0.1 kg m^2 on every axis)
    assert max(client.getDynamicsInfo(body, j)[2][0] for j in range(7)) < 0.05
    with pytest.raises(ValueError, match="no joint 'elbow'"):
        kernel.dynamics_parameters(URDF, [("elbow", *links[0][1:])])
    with pytest.raises(ValueError, match="comes before its parent link's joint"):
        kernel.dynamics_parameters(URDF, links[1:])


@settings(max_examples=150, deadline=None)
@given(UNIT, UNIT)
def test_the_bias_is_pybullets_inverse_dynamics_at_zero_acceleration(panda, model, position, rate):
    client, body, _ = panda
    q, qd = joint_state(panda, position, rate)
    close_to(model.bias(q, qd), client.calculateInverseDynamics(body, q, qd, [0.0] * DOF))


@settings(max_examples=150, deadline=None)
@given(UNIT)
def test_the_mass_matrix_is_pybullets_and_symmetric_positive_definite(panda, model, position):
    client, body, _ = panda
    q, _ = joint_state(panda, position, [0.5] * DOF)
    mass = np.array(model.mass_matrix(q))
    close_to(mass, client.calculateMassMatrix(body, q))
    assert mass.shape == (DOF, DOF)
    np.testing.assert_array_equal(mass, mass.T)
    # positive definite, far from singular: the smallest eigenvalue is ~3e-3 kg m^2 (joint 7
    # turns the hand alone), rounding errors are ~1e-16
    assert np.linalg.eigvalsh(mass).min() > 1e-3


def test_gravity_and_the_velocity_terms_are_what_they_are(panda, model):
    """At rest the bias is gravity alone: linear in g. At zero gravity it is quadratic in
    qd (Coriolis and centrifugal), which a wrong frame or a lost term would break."""
    client, body, _ = panda
    q = [0.3, -0.6, 0.2, -2.1, 0.4, 1.6, 0.7, 0.02, 0.03]
    qd = [0.5, -0.4, 0.9, 0.3, -1.2, 0.8, 2.0, 0.1, -0.1]
    zero = [0.0] * DOF
    bodies = kernel.dynamics_parameters(URDF, kernel.pybullet_links(client, body))
    weightless = type(model)(bodies, (0.0, 0.0, 0.0))
    doubled = type(model)(bodies, (0.0, 0.0, 2.0 * GRAVITY))
    np.testing.assert_allclose(
        doubled.bias(q, zero), 2.0 * np.array(model.bias(q, zero)), rtol=1e-12, atol=1e-12
    )
    assert np.abs(weightless.bias(q, zero)).max() == 0.0
    velocity = np.array(weightless.bias(q, qd))
    assert np.abs(velocity).max() > 0.01
    np.testing.assert_allclose(
        weightless.bias(q, (3.0 * np.array(qd)).tolist()), 9.0 * velocity, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        np.add(velocity, model.bias(q, zero)), model.bias(q, qd), rtol=1e-12, atol=1e-12
    )


GAINS = PandaGains()


@settings(max_examples=100, deadline=None)
@given(UNIT, UNIT, st.lists(st.floats(-0.05, 0.05), min_size=14, max_size=14))
def test_the_models_pd_is_stable_pd_on_its_mass_matrix_and_bias(
    panda, model, position, rate, offset
):
    _, _, (_, _, speed) = panda
    q, qd = joint_state(panda, position, rate)
    q_target = np.add(q[:7], offset[:7]).tolist()
    qd_target = np.add(qd[:7], offset[7:]).tolist()
    limit = (speed[:7] * 10.0).tolist()  # binds on some draws
    tau = model.stable_pd(GAINS.joint_kp, GAINS.joint_kd, q_target, q, qd_target, qd, limit, 0.002)
    assert tau == kernel.stable_pd(
        model.mass_matrix(q),
        GAINS.joint_kp,
        GAINS.joint_kd,
        q_target,
        q,
        qd_target,
        qd,
        model.bias(q, qd),
        limit,
        0.002,
    )


@needs_kernel
@settings(max_examples=200, deadline=None)
@given(UNIT, UNIT)
def test_the_c_dynamics_gives_the_python_dynamics_floats(panda, position, rate):
    client, body, _ = panda
    c = kernel.load_dynamics(client, body, URDF, (0.0, 0.0, GRAVITY))
    py = kernel.load_dynamics(client, body, URDF, (0.0, 0.0, GRAVITY), python=True)
    q, qd = joint_state(panda, position, rate)
    assert c.bias(q, qd) == py.bias(q, qd)
    assert c.mass_matrix(q) == py.mass_matrix(q)
    args = (GAINS.joint_kp, GAINS.joint_kd, q[:7], q, qd[:7], qd, [87.0] * 7, 0.002)
    assert c.stable_pd(*args) == py.stable_pd(*args)


@pytest.mark.skipif(pure_python(), reason="SANDBOX_PURE_PYTHON is set: C extensions disabled")
def test_the_c_dynamics_is_the_default():
    assert kernel.Dynamics is importlib.import_module("sandbox.follower._kernel").Dynamics


def test_a_body_before_its_parent_is_refused():
    spec = (
        1,
        False,
        [1, 0, 0, 0, 1, 0, 0, 0, 1],
        [0, 0, 0],
        [0, 0, 1],
        1.0,
        [0, 0, 0],
        [1, 0, 0, 0, 1, 0, 0, 0, 1],
    )
    with pytest.raises(ValueError, match="body 0's parent must be -1 or a body before it"):
        kernel.Dynamics([spec], (0.0, 0.0, GRAVITY))
    with pytest.raises(ValueError, match="body 0's parent must be -1 or a body before it"):
        kernel.PyDynamics([spec], (0.0, 0.0, GRAVITY))
