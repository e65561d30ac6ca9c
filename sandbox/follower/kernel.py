"""The follower's per-tick arithmetic on plain floats: arm kinematics, dynamics, joint PD.

Three pieces, each written here in pure Python as the reference, and transcribed operation
for operation in the optional C extension `sandbox.follower._kernel` (`_kernel.c`), which
gives the same floats (tests/test_follower_kernel.py, tests/test_dynamics.py) at a fraction
of the cost. `Chain`, `Dynamics` and `stable_pd` are the C versions when the extension is
built and the environment variable `SANDBOX_PURE_PYTHON` is not set (`KERNEL_AVAILABLE`,
`sandbox/_extensions.py`); the pure-Python ones stay importable as `PyChain`, `PyDynamics`
and `py_stable_pd`.

**Kinematics** (`Chain`): a serial chain of revolute joints from the base frame to a tool
frame, read from the URDF (`load_chain`). Forward kinematics, the tool's velocity `J qdot`,
and one damped-least-squares IK step towards a tool pose:
`q' = q + J^T (J J^T + lambda^2 I)^-1 [p* - p; e_o]`, with `e_o = 1/2 sum_k R_k x R*_k`
(columns of the current and the target rotation), the rotation vector of the error for
small errors. The follower calls it once per control period, warm started from the previous
target, where the target has moved by a few millimetres. `Chain.ik_step` adds what the
follower needs to be safe anywhere: a posture pull in the null space, a damping that grows
with the error, and a per-joint step limit. It takes the place of PyBullet's `getLinkState`
and `calculateInverseKinematics` on the tick.

**Dynamics** (`Dynamics`): the joint-space mass matrix M(q) (composite-rigid-body
algorithm) and the bias h(q, qdot) = C(q, qdot) qdot + g(q) (recursive Newton-Euler at zero
acceleration) of a tree of revolute and prismatic joints on a fixed base. `load_dynamics`
builds it from a body PyBullet loaded: the URDF's tree and joint frames, PyBullet's masses
and inertias (by default it computes them from the collision shapes, not the URDF's
`<inertia>`), the links on fixed joints folded into the bodies they are fixed to. It gives
PyBullet's `calculateMassMatrix` and `calculateInverseDynamics` (zero acceleration) to
~3e-15 of their largest entry. `Dynamics.stable_pd` is the joint PD on the model's M and h
in one call, without making them Python objects.

**Joint PD** (`stable_pd`): eq. (11), `tau = K_f (q_p - q_f) + D_f (qdot_p - qdot_f) +
h(q_f, qdot_f)` (`h`: gravity and Coriolis), evaluated on the state at the start of a
physics step, as an explicit controller does, is unstable on the Panda at 500 Hz with the
follower's gains: when joint 2 is near 0, joints 1 and 3 turn about nearly the same axis,
and the mode where they counter-rotate moves link 2 alone, whose inertia is small, so its
damping per step, D dt / M, exceeds 2 (`docs/follower.md`). `stable_pd` is the same PD
evaluated on the state at the *end* of the step, as the simulator's semi-implicit Euler step
reaches it (`qdot' = qdot + dt M^-1 (tau - h)`, `q' = q + dt qdot'`). Solving for `tau`:

    tau = h + M A^-1 (K_f (q_p - q_f - dt qdot_f) + D_f (qdot_p - qdot_f)),
    A = M + dt D_f + dt^2 K_f,

stable for any gains and step, and eq. (11) as dt -> 0 (`M A^-1 -> I`). M and h are the
plain Panda's model, so an unmodelled payload stays a disturbance. The torque is clipped to
the effort limits afterwards.

Both solve a small symmetric positive definite system by Cholesky (`cholesky_solve`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol, cast, overload

from sandbox._extensions import optional_extension

if TYPE_CHECKING:
    from sandbox.sim.bullet import BulletClient

__all__ = [
    "KERNEL_AVAILABLE",
    "BodySpec",
    "Chain",
    "Dynamics",
    "DynamicsModel",
    "Kinematics",
    "LinkInertial",
    "PyChain",
    "PyDynamics",
    "cholesky_solve",
    "dynamics_parameters",
    "load_chain",
    "load_dynamics",
    "py_stable_pd",
    "pybullet_links",
    "stable_pd",
]

Vec3 = tuple[float, float, float]
Mat3 = tuple[float, float, float, float, float, float, float, float, float]  # row-major
#: A revolute joint of `Chain`: (rotation, translation) from the previous frame, and its axis.
JointSpec = tuple[Sequence[float], Sequence[float], Sequence[float]]
_Floats = Sequence[float]


def cholesky_solve(a: Sequence[Sequence[float]], b: Sequence[float]) -> list[float]:
    """x = a^-1 b for a symmetric positive definite `a` (its lower triangle is read)."""
    n = len(b)
    chol = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = a[i][j]
            for k in range(j):
                s -= chol[i][k] * chol[j][k]
            chol[i][j] = math.sqrt(s) if i == j else s / chol[j][j]
    y = [0.0] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= chol[i][k] * y[k]
        y[i] = s / chol[i][i]
    x = [0.0] * n
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s -= chol[k][i] * x[k]
        x[i] = s / chol[i][i]
    return x


def py_rate(q: Sequence[float], q_prev: Sequence[float], per_second: float) -> list[float]:
    """(q[i] - q_prev[i]) * per_second for each of q's values: a finite-difference rate."""
    return [(q[i] - q_prev[i]) * per_second for i in range(len(q))]


