"""The follower's kernel (sandbox/follower/kernel.py): kinematics and the step-stable PD.

Checked against their definitions (PyBullet's own kinematics of the same URDF, the implicit
step the PD is solved for) and, for the C extension, against the pure-Python reference.
"""

from __future__ import annotations

import importlib
import itertools
import math

import numpy as np
import pybullet_data
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sandbox._extensions import pure_python
from sandbox.follower import kernel
from sandbox.follower.panda import HOME, PandaFollower, PandaGains, elbow_stretch
from sandbox.leader.scripted import ScriptedLeader
from sandbox.run.session import Session
from sandbox.scene import scene_from_dict
from sandbox.sim.world import World

URDF = f"{pybullet_data.getDataPath()}/franka_panda/panda.urdf"
TOOL = "panda_grasptarget"
DOWN = (1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)  # tool z down, fingers along y
LOWER, UPPER = [-3.0] * 7, [3.0] * 7
REST = HOME.tolist()
FREE = [math.inf] * 7  # no step limit
# The float rounding of a forward kinematics of ~1 m (positions [m], rotation entries) through
# seven transforms, with margin: an absolute floor under tolerances that scale with a motion.
FK_ROUNDING = 1e-14
# The rounding of a joint angle of up to ~3 rad, summed over seven joints [rad].
JOINT_ROUNDING = 1e-15

needs_kernel = pytest.mark.needs_kernel("follower")  # tests/conftest.py, as is `panda`


def random_joints(rng: np.random.Generator) -> tuple[list[float], list[float]]:
    return rng.uniform(-2.5, 2.5, 7).tolist(), rng.uniform(-1.5, 1.5, 7).tolist()


@pytest.mark.skipif(pure_python(), reason="SANDBOX_PURE_PYTHON is set: C extensions disabled")
def test_the_extension_is_built():
    """`pip install` compiles it here: fail loudly if the build silently stopped."""
    module = importlib.import_module("sandbox.follower._kernel")
    assert kernel.Chain is module.Chain and kernel.stable_pd is module.stable_pd
    assert kernel.rate is module.rate


@given(
    st.lists(st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)), max_size=16),
    st.sampled_from([1.0, 500.0, 1000.0]),
)
def test_the_rate_is_the_finite_difference(pairs, per_second):
    """qdot_p = (q_p - q_p,prev) / dt, value by value; the C one gives the Python floats."""
    q, q_prev = [a for a, _ in pairs], [b for _, b in pairs]
    expected = [(a - b) * per_second for a, b in pairs]
    assert kernel.py_rate(q, q_prev, per_second) == expected
    assert kernel.rate(q, q_prev + [9.0], per_second) == expected  # extra values unread
    with pytest.raises((ValueError, IndexError)):
        kernel.rate(q + [1.0], q_prev, per_second)  # too few previous values


def test_the_chain_is_pybullets_kinematics_of_the_urdf(panda):
    client, body, _ = panda
    chain = kernel.load_chain(URDF, TOOL)
    assert chain.n == 7
    rng = np.random.default_rng(3)
    for _ in range(40):
        q, qd = random_joints(rng)
        for joint in range(7):
            client.resetJointState(body, joint, q[joint], qd[joint])
        state = client.getLinkState(body, 11, computeLinkVelocity=1, computeForwardKinematics=1)
        position, velocity = chain.tool_state(q, qd)
        np.testing.assert_allclose(position, state[4], atol=1e-6)
        np.testing.assert_allclose(velocity, state[6], atol=1e-9)
        rotation = np.reshape(chain.fk(q)[1], (3, 3))
        expected = np.reshape(client.getMatrixFromQuaternion(state[5]), (3, 3))
        np.testing.assert_allclose(rotation, expected, atol=1e-6)
        linear, angular = client.calculateJacobian(
            body, 11, [0.0] * 3, [*q, 0.0, 0.0], [0.0] * 9, [0.0] * 9
        )
        jacobian = np.vstack([np.array(linear)[:, :7], np.array(angular)[:, :7]])
        np.testing.assert_allclose(chain.jacobian(q), jacobian, atol=1e-9)


