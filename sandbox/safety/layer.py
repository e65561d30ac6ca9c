"""The safety layer: virtual proxy, nominal PD, barrier QP and IA-ACBF, one `step` per tick.

One tick (`docs/safety.md`):

1. Reference velocity and acceleration: filtered finite differences of the leader samples.
2. Nominal input, eq. (10) with the reference acceleration in place of the proxy's own:
   u_no = M_p a_r + D_p (v_r - v_p) + K_p (p_r - p_p).
3. Safe input by method: `ia-acbf` and `cbf` project u_no on the barrier rows (eq. 5),
   `apf` adds the repulsion, `none` passes u_no through; a plugin's Python method
   (`methods.py`) gives it from a `FilterInput`, the kernel running in its `external` mode.
4. Proxy integration, semi-implicit Euler: v <- v + dt u_p / m_p, p <- p + dt v (eq. 9).
5. Intention detection at the new state, then confidence and Delta h (eqs. 14-21). The
   Delta h computed in tick k shapes the barrier of tick k + 1.

The per-tick state and arithmetic are a kernel's (`kernel.py`): `PyKernel`, on plain Python
floats, the readable definition, or the C kernel `_kernel.Kernel`, its transcription, same
interface and same floats. `SafetyLayer(..., kernel="auto")` runs the C one when it is built
and the environment variable `SANDBOX_PURE_PYTHON` is not set, `"python"` or `"c"` choose.
The layer owns what is not per-tick arithmetic: validating its arguments and the
configuration, boundary names, the OSQP solve and the braking fallback on the ticks where
the kernel's closed forms do not decide (`_filter`), and the counters. Arrays appear at the
edges: `StepResult` turns a field of the kernel's result tuple into a read-only numpy array
when it is first read.

When the QP has no solution (or its inputs are not finite), or a Python method raises or
returns anything but 3 finite numbers (`method_error` then names it, and it is not called
again), the proxy brakes: the safe input
is the one that stops it within the tick, u = -m_p v / dt, clipped to `u_max` if set. A
stopped proxy stays where it is, which is safe for fixed boundaries. The tick is flagged
(`qp_ok = False`) and counted in `qp_failures`; the next tick tries the QP again.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from sandbox.errors import ConfigError
from sandbox.registry import METHODS
from sandbox.safety.barrier import Boundary
from sandbox.safety.config import ADAPTATION_FIELDS, SafetyConfig, check_adaptation
from sandbox.safety.intention import AdaptationParams, Events, IntentionState
from sandbox.safety.kernel import (
    CONFIG_FIELDS,
    KERNEL_AVAILABLE,
    RESULT_FIELDS,
    CKernel,
    Kernel,
    PyKernel,
)
from sandbox.safety.methods import FilterInput, FilterMethod
from sandbox.safety.physical import SPHERE, CollisionModel, Limits, Obstacle
from sandbox.safety.qp import QPFailure, SafetyQP, SolvePath
from sandbox.safety.yaw import YawProxy

#: Which kernel a SafetyLayer runs: `auto` (C when available), `python`, `c`.
KernelChoice = Literal["auto", "python", "c"]
KERNELS: tuple[str, ...] = ("auto", "python", "c")

__all__ = ["KERNELS", "KERNEL_AVAILABLE", "KernelChoice", "SafetyLayer", "StepResult"]


class _Field:
    """A StepResult attribute: the item of the kernel's result tuple named like it
    (`RESULT_FIELDS`), cached when first read."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name
        self.index: int | slice = RESULT_FIELDS.index(name)

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.convert(obj._raw[self.index])
        return value

    def convert(self, raw: Any) -> Any:
        return raw


class _ArrayField(_Field):
    """A StepResult field stored as a tuple and read as a read-only numpy array (cached)."""

    def convert(self, raw: tuple) -> np.ndarray:
        value = np.array(raw)
        value.setflags(write=False)
        return value


