"""The follower: PyBullet's Franka Panda, torque-controlled along a tool-point target.

Tool point: link 11 `panda_grasptarget` of pybullet_data's `franka_panda/panda.urdf`, between
the fingertips (7 mm above their ends). The gripper is held pointing straight down; `yaw`
turns it about world z (0: the fingers open along world y).

Joint-space tracking, eq. (11) with the damping on the velocity error,
`tau = K_f (q_p - q_f) + D_f (qdot_p - qdot_f) + h(q_f, qdot_f)`:

- Once per control period (`command`), `q_p` by one damped-least-squares IK step towards the
  target with the fixed orientation, on the URDF's chain (`kernel.Chain.ik_step`), warm
  started from the previous `q_p`: a pull of the redundancy towards `HOME`'s posture in the
  null space (`IK_POSTURE_TIME_CONSTANT`), a damping that grows with the error, a step
  scaled to the joints' speed limits, and Franka's joint ranges with joint 4 kept at or
  below `elbow_stretch()`.
- `qdot_p` is the finite difference of successive `q_p` over the control period.
- At every physics step (`step`; one per control period in every run, `substeps`), the
  joint PD with Coriolis and gravity on the period's `q_p`, `qdot_p`, discretized so that it
  is stable at the step (`sandbox.follower.kernel.stable_pd`), clipped to the URDF's effort
  limits. M and h are the kernel's `Dynamics` of the loaded body, both at every step, in one
  call. PyBullet clears TORQUE_CONTROL forces after every `stepSimulation`, so a torque is
  sent before each step.

`command_acceleration` is the `direct` framework: operational-space control of the tool
point through the nominal model, its torque held over the period. Any payload is unknown to
both controllers: they use the plain Panda model, so it acts as a disturbance. Near a
singularity (a reference out of reach) its task-space inertia is capped
(`_OSC_EIGENVALUE_FLOOR`), and a joint past its speed limit is braked.

The tool point and its velocity are the chain's forward kinematics of the joint state, read
once per physics step. `reachable` tells whether a tool point can be reached with the
downward orientation. The per-period path calls `pybullet` with `physicsClientId` directly
and does its 7-element arithmetic on Python floats.

Why each piece is the way it is, with the measurements: `docs/follower.md`.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet_data

from sandbox.errors import ConfigError
from sandbox.follower import kernel
from sandbox.follower.base import RobotBody
from sandbox.follower.robots import Payload
from sandbox.sim.bullet import BulletClient, connect, pybullet
from sandbox.sim.world import GRAVITY, World

PANDA_URDF = "franka_panda/panda.urdf"
ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS = (9, 10)
JOINTS = ARM_JOINTS + FINGER_JOINTS  # every movable joint, in PyBullet's DoF order
TOOL_LINK = 11  # panda_grasptarget
HAND_LINK = 8  # panda_hand: holds a grasped object
FINGER_LINKS = (9, 10)  # panda_leftfinger, panda_rightfinger
LINKS = 13  # the base and its 12 PyBullet links, as the page draws them

#: Rest posture [rad]: elbow up, hand down, fingers along world y. Seed and null-space
#: target of the IK in `reset`, posture target of the operational-space control.
HOME = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
HOME.setflags(write=False)

FINGER_OPEN = 0.04  # opening of each finger when open [m]
FINGER_FORCE = 20.0  # force limit of each finger's position motor, the URDF's effort [N]

PAYLOAD_RADIUS = 0.02  # radius of the payload sphere [m]

#: A tool point is reachable when the IK lands within this distance of it [m].
REACH_TOLERANCE = 5e-3
SHOULDER = np.array([0.0, 0.0, 0.333])  # joint 2's axis above the base [m]
REACH_RADIUS = 0.855  # farthest tool point from the shoulder [m]
MIN_RADIUS_XY = 0.15  # nearest tool point to the base's vertical axis [m]

#: Damping of the IK of `reset`, per joint; PyBullet's default (0.1) converges slowly.
_RESET_DAMPING = [1e-3] * len(JOINTS)
#: lambda of the tracking IK step [-]: small beside the Jacobian's singular values (> 0.05
#: in the workspace), so the step lands on the target.
_IK_STEP_DAMPING = 1e-3
#: The tracking IK pulls the arm's redundancy (its self-motion, which leaves the tool pose
#: alone) towards HOME's with this time constant [s]. Without the pull, minimum-norm steps
#: let the elbow wander: 2 rad in five 0.15-m circles, until joint 2 nears its limit.
IK_POSTURE_TIME_CONSTANT = 1.0
_RESET_ITERATIONS = 200
#: `reset` settles PyBullet's solution with this many tracking IK steps, each asking for this
#: share of the way to HOME's posture: (1 - 0.2)^100 = 2e-10 of the offset is left.
_RESET_SETTLE_STEPS = 100
_RESET_POSTURE_GAIN = 0.2
_NO_STEP_LIMIT = [math.inf] * len(ARM_JOINTS)
#: The direct framework's task-space inertia inverts the eigenvalues of `J M^-1 J^T`
#: (inverse effective masses [1/kg], inertias [1/(kg m^2)]) floored at this: at most 33 kg
#: or kg m^2 near a singularity. Its smallest in Experiment 1 is 0.084; a reference dragged
#: out of reach drives it to 0, where the plain inverse spun the joints at 76 rad/s.
_OSC_EIGENVALUE_FLOOR = 0.03


@dataclass(frozen=True)
class PandaGains:
    """Gains of the Panda's controllers.

    The joint gains are stable with the step-stable PD (`kernel.stable_pd`), and with the
    explicit PD at 1 kHz; a large damping on joint 7 diverges (`docs/follower.md`).

    Attributes:
        joint_kp: K_f of eq. (11), one per arm joint [N m/rad].
        joint_kd: D_f of eq. (11), one per arm joint [N m s/rad].
        orientation_kp: Operational-space orientation stiffness [1/s^2].
        orientation_kd: Operational-space orientation damping [1/s].
        posture_kp: Operational-space null-space joint stiffness towards `HOME` [N m/rad].
        posture_kd: Operational-space null-space joint damping [N m s/rad].
    """

    joint_kp: tuple[float, ...] = (600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0)
    joint_kd: tuple[float, ...] = (30.0, 30.0, 30.0, 30.0, 10.0, 10.0, 2.0)
    orientation_kp: float = 400.0
    orientation_kd: float = 40.0
    posture_kp: float = 10.0
    posture_kd: float = 2.0

    def __post_init__(self) -> None:
        for name in ("joint_kp", "joint_kd"):
            values = getattr(self, name)
            if len(values) != len(ARM_JOINTS) or min(values) < 0.0:
                raise ConfigError(f"{name} must be 7 values >= 0, got {values}")
        for name in ("orientation_kp", "orientation_kd", "posture_kp", "posture_kd"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")


def downward_orientation(yaw: float = 0.0) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of the tool frame pointing down, turned by `yaw` [rad] about z.

    The tool frame is `Rz(yaw) Rx(pi)`: its z axis points down and the fingers open along
    (sin yaw, -cos yaw, 0), i.e. along world y for yaw = 0 and world x for yaw = pi/2.
    """
    return (math.cos(0.5 * yaw), math.sin(0.5 * yaw), 0.0, 0.0)


