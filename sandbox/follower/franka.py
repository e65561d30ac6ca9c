"""A real Franka arm (or a franky-sim server) over libfranka's network protocol, via franky.

The loop never touches the network. A link thread owns the `franky.Robot`: every control
period it takes the latest command the loop posted (a tuple, replaced whole), turns it into a
Cartesian velocity, applies the arm's limits, sends it as a short `CartesianVelocityMotion`
(a new motion preempts the running one), then reads the arm's state back and publishes it as
the latest state (again one tuple). The loop's `tool_point`, `tool_velocity` and `step` only
read that tuple; a slow or dead link shows as a growing state age, never as a late tick.

The control mode (docs/franka.md has the measurements): streamed Cartesian velocity with
position feedback,

    v = v_p + gain (p_p - p_f),

the feedback no faster than the arm can brake from to stop on the proxy (`approach_speed`),
each motion lasting `MOTION_MS`, so an arm whose link thread stalls comes to rest by itself.
The orientation is held pointing down (tool z along world -z) by an angular-velocity
feedback. In the `direct` framework the velocity sent is the measured one plus the safe
acceleration times the arm's velocity lag (a first-order model of the arm: it neither winds
up nor needs the proxy).

Limits applied before anything is sent (all below Franka's 1.7 m/s and 13 m/s^2): the
proxy's target is clamped into the workspace box and the velocity toward a face is at most
`gain` times the distance to it (none on or past it); the speed is clipped to `max_speed`; the change of the sent
velocity to `max_acceleration` times the time since the last send.

A franky exception while streaming (a reflex, a control exception) stops the follower: no
more motions are sent, its `status` says why, and `recover()` asks the arm's automatic error
recovery (reconnecting when the connection was closed). A network error or no fresh state for
`LOST_S` marks the arm lost.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sandbox.errors import SandboxError

VELOCITY_LAG_S = 0.02  # the arm's velocity follows the one sent about this late [s]
MOTION_MS = 30  # each velocity motion lasts this long unless the next one preempts it [ms]
LOST_S = 0.5  # no fresh arm state for this long: the arm is lost [s]
ROTATION_GAIN = 5.0  # angular velocity per radian of orientation error [1/s]
MAX_ANGULAR_SPEED = 0.5  # [rad/s]
SETTLED_M = 2e-4  # at the start point within this [m], and slower than this per second
SETTLE_TIMEOUT_S = 5.0  # longest wait for it [s]
RESET_SPEED = 0.1  # relative dynamics factor of the move to the start point [-]
GRIPPER_OPEN_M = 0.08  # finger separation when open [m]
GRIPPER_SPEED = 0.05  # [m/s]
PLANNER_FAILED = "Motion planner failed"  # franky's RuntimeError when Ruckig fails on a motion
MAX_REPLANS = 3  # planner failures in a row that stop the follower
WINDOW = 500  # commands the rate and latency statistics look back over
#: Rotation of the tool pointing down: 180 degrees about world x (tool z along world -z).
DOWN = np.diag([1.0, -1.0, -1.0])


@contextlib.contextmanager
def keep_scheduling() -> Iterator[None]:
    """Around making a `franky.Robot`: libfranka raises the thread that makes one to
    SCHED_FIFO 99 wherever the OS lets it (as root; `RealtimeConfig.Ignore` only keeps it
    from failing where it may not). The thread, and every process it starts later, would
    then run ahead of everything else on its core; this puts its scheduling back."""
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)


class ArmError(SandboxError):
    """The arm stopped or was lost during a run (exit status 1: not the user's input)."""

    exit_status = 1


@dataclass(frozen=True)
class ArmLimits:
    """What the link never sends past (scene keys `follower.*`)."""

    low: np.ndarray  # (3,) workspace box [m]
    high: np.ndarray
    max_speed: float  # [m/s]
    max_acceleration: float  # [m/s^2]
    gain: float  # [1/s]


def approach_speed(distance: np.ndarray | float, limits: ArmLimits) -> np.ndarray:
    """The fastest approach to a point `distance` [m] away that can still stop on it:
    `gain` times the distance, and no more than braking at half `max_acceleration` allows
    (the other half is left to the arm's lag)."""
    d = np.maximum(distance, 0.0)
    return np.minimum(limits.gain * d, np.sqrt(limits.max_acceleration * d))


def limit_velocity(
    v: np.ndarray, p_f: np.ndarray, v_last: np.ndarray, elapsed: float, limits: ArmLimits
) -> np.ndarray:
    """The velocity to send: toward a face of the box no faster than `approach_speed` of
    the distance to it (none on or past it: the arm comes to a face without overshoot), speed
    and acceleration clipped.

    Args:
        v: (3,) the velocity asked for [m/s].
        p_f: (3,) the tool point measured [m].
        v_last: (3,) the velocity last sent [m/s].
        elapsed: Time since it was sent [s].
        limits: The arm's limits.
    """
    v = np.clip(
        v, -approach_speed(p_f - limits.low, limits), approach_speed(limits.high - p_f, limits)
    )
    speed = float(np.linalg.norm(v))
    if speed > limits.max_speed:
        v *= limits.max_speed / speed
    dv = v - v_last
    step = float(np.linalg.norm(dv))
    largest = limits.max_acceleration * max(elapsed, 1e-4)
    if step > largest:
        v = v_last + dv * (largest / step)
    return v


def rotation_error(rotation: np.ndarray) -> np.ndarray:
    """(3,) rotation vector from `rotation` to `DOWN`, world frame [rad]."""
    r = DOWN @ rotation.T
    cos = max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0))
    angle = math.acos(cos)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    norm = float(np.linalg.norm(axis))
    if norm < 1e-9:
        return np.zeros(3)
    return axis / norm * angle