class _EventsField(_Field):
    """StepResult.events, an `Events` built from the result's items e1, e2, e3, e4, rho."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name
        first = RESULT_FIELDS.index(Events._fields[0])
        self.index = slice(first, first + len(Events._fields))
        if RESULT_FIELDS[self.index] != Events._fields:
            raise TypeError(f"RESULT_FIELDS must hold {Events._fields} in a row")

    def convert(self, raw: tuple) -> Events:
        return Events._make(raw)


_POSITION, _VELOCITY = RESULT_FIELDS.index("position"), RESULT_FIELDS.index("velocity")
_YAW_BLOCKED = RESULT_FIELDS.index("yaw_blocked")
_FIRST_EVENT = RESULT_FIELDS.index(Events._fields[0])
_RAW_INDEX: dict[str, int | slice] = {
    **{name: i for i, name in enumerate(RESULT_FIELDS)},
    "events": slice(_FIRST_EVENT, _FIRST_EVENT + len(Events._fields)),
}


class StepResult:
    """What one safety step computed.

    Attributes:
        u_nominal: (3,) nominal input u_no [N].
        u_safe: (3,) input applied to the proxy u_p [N].
        position: (3,) proxy position after the step [m].
        velocity: (3,) proxy velocity after the step [m/s].
        h_tilde: (n,) adaptive barrier h~ at the new position, with the new Delta h [m].
        confidence: (n,) confidence c_t [-].
        delta_h: (n,) boundary adaptation Delta h [m] (radius r0 + margin - Delta h).
        interaction: (n,) transient intention, True = object interaction.
        events: Events 1-4 of this tick.
        qp_ok: False when the braking fallback was used.
        solve_path: `free` (u_no was safe or no filter), `closed-form`, `active-set`, `osqp`,
            `method` (a Python method's input) or `fallback`.
        physical_margin: The smallest physical barrier in force after the step [m]; inf:
            none was in force (every one far from its constraint).
        physical_active: A physical barrier held with equality: it shaped the input.
        yaw_blocked: The yaw's turn of this tick was stopped (it would have pushed the hand
            against an object).

    Every field is kept in one tuple `_raw`, the kernel's result as it returns it (its items
    named by `RESULT_FIELDS`), and converted when first read.
    """

    u_nominal = _ArrayField()
    u_safe = _ArrayField()
    position = _ArrayField()
    velocity = _ArrayField()
    h_tilde = _ArrayField()
    confidence = _ArrayField()
    delta_h = _ArrayField()
    interaction = _ArrayField()
    events = _EventsField()
    qp_ok = _Field()
    solve_path = _Field()
    physical_margin = _Field()
    physical_active = _Field()
    yaw_blocked = _Field()

    def __init__(
        self,
        *,
        u_nominal: tuple,
        u_safe: tuple,
        position: tuple,
        velocity: tuple,
        h_tilde: tuple,
        confidence: tuple,
        delta_h: tuple,
        interaction: tuple,
        events: Events,
        qp_ok: bool,
        solve_path: SolvePath,
        physical_margin: float = math.inf,
        physical_active: bool = False,
        yaw_blocked: bool = False,
    ) -> None:
        items = dict(
            physical_margin=physical_margin,
            physical_active=physical_active,
            yaw_blocked=yaw_blocked,
            u_nominal=u_nominal,
            u_safe=u_safe,
            position=position,
            velocity=velocity,
            h_tilde=h_tilde,
            confidence=confidence,
            delta_h=delta_h,
            interaction=interaction,
            qp_ok=qp_ok,
            solve_path=solve_path,
            **events._asdict(),
        )
        self._raw = tuple(items[name] for name in RESULT_FIELDS)
        self.events = events

    def raw(self, field: str) -> Any:
        """A field as the step produced it: tuples of floats (bools) instead of arrays, the
        events as their 5-tuple (e1, e2, e3, e4, rho). Cheap: nothing is built."""
        return self._raw[_RAW_INDEX[field]]

    def proxy_state(self) -> tuple[Sequence[float], Sequence[float]]:
        """`position` and `velocity`, (3,) each, as the step produced them (tuples of floats),
        without building the arrays: the control loop's path to the follower."""
        return self._raw[_POSITION], self._raw[_VELOCITY]

    @classmethod
    def _from_raw(cls, raw: tuple) -> StepResult:
        """The result of a kernel tick: `raw` in the order of `RESULT_FIELDS`."""
        self = cls.__new__(cls)
        self._raw = raw
        return self