def py_stable_pd(
    mass: Sequence[Sequence[float]],
    kp: Sequence[float],
    kd: Sequence[float],
    q_target: Sequence[float],
    q: Sequence[float],
    qd_target: Sequence[float],
    qd: Sequence[float],
    bias: Sequence[float],
    limit: Sequence[float],
    dt: float,
) -> list[float]:
    """Joint torques of the step-stable PD (module docstring), clipped to `limit`.

    Args:
        mass: Joint-space mass matrix M(q), at least n x n (PyBullet's includes the
            fingers: its top-left n x n block is used).
        kp, kd: K_f and D_f, one per joint, n values [N m/rad], [N m s/rad].
        q_target, qd_target: q_p and qdot_p, at least n values [rad], [rad/s].
        q, qd: Measured joint positions and velocities, at least n values.
        bias: h(q, qdot), gravity and Coriolis torques, at least n values [N m].
        limit: Effort limits, n values [N m].
        dt: Physics step [s].

    Returns:
        tau, n values [N m].
    """
    n = len(kp)
    pd = [
        kp[i] * (q_target[i] - q[i] - dt * qd[i]) + kd[i] * (qd_target[i] - qd[i]) for i in range(n)
    ]
    a = [list(mass[i][:n]) for i in range(n)]
    for i in range(n):
        a[i][i] += dt * kd[i] + dt * dt * kp[i]
    x = cholesky_solve(a, pd)
    tau = []
    for i in range(n):
        s = bias[i]
        for k in range(n):
            s += mass[i][k] * x[k]
        tau.append(limit[i] if s > limit[i] else -limit[i] if s < -limit[i] else s)
    return tau


def _mat_mul(a: Sequence[float], b: Sequence[float]) -> Mat3:
    """Product of two row-major 3x3 matrices."""
    product = tuple(
        a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j]
        for i in range(3)
        for j in range(3)
    )
    return cast(Mat3, product)  # 9 entries by construction