def test_the_jacobian_is_the_derivative_of_the_forward_kinematics():
    chain = kernel.load_chain(URDF, TOOL, python=True)
    q = [0.3, -0.5, 0.2, -2.0, 0.1, 1.7, 0.6]
    jacobian = np.array(chain.jacobian(q))
    eps = 1e-6
    for j in range(7):
        plus, minus = list(q), list(q)
        plus[j] += eps
        minus[j] -= eps
        dp = (np.subtract(chain.fk(plus)[0], chain.fk(minus)[0])) / (2 * eps)
        np.testing.assert_allclose(jacobian[:3, j], dp, atol=1e-8)
        # angular column: dR/dq R^T is the skew matrix of the joint's world axis
        r_plus, r_minus = (np.reshape(chain.fk(x)[1], (3, 3)) for x in (plus, minus))
        rotation = np.reshape(chain.fk(q)[1], (3, 3))
        skew = (r_plus - r_minus) / (2 * eps) @ rotation.T
        np.testing.assert_allclose([skew[2, 1], skew[0, 2], skew[1, 0]], jacobian[3:, j], atol=1e-8)


def test_an_ik_step_converges_quadratically_and_keeps_the_limits():
    chain = kernel.load_chain(URDF, TOOL)
    start = np.array([0.45, 0.0, 0.3])
    q = HOME.tolist()
    for _ in range(30):  # from HOME onto the start pose
        q = chain.ik_step(q, start, DOWN, 1e-3, LOWER, UPPER, REST, 0.0, FREE)
    np.testing.assert_allclose(chain.fk(q)[0], start, atol=1e-12)
    errors = []
    for offset in (1e-3, 2e-3, 4e-3):
        target = start + [offset, -offset, offset]
        position, rotation = chain.fk(
            chain.ik_step(q, target, DOWN, 1e-3, LOWER, UPPER, REST, 0.0, FREE)
        )
        errors.append(math.dist(position, target))
        np.testing.assert_allclose(rotation, DOWN, atol=1e-4)
    assert errors[0] < 1e-5  # a 1.7-mm step lands within 10 um
    for small, large in itertools.pairwise(errors):
        assert 3.0 < large / small < 5.0  # the error of one step is quadratic in its size
    upper = list(UPPER)
    upper[3] = q[3]  # joint 4 may not unfold
    new = chain.ik_step(q, start + [0.05, 0.0, 0.0], DOWN, 1e-3, LOWER, upper, REST, 0.0, FREE)
    assert new[3] == q[3]