class PandaFollower:
    """The Franka Panda in a `World`, tracking a tool-point target.

    Args:
        world: The world to load the robot into; its `dt_physics` must be
            `1 / (rate_hz * substeps)`.
        rate_hz: Control rate [Hz].
        substeps: Physics steps per control period.
        payload: Unmodelled swinging payload (Experiment 1): a sphere of `payload.mass` and
            radius `PAYLOAD_RADIUS` hung `payload.length` below the tool point by a ball
            joint (a point-to-point constraint). It collides with the world, not with the
            robot. None: no payload.
        yaw: Rotation of the downward gripper about world z [rad]; see
            `downward_orientation`.
        gains: Controller gains; None: `PandaGains()`.
        ik_iterations: IK iterations per control period, >= 1.

    Raises:
        ConfigError: On an argument out of range or a world whose time step does not match.
    """

    def __init__(
        self,
        world: World,
        *,
        rate_hz: float = 500.0,
        substeps: int = 1,
        payload: Payload | None = None,
        yaw: float = 0.0,
        gains: PandaGains | None = None,
        ik_iterations: int = 1,
    ) -> None:
        if not rate_hz > 0.0:
            raise ConfigError(f"rate_hz must be > 0 Hz, got {rate_hz}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ConfigError(f"substeps must be an integer >= 1, got {substeps}")
        if not (isinstance(ik_iterations, int) and ik_iterations >= 1):
            raise ConfigError(f"ik_iterations must be an integer >= 1, got {ik_iterations}")
        dt_physics = 1.0 / (rate_hz * substeps)
        if not math.isclose(world.dt_physics, dt_physics, rel_tol=1e-9):
            raise ConfigError(
                f"the world's dt_physics is {world.dt_physics} s but 1 / (rate_hz * substeps)"
                f" = {dt_physics} s: build the World with dt_physics={dt_physics}"
            )
        if payload is not None and not (payload.mass > 0.0 and payload.length > 0.0):
            raise ConfigError(f"payload mass and length must be > 0, got {payload}")
        self._world = world
        self._cid = world.client_id
        # (world.steps, (q, qd) of the 9 joints, tool (position, velocity)): read once a step
        self._state_cache: tuple[int, tuple | None, tuple | None] = (-1, None, None)
        self._rate = float(rate_hz)
        self._dt_physics = dt_physics
        self._substeps = substeps
        self._gains = PandaGains() if gains is None else gains
        self._ik_iterations = ik_iterations
        self._rest = HOME.tolist()
        self._posture_gain = 1.0 / (rate_hz * ik_iterations * IK_POSTURE_TIME_CONSTANT)
        self.set_yaw(yaw)
        client = world.client
        self._body = _load_panda(client)
        self._body_facts = RobotBody(
            body_id=self._body,
            urdf=PANDA_URDF,
            joints=JOINTS,
            hand_link=HAND_LINK,
            finger_links=FINGER_LINKS,
            links=LINKS,
            base_links=(-1, 0),  # panda_link0 and panda_link1
        )
        _, _, self._effort, speed = (limit.tolist() for limit in _arm_limits(client, self._body))
        self._lower, self._upper = (limit.tolist() for limit in tracking_limits())
        # q_p moves no faster than the joints' speed limits: the IK step's largest move
        self._max_step = [v / (rate_hz * ik_iterations) for v in speed]
        self._speed = np.array(speed)  # [rad/s]
        self._chain = kernel.load_chain(urdf_path(), "panda_grasptarget")  # base at the origin
        self._dynamics = kernel.load_dynamics(client, self._body, urdf_path(), (0.0, 0.0, GRAVITY))
        # The base stands on the ground: that permanent contact costs ~70 us per physics step.
        client.setCollisionFilterPair(self._body, world.ground_id, -1, -1, 0)
        client.setJointMotorControlArray(
            self._body, ARM_JOINTS, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(ARM_JOINTS)
        )
        self._payload = payload
        self._payload_body = None if payload is None else self._attach_payload(payload)
        self._gripper_closed = False
        self.set_gripper(closed=False)
        self._q_target: Sequence[float] = HOME.tolist()  # q_p, 7 [rad]
        self._qd_target: Sequence[float] = [0.0] * len(ARM_JOINTS)  # qdot_p, 7 [rad/s]
        # Torque of `command_acceleration`, held over the period, 7 [N m]; None: joint PD.
        self._held_torque: list[float] | None = None
        self._torque: Sequence[float] = [0.0] * len(ARM_JOINTS)  # sent for the last step [N m]
        self._jacobian_prev: np.ndarray | None = None  # (6, 7), for Jdot qdot
        self._set_rest(HOME.tolist())

    @property
    def world(self) -> World:
        """The world the robot lives in."""
        return self._world

    @property
    def body_id(self) -> int:
        """PyBullet body id of the robot."""
        return self._body

    @property
    def body(self) -> RobotBody:
        """The robot's body in the world (`Follower.body`)."""
        return self._body_facts

    @property
    def payload_body_id(self) -> int | None:
        """PyBullet body id of the payload sphere, None without payload."""
        return self._payload_body

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self._rate

    @property
    def gripper_closed(self) -> bool:
        """The last gripper command."""
        return self._gripper_closed

    def reset(self, tool_point: np.ndarray | Sequence[float]) -> None:
        """Put the robot at rest with its tool point at `tool_point`.

        The joints are set (not driven) to the IK solution from `HOME` with a null-space
        pull towards it (PyBullet's), settled by the tracking IK step with a strong pull to
        the posture that step keeps (so the arm holds still there); the fingers to the
        current gripper command; the payload, if any, hangs at rest below the tool point.

        Args:
            tool_point: (3,) [m].

        Raises:
            ConfigError: When the tool point cannot be reached within `REACH_TOLERANCE`;
                the robot then stays where it was.
        """
        target = np.asarray(tool_point, dtype=float)
        q = _solve(self._world.client, self._body, self._chain, target, self._orientation)
        q_before = self.joint_positions()[: len(ARM_JOINTS)]
        self._set_rest(q)
        error = float(np.linalg.norm(self.tool_point() - target))
        if error > REACH_TOLERANCE:
            self._set_rest(q_before.tolist())
            raise ConfigError(
                f"tool point {target.tolist()} is out of the Panda's reach with the gripper"
                f" pointing down (IK error {error:.4f} m > {REACH_TOLERANCE} m)"
            )

    def set_yaw(self, yaw: float) -> None:
        """Turn the downward gripper's target about world z to `yaw` [rad] (`downward_orientation`);
        the tracking keeps joint 7 within its limits, so a yaw beyond them is met as far as
        they allow."""
        self.yaw = yaw
        self._orientation = downward_orientation(yaw)
        self._rotation_rows = tuple(pybullet.getMatrixFromQuaternion(self._orientation))
        self._rotation = np.array(self._rotation_rows).reshape(3, 3)

    def command(self, p_target: Sequence[float], v_target: Sequence[float] | None = None) -> None:
        """Set the joint-space tracking target for the coming period, eq. (11).

        Args:
            p_target: Tool-point target p_p, (3,) [m]; the orientation is the downward one
                at the yaw of `set_yaw`.
            v_target: Target velocity (3,) [m/s], taken for the `Follower` protocol and not
                used: qdot_p is the finite difference of successive q_p (module docstring).
        """
        q_prev = q_target = self._q_target
        for _ in range(self._ik_iterations):
            q_target = self._chain.ik_step(
                q_target,
                p_target,
                self._rotation_rows,
                _IK_STEP_DAMPING,
                self._lower,
                self._upper,
                self._rest,
                self._posture_gain,
                self._max_step,
            )
        self._qd_target = kernel.rate(q_target, q_prev, self._rate)
        self._q_target = q_target
        self._held_torque = None
        self._jacobian_prev = None

    def command_acceleration(self, a_tool: np.ndarray | Sequence[float]) -> None:
        """Compute the torque giving the tool point acceleration `a_tool` (`direct` framework).

        Operational-space control through the nominal model (the URDF's, without payload):
        `tau = J^T Lambda (a - Jdot qdot) + N^T (kp_n (q_home - q) - kd_n qdot) + C qdot + g`
        with the 6-D task `a = [a_tool; kp_o e_o - kd_o omega]` holding the downward
        orientation, `Lambda = (J M^-1 J^T)^-1`, `N^T = I - J^T Jbar^T`,
        `Jbar = M^-1 J^T Lambda`. `Jdot qdot` is the finite difference of J over the control
        period times qdot (0 on the first call after `reset`). The torque is held over the
        period. The joint target follows the measured joints, so `command` can take over.

        Args:
            a_tool: Desired tool-point acceleration, (3,) [m/s^2].
        """
        q_all, qd_all = self._joint_states()
        q, qd = np.array(q_all[:7]), np.array(qd_all[:7])
        self._q_target, self._qd_target = q_all[:7], qd_all[:7]
        mass = np.array(self._dynamics.mass_matrix(q_all))[:7, :7]
        jacobian = np.array(self._chain.jacobian(q_all))  # (6, 7)
        bias = self._dynamics.bias(q_all, qd_all)
        rotation = np.array(self._chain.fk(q_all)[1]).reshape(3, 3)
        # Orientation error, a rotation vector for small errors [rad], (3,).
        e_orientation = 0.5 * np.cross(rotation.T, self._rotation.T).sum(axis=0)
        omega = jacobian[3:] @ qd  # [rad/s]
        gains = self._gains
        a_task = np.concatenate(
            [a_tool, gains.orientation_kp * e_orientation - gains.orientation_kd * omega]
        )
        if self._jacobian_prev is not None:
            a_task -= (jacobian - self._jacobian_prev) @ qd * self._rate
        self._jacobian_prev = jacobian
        mass_inv = np.linalg.inv(mass)
        # Lambda = (J M^-1 J^T)^-1 with the inverse's eigenvalues floored (module docstring)
        w, v = np.linalg.eigh(jacobian @ mass_inv @ jacobian.T)
        lam = (v / np.maximum(w, _OSC_EIGENVALUE_FLOOR)) @ v.T  # (6, 6)
        jacobian_bar = mass_inv @ jacobian.T @ lam  # (7, 6)
        posture = gains.posture_kp * (HOME - q) - gains.posture_kd * qd  # (7,) [N m]
        null_projector_t = np.eye(7) - jacobian.T @ jacobian_bar.T  # N^T (7, 7)
        tau = jacobian.T @ (lam @ a_task) + null_projector_t @ posture + bias[:7]
        # a joint past its speed limit is braked by its D_f, on the speed above the limit
        tau -= np.array(gains.joint_kd) * (qd - np.clip(qd, -self._speed, self._speed))
        effort = np.array(self._effort)
        self._held_torque = np.clip(tau, -effort, effort).tolist()

    def set_gripper(self, closed: bool) -> None:
        """Close the fingers (target 0, squeezing with FINGER_FORCE) or open them (0.04 m each)."""
        self._gripper_closed = bool(closed)
        opening = 0.0 if closed else FINGER_OPEN
        self._world.client.setJointMotorControlArray(
            self._body,
            FINGER_JOINTS,
            pybullet.POSITION_CONTROL,
            targetPositions=[opening, opening],
            forces=[FINGER_FORCE, FINGER_FORCE],
        )

    def step(self) -> None:
        """Advance the physics by one control period (`substeps` physics steps).

        After `command`, the joint PD runs at every physics step on the period's `q_p`,
        `qdot_p`; after `command_acceleration`, its torque is held over the period.
        """
        for _ in range(self._substeps):
            tau = self._joint_pd() if self._held_torque is None else self._held_torque
            self._torque = tau
            pybullet.setJointMotorControlArray(
                self._body,
                ARM_JOINTS,
                pybullet.TORQUE_CONTROL,
                forces=tau,
                physicsClientId=self._cid,
            )
            self._world.step()

    @property
    def joint_torques(self) -> list[float]:
        """The arm's joint torques sent for the last physics step, 7 [N m] (zeros before the
        first; PyBullet's joint states report 0 as the applied torque in torque control)."""
        return list(self._torque)

    def tool_point(self) -> np.ndarray:
        """Tool-point position p_f, (3,) [m]."""
        return np.array(self._state()[2][0])

    def opening(self) -> tuple[float, float]:
        """The gripper's opening, each finger's [m] (0 closed, 0.04 open), and its rate
        [m/s]: the two fingers' mean."""
        q, qd = self._state()[1]
        return 0.5 * (q[7] + q[8]), 0.5 * (qd[7] + qd[8])

    def tool_velocity(self) -> np.ndarray:
        """Tool-point linear velocity, (3,) [m/s]."""
        return np.array(self._state()[2][1])

    def _state(self) -> tuple:
        """(steps, (q, qd), (tool position, velocity)) of the current physics step.

        The joints are read and the tool's kinematics computed once per physics step, not
        per call.
        """
        state = self._state_cache
        if state[0] != self._world.steps:  # -1 after a reset
            states = pybullet.getJointStates(self._body, JOINTS, physicsClientId=self._cid)
            q, qd, _, _ = zip(*states, strict=True)  # positions, velocities, forces, torques
            state = (self._world.steps, (q, qd), self._chain.tool_state(q, qd))
            self._state_cache = state
        return state

    def joint_positions(self) -> np.ndarray:
        """Joint positions, 7 arm joints [rad] then 2 fingers [m], (9,)."""
        return np.array(self._joint_states()[0])

    def _set_rest(self, q: list[float]) -> None:
        """Set the arm at rest at `q`, 7 [rad], hold it there, hang the payload below."""
        client = self._world.client
        fingers = 0.0 if self._gripper_closed else FINGER_OPEN
        for joint, angle in zip(JOINTS, (*q, fingers, fingers), strict=True):
            client.resetJointState(self._body, joint, angle, targetVelocity=0.0)
        self._q_target = list(q)
        self._qd_target = [0.0] * len(ARM_JOINTS)
        self._jacobian_prev = None
        self._held_torque = None
        self._state_cache = (-1, None, None)
        if self._payload is not None and self._payload_body is not None:
            below = self.tool_point() - [0.0, 0.0, self._payload.length]
            client.resetBasePositionAndOrientation(self._payload_body, below, [0, 0, 0, 1])
            client.resetBaseVelocity(self._payload_body, [0.0] * 3, [0.0] * 3)

    def _joint_pd(self) -> list[float]:
        """Eq. (11), damping on the velocity error, plus Coriolis and gravity, step-stable,
        clipped.

        `sandbox.follower.kernel.stable_pd` gives the discretization; M and h are the plain
        Panda's (`kernel.Dynamics`), both computed at every step, in one call.
        Returns tau, 7 [N m].
        """
        q_all, qd_all = self._state()[1]
        gains = self._gains
        return self._dynamics.stable_pd(
            gains.joint_kp,
            gains.joint_kd,
            self._q_target,
            q_all,
            self._qd_target,
            qd_all,
            self._effort,
            self._dt_physics,
        )

    def _joint_states(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Positions and velocities of the 9 movable joints."""
        return self._state()[1]

    def _attach_payload(self, payload: Payload) -> int:
        client = self._world.client
        body = client.createMultiBody(
            baseMass=payload.mass,
            baseCollisionShapeIndex=client.createCollisionShape(
                pybullet.GEOM_SPHERE, radius=PAYLOAD_RADIUS
            ),
            baseVisualShapeIndex=client.createVisualShape(
                pybullet.GEOM_SPHERE, radius=PAYLOAD_RADIUS, rgbaColor=[0.3, 0.3, 0.3, 1.0]
            ),
        )
        client.createConstraint(
            self._body,
            TOOL_LINK,
            body,
            -1,
            pybullet.JOINT_POINT2POINT,
            jointAxis=[0.0, 0.0, 0.0],
            parentFramePosition=[0.0, 0.0, 0.0],
            childFramePosition=[0.0, 0.0, payload.length],
        )
        for link in range(-1, client.getNumJoints(self._body)):
            client.setCollisionFilterPair(self._body, body, link, -1, 0)
        return body


def reachable(tool_point: Sequence[float], *, yaw: float = 0.0) -> bool:
    """Whether the Panda can put its tool point at `tool_point` with the gripper down.

    True when the point lies in the workspace shell (at most `REACH_RADIUS` from the
    shoulder, at least `MIN_RADIUS_XY` from the base's vertical axis, not below the ground)
    and the IK from `HOME`, within the joint limits, lands within `REACH_TOLERANCE` of it.
    Uses a private kinematic model, created on the first call (~0.1 s) and kept; later
    calls take ~2 ms.

    Args:
        tool_point: (3,) [m].
        yaw: Gripper yaw about world z [rad], as `PandaFollower`'s.
    """
    target = np.asarray(tool_point, dtype=float)
    if (
        np.linalg.norm(target - SHOULDER) > REACH_RADIUS
        or math.hypot(target[0], target[1]) < MIN_RADIUS_XY
        or target[2] < 0.0
    ):
        return False
    client, body, chain = _kinematic_model()
    q = _solve(client, body, chain, target, downward_orientation(yaw))
    return math.dist(chain.fk(q)[0], target) <= REACH_TOLERANCE


@functools.cache
def _kinematic_model() -> tuple[BulletClient, int, kernel.Kinematics]:
    """A Panda alone in its own DIRECT client, and its chain, for `reachable`."""
    client = connect()
    return client, _load_panda(client), kernel.load_chain(urdf_path(), "panda_grasptarget")


@functools.cache
def tracking_limits() -> tuple[np.ndarray, np.ndarray]:
    """The joint ranges the IK keeps the arm in [rad], (7,) each: Franka's (the URDF's
    `safety_controller` soft limits, inside the `limit` ones PyBullet reads), with joint 4
    at most `elbow_stretch()`."""
    robot = ET.parse(urdf_path()).getroot()
    by_name = {joint.get("name"): joint for joint in robot.findall("joint")}
    arm = [by_name[f"panda_joint{i}"] for i in range(1, 8)]
    lower, upper = (
        np.array([float(kernel.urdf_attribute(j, limit, "safety_controller")) for j in arm])
        for limit in ("soft_lower_limit", "soft_upper_limit")
    )
    upper[3] = min(upper[3], elbow_stretch())
    lower.setflags(write=False)
    upper.setflags(write=False)
    return lower, upper


def urdf_path() -> str:
    return str(Path(pybullet_data.getDataPath()) / PANDA_URDF)


def _load_panda(client: BulletClient) -> int:
    """The Panda, its base frame at the world's origin (where `Chain` puts it).

    Without its visual meshes: nothing renders this world (the camera has a mirror of its
    own, the page its own meshes), and they are 85 % of the load (~90 ms of ~105 ms here),
    which every run pays.
    """
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    return client.loadURDF(
        PANDA_URDF, [0.0, 0.0, 0.0], useFixedBase=True, flags=pybullet.URDF_IGNORE_VISUAL_SHAPES
    )


def _arm_limits(
    client: BulletClient, body: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arm's lower and upper position limits [rad], effort limits [N m] and speed limits
    [rad/s], (7,) each, from the URDF."""
    infos = [client.getJointInfo(body, joint) for joint in ARM_JOINTS]
    lower, upper, effort, speed = (np.array([info[i] for info in infos]) for i in (8, 9, 10, 11))
    return lower, upper, effort, speed


@functools.cache
def elbow_stretch() -> float:
    """Joint 4's angle at which the shoulder-to-wrist distance (joint 2's origin to joint
    6's) is largest, -0.467 rad for the Panda [rad].

    The elbow's two 0.0825-m offsets make the arm longest with the elbow bent by this much,
    not straight. At the edge of the reach both sides of it are a first-order tie, and an IK
    that took the straight side (up to the limit, -0.07) can no more come back in: moving
    the tool inwards would first need the arm to get longer. The tracking IK keeps joint 4
    at or below this angle, which costs no reach.
    """
    chain = kernel.load_chain(urdf_path(), "panda_grasptarget", python=True)
    origins, axes = chain.joint_axes([0.0] * chain.n)
    axis = np.array(axes[3])

    def across(v: np.ndarray) -> np.ndarray:
        return v - axis * (axis @ v)

    shoulder = across(np.subtract(origins[3], origins[1]))  # joint 2 -> 4, then 4 -> 6
    wrist = across(np.subtract(origins[5], origins[3]))
    # joint 4 turns `wrist` about `axis`: the distance is largest when it lines up with
    # `shoulder`, i.e. after turning by minus their signed angle
    return -math.atan2(axis @ np.cross(shoulder, wrist), shoulder @ wrist)


def _solve(
    client: BulletClient,
    body: int,
    chain: kernel.Kinematics,
    target: np.ndarray,
    orientation: tuple[float, float, float, float],
) -> list[float]:
    """Arm angles, 7 [rad], putting the tool point at `target` (3,) [m] with `orientation`.

    PyBullet's null-space IK from `HOME` finds the pose (`_solve_from_home`); clipped to
    `tracking_limits`, it is settled by the tracking IK step with a strong pull to the
    posture that step keeps, so that an arm reset there holds still under tracking.
    """
    lower, upper = (limit.tolist() for limit in tracking_limits())
    rotation = pybullet.getMatrixFromQuaternion(orientation)
    q = np.clip(_solve_from_home(client, body, target, orientation), lower, upper).tolist()
    goal, rest = target.tolist(), HOME.tolist()
    for _ in range(_RESET_SETTLE_STEPS):
        q = chain.ik_step(
            q,
            goal,
            rotation,
            _IK_STEP_DAMPING,
            lower,
            upper,
            rest,
            _RESET_POSTURE_GAIN,
            _NO_STEP_LIMIT,
        )
    return q


def _solve_from_home(
    client: BulletClient,
    body: int,
    target: np.ndarray,
    orientation: tuple[float, float, float, float],
) -> np.ndarray:
    """Arm angles (7,) [rad] putting the tool point at `target` (3,) [m], from `HOME`.

    A null-space IK pulled towards `HOME` chooses the elbow; it stops ~1.5 mm short of the
    target (PyBullet's null-space term leaks into the task), so undamped iterations polish
    the solution. Both run from explicit seeds: the body's joint state is not used.
    """
    lower, upper, _, _ = _arm_limits(client, body)
    base_com = np.array(client.getBasePositionAndOrientation(body)[0])
    goal = (target - base_com).tolist()
    home = [*HOME, FINGER_OPEN, FINGER_OPEN]
    q = client.calculateInverseKinematics(
        body,
        TOOL_LINK,
        goal,
        orientation,
        lowerLimits=[*lower, 0.0, 0.0],
        upperLimits=[*upper, FINGER_OPEN, FINGER_OPEN],
        jointRanges=[*(upper - lower), FINGER_OPEN, FINGER_OPEN],
        restPoses=home,
        currentPositions=home,
        maxNumIterations=_RESET_ITERATIONS,
        residualThreshold=1e-9,
    )
    q = client.calculateInverseKinematics(
        body,
        TOOL_LINK,
        goal,
        orientation,
        currentPositions=list(q),
        jointDamping=_RESET_DAMPING,
        maxNumIterations=_RESET_ITERATIONS,
        residualThreshold=1e-9,
    )
    return np.array(q[: len(ARM_JOINTS)])