def _mat_vec(a: Sequence[float], v: Sequence[float]) -> Vec3:
    return (
        a[0] * v[0] + a[1] * v[1] + a[2] * v[2],
        a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
        a[6] * v[0] + a[7] * v[1] + a[8] * v[2],
    )


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _axis_rotation(axis: Sequence[float], angle: float) -> Mat3:
    """Rotation by `angle` [rad] about the unit `axis` (Rodrigues), row-major."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return (
        t * x * x + c,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        t * y * y + c,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        t * z * z + c,
    )


class PyChain:
    """Kinematics of a serial chain of revolute joints (module docstring); pure Python.

    Args:
        joints: Per revolute joint, in order from the base: the fixed transform from the
            previous joint's child frame (the base frame for the first) to this joint's
            frame, as (rotation, translation), and the joint's unit axis in its frame.
            Rotations are row-major 3x3 (9 floats), translations and axes 3 floats.
        tool: The fixed transform from the last joint's child frame to the tool frame.
    """

    def __init__(
        self,
        joints: Sequence[JointSpec],
        tool: tuple[Sequence[float], Sequence[float]],
    ) -> None:
        self.joints = [
            (tuple(map(float, r)), tuple(map(float, t)), tuple(map(float, a))) for r, t, a in joints
        ]
        self.tool = (tuple(map(float, tool[0])), tuple(map(float, tool[1])))
        self.n = len(self.joints)

    def _frames(self, q: Sequence[float]) -> tuple[Vec3, Mat3, list[Vec3], list[Vec3]]:
        """Tool position, rotation, and every joint's origin and axis in the base frame."""
        rotation: Mat3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        position: Vec3 = (0.0, 0.0, 0.0)
        origins, axes = [], []
        for (r_fixed, t_fixed, axis), angle in zip(self.joints, q, strict=False):
            tx, ty, tz = _mat_vec(rotation, t_fixed)
            position = (position[0] + tx, position[1] + ty, position[2] + tz)
            rotation = _mat_mul(rotation, r_fixed)
            origins.append(position)
            axes.append(_mat_vec(rotation, axis))
            rotation = _mat_mul(rotation, _axis_rotation(axis, angle))
        tx, ty, tz = _mat_vec(rotation, self.tool[1])
        position = (position[0] + tx, position[1] + ty, position[2] + tz)
        return position, _mat_mul(rotation, self.tool[0]), origins, axes

    def joint_axes(self, q: Sequence[float]) -> tuple[list[Vec3], list[Vec3]]:
        """Every joint's origin [m] and unit axis in the base frame at joint angles `q`."""
        _, _, origins, axes = self._frames(q)
        return origins, axes

    def fk(self, q: Sequence[float]) -> tuple[Vec3, Mat3]:
        """Tool position [m] and rotation (row-major 3x3) at joint angles `q` [rad]."""
        position, rotation, _, _ = self._frames(q)
        return position, rotation

    def jacobian(self, q: Sequence[float]) -> list[list[float]]:
        """Geometric Jacobian of the tool point, 6 rows (linear, then angular) of n."""
        position, _, origins, axes = self._frames(q)
        return self._jacobian(position, origins, axes)

    def _jacobian(self, position: Vec3, origins: list[Vec3], axes: list[Vec3]) -> list[list[float]]:
        jac = [[0.0] * self.n for _ in range(6)]
        for i, (origin, z) in enumerate(zip(origins, axes, strict=True)):
            r = (position[0] - origin[0], position[1] - origin[1], position[2] - origin[2])
            linear = _cross(z, r)
            for row in range(3):
                jac[row][i] = linear[row]
                jac[row + 3][i] = z[row]
        return jac

    def tool_state(self, q: Sequence[float], qd: Sequence[float]) -> tuple[Vec3, Vec3]:
        """Tool position [m] and linear velocity `J_v qdot` [m/s]."""
        position, _, origins, axes = self._frames(q)
        jac = self._jacobian(position, origins, axes)
        velocity = [0.0, 0.0, 0.0]
        for row in range(3):
            for i in range(self.n):
                velocity[row] += jac[row][i] * qd[i]
        return position, (velocity[0], velocity[1], velocity[2])

    def ik_step(
        self,
        q: Sequence[float],
        target: Sequence[float],
        rotation: Sequence[float],
        damping: float,
        lower: Sequence[float],
        upper: Sequence[float],
        rest: Sequence[float],
        posture_gain: float,
        max_step: Sequence[float],
    ) -> list[float]:
        """One damped-least-squares step from `q` towards the tool pose, with a pull towards
        the posture `rest` in the null space of the tool's Jacobian (module docstring).

        With the task error `e` (position, then half the summed cross products of the
        rotation's columns) and `z = posture_gain (rest - q)`:
        `y = (J J^T + (damping^2 + |e|^2 / 2) I)^-1 (e - J z)`, `dq = z + J^T y`. The task
        error is corrected as without the pull, and of the posture step only what leaves the
        tool pose alone remains. The damping grows with the error (Levenberg-Marquardt, as
        Sugihara's): negligible while tracking (a 5-mm error adds 1.3e-5 to the diagonal),
        it turns a far or unreachable target's step into a short one along `J^T e` instead
        of a jump through a singularity. `dq` is then scaled down, all joints alike, so that
        no joint moves more than its `max_step`, and the result is clipped to the limits.

        Args:
            q: Joint angles, at least n [rad].
            target: Tool position [m].
            rotation: Tool rotation, row-major 3x3.
            damping: lambda [-].
            lower, upper: Joint limits, n each [rad]: the new angles are clipped to them.
            rest: The posture the redundancy is pulled towards, n [rad].
            posture_gain: The share of `rest - q` asked for in one step [-] (0: none).
            max_step: The largest move of each joint in one step, n [rad] (> 0).

        Returns:
            The n new joint angles [rad].
        """
        position, current, origins, axes = self._frames(q)
        jac = self._jacobian(position, origins, axes)
        n = self.n
        pull = [posture_gain * (rest[k] - q[k]) for k in range(n)]
        error = [
            target[0] - position[0],
            target[1] - position[1],
            target[2] - position[2],
            0.0,
            0.0,
            0.0,
        ]
        for k in range(3):
            c = _cross(
                (current[k], current[3 + k], current[6 + k]),
                (rotation[k], rotation[3 + k], rotation[6 + k]),
            )
            for row in range(3):
                error[3 + row] += 0.5 * c[row]
        diagonal = damping * damping
        for i in range(6):
            diagonal += 0.5 * error[i] * error[i]
        for i in range(6):
            s = 0.0
            for k in range(n):
                s += jac[i][k] * pull[k]
            error[i] -= s
        a = [[0.0] * 6 for _ in range(6)]
        for i in range(6):
            for j in range(i + 1):
                s = 0.0
                for k in range(n):
                    s += jac[i][k] * jac[j][k]
                a[i][j] = s
            a[i][i] += diagonal
        y = cholesky_solve(a, error)
        step = []
        scale = 1.0
        for k in range(n):
            s = pull[k]
            for i in range(6):
                s += jac[i][k] * y[i]
            step.append(s)
            if abs(s) * scale > max_step[k]:
                scale = max_step[k] / abs(s)
        out = []
        for k in range(n):
            s = q[k] + scale * step[k]
            out.append(lower[k] if s < lower[k] else upper[k] if s > upper[k] else s)
        return out