class SafetyLayer:
    """Point-mass virtual proxy behind a barrier filter with IA-ACBF boundary adaptation.

    Python, numpy and OSQP, and the optional C kernel: no simulator or viewer is needed to
    run it.

    Args:
        config: Parameters (the documented defaults).
        boundaries: The spherical safety boundaries; the layer knows nothing else about the
            objects (not which are to be grasped).
        initial_position: (3,) proxy start, at rest [m].
        dt: Tick [s]; `config.alpha2 * dt` must be below 1.
        kernel: `auto` runs the C kernel when it is built and SANDBOX_PURE_PYTHON is not
            set, the Python kernel otherwise; `python` or `c` choose (`c` fails without it).
        initial_yaw: The gripper's yaw about world z the proxy starts with, at rest [rad].
        collision: The robot's collision spheres (`physical.CollisionModel`); None: a point.
        obstacles: The objects' true shapes the physical barriers keep the spheres off.
        limits: The table and the workspace (`physical.Limits`); None: neither.

    Raises:
        ConfigError: Invalid arguments (duplicate names, bad shapes, a too long tick,
            `kernel="c"` without the extension).
    """

    def __init__(
        self,
        config: SafetyConfig,
        boundaries: Sequence[Boundary] = (),
        initial_position: np.ndarray | Sequence[float] = (0.0, 0.0, 0.0),
        *,
        dt: float = 0.002,
        kernel: KernelChoice = "auto",
        initial_yaw: float = 0.0,
        collision: CollisionModel | None = None,
        obstacles: Sequence[Obstacle] = (),
        limits: Limits | None = None,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt must be a positive number of seconds, got {dt!r}")
        kernel_type = _kernel_type(kernel)
        self.dt = dt
        self.boundaries = tuple(boundaries)
        self.names = tuple(b.name for b in self.boundaries)
        if len(set(self.names)) != len(self.names):
            raise ConfigError(f"boundary names must be unique, got {list(self.names)}")
        n = len(self.boundaries)
        self._kernel = kernel_type([float(b.radius) for b in self.boundaries], dt)
        zero = [(0.0, 0.0, 0.0)] * n
        self._kernel.set_centers([tuple(b.center.tolist()) for b in self.boundaries], zero, zero)
        self._center_velocities = zero
        self._geometry: tuple | None = None  # a Python method's boundaries, built when read
        self.qp: SafetyQP | None = None
        self.qp_failures = 0
        self.ticks = 0
        self._config = config
        self._yaw = YawProxy(initial_yaw, dt)
        self._method: FilterMethod | None = None  # a Python method's, None: the kernel's
        self.method_error: str | None = None  # why a Python method (or a leader) failed
        self._apply_config(config, previous=None)
        self.collision = CollisionModel.point() if collision is None else collision
        self.obstacles = tuple(obstacles)
        self.obstacle_names = tuple(o.name for o in self.obstacles)
        if len(set(self.obstacle_names)) != len(self.obstacle_names):
            raise ConfigError(f"obstacle names must be unique, got {list(self.obstacle_names)}")
        self.limits = Limits() if limits is None else limits
        self._kernel_collision = self.collision.spheres.tolist()  # as the kernel has it
        self._kernel.set_collision(self._kernel_collision, self.collision.gap)
        self._kernel.set_objects([o.kernel_shape() for o in self.obstacles])
        m = len(self.obstacles)
        self._kernel.set_object_centers(
            [tuple(o.center.tolist()) for o in self.obstacles], [(0.0,) * 3] * m, [(0.0,) * 3] * m
        )
        self._kernel.set_limits(*self.limits.kernel_limits())
        self._obstacle_enabled = [True] * m
        self._held: str | None = None
        self._opening = (0.0, 0.0)  # the gripper's opening [m] and its rate [m/s]
        self._hand = (initial_yaw,) * 3 + self._opening  # as the kernel last got it
        self._kernel.set_hand(*self._hand)
        self.reset(initial_position)

    # -- configuration -------------------------------------------------------------------

    @property
    def config(self) -> SafetyConfig:
        return self._config

    def update_config(self, config: SafetyConfig) -> None:
        """Change parameters live, keeping the proxy and boundary state.

        Switching to a method without adaptation resets every Delta h to 0.
        """
        self._apply_config(config, previous=self._config)
        self._config = config

    def _apply_config(self, config: SafetyConfig, previous: SafetyConfig | None) -> None:
        if config.alpha2 * self.dt >= 1.0:
            raise ConfigError(
                f"alpha2 * dt must be below 1 for the discrete barrier, got "
                f"{config.alpha2!r} * {self.dt!r}"
            )
        params = _adaptation_params(config, self.boundaries)
        solver_keys = ("u_max", "qp_eps", "fast_path")
        if previous is None or any(getattr(previous, k) != getattr(config, k) for k in solver_keys):
            self.qp = SafetyQP(
                len(self.boundaries),
                u_max=config.u_max,
                eps=config.qp_eps,
                fast_path=config.fast_path,
            )
        entry = METHODS.get_entry(config.method)
        kept = (  # a Python method keeps its state through other parameters' changes
            previous is not None
            and (previous.method, previous.options) == (config.method, config.options)
            and self.method_error is None
        )
        method = None if entry.in_kernel else self._method if kept else entry.build(config.options)
        values = {name: getattr(config, name) for name in CONFIG_FIELDS}
        values["method"] = config.method if method is None else "external"
        self._kernel.configure(**values)
        self._method, self.method_entry = method, entry
        self.method_error = None
        self._yaw.configure(
            mass=config.proxy_mass,
            stiffness=config.stiffness,
            damping=config.damping,
            filter_gain=1.0 - math.exp(-2.0 * math.pi * config.reference_filter_hz * self.dt),
            feedforward=config.reference_acceleration,
        )
        self._kernel.set_params(*params)
        self.params = params
        if not entry.adapts:
            growing, c0, t, confidence, _ = self._kernel.intention()
            self._kernel.set_intention(growing, c0, t, confidence, [0.0] * len(self.boundaries))

    def halt(self, reason: str) -> None:
        """Brake the proxy from the next step on, and say why (`method_error`): what a run
        does when a plugin's leader fails. `update_config` lifts it."""
        values = {name: getattr(self._config, name) for name in CONFIG_FIELDS}
        self._kernel.configure(**{**values, "method": "external"})
        self._method = _HALTED
        self.method_error = reason

    # -- state -----------------------------------------------------------------------------

    @property
    def kernel(self) -> str:
        """`c` when the tick runs in the C kernel, else `python`."""
        return "python" if isinstance(self._kernel, PyKernel) else "c"

    @property
    def intention(self) -> IntentionState:
        """Confidence and Delta h of every boundary: a copy, changing it does not change the
        layer."""
        state = IntentionState(len(self.boundaries))
        growing, c0, t, confidence, delta_h = self._kernel.intention()
        state.growing, state.c0, state.t = list(growing), list(c0), list(t)
        state.confidence, state.delta_h = list(confidence), list(delta_h)
        return state

    def reset(self, position: np.ndarray | Sequence[float], yaw: float | None = None) -> None:
        """Put the proxy at rest at `position` (and `yaw` [rad], None: its current one) and
        forget the reference history and the intention filter's."""
        self._kernel.reset(_vec3(position, "position"))
        self._yaw.reset(self._yaw.yaw if yaw is None else yaw)

    def set_state(
        self, position: np.ndarray | Sequence[float], velocity: np.ndarray | Sequence[float]
    ) -> None:
        """Overwrite the state the barrier acts on (the `direct` framework: the robot's own)."""
        self._kernel.set_state(_vec3(position, "position"), _vec3(velocity, "velocity"))

    @property
    def position(self) -> np.ndarray:
        """(3,) proxy position [m]."""
        return np.array(self._kernel.position)

    @property
    def velocity(self) -> np.ndarray:
        """(3,) proxy velocity [m/s]."""
        return np.array(self._kernel.velocity)

    @property
    def centers(self) -> np.ndarray:
        """(n, 3) boundary centres [m]."""
        return np.array(self._kernel.centers, dtype=float).reshape(len(self.boundaries), 3)

    @property
    def radii(self) -> np.ndarray:
        """(n,) current boundary radii r0 + margin - Delta h [m]."""
        return np.array(self._kernel.radii, dtype=float)

    @property
    def margins(self) -> np.ndarray:
        """(n,) radius growth of every boundary (`set_boundary_margin`) [m]."""
        return np.array(self._kernel.margins, dtype=float)

    @property
    def enabled(self) -> np.ndarray:
        """(n,) which boundaries constrain the proxy."""
        return np.array(self._kernel.enabled, dtype=bool)

    @property
    def enabled_flags(self) -> tuple[bool, ...]:
        """`enabled` as a tuple of bools, as the kernel holds it (the loop's per-tick read)."""
        return self._kernel.enabled

    def set_boundary_centers(
        self,
        centers: ArrayLike,
        velocities: ArrayLike | None = None,
        accelerations: ArrayLike | None = None,
    ) -> None:
        """Move the boundaries (perception, a carried object).

        Args:
            centers: (n, 3) new centres [m].
            velocities: (n, 3) their velocities [m/s]; None: at rest.
            accelerations: (n, 3) their accelerations [m/s^2]; None: zero.
        """
        n = len(self.boundaries)
        zero = [(0.0, 0.0, 0.0)] * n
        rates = zero if velocities is None else _rows3(velocities, n, "velocities")
        self._kernel.set_centers(
            _rows3(centers, n, "centers"),
            rates,
            zero if accelerations is None else _rows3(accelerations, n, "accelerations"),
        )
        self._center_velocities = rates  # for a Python method's FilterInput
        self._geometry = None

    def set_boundary_enabled(self, name: str, enabled: bool) -> None:
        """Switch a boundary's row on or off (off: it no longer constrains the proxy)."""
        i = self._index(name)
        flags = list(self._kernel.enabled)
        flags[i] = bool(enabled)
        self._kernel.set_enabled(flags)
        self._geometry = None

    def set_boundary_margin(self, name: str, margin: float) -> None:
        """Grow a boundary's radius by `margin` on top of r0 (e.g. the radius of a held ball).

        The radius becomes r0 + margin - Delta h; Delta h, its saturations
        [Delta h_min, Delta h_max] and the reported `delta_h` stay relative to r0. A margin
        that puts the proxy inside the boundary pushes it out at once.

        Args:
            name: The boundary.
            margin: Radius growth, >= 0 [m].

        Raises:
            ConfigError: No such boundary, or a negative or non-finite margin.
        """
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ConfigError(f"margin must be a finite number >= 0 m, got {margin!r}")
        i = self._index(name)
        margins = list(self._kernel.margins)
        margins[i] = float(margin)
        self._kernel.set_margins(margins)
        self._geometry = None

    def set_boundary_radius(self, name: str, radius: float) -> None:
        """Change a boundary's initial radius r0 (e.g. a re-measured object).

        Delta h stays relative to r0: the radius becomes r0 + margin - Delta h. When the
        boundary's `delta_h_max` is the default (its own r0) it follows the new r0, and a
        Delta h outside the new saturations is brought back into them. A radius that puts the
        proxy inside the boundary pushes it out at once.

        Args:
            name: The boundary.
            radius: New r0, > 0 [m].

        Raises:
            ConfigError: No such boundary, a radius that is not a positive finite number, or
                adaptation bounds that no longer hold with it.
        """
        if not (math.isfinite(radius) and radius > 0.0):
            raise ConfigError(f"radius must be a finite number > 0 m, got {radius!r}")
        i = self._index(name)
        boundaries = list(self.boundaries)
        boundaries[i] = dataclasses.replace(boundaries[i], radius=float(radius))
        try:
            params = _adaptation_params(self._config, boundaries)
        except ConfigError as e:
            raise ConfigError(f"radius {radius!r}: {e}") from e
        self.boundaries = tuple(boundaries)
        self._kernel.set_r0([float(b.radius) for b in self.boundaries])
        self._geometry = None
        self._kernel.set_params(*params)
        self.params = params
        growing, c0, t, confidence, delta_h = self._kernel.intention()
        delta_h = list(delta_h)
        delta_h[i] = min(max(delta_h[i], params.delta_h_min[i]), params.delta_h_max[i])
        self._kernel.set_intention(growing, c0, t, confidence, delta_h)

    def _index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigError(
                f"no boundary named {name!r}; boundaries: {', '.join(self.names)}"
            ) from None

    # -- the tick --------------------------------------------------------------------------

    def step(
        self,
        p_reference: np.ndarray | Sequence[float],
        p_follower: np.ndarray | Sequence[float] | None = None,
        yaw_reference: float | None = None,
    ) -> StepResult:
        """Advance the safety layer one tick.

        Args:
            p_reference: (3,) operator reference p_r [m].
            p_follower: (3,) follower tool point p_f for Event 1 [m]; None: synchronised.
            yaw_reference: The leader's gripper yaw about world z [rad]; None (or not
                finite): the held one (`yaw` after the step).

        Returns:
            What the step computed; the layer's state is updated.
        """
        kernel, yaw = self._kernel, self._yaw
        now = yaw.yaw
        after = yaw.propose(yaw_reference)
        hand = (self._hand[1], now, after, *self._opening)
        if hand != self._hand:
            kernel.set_hand(*hand)
            self._hand = hand
        raw = kernel.step(p_reference, p_follower)
        while raw is None:  # OSQP, the braking fallback, or a Python method
            target, A, b = kernel.pending()
            if kernel.awaiting_method:
                assert self._method is not None
                u_p, path, qp_ok = self._external(self._method, target, p_reference)
            else:
                u_p, path, qp_ok = self._filter(target, A, b)
            raw = kernel.finish(*u_p, path, qp_ok)
        if after != now:
            blocked = raw[_YAW_BLOCKED]
            yaw.commit(blocked)
            if blocked or yaw.yaw != after:
                self._hand = (*self._hand[:2], yaw.yaw, *self._opening)
        else:
            yaw.commit()
        self.ticks += 1
        return StepResult._from_raw(raw)

    # -- the physical barriers' geometry -----------------------------------------------------

    def set_obstacle_centers(
        self,
        centers: ArrayLike,
        velocities: ArrayLike | None = None,
        accelerations: ArrayLike | None = None,
    ) -> None:
        """Move the obstacles (their true shapes): (m, 3) centres [m], velocities [m/s]
        (None: at rest) and accelerations [m/s^2] (None: zero)."""
        m = len(self.obstacles)
        zero = [(0.0, 0.0, 0.0)] * m
        self._kernel.set_object_centers(
            _rows3(centers, m, "centers"),
            zero if velocities is None else _rows3(velocities, m, "velocities"),
            zero if accelerations is None else _rows3(accelerations, m, "accelerations"),
        )

    @property
    def obstacle_centers(self) -> np.ndarray:
        """(m, 3) the obstacles' centres as the physical barriers see them [m]."""
        return np.array(self._kernel.object_centers, dtype=float).reshape(-1, 3)

    def set_obstacle_enabled(self, name: str, enabled: bool) -> None:
        """Make an obstacle a barrier or not (a held object is not)."""
        try:
            i = self.obstacle_names.index(name)
        except ValueError:
            raise ConfigError(
                f"no obstacle named {name!r}; obstacles: {', '.join(self.obstacle_names)}"
            ) from None
        self._obstacle_enabled[i] = bool(enabled)
        self._kernel.set_object_enabled(self._obstacle_enabled)

    def set_opening(self, opening: float, rate: float = 0.0) -> None:
        """The gripper's opening [m] (the fingers' spheres follow it) and its rate [m/s]."""
        self._opening = (float(opening), float(rate))
        self._hand = (*self._hand[:3], *self._opening)
        self._kernel.set_hand(*self._hand)

    def hold(
        self, name: str | None, center: Sequence[float] = (0.0, 0.0, 0.0), radius: float = 0.0
    ) -> None:
        """An object is held (None: nothing is): it joins the collision model as a sphere of
        `radius` [m] at `center`, relative to the tool point in world axes [m], and stops
        being an obstacle. Letting go puts the model back; the object becomes an obstacle
        again with `set_obstacle_enabled`, once the hand is clear of it."""
        model = self.collision
        if name is not None:
            c, s = math.cos(self._yaw.yaw), math.sin(self._yaw.yaw)
            x, y, z = (float(v) for v in center)
            model = model.with_held((c * x + s * y, c * y - s * x, z), float(radius))
            if name in self.obstacle_names:
                self.set_obstacle_enabled(name, False)
        self._held = name
        self._kernel_collision = model.spheres.tolist()
        self._kernel.set_collision(self._kernel_collision, model.gap)

    def _spheres_now(self) -> np.ndarray:
        """(k, 4) the collision spheres in the world now: centres [m] and radii [m]."""
        spheres = np.array(self._kernel_collision, dtype=float).reshape(-1, 7)
        c, s = math.cos(self._yaw.yaw), math.sin(self._yaw.yaw)
        local = spheres[:, :3] + self._opening[0] * spheres[:, 4:]
        world = np.column_stack(
            [c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]]
        )
        return np.column_stack([world + self.position, spheres[:, 3]])

    def obstacle_margin(self, name: str) -> float:
        """The smallest physical barrier of obstacle `name` at the current state [m]
        (distance less radius less clearance, over the collision spheres; the fingers'
        ignore an obstacle between the pads, as the kernel's do)."""
        i = self.obstacle_names.index(name)
        obstacle = self.obstacles[i]
        spheres = self._spheres_now()
        moving = np.any(
            np.array(self._kernel_collision, float).reshape(-1, 7)[:, 4:] != 0.0, axis=1
        )
        centre = self.obstacle_centers[i]
        kind, sx, _, _ = obstacle.kernel_shape()
        if self._in_gap(centre, sx if kind == SPHERE else 0.0):
            spheres = spheres[~moving]
        d = _shape_distance(obstacle, spheres[:, :3] - centre)
        return float(np.min(d - spheres[:, 3] - self._config.clearance, initial=math.inf))

    def _in_gap(self, centre: np.ndarray, radius: float) -> bool:
        """Whether a centre [m] of a ball of `radius` [m] (0: a box) lies between the finger
        pads (`CollisionModel.gap`)."""
        c, s = math.cos(self._yaw.yaw), math.sin(self._yaw.yaw)
        rx, ry, rz = (centre - self.position).tolist()
        lx, ly = c * rx + s * ry, c * ry - s * rx
        gx, low, high = self.collision.gap
        return (
            abs(lx) <= gx + radius
            and abs(ly) <= self._opening[0]
            and low - radius <= rz <= high + radius
        )

    def room(self, center: Sequence[float]) -> float:
        """How large a held sphere at `center` (relative to the tool point, world axes [m])
        may be with every physical barrier it would have >= 0, and their psi = dh/dt +
        alpha1 h >= 0 too (a sphere grown to h = 0 while the hand approaches would let the
        barrier's recursion take h below 0) [m]: its distance to every obstacle that is on,
        and to the table, less the clearance, at the proxy now and a tick ago."""
        offset = np.asarray(center, dtype=float)
        now = self._room_at(self.position + offset)
        before = self._room_at(self.position - self.dt * self.velocity + offset)
        with_rate = now + (now - before) / (self._config.alpha1 * self.dt)
        return min(now, with_rate)

    def _room_at(self, point: np.ndarray) -> float:
        """The distance of `point` [m] to every obstacle that is on and to the table, less
        the clearance [m]."""
        clearance = self._config.clearance
        room = math.inf
        if self.limits.table is not None:
            room = float(point[2]) - self.limits.table - clearance
        for i, obstacle in enumerate(self.obstacles):
            if not self._obstacle_enabled[i]:
                continue
            d = float(_shape_distance(obstacle, (point - self.obstacle_centers[i])[None])[0])
            room = min(room, d - clearance)
        return room

    @property
    def opening(self) -> float:
        """The gripper's opening the collision model has [m] (`set_opening`)."""
        return self._opening[0]

    @property
    def held(self) -> str | None:
        """The object held, None: nothing."""
        return self._held

    def _external(
        self, method: FilterMethod, u_no: Sequence[float], p_reference: Any
    ) -> tuple[tuple[float, float, float], SolvePath, bool]:
        """The safe input of a Python method, its solve path and whether it is not the
        fallback. A method that raises, or gives anything but 3 finite numbers, is
        `method_error` from then on and the proxy brakes (the caller ends the run, or
        switches methods)."""
        if self.method_error is None:
            if self._geometry is None:
                self._geometry = self._filter_geometry()
            centers, velocities, radii, names = self._geometry
            x = FilterInput(
                t=self.ticks * self.dt,
                dt=self.dt,
                mass=self._config.proxy_mass,
                position=np.array(self._kernel.position),
                velocity=np.array(self._kernel.velocity),
                reference=np.array(p_reference, dtype=float).reshape(3),
                nominal=np.array(u_no),
                centers=centers,
                velocities=velocities,
                radii=radii,
                names=names,
            )
            try:
                u = np.asarray(method.filter(x), dtype=float)
                if u.shape != (3,) or not np.all(np.isfinite(u)):
                    raise ValueError(f"filter() must return 3 finite numbers, got {u!r}")
                ux, uy, uz = u.tolist()
                return (ux, uy, uz), "method", True
            except Exception as e:  # a plugin's failure: brake, and say so once
                self.method_error = f"{self.method_entry.label}: {type(e).__name__}: {e}"
        return self._brake(), "fallback", False

    def _filter_geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
        """The boundaries that are on, as a Python method sees them: (n, 3) centres [m],
        (n, 3) their velocities [m/s], (n,) radii r0 + margin [m], their names; read-only."""
        pick = [i for i, e in enumerate(self._kernel.enabled) if e]
        centers = np.array(self._kernel.centers, dtype=float).reshape(-1, 3)[pick]
        velocities = np.array(self._center_velocities, dtype=float).reshape(-1, 3)[pick]
        radii = np.add(self._kernel.r0, self._kernel.margins)[pick]
        for array in (centers, velocities, radii):
            array.setflags(write=False)
        return centers, velocities, radii, tuple(self.names[i] for i in pick)

    def _brake(self) -> tuple[float, float, float]:
        """The fallback: the input that stops the proxy within the tick, within `u_max`."""
        self.qp_failures += 1
        k, u_max = -self._config.proxy_mass / self.dt, self._config.u_max
        vx, vy, vz = self._kernel.velocity
        brake = (k * vx, k * vy, k * vz)
        if u_max is not None:
            bx, by, bz = (min(max(x, -u_max), u_max) for x in brake)
            return bx, by, bz
        return brake

    @property
    def yaw(self) -> float:
        """The proxy's yaw about world z [rad]."""
        return self._yaw.yaw

    def _filter(
        self, u_no: Sequence[float], A: Sequence, b: Sequence[float]
    ) -> tuple[tuple[float, float, float], SolvePath, bool]:
        """The safe input u_p by OSQP, its solve path and whether it is not the fallback.

        Called when the kernel found u_no unsafe and no closed form, or non-finite inputs.
        """
        assert self.qp is not None
        if all(map(math.isfinite, u_no)) and all(map(math.isfinite, b)):
            try:
                solution = self.qp.solve(u_no, A, b, force_osqp=True)
                return solution.u, solution.path, True
            except QPFailure:
                pass
        return self._brake(), "fallback", False