@needs_kernel
def test_the_c_chain_gives_the_python_chains_floats():
    c, py = kernel.load_chain(URDF, TOOL), kernel.load_chain(URDF, TOOL, python=True)
    rng = np.random.default_rng(11)
    for _ in range(50):
        q, qd = random_joints(rng)
        target = rng.uniform([0.2, -0.4, 0.05], [0.7, 0.4, 0.6]).tolist()
        assert c.fk(q) == py.fk(q)
        assert c.jacobian(q) == py.jacobian(q)
        assert c.tool_state(q, qd) == py.tool_state(q, qd)
        rest, gain = rng.uniform(-2.5, 2.5, 7).tolist(), float(rng.uniform(0.0, 0.1))
        limit = rng.uniform(0.001, 0.5, 7).tolist()  # binds on some draws, not on others
        assert c.ik_step(q, target, DOWN, 1e-3, LOWER, UPPER, rest, gain, limit) == py.ik_step(
            q, target, DOWN, 1e-3, LOWER, UPPER, rest, gain, limit
        )


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-0.6, 0.6), min_size=7, max_size=7), st.floats(1e-3, 0.05))
def test_the_posture_pull_moves_the_arm_towards_rest_and_leaves_the_tool_alone(offset, gain):
    """With the tool on its target, a step is pure self-motion: the tool pose stays (to second
    order in the step) and the distance to the rest posture shrinks."""
    chain = kernel.load_chain(URDF, TOOL, python=True)
    q = (HOME + np.array(offset)).tolist()
    position, rotation = chain.fk(q)
    new = chain.ik_step(q, position, rotation, 1e-3, LOWER, UPPER, REST, gain, FREE)
    step = float(np.linalg.norm(np.subtract(new, q)))
    # of what the pull alone would move the tool, the damping (1e-3) lets < 0.1 % through;
    # FK_ROUNDING floors it where the pull is so small that two FK evaluations' rounding is more
    pull_motion = np.linalg.norm(np.array(chain.jacobian(q)) @ (gain * (HOME - q)))
    moved, turned = chain.fk(new)
    bound = 1e-3 * pull_motion + step**2 + FK_ROUNDING
    assert math.dist(moved, position) <= bound
    assert np.max(np.abs(np.subtract(turned, rotation))) <= bound
    before = np.linalg.norm(np.subtract(q, REST))
    assert np.linalg.norm(np.subtract(new, REST)) <= before + 1e-12
    # the step is the null-space projection of gain * (rest - q): no longer than it, up to the
    # rounding of `new` to the joint angles' own precision
    assert step <= gain * before * (1.0 + 1e-9) + JOINT_ROUNDING