#: A body of `Dynamics`, one per joint (module docstring): (parent, prismatic, rotation,
#: translation, axis, mass, first_moment, inertia). `parent` is the index of the parent
#: body, -1 for the fixed base; (rotation, translation) the joint's frame in the parent's
#: frame at zero displacement (row-major 3x3, 3 floats); `axis` the unit joint axis in the
#: joint's frame, which is the body's; `mass` [kg], `first_moment` mass times the centre
#: of mass [kg m] and `inertia` about the body frame's origin [kg m^2] (row-major 3x3),
#: all in the body's frame.
BodySpec = tuple[int, bool, _Floats, _Floats, _Floats, float, _Floats, _Floats]


def _shifted_inertia(
    rotation: Sequence[float],
    translation: Sequence[float],
    mass: float,
    first_moment: Sequence[float],
    inertia: Sequence[float],
) -> tuple[Vec3, Mat3]:
    """A body's first moment and inertia (about its frame's origin, in its frame) expressed
    in another frame, where the body's frame sits at (rotation, translation).

    With `h = R h_b` and `r` the translation: `h' = h + m r`,
    `I' = R I_b R^T + (m r.r + 2 r.h) 1 - m r r^T - r h^T - h r^T` (parallel axes).
    """
    h = _mat_vec(rotation, first_moment)
    turned = _mat_mul(rotation, inertia)
    r = translation
    rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    rh = r[0] * h[0] + r[1] * h[1] + r[2] * h[2]
    out = []
    for a in range(3):
        for b in range(3):
            s = turned[3 * a] * rotation[3 * b] + turned[3 * a + 1] * rotation[3 * b + 1]
            s += turned[3 * a + 2] * rotation[3 * b + 2]
            if a == b:
                s += mass * rr + 2.0 * rh
            out.append(s - mass * r[a] * r[b] - r[a] * h[b] - h[a] * r[b])
    moment = (h[0] + mass * r[0], h[1] + mass * r[1], h[2] + mass * r[2])
    return moment, cast(Mat3, tuple(out))


@overload
def _floats(values: Sequence[float], n: Literal[3]) -> Vec3: ...
@overload
def _floats(values: Sequence[float], n: Literal[9]) -> Mat3: ...
def _floats(values: Sequence[float], n: int) -> tuple[float, ...]:
    """`values` as a tuple of n floats.

    Raises:
        ValueError: When there are not n of them.
    """
    out = tuple(map(float, values))
    if len(out) != n:
        raise ValueError(f"expected {n} numbers, got {len(out)}")
    return out


def _mat_t_vec(a: Sequence[float], v: Sequence[float]) -> Vec3:
    """a^T v for a row-major 3x3 `a`: a parent frame's vector in a child's frame."""
    return (
        a[0] * v[0] + a[3] * v[1] + a[6] * v[2],
        a[1] * v[0] + a[4] * v[1] + a[7] * v[2],
        a[2] * v[0] + a[5] * v[1] + a[8] * v[2],
    )