class _Halted:
    """The method of a halted layer: `_external` brakes before it could be called."""

    def filter(self, x: FilterInput) -> Any:
        raise AssertionError("a halted layer brakes")


_HALTED = _Halted()


def _shape_distance(obstacle: Obstacle, rel: np.ndarray) -> np.ndarray:
    """(k,) the signed distance to `obstacle`'s true shape of k points relative to its
    centre, (k, 3) [m] (numpy's, for the layer's rare checks; the kernels have their own)."""
    kind, sx, sy, sz = obstacle.kernel_shape()
    if kind == SPHERE:
        return np.linalg.norm(rel, axis=1) - sx
    q = np.abs(rel) - (sx, sy, sz)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _kernel_type(choice: str) -> type:
    """The kernel class for SafetyLayer's `kernel` argument."""
    if choice not in KERNELS:
        raise ConfigError(f"kernel must be one of {', '.join(KERNELS)}, got {choice!r}")
    if choice == "python":
        return PyKernel
    if choice == "c":
        if CKernel is None:
            raise ConfigError(
                "kernel='c' but the C kernel is not available: the extension "
                "sandbox.safety._kernel is not built (pip install needs a C compiler) or "
                "SANDBOX_PURE_PYTHON is set; use 'auto' or 'python'"
            )
        return CKernel
    return Kernel