def _quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion [x, y, z, w] of a rotation matrix (franky's `Affine` order)."""
    m = rotation
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    x = math.copysign(
        math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2.0, m[2, 1] - m[1, 2]
    )
    y = math.copysign(
        math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2.0, m[0, 2] - m[2, 0]
    )
    z = math.copysign(
        math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2.0, m[1, 0] - m[0, 1]
    )
    return np.array([x, y, z, w])


class FrankaFollower:
    """A Franka arm behind the safety layer (module docstring).

    Args:
        host: The arm's address (its FCI), or a franky-sim server's.
        dt: Control period of the loop [s]; the link sends at most one motion per period.
        limits: What is never sent past.

    Raises:
        SandboxError: franky is not installed, or the arm does not answer at `host`.
    """

    body = None  # no PyBullet body: the scene's objects are virtual obstacles

    def __init__(self, host: str, *, dt: float, limits: ArmLimits) -> None:
        try:
            import franky
        except ImportError as e:
            raise SandboxError(
                "robot franka needs franky: pip install 'ia-acbf-sandbox[franka]'"
            ) from e
        self._franky: Any = franky
        self.host, self.dt, self.limits = host, dt, limits
        self._robot = self._connect()
        self._gripper = self._open_gripper()
        self.gripper_closed = False
        # (kind, values, command id, hand-off time): kind "track" (p, v) or "velocity" (v)
        self._command: tuple[str, tuple[float, ...], int, float] | None = None
        self._command_id = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._recover = threading.Event()
        self._gripper_request: bool | None = None
        # latest state: (p (3,), v (3,), q (7,), read time, id of the last command sent)
        self._arm_time = -1.0
        # (wall, arm) clocks [s] when the run started and now; None: not yet
        self._clock: tuple[tuple[float, float] | None, tuple[float, float] | None] = (None, None)
        self._rotation = DOWN
        self._state = (np.zeros(3), np.zeros(3), np.zeros(7), time.monotonic(), 0)
        self._state = self._read_state(0)
        self._handoffs: deque[tuple[int, float]] = deque(maxlen=WINDOW)
        self._latencies: deque[float] = deque(maxlen=WINDOW)
        self._sends: deque[float] = deque(maxlen=WINDOW)
        self.status = "ok"  # ok | stopped (a reflex, a control exception) | lost
        self.error: str | None = None  # why the arm stopped, while it is stopped
        self.start_error_m = 0.0  # the tool point's distance from the start point [m] (`reset`)
        self.faults = {"reflexes": 0, "recoveries": 0, "lost": 0, "replans": 0}
        self._replans = 0  # planner failures since the last motion sent
        self._thread: threading.Thread | None = None

    # --- set-up ------------------------------------------------------------------------------

    def _connect(self) -> Any:
        franky = self._franky
        try:
            with keep_scheduling():
                robot = franky.Robot(self.host, realtime_config=franky.RealtimeConfig.Ignore)
            robot.recover_from_errors()
        except Exception as e:  # franky raises its own classes, none derived from OSError
            raise SandboxError(
                f"follower.host: no Franka answers at {self.host} ({e}); check the address, "
                "that the arm's FCI is enabled, or start franky-sim"
            ) from e
        return robot

    def _read_state(self, sent: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
        """Read the arm: (tool point, tool velocity, joints, when it last advanced, id of the
        last command sent); the tool's rotation goes to `_rotation` (link thread only)."""
        robot = self._robot
        state = robot.state
        pose = np.array(state.O_T_EE.matrix, dtype=float)
        velocity = robot.current_cartesian_velocity.end_effector_twist.linear
        self._rotation = pose[:3, :3]
        arm_time = state.time.to_sec()
        now = time.monotonic()
        fresh = now if arm_time != self._arm_time else self._state[3]
        if arm_time != self._arm_time:
            self._clock = (self._clock[0] or (now, arm_time), (now, arm_time))
        self._arm_time = arm_time
        return (
            pose[:3, 3].copy(),
            np.array(velocity, dtype=float),
            np.array(state.q, dtype=float),
            fresh,
            sent,
        )

    def reset(self, tool_point: np.ndarray) -> None:
        """Move the arm (slowly, gripper down) to `tool_point`, then start streaming.

        Raises:
            ArmError: The arm does not get there.
        """
        self._halt_thread()
        franky = self._franky
        target = np.clip(np.asarray(tool_point, dtype=float), self.limits.low, self.limits.high)
        motion = franky.CartesianMotion(
            franky.Affine(target, _quaternion_xyzw(DOWN)),
            franky.ReferenceType.Absolute,
            relative_dynamics_factor=RESET_SPEED,
        )
        try:
            self._robot.move(motion)
            self._state = self._read_state(self._command_id)
        except Exception as e:
            raise ArmError(f"franka at {self.host}: cannot move to the start point ({e})") from e
        self._command = None
        self.status, self.error = "ok", None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"franka {self.host}", daemon=True)
        self._thread.start()
        # the pose motion ends near the point: track it until the arm rests on it (after a
        # control exception on the way, recovering: nobody is driving the arm yet)
        deadline = time.monotonic() + SETTLE_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.status == "stopped":
                self.recover()
            elif self.status == "ok":
                self.command(target.tolist(), (0.0, 0.0, 0.0))
                p_f, v_f = self._state[0], self._state[1]
                if np.linalg.norm(p_f - target) < SETTLED_M and np.linalg.norm(v_f) < SETTLED_M:
                    break
            time.sleep(self.dt)
        # how far from the start point the run begins (beyond SETTLED_M: the wait timed out)
        self.start_error_m = float(np.linalg.norm(self._state[0] - target))
        if self.status != "ok":
            raise ArmError(
                f"franka at {self.host}: {self.status} at the start point ({self.error})"
            )
        self._handoffs.clear()  # a run's statistics start here
        self._latencies.clear()
        self._sends.clear()
        self.faults = dict.fromkeys(self.faults, 0)
        self._clock = (None, None)

    # --- the loop side: never blocks ----------------------------------------------------------

    def _post(self, kind: str, values: tuple[float, ...]) -> None:
        self._command_id += 1
        now = time.monotonic()
        self._command = (kind, values, self._command_id, now)
        self._handoffs.append((self._command_id, now))
        self._wake.set()

    def command(self, p_target: Sequence[float], v_target: Sequence[float]) -> None:
        self._post("track", (*p_target, *v_target))

    def command_acceleration(self, a_tool: np.ndarray) -> None:
        """The direct framework: the velocity that gives the arm the safe acceleration, its
        velocity following the one sent with a lag of about `VELOCITY_LAG_S`:
        v = v_f + VELOCITY_LAG_S a."""
        v = self._state[1] + VELOCITY_LAG_S * np.asarray(a_tool, dtype=float)
        self._post("velocity", tuple(v.tolist()))

    def set_gripper(self, closed: bool) -> None:
        self.gripper_closed = closed
        self._gripper_request = closed
        self._wake.set()

    def step(self) -> None:
        """Account the latency of the commands the latest state answers; the arm itself runs
        in real time."""
        sent = self._state[4]
        now = time.monotonic()
        while self._handoffs and self._handoffs[0][0] <= sent:
            _, handed = self._handoffs.popleft()
            self._latencies.append(now - handed)
        if self.status == "ok" and now - self._state[3] > LOST_S:
            self._fail("lost", f"no state from the arm for {now - self._state[3]:.1f} s")

    def tool_point(self) -> np.ndarray:
        return self._state[0].copy()

    def tool_velocity(self) -> np.ndarray:
        return self._state[1].copy()

    def joint_positions(self) -> np.ndarray:
        """(7,) the arm's measured joint positions [rad]."""
        return self._state[2].copy()

    def state_age(self) -> float:
        """Seconds since the last fresh state from the arm."""
        return time.monotonic() - self._state[3]

    def link_stats(self) -> dict[str, Any]:
        """The link's measured command rate [Hz] and command-to-state latency [ms]: from a
        command's hand-off by the loop to the loop's first read of an arm state read after
        the command was sent."""
        sends = list(self._sends)
        rate = (
            (len(sends) - 1) / (sends[-1] - sends[0])
            if len(sends) > 1 and sends[-1] > sends[0]
            else 0.0
        )
        latencies = np.array(self._latencies) * 1e3
        first, last = self._clock
        wall = last[0] - first[0] if first is not None and last is not None else 0.0
        return {
            "status": self.status,
            "error": self.error,
            "start_error_m": self.start_error_m,
            "command_rate_hz": float(rate),
            # the arm's clock against the wall's since the run started: 1 for a real arm; a
            # franky-sim server on a busy machine runs slower, and its arm follows as much later
            "arm_clock_rate": float((last[1] - first[1]) / wall)
            if first is not None and last is not None and wall > 0.0
            else None,
            "latency_ms": {
                "median": float(np.median(latencies)) if len(latencies) else None,
                "p99": float(np.percentile(latencies, 99)) if len(latencies) else None,
            },
            "state_age_ms": float(self.state_age() * 1e3),
            **self.faults,
        }

    def recover(self) -> None:
        """Ask the link to recover the arm from its error (automatic error recovery, or a new
        connection when the old one was closed); the status says how it went."""
        self._recover.set()
        self._wake.set()

    def close(self) -> None:
        """Stop the arm's motion and the link (idempotent)."""
        self._halt_thread()

    # --- the link thread ----------------------------------------------------------------------

    def _halt_thread(self) -> None:
        thread = self._thread
        if thread is not None and thread.is_alive():
            self._stop.set()
            self._wake.set()
            thread.join(timeout=3.0)
        self._thread = None
        with contextlib.suppress(Exception):  # an arm already stopped or gone: nothing to stop
            self._robot.stop()
            self._robot.join_motion(timeout=2.0)

    def _fail(self, status: str, message: str) -> None:
        if status == "lost":
            self.faults["lost"] += 1
        else:
            self.faults["reflexes"] += 1
        self.error, self.status = message, status

    def _run(self) -> None:
        franky = self._franky
        v_last, t_last = np.zeros(3), time.monotonic()
        sent = self._state[4]
        while not self._stop.is_set():
            self._wake.wait(self.dt)
            self._wake.clear()
            if self._recover.is_set():
                self._recover.clear()
                self._try_recover()
                v_last, t_last = np.zeros(3), time.monotonic()
            if self.status != "ok":
                continue
            try:
                command = self._command
                if command is not None and command[2] != sent:
                    p_f, _, _, _, _ = self._state
                    v = self._velocity(command, p_f)
                    now = time.monotonic()
                    v = limit_velocity(v, p_f, v_last, now - t_last, self.limits)
                    w = np.clip(
                        ROTATION_GAIN * rotation_error(self._rotation),
                        -MAX_ANGULAR_SPEED,
                        MAX_ANGULAR_SPEED,
                    )
                    self._robot.move(
                        franky.CartesianVelocityMotion(
                            franky.Twist(v.tolist(), w.tolist()),
                            duration=franky.Duration(MOTION_MS),
                        ),
                        asynchronous=True,
                    )
                    v_last, t_last, sent = v, now, command[2]
                    self._sends.append(now)
                    self._replans = 0
                self._state = self._read_state(sent)
                request = self._gripper_request
                if request is not None:
                    self._gripper_request = None
                    self._move_gripper(request)
            except franky.NetworkException as e:
                self._fail("lost", f"connection lost ({e})")
            except Exception as e:  # franky's ControlException, CommandException, ...
                if self._replan(e):
                    continue
                self._fail("stopped", f"{type(e).__name__}: {e}")

    def _replan(self, error: Exception) -> bool:
        """Whether `error` is franky's motion planner failing on one motion (Ruckig, on the
        arm's measured state; seen once in a few runs against a busy franky-sim), recovered
        from here: the arm held still for that motion. A few in a row stop the follower."""
        if not (isinstance(error, RuntimeError) and PLANNER_FAILED in str(error)):
            return False
        if self._replans >= MAX_REPLANS:
            return False
        self._replans += 1
        self.faults["replans"] += 1
        with contextlib.suppress(Exception):  # the arm gone as well: the next read says so
            self._robot.recover_from_errors()
        return True

    def _velocity(
        self, command: tuple[str, tuple[float, ...], int, float], p_f: np.ndarray
    ) -> np.ndarray:
        kind, values = command[0], np.array(command[1])
        if kind == "velocity":
            return values
        error = np.clip(values[:3], self.limits.low, self.limits.high) - p_f
        distance = float(np.linalg.norm(error))
        if distance < 1e-12:
            return values[3:]
        return values[3:] + error * (float(approach_speed(distance, self.limits)) / distance)

    def _open_gripper(self) -> Any:
        """franky's `Gripper` at the arm's address, or None for an arm without one."""
        try:
            return self._franky.Gripper(self.host)
        except Exception:  # no gripper server: the arm has no hand
            return None

    def _move_gripper(self, closed: bool) -> None:
        """Start the fingers moving (franky's asynchronous move: it never waits)."""
        if self._gripper is not None:
            self._gripper.move_async(0.0 if closed else GRIPPER_OPEN_M, GRIPPER_SPEED)

    def gripper_width(self) -> float | None:
        """The fingers' separation [m] (a blocking read: not for the loop), None without
        a gripper."""
        return None if self._gripper is None else float(self._gripper.width)

    def _try_recover(self) -> None:
        franky = self._franky
        try:
            try:
                self._robot.recover_from_errors()
            except franky.NetworkException:
                self._robot = self._connect()
                self._gripper = self._open_gripper()
            self._state = self._read_state(self._state[4])
        except Exception as e:
            self.error = f"recovery failed ({e})"
            return
        self._command = None
        self.faults["recoveries"] += 1
        self.status, self.error = "ok", None


class ArmPoses:
    """The link poses the page draws, from the arm's measured joint positions: the Panda's
    model, kinematic only (a PyBullet client of its own, no world, nothing simulated)."""

    def __init__(self) -> None:
        from sandbox.follower.panda import _load_panda
        from sandbox.sim.bullet import connect

        self._client = connect()
        self._body = _load_panda(self._client)

    def links(self, q: np.ndarray, out: np.ndarray) -> None:
        """Fill `out` (LINKS, 7), rows 1.. with the links' world poses (position, xyzw) at
        joint positions `q` (7,); row 0, the base, stays at the origin."""
        from sandbox.follower.panda import ARM_JOINTS, LINKS

        client = self._client
        for joint, angle in zip(ARM_JOINTS, q, strict=True):
            client.resetJointState(self._body, joint, float(angle))
        states = client.getLinkStates(
            self._body, list(range(LINKS - 1)), computeForwardKinematics=1
        )
        for i, state in enumerate(states):
            out[i + 1, :3], out[i + 1, 3:] = state[4], state[5]

    def close(self) -> None:
        self._client.disconnect()