def test_a_far_target_is_approached_in_short_steps_that_never_raise_the_error():
    """Levenberg-Marquardt damping and the step limit: towards a point 1.5 m out of reach,
    every step is within the joints' limits, along the unlimited step, and lowers the
    error, which settles at the closest the arm gets."""
    chain = kernel.load_chain(URDF, TOOL)
    start = np.array([0.45, 0.0, 0.3])
    q = HOME.tolist()
    for _ in range(30):
        q = chain.ik_step(q, start, DOWN, 1e-3, LOWER, UPPER, REST, 0.0, FREE)
    far, limit = [2.0, 0.0, 0.3], [0.005] * 7
    free_step = np.subtract(chain.ik_step(q, far, DOWN, 1e-3, LOWER, UPPER, REST, 0.0, FREE), q)
    step = np.subtract(chain.ik_step(q, far, DOWN, 1e-3, LOWER, UPPER, REST, 0.0, limit), q)
    assert np.max(np.abs(step)) == pytest.approx(0.005, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(
        step, free_step * 0.005 / np.max(np.abs(free_step)), rtol=1e-9, atol=1e-12
    )

    def task_error(q: list[float]) -> float:
        """|e| of the step: position, then half the cross products of the rotation's columns."""
        position, rotation = chain.fk(q)
        have, want = np.reshape(rotation, (3, 3)), np.reshape(DOWN, (3, 3))
        turn = 0.5 * sum(np.cross(have[:, k], want[:, k]) for k in range(3))
        return float(np.linalg.norm(np.r_[np.subtract(far, position), turn]))

    errors = []
    for _ in range(3000):
        new = chain.ik_step(q, far, DOWN, 1e-3, LOWER, UPPER, REST, 0.0, limit)
        assert np.max(np.abs(np.subtract(new, q))) <= 0.005 + 1e-15
        q = new
        errors.append(task_error(q))
    # a descent direction: the error falls at every step, to second order in the step
    assert all(b <= a + 1e-6 for a, b in itertools.pairwise(errors))
    assert errors[-1] < errors[0] - 0.3
    assert errors[-1] == pytest.approx(errors[-2], abs=1e-9)  # settled
    assert math.dist(chain.fk(q)[0], far) < 2.0 - 0.45 - 0.3  # it reached out


def test_the_elbow_stretch_is_the_joint4_angle_of_the_longest_arm():
    chain = kernel.load_chain(URDF, TOOL, python=True)

    def arm_length(q4: float) -> float:
        origins, _ = chain.joint_axes([0.0, 0.0, 0.0, q4, 0.0, 0.0, 0.0])
        return math.dist(origins[1], origins[5])  # joint 2 to joint 6

    stretch = elbow_stretch()
    assert -0.6 < stretch < -0.3  # bent: the elbow's offsets, not straight (0)
    longest = arm_length(stretch)
    for q4 in np.linspace(-3.0, 0.0, 301):
        assert arm_length(q4) <= longest + 1e-12


@pytest.mark.parametrize("framework", ["proxy", "direct"])
@pytest.mark.parametrize(
    "far",
    [(1.2, 0.0, 0.3), (0.0, 0.9, 0.3), (0.3, 0.3, 1.2)],
    ids=["straight out", "to the side", "overhead"],
)
def test_the_arm_comes_back_from_a_reference_out_of_reach(far, framework):
    """The operator drags the reference out of reach and back (through the loop, no
    boundaries): the joints keep (near) their speed limits on the way, and the arm is back
    on the reference, in its posture. Proxy: the tracking IK; direct: the operational-space
    control."""
    home = (0.45, 0.0, 0.3)
    scene = scene_from_dict(
        {
            "version": 1,
            "name": "out-and-back",
            "robot": "panda",
            "safety": {"method": "none", "framework": framework},
            "leader": {"kind": "scripted", "waypoints": [{"t": 0.0, "p": list(home)}]},
        },
        "inline",
    )
    # the scene's leader holds home (a scene out of reach is refused); this one leaves it
    leader = ScriptedLeader([0.0, 1.0, 4.0, 7.0], [home, home, far, home])
    with Session.from_scene(scene, leader=lambda start: leader) as session:
        follower, loop, world = session.follower, session.loop, session.world
        start = follower.joint_positions()[:7]
        speed_limits = [world.client.getJointInfo(follower.body_id, j)[11] for j in range(7)]
        previous, fastest = start, np.zeros(7)
        for _ in range(int(10.0 / follower.dt)):  # back at 7 s; the posture settles in ~1 s
            loop.tick()
            q = follower.joint_positions()[:7]
            fastest = np.maximum(fastest, np.abs(q - previous) / follower.dt)
            previous = q
        # the rate-limited IK target (proxy) or the speed brake (direct) holds the joints
        # to within 5-18 % of their limits (measured); unguarded, they spun at 76-92 rad/s
        assert np.all(fastest < 1.25 * np.array(speed_limits)), fastest
        assert math.dist(follower.tool_point(), home) < 1e-3
        np.testing.assert_allclose(follower.joint_positions()[:7], start, atol=0.01)


def test_the_tracking_ik_keeps_the_posture_on_repeated_circles():
    """Minimum-norm IK steps are not cyclic: without the pull the elbow wanders off (2 rad
    in five loops); with it the arm comes back to the same posture every loop."""
    with World((), dt_physics=0.002) as world:
        follower = PandaFollower(world)
        centre, period = np.array([0.45, 0.0, 0.3]), 4.0

        def circle(t: float) -> tuple[float, float, float]:
            a = 2.0 * math.pi * t / period
            return tuple(centre + [0.15 * math.cos(a), 0.15 * math.sin(a), 0.08 * math.sin(2 * a)])

        follower.reset(circle(0.0))
        start = follower.joint_positions()[:7]
        ends = []
        for _ in range(6):
            for k in range(int(period / follower.dt)):
                follower.command(circle(k * follower.dt))
                follower.step()
            ends.append(follower.joint_positions()[:7])
        assert np.max(np.abs(ends[-1] - start)) < 0.1
        np.testing.assert_allclose(ends[-1], ends[-2], atol=1e-3)  # a settled cycle


def spd_matrices(n: int):
    """Symmetric positive definite n x n matrices, like a mass matrix (0.005-2 kg m^2)."""
    entries = st.lists(st.floats(-0.5, 0.5), min_size=n * n, max_size=n * n)
    diagonal = st.lists(st.floats(0.005, 2.0), min_size=n, max_size=n)
    return st.tuples(entries, diagonal).map(
        lambda ed: (
            np.reshape(ed[0], (n, n)) @ np.reshape(ed[0], (n, n)).T * 0.1 + np.diag(ed[1])
        ).tolist()
    )


GAINS = PandaGains()
PD_INPUTS = st.tuples(
    spd_matrices(7),
    *(st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7) for _ in range(5)),
    st.sampled_from([0.001, 0.002, 0.01]),
)