def _adaptation_params(config: SafetyConfig, boundaries: Sequence[Boundary]) -> AdaptationParams:
    """The per-boundary parameters of eqs. (18)-(21): each boundary's overrides, else config's.

    Raises:
        ConfigError: Thresholds or saturations of a boundary out of order.
    """
    values: dict[str, list[float]] = {name: [] for name in ADAPTATION_FIELDS}
    for boundary in boundaries:
        for name in ADAPTATION_FIELDS:
            value = boundary.adaptation.get(name, getattr(config, name))
            if name == "delta_h_max" and value is None:
                value = boundary.radius
            values[name].append(float(value))
        try:
            check_adaptation(
                values["c1"][-1],
                values["c2"][-1],
                values["delta_h_min"][-1],
                values["delta_h_max"][-1],
            )
        except ConfigError as e:
            raise ConfigError(f"boundary {boundary.name!r}: {e}") from e
    return AdaptationParams(**{k: tuple(v) for k, v in values.items()})


def _vec3(value: np.ndarray | Sequence[float], name: str) -> tuple[float, float, float]:
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.shape != (3,) or not np.all(np.isfinite(out)):
        raise ConfigError(f"{name} must be 3 finite numbers, got {value!r}")
    x, y, z = out.tolist()
    return x, y, z


def _rows3(value: ArrayLike, n: int, name: str) -> list[tuple[float, float, float]]:
    out = np.asarray(value, dtype=float)
    if out.shape != (n, 3) or not np.all(np.isfinite(out)):
        raise ConfigError(f"{name} must be ({n}, 3) finite numbers, got shape {out.shape}")
    return [tuple(row) for row in out.tolist()]