def _add(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class PyDynamics:
    """Rigid-body dynamics of a tree of revolute and prismatic joints on a fixed base
    (module docstring); pure Python.

    Args:
        bodies: One `BodySpec` per joint, in the joints' (the degrees of freedom's) order,
            every parent before its children.
        gravity: The gravitational acceleration in the base frame, 3 floats [m/s^2].
    """

    def __init__(self, bodies: Sequence[BodySpec], gravity: Sequence[float]) -> None:
        self.n = len(bodies)
        self.parent: list[int] = []
        self.prismatic: list[bool] = []
        self.mass: list[float] = []
        self.axis: list[Vec3] = []
        self.translation: list[Vec3] = []
        self.first_moment: list[Vec3] = []
        self.inertia: list[Mat3] = []
        # The body's rotation in its parent's frame, R0 Rot(axis, q) by Rodrigues:
        # P + cos(q) Q + sin(q) B, with P = (R0 a) a^T, Q = R0 - P and B = R0 [a]x
        # (a prismatic joint's is R0, kept as P; its Q and B are not used).
        self.p_part: list[Mat3] = []
        self.q_part: list[Mat3] = []
        self.b_part: list[Mat3] = []
        self.slide: list[Vec3] = []  # R0 a: the axis in the parent's frame
        for k, body in enumerate(bodies):
            parent, prismatic, rotation, translation, axis, mass, moment, inertia = body
            if not -1 <= parent < k:
                raise ValueError(f"body {k}'s parent must be -1 or a body before it, got {parent}")
            r0, a = _floats(rotation, 9), _floats(axis, 3)
            slide = _mat_vec(r0, a)
            p_part = tuple(slide[i] * a[j] for i in range(3) for j in range(3))
            skew = (0.0, -a[2], a[1], a[2], 0.0, -a[0], -a[1], a[0], 0.0)
            self.parent.append(int(parent))
            self.prismatic.append(bool(prismatic))
            self.translation.append(_floats(translation, 3))
            self.axis.append(a)
            self.mass.append(float(mass))
            self.first_moment.append(_floats(moment, 3))
            self.inertia.append(_floats(inertia, 9))
            self.slide.append(slide)
            self.p_part.append(r0 if prismatic else cast(Mat3, p_part))
            self.q_part.append(cast(Mat3, tuple(r0[i] - p_part[i] for i in range(9))))
            self.b_part.append(_mat_mul(r0, skew))
        self.gravity = _floats(gravity, 3)

    def _pose(self, k: int, q: float) -> tuple[Mat3, Vec3]:
        """Body k's rotation and origin in its parent's frame at joint displacement q."""
        t = self.translation[k]
        if self.prismatic[k]:
            a = self.slide[k]
            return self.p_part[k], (t[0] + q * a[0], t[1] + q * a[1], t[2] + q * a[2])
        c, s = math.cos(q), math.sin(q)
        p, qq, b = self.p_part[k], self.q_part[k], self.b_part[k]
        rotation = tuple(p[i] + c * qq[i] + s * b[i] for i in range(9))
        return cast(Mat3, rotation), t

    def bias(self, q: Sequence[float], qd: Sequence[float]) -> list[float]:
        """Joint forces at zero acceleration, h(q, qdot): Coriolis, centrifugal, gravity.

        Recursive Newton-Euler in the bodies' frames, on spatial vectors as pairs of
        3-vectors: velocities (w, v) and accelerations (dw, dv) of the frame's origin as a
        point of the body, forces (moment about the origin, force). The base accelerates at
        -g, which stands for gravity on every body.

        Args:
            q, qd: Joint displacements [rad, m] and rates, at least n values each.

        Returns:
            n joint torques and forces [N m, N].
        """
        zero: Vec3 = (0.0, 0.0, 0.0)
        g = self.gravity
        base = (zero, zero, zero, (-g[0], -g[1], -g[2]))
        motion: list[tuple[Vec3, Vec3, Vec3, Vec3]] = []  # (w, v, dw, dv) per body
        poses, moments, forces = [], [], []
        for k in range(self.n):
            rotation, r = self._pose(k, q[k])
            poses.append((rotation, r))
            w0, v0, dw0, dv0 = base if self.parent[k] < 0 else motion[self.parent[k]]
            w = _mat_t_vec(rotation, w0)
            v = _mat_t_vec(rotation, _add(v0, _cross(w0, r)))
            dw = _mat_t_vec(rotation, dw0)
            dv = _mat_t_vec(rotation, _add(dv0, _cross(dw0, r)))
            a = self.axis[k]
            rate = (a[0] * qd[k], a[1] * qd[k], a[2] * qd[k])
            if self.prismatic[k]:
                v = _add(v, rate)
                dv = _add(dv, _cross(w, rate))
            else:
                w = _add(w, rate)
                dw = _add(dw, _cross(w, rate))
                dv = _add(dv, _cross(v, rate))
            motion.append((w, v, dw, dv))
            m, h, inertia = self.mass[k], self.first_moment[k], self.inertia[k]
            angular = _add(_mat_vec(inertia, w), _cross(h, v))  # momentum about the origin
            hw = _cross(h, w)
            linear = (m * v[0] - hw[0], m * v[1] - hw[1], m * v[2] - hw[2])
            moment = _add(
                _add(_mat_vec(inertia, dw), _cross(h, dv)),
                _add(_cross(w, angular), _cross(v, linear)),
            )
            hdw, wl = _cross(h, dw), _cross(w, linear)
            moments.append(moment)
            forces.append(tuple(m * dv[i] - hdw[i] + wl[i] for i in range(3)))
        tau = [0.0] * self.n
        for k in reversed(range(self.n)):
            moment, force = moments[k], forces[k]
            tau[k] = _dot(self.axis[k], force if self.prismatic[k] else moment)
            parent = self.parent[k]
            if parent >= 0:
                rotation, r = poses[k]
                turned = _mat_vec(rotation, force)
                forces[parent] = _add(forces[parent], turned)
                moments[parent] = _add(
                    moments[parent], _add(_mat_vec(rotation, moment), _cross(r, turned))
                )
        return tau

    def mass_matrix(self, q: Sequence[float]) -> tuple[tuple[float, ...], ...]:
        """The joint-space mass matrix M(q), n rows of n, by the composite-rigid-body algorithm.

        Each body's composite inertia (its own and its descendants', in its frame) times its
        joint's motion is a spatial force; carried to the root, its component along each
        ancestor's joint is that row's entry.

        Args:
            q: Joint displacements [rad, m], at least n values.
        """
        n = self.n
        poses = [self._pose(k, q[k]) for k in range(n)]
        mass, moment, inertia = list(self.mass), list(self.first_moment), list(self.inertia)
        for k in reversed(range(n)):
            parent = self.parent[k]
            if parent >= 0:
                h, j = _shifted_inertia(*poses[k], mass[k], moment[k], inertia[k])
                mass[parent] += mass[k]
                moment[parent] = _add(moment[parent], h)
                inertia[parent] = cast(Mat3, tuple(inertia[parent][i] + j[i] for i in range(9)))
        out = [[0.0] * n for _ in range(n)]
        for k in range(n):
            a, m, h = self.axis[k], mass[k], moment[k]
            if self.prismatic[k]:
                torque, force = _cross(h, a), (m * a[0], m * a[1], m * a[2])
            else:
                torque, force = _mat_vec(inertia[k], a), _cross(a, h)
            out[k][k] = _dot(a, force if self.prismatic[k] else torque)
            body = k
            while self.parent[body] >= 0:
                rotation, r = poses[body]
                force = _mat_vec(rotation, force)
                torque = _add(_mat_vec(rotation, torque), _cross(r, force))
                body = self.parent[body]
                entry = _dot(self.axis[body], force if self.prismatic[body] else torque)
                out[k][body] = out[body][k] = entry
        return tuple(tuple(row) for row in out)

    def stable_pd(
        self,
        kp: Sequence[float],
        kd: Sequence[float],
        q_target: Sequence[float],
        q: Sequence[float],
        qd_target: Sequence[float],
        qd: Sequence[float],
        limit: Sequence[float],
        dt: float,
    ) -> list[float]:
        """`py_stable_pd` on this model's M(q) and h(q, qdot), for the first len(kp) joints.

        The C version computes both without making them Python objects (~1 us less).
        """
        return py_stable_pd(
            self.mass_matrix(q), kp, kd, q_target, q, qd_target, qd, self.bias(q, qd), limit, dt
        )


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> Mat3:
    """URDF's rpy: Rz(yaw) Ry(pitch) Rx(roll), row-major."""
    rx = _axis_rotation((1.0, 0.0, 0.0), roll)
    ry = _axis_rotation((0.0, 1.0, 0.0), pitch)
    rz = _axis_rotation((0.0, 0.0, 1.0), yaw)
    return _mat_mul(rz, _mat_mul(ry, rx))


def _origin(joint: ET.Element) -> tuple[Mat3, Vec3]:
    element = joint.find("origin")
    xyz = [0.0] * 3 if element is None else [float(v) for v in element.get("xyz", "0 0 0").split()]
    rpy = [0.0] * 3 if element is None else [float(v) for v in element.get("rpy", "0 0 0").split()]
    return _rpy_matrix(*rpy), (xyz[0], xyz[1], xyz[2])


def urdf_attribute(element: ET.Element, name: str, path: str = ".") -> str:
    """The attribute `name` of `element`'s first sub-element at `path` (`.`: its own).

    Raises:
        ValueError: When the URDF has no such element or attribute.
    """
    found = element.find(path)
    value = None if found is None else found.get(name)
    if value is None:
        missing = f"attribute {name!r}" if path == "." else f"<{path} {name}=...>"
        raise ValueError(f"URDF {element.tag} {element.get('name')!r} has no {missing}")
    return value


def chain_parameters(
    urdf: str | Path, tool_link: str
) -> tuple[list[tuple[Mat3, Vec3, Vec3]], tuple[Mat3, Vec3]]:
    """The (joints, tool) arguments of `Chain` for the path from the URDF's root to a link.

    Fixed joints are folded into the neighbouring transforms.

    Raises:
        ValueError: When the link is not in the file, the path has a joint other than
            revolute and fixed, or a joint lacks an element or attribute it needs.
    """
    robot = ET.parse(urdf).getroot()
    by_child = {urdf_attribute(j, "link", "child"): j for j in robot.findall("joint")}
    if tool_link not in by_child:
        raise ValueError(f"{urdf}: no joint has the child link {tool_link!r}")
    path = []
    link = tool_link
    while link in by_child:
        joint = by_child[link]
        path.append(joint)
        link = urdf_attribute(joint, "link", "parent")
    path.reverse()
    identity: Mat3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    joints = []
    pending_r, pending_t = identity, (0.0, 0.0, 0.0)  # fixed transform since the last joint
    for joint in path:
        r, t = _origin(joint)
        tx, ty, tz = _mat_vec(pending_r, t)
        pending_t = (pending_t[0] + tx, pending_t[1] + ty, pending_t[2] + tz)
        pending_r = _mat_mul(pending_r, r)
        kind = joint.get("type")
        if kind == "fixed":
            continue
        if kind not in ("revolute", "continuous"):
            raise ValueError(f"{urdf}: joint {joint.get('name')!r} is {kind}, not revolute")
        axis_element = joint.find("axis")
        axis = (
            [1.0, 0.0, 0.0]
            if axis_element is None
            else [float(v) for v in urdf_attribute(joint, "xyz", "axis").split()]
        )
        norm = math.sqrt(sum(v * v for v in axis))
        joints.append((pending_r, pending_t, (axis[0] / norm, axis[1] / norm, axis[2] / norm)))
        pending_r, pending_t = identity, (0.0, 0.0, 0.0)
    return joints, (pending_r, pending_t)


#: A link as the simulator has it, for `dynamics_parameters`: the name of the joint that
#: moves it, its mass [kg], the diagonal of its inertia [kg m^2] in its inertial frame, and
#: that frame's origin and rotation (row-major 3x3) in the link's frame.
LinkInertial = tuple[str, float, _Floats, _Floats, _Floats]


def dynamics_parameters(urdf: str | Path, links: Sequence[LinkInertial]) -> list[BodySpec]:
    """The `bodies` argument of `Dynamics` for a URDF's joints, in a simulator's link order.

    The tree and the joints' frames and axes are the URDF's; the masses and inertias are
    `links`' (PyBullet, unless told otherwise, computes the inertias from the collision
    shapes instead of reading the URDF's). A link on a fixed joint is folded into the body it
    is fixed to (on the base: dropped, it moves with nothing), so that the bodies are the
    movable joints, in their order in `links`.

    Raises:
        ValueError: When a joint of `links` is not in the URDF, its parent link comes after
            it, or it is not revolute, continuous, prismatic or fixed.
    """
    robot = ET.parse(urdf).getroot()
    by_name = {j.get("name"): j for j in robot.findall("joint")}
    identity: Mat3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    # per link seen: (the body it belongs to, -1: the base; the link's frame in that body's)
    frames: dict[str, tuple[int, Mat3, Vec3]] = {}
    bodies: list[list] = []
    for name, mass, diagonal, position, orientation in links:
        if name not in by_name:
            raise ValueError(f"{urdf}: no joint {name!r}")
        joint = by_name[name]
        parent_link = urdf_attribute(joint, "link", "parent")
        if parent_link in frames:
            body, r_parent, t_parent = frames[parent_link]
        elif parent_link in {urdf_attribute(j, "link", "child") for j in by_name.values()}:
            raise ValueError(f"{urdf}: joint {name!r} comes before its parent link's joint")
        else:  # the root
            body, r_parent, t_parent = -1, identity, (0.0, 0.0, 0.0)
        r, t = _origin(joint)
        r_joint = _mat_mul(r_parent, r)
        t_joint = _add(t_parent, _mat_vec(r_parent, t))
        # the link's first moment and inertia about its origin, in its frame
        principal = (diagonal[0], 0.0, 0.0, 0.0, diagonal[1], 0.0, 0.0, 0.0, diagonal[2])
        moment, inertia = _shifted_inertia(
            orientation, tuple(map(float, position)), float(mass), (0.0, 0.0, 0.0), principal
        )
        kind = joint.get("type")
        child = urdf_attribute(joint, "link", "child")
        if kind == "fixed":
            frames[child] = (body, r_joint, t_joint)
            if body >= 0:
                h, j = _shifted_inertia(r_joint, t_joint, float(mass), moment, inertia)
                spec = bodies[body]
                spec[5] += float(mass)
                spec[6] = _add(spec[6], h)
                spec[7] = tuple(spec[7][i] + j[i] for i in range(9))
            continue
        if kind not in ("revolute", "continuous", "prismatic"):
            raise ValueError(f"{urdf}: joint {name!r} is {kind}, not revolute, prismatic or fixed")
        axis_element = joint.find("axis")
        axis = (
            [1.0, 0.0, 0.0]
            if axis_element is None
            else [float(v) for v in urdf_attribute(joint, "xyz", "axis").split()]
        )
        norm = math.sqrt(sum(v * v for v in axis))
        frames[child] = (len(bodies), identity, (0.0, 0.0, 0.0))
        bodies.append(
            [
                body,
                kind == "prismatic",
                r_joint,
                t_joint,
                (axis[0] / norm, axis[1] / norm, axis[2] / norm),
                float(mass),
                moment,
                inertia,
            ]
        )
    return [cast(BodySpec, tuple(spec)) for spec in bodies]


class Kinematics(Protocol):
    """What a `Chain` computes, in C or in Python: see `PyChain`'s methods."""

    @property
    def n(self) -> int: ...

    def fk(self, q: Sequence[float], /) -> tuple[Vec3, Mat3]: ...

    def jacobian(self, q: Sequence[float], /) -> list[list[float]]: ...

    def tool_state(self, q: Sequence[float], qd: Sequence[float], /) -> tuple[Vec3, Vec3]: ...

    def ik_step(
        self,
        q: Sequence[float],
        target: Sequence[float],
        rotation: Sequence[float],
        damping: float,
        lower: Sequence[float],
        upper: Sequence[float],
        rest: Sequence[float],
        posture_gain: float,
        max_step: Sequence[float],
        /,
    ) -> list[float]: ...


class DynamicsModel(Protocol):
    """What a `Dynamics` computes, in C or in Python: see `PyDynamics`'s methods."""

    @property
    def n(self) -> int: ...

    def bias(self, q: Sequence[float], qd: Sequence[float], /) -> list[float]: ...

    def mass_matrix(self, q: Sequence[float], /) -> tuple[tuple[float, ...], ...]: ...

    def stable_pd(
        self,
        kp: Sequence[float],
        kd: Sequence[float],
        q_target: Sequence[float],
        q: Sequence[float],
        qd_target: Sequence[float],
        qd: Sequence[float],
        limit: Sequence[float],
        dt: float,
        /,
    ) -> list[float]: ...


#: The C extension, None when it is not built or SANDBOX_PURE_PYTHON is set (sandbox._extensions).
_kernel = optional_extension("sandbox.follower._kernel")
KERNEL_AVAILABLE = _kernel is not None

#: The chain kinematics, in C when the extension is built (same methods as `PyChain`).
Chain: Callable[[Sequence[JointSpec], tuple[_Floats, _Floats]], Kinematics]
#: `py_stable_pd`, in C when the extension is built (positional arguments only).
stable_pd: Callable[
    [
        Sequence[_Floats],
        _Floats,
        _Floats,
        _Floats,
        _Floats,
        _Floats,
        _Floats,
        _Floats,
        _Floats,
        float,
    ],
    list[float],
]
#: The rigid-body dynamics, in C when the extension is built (same methods as `PyDynamics`).
Dynamics: Callable[[Sequence[BodySpec], _Floats], DynamicsModel]
#: `py_rate`, in C when the extension is built (positional arguments only).
rate: Callable[[_Floats, _Floats, float], list[float]]
if _kernel is None:
    Chain, stable_pd, Dynamics, rate = PyChain, py_stable_pd, PyDynamics, py_rate
else:
    Chain, stable_pd, Dynamics = _kernel.Chain, _kernel.stable_pd, _kernel.Dynamics
    rate = _kernel.rate


@overload
def load_chain(urdf: str | Path, tool_link: str, *, python: Literal[True]) -> PyChain: ...
@overload
def load_chain(urdf: str | Path, tool_link: str, *, python: bool = False) -> Kinematics: ...
def load_chain(urdf: str | Path, tool_link: str, *, python: bool = False) -> Kinematics:
    """The `Chain` (C when built, or `PyChain` when `python`) from a URDF's root to a link."""
    joints, tool = chain_parameters(urdf, tool_link)
    if python:
        return PyChain(joints, tool)
    return Chain(joints, tool)


def load_dynamics(
    client: BulletClient,
    body: int,
    urdf: str | Path,
    gravity: Sequence[float],
    *,
    python: bool = False,
) -> DynamicsModel:
    """The `Dynamics` (C when built, or `PyDynamics` when `python`) of a body PyBullet loaded
    from `urdf` with a fixed base: the URDF's tree with PyBullet's masses and inertias
    (`getDynamicsInfo`), so that `bias` is its `calculateInverseDynamics` at zero
    acceleration and `mass_matrix` its `calculateMassMatrix`.

    Args:
        client: The PyBullet client holding the body.
        body: Its body id.
        urdf: The file it was loaded from.
        gravity: The world's gravity, 3 floats [m/s^2]. PyBullet's inverse dynamics takes it
            as it is in the base frame, whatever the base's orientation.
    """
    bodies = dynamics_parameters(urdf, pybullet_links(client, body))
    return PyDynamics(bodies, gravity) if python else Dynamics(bodies, gravity)


def pybullet_links(client: BulletClient, body: int) -> list[LinkInertial]:
    """The `links` argument of `dynamics_parameters` for a body PyBullet loaded: its links in
    PyBullet's order (`getJointInfo`), with their masses and inertias (`getDynamicsInfo`)."""
    links: list[LinkInertial] = []
    for j in range(client.getNumJoints(body)):
        name = client.getJointInfo(body, j)[1].decode()
        mass, _, diagonal, position, orientation = client.getDynamicsInfo(body, j)[:5]
        links.append((name, mass, diagonal, position, client.getMatrixFromQuaternion(orientation)))
    return links