@settings(max_examples=200, deadline=None)
@given(PD_INPUTS)
def test_the_pd_is_eq_11_on_the_state_the_step_reaches(inputs):
    """tau - h = K (q_p - q') + D (qd_p - qd'), q' and qd' from the semi-implicit step."""
    mass, q_p, q, qd_p, qd, bias, dt = inputs
    kp, kd = GAINS.joint_kp, GAINS.joint_kd
    tau = kernel.py_stable_pd(mass, kp, kd, q_p, q, qd_p, qd, bias, [1e9] * 7, dt)
    m = np.array(mass)
    qd_next = np.array(qd) + dt * np.linalg.solve(m, np.subtract(tau, bias))
    q_next = np.array(q) + dt * qd_next
    expected = np.multiply(kp, np.subtract(q_p, q_next)) + np.multiply(kd, qd_p - qd_next)
    np.testing.assert_allclose(np.subtract(tau, bias), expected, rtol=1e-7, atol=1e-7)
    if kernel.KERNEL_AVAILABLE:
        limit = [20.0] * 7
        assert kernel.stable_pd(
            mass, kp, kd, q_p, q, qd_p, qd, bias, limit, dt
        ) == kernel.py_stable_pd(mass, kp, kd, q_p, q, qd_p, qd, bias, limit, dt)


def test_the_pd_tends_to_the_explicit_one_as_the_step_shrinks():
    mass = (np.eye(7) * 0.5 + 0.05).tolist()
    kp, kd = GAINS.joint_kp, GAINS.joint_kd
    q_p, q, qd_p, qd = [0.1] * 7, [0.0] * 7, [0.2] * 7, [0.05] * 7
    explicit = np.multiply(kp, 0.1) + np.multiply(kd, 0.15)
    errors = [
        np.abs(
            kernel.stable_pd(mass, kp, kd, q_p, q, qd_p, qd, [0.0] * 7, [1e9] * 7, dt) - explicit
        ).max()
        for dt in (1e-3, 1e-4, 1e-5)
    ]
    assert errors[0] > 9 * errors[1] > 81 * errors[2] > 0  # O(dt)


def test_the_explicit_pd_would_be_unstable_at_500_hz_where_the_panda_holds_still():
    """The reason for the step-stable form, and that it holds: at [0.4, -0.15, 0.2] the
    damping of the joints-1-and-3 mode exceeds 2 per 2-ms step."""
    with World((), dt_physics=0.002) as world:
        follower = PandaFollower(world)
        follower.reset([0.4, -0.15, 0.2])
        client, body = world.client, follower.body_id
        mass = np.array(client.calculateMassMatrix(body, follower.joint_positions().tolist()))
        damping = np.diag(GAINS.joint_kd)
        worst = max(np.linalg.eigvals(np.linalg.solve(mass[:7, :7], damping)).real) * 0.002
        assert worst > 2.0
        angles = []
        for _ in range(1000):
            follower.command([0.4, -0.15, 0.2])
            follower.step()
            angles.append(follower.joint_positions()[:7])
        assert np.ptp(np.array(angles[500:]), axis=0).max() < 1e-4
        assert math.dist(follower.tool_point(), [0.4, -0.15, 0.2]) < 1e-4
