"""The per-tick state and arithmetic of the safety layer, behind one interface, in two kernels.

`PyKernel` here is the readable definition, on plain Python floats: the reference filter,
the nominal input (eq. 10), the barrier rows (`barrier.barrier_rows`) and the physical ones
(`physical.tick`, projected on with the adaptive rows or after any other method), the free check, the
closed-form projection and the exact active set (`qp.solve_without_osqp`), the APF and
`none` methods (`apf.repulsion`), the integration (eq. 9), Events 1-4 (`intention.detect`),
confidence and Delta h (`intention.IntentionState`). `_kernel.c` (type `Kernel`) transcribes it operation
for operation, with no fused multiply-add (`sandbox/_floats.h`), so both give the same
floats to the bit (`tests/test_kernel.py`). What needs a general solver is left to the
caller (`SafetyLayer`): OSQP (when the active set reports infeasible or degenerate rows, or
its answer leaves the box) and the braking fallback.

`Kernel` is chosen once, at import: the C type when the extension is built and the
environment variable `SANDBOX_PURE_PYTHON` is not set (`sandbox/_extensions.py`), else
`PyKernel`.

The interface, alike in both (n boundaries, 3-vectors as tuples of floats):

    kernel = Kernel(r0, dt)              # r0: n initial radii [m]; dt: tick [s]
    kernel.configure(**{name: getattr(config, name) for name in CONFIG_FIELDS})
    kernel.set_params(*adaptation)       # intention.AdaptationParams, n values each
    kernel.set_centers(centers, velocities, accelerations)   # n 3-vectors each
    kernel.set_enabled(flags)            # n truth values
    kernel.set_r0(r0); kernel.set_margins(margins)           # n values each [m]
    kernel.set_state(position, velocity); kernel.reset(position)
    kernel.intention(); kernel.set_intention(growing, c0, t, confidence, delta_h)

    kernel.set_collision(spheres, gap); kernel.set_objects(shapes)    # physical barriers
    kernel.set_object_centers(c, v, a); kernel.set_object_enabled(flags)
    kernel.set_limits(table, low, high, reach_center, reach_radius)
    kernel.set_hand(yaw_before, yaw, yaw_after, opening, rate)

    raw = kernel.step(p_reference, p_follower)   # p_follower: 3 numbers or None
    while raw is None:                           # no closed form, non-finite, or a method
        target, A, b = kernel.pending()          # the rows in force
        u = method(...) if kernel.awaiting_method else OSQP(target, A, b) or the brake
        raw = kernel.finish(*u, solve_path, qp_ok)   # None: the physical rows ask again

and the read-only attributes `n`, `dt`, `position`, `velocity`, `centers`, `enabled`, `r0`,
`margins`, `radii`, `object_centers` and `awaiting_method`. `raw` is one tuple, its items named by `RESULT_FIELDS` in order.

Boundary i's radius is r0_i + margin_i - Delta h_i: the margin grows a sphere (a held ball's
extent), Delta h stays relative to r0 with its saturations [Delta h_min, Delta h_max] of
`set_params`, and the reported h~ is measured from that radius.

Every setter drops a tick waiting for `finish`. Wrong shapes and types raise ValueError or
TypeError and leave the state as it was; the ranges of the values are `SafetyLayer`'s and
`SafetyConfig`'s to check.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from sandbox._extensions import optional_extension
from sandbox.safety import physical
from sandbox.safety.apf import repulsion
from sandbox.safety.barrier import BarrierRows, barrier_rows
from sandbox.safety.intention import (
    AdaptationParams,
    IntentionState,
    detect,
    lowpass3,
    lowpass_gain,
)
from sandbox.safety.qp import solve_without_osqp

#: The items of a tick's result tuple, in order: the `StepResult` fields, with the events
#: as their five items e1, e2, e3, e4, rho (`intention.Events`).
RESULT_FIELDS: tuple[str, ...] = (
    "u_nominal",  # (3,) [N]
    "u_safe",  # (3,) [N]
    "position",  # (3,) after the step [m]
    "velocity",  # (3,) after the step [m/s]
    "h_tilde",  # n, at the new position with the new Delta h [m]
    "confidence",  # n [-]
    "delta_h",  # n [m]
    "interaction",  # n bools
    "e1",
    "e2",  # n bools
    "e3",
    "e4",
    "rho",
    "qp_ok",
    "solve_path",
    "physical_margin",  # the smallest physical barrier in force at the new state [m]; inf: none
    "physical_active",  # a physical row holds with equality: it shapes the input
    "yaw_blocked",  # the yaw's turn of this tick was stopped (`physical.YAW_GUARD`)
)

#: The keyword arguments of `configure`: `SafetyConfig` fields, in their declaration order.
CONFIG_FIELDS: tuple[str, ...] = (
    "method",
    "proxy_mass",
    "physical_barriers",
    "clearance",
    "barrier_mass",  # None: the proxy's own
    "stiffness",
    "damping",
    "reference_filter_hz",
    "reference_acceleration",
    "alpha1",
    "alpha2",
    "u_max",  # None: no box
    "p_ref",
    "h_ref",
    "u_ref1",
    "u_ref2",
    "intention_filter",
    "intention_filter_hz",
    "h_ref_hysteresis",
    "recovery",
    "apf_gain",
    "apf_influence",
    "fast_path",
)

#: The methods the kernels implement; `external`: the caller's (a Python method), the tick
#: always left pending for `finish` (the C kernel's `METHODS` is the same tuple).
KERNEL_METHODS: tuple[str, ...] = ("ia-acbf", "cbf", "apf", "none", "external")
_INTENTION_FILTERS = ("none", "lowpass-hysteresis")
_RECOVERIES = ("safe", "paper")
_DOUBLE_FIELDS = (
    "stiffness",
    "damping",
    "reference_filter_hz",
    "alpha1",
    "alpha2",
    "p_ref",
    "h_ref",
    "u_ref1",
    "u_ref2",
    "apf_gain",
    "apf_influence",
    "intention_filter_hz",
    "h_ref_hysteresis",
    "clearance",
)
_ACTIVE_TOL = 1e-6  # a physical row is active when its slack is below this (1 + |b|)
_ZERO3 = (0.0, 0.0, 0.0)
_Vec3 = tuple[float, float, float]


class _Tick(NamedTuple):
    """What `step` computed before the safe input, kept for `finish`."""

    u_nominal: tuple[float, float, float]
    rows: BarrierRows
    radii: list[float]  # r0 + margin - Delta h at the start of the tick [m]
    delta_h: tuple[float, ...]  # Delta h at the start of the tick [m]
    p_follower: tuple[float, float, float] | None


class _Solve(NamedTuple):
    """A projection waiting for the caller: of `target` on the rows A u >= b (the adaptive
    rows in force `base`, then the physical rows in force), or, with `method`, the caller's
    method's input still to come."""

    tick: _Tick
    target: tuple[float, float, float]
    base_A: list
    base_b: list
    box: bool  # the u_max box applies (the QP methods)
    free_path: str  # the path when the target needs no change
    physical: physical.Tick | None
    u_bound: float  # U: the physical rows in force are those with u_drop < U [N]
    in_force: list  # the physical rows in force
    A: list
    b: list
    method: bool = False


class PyKernel:
    """The safety layer's per-tick state and arithmetic on plain floats (module docstring).

    Args:
        r0: n initial radii [m]; the centres start at the origin, at rest, all enabled, with
            no margin.
        dt: Tick [s], > 0.

    Raises:
        TypeError, ValueError: Not a sequence of numbers, or dt not a positive number.
    """

    def __init__(self, r0: Sequence[float], dt: float) -> None:
        dt = _as_float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError("dt must be a positive number")
        radii = _floats(r0, len(r0), "r0")
        n = len(radii)
        self._n, self._dt = n, dt
        self._r0, self._margins = radii, [0.0] * n
        self._centers = [_ZERO3] * n
        self._center_velocities = [_ZERO3] * n
        self._center_accelerations = [_ZERO3] * n
        self._enabled = [True] * n
        self._intention = IntentionState(n)
        zeros = (0.0,) * n
        self._params = AdaptationParams(*[zeros] * len(AdaptationParams._fields))
        self._configured = False
        self._p, self._v = _ZERO3, _ZERO3
        self._p_ref_prev: tuple[float, float, float] | None = None
        self._v_ref, self._a_ref = _ZERO3, _ZERO3
        # `intention_filter`: u_no and u_p low-passed [N], each boundary's h~ low-passed [m]
        # (None until the first tick after a reset starts it at h~) and its last Event 2
        self._u_lowpass: tuple[_Vec3, _Vec3] = (_ZERO3, _ZERO3)
        self._h_lowpass: list[float] | None = None
        self._e2 = [False] * n
        self._scene = physical.Scene()  # what the physical barriers see
        self._pending: _Solve | None = None

    # -- configuration and state ---------------------------------------------------------

    def configure(self, **config: Any) -> None:
        """Set the `SafetyConfig` values the tick uses, by the names in `CONFIG_FIELDS`.

        Must be called before the first step.

        Raises:
            TypeError: A name missing or not in `CONFIG_FIELDS`.
            ValueError: An unknown method, or a mass that is not a positive number.
        """
        missing = [name for name in CONFIG_FIELDS if name not in config]
        if missing:
            raise TypeError(f"configure() missing keyword argument {missing[0]!r}")
        unknown = [name for name in config if name not in CONFIG_FIELDS]
        if unknown:
            raise TypeError(f"configure() got an unexpected keyword argument {unknown[0]!r}")
        method = config["method"]
        if method not in KERNEL_METHODS:
            raise ValueError(f"method must be one of {', '.join(KERNEL_METHODS)}, got {method!r}")
        intention_filter = config["intention_filter"]
        if intention_filter not in _INTENTION_FILTERS:
            raise ValueError(
                f"intention_filter must be one of {', '.join(_INTENTION_FILTERS)}, "
                f"got {intention_filter!r}"
            )
        recovery = config["recovery"]
        if recovery not in _RECOVERIES:
            raise ValueError(f"recovery must be one of {', '.join(_RECOVERIES)}, got {recovery!r}")
        proxy_mass = _as_float(config["proxy_mass"])
        barrier_mass = config["barrier_mass"]
        model_mass = proxy_mass if barrier_mass is None else _as_float(barrier_mass)
        if not (
            math.isfinite(proxy_mass)
            and proxy_mass > 0.0
            and math.isfinite(model_mass)
            and model_mass > 0.0
        ):
            raise ValueError("proxy_mass and barrier_mass must be positive numbers")
        u_max = config["u_max"]
        values = {name: _as_float(config[name]) for name in _DOUBLE_FIELDS}
        self._method = method
        self._proxy_mass, self._model_mass = proxy_mass, model_mass
        self._stiffness, self._damping = values["stiffness"], values["damping"]
        self._mff = proxy_mass if config["reference_acceleration"] else 0.0  # M_p a_r, eq. (10)
        self._filter_gain = 1.0 - math.exp(
            -2.0 * math.pi * values["reference_filter_hz"] * self._dt
        )
        self._alpha1, self._alpha2 = values["alpha1"], values["alpha2"]
        self._u_max = None if u_max is None else _as_float(u_max)
        self._fast_path = bool(config["fast_path"])
        self._p_ref, self._h_ref = values["p_ref"], values["h_ref"]
        self._u_ref1, self._u_ref2 = values["u_ref1"], values["u_ref2"]
        self._apf_gain, self._apf_influence = values["apf_gain"], values["apf_influence"]
        self._filtered_events = intention_filter == "lowpass-hysteresis"
        self._event_gain = lowpass_gain(values["intention_filter_hz"], self._dt)
        self._h_release = values["h_ref"] + values["h_ref_hysteresis"]
        self._safe_recovery = recovery == "safe"
        self._physical = bool(config["physical_barriers"])
        self._clearance = values["clearance"]
        self._consts = physical.consts(self._dt, values["alpha1"], values["alpha2"], model_mass)
        self._configured = True
        self._pending = None

    def set_params(self, *params: Sequence[float]) -> None:
        """The adaptation parameters of eqs. (18)-(21): `AdaptationParams`' 7 fields, n each."""
        if len(params) != len(AdaptationParams._fields):
            raise TypeError(f"set_params takes 7 arguments, got {len(params)}")
        values = [
            tuple(_floats(p, self._n, name))
            for p, name in zip(params, AdaptationParams._fields, strict=True)
        ]
        self._params = AdaptationParams(*values)
        self._pending = None

    def set_centers(self, centers: Sequence, velocities: Sequence, accelerations: Sequence) -> None:
        """The boundary centres [m], their velocities [m/s] and accelerations [m/s^2]."""
        rows = [
            _rows3(value, self._n, name)
            for value, name in (
                (centers, "centers"),
                (velocities, "velocities"),
                (accelerations, "accelerations"),
            )
        ]
        self._centers, self._center_velocities, self._center_accelerations = rows
        self._pending = None

    def set_enabled(self, flags: Sequence[object]) -> None:
        """Which boundaries constrain the proxy: n truth values."""
        values = [bool(f) for f in _sequence(flags, "flags")]
        if len(values) != self._n:
            raise ValueError(f"flags must have {self._n} values, got {len(values)}")
        self._enabled = values
        self._pending = None

    def set_r0(self, r0: Sequence[float]) -> None:
        """The initial radii r0 [m], n values (Delta h stays relative to them)."""
        self._r0 = _floats(r0, self._n, "r0")
        self._pending = None

    def set_margins(self, margins: Sequence[float]) -> None:
        """The radius growth of every boundary on top of r0 [m], n values."""
        self._margins = _floats(margins, self._n, "margins")
        self._pending = None

    def set_state(self, position: Sequence[float], velocity: Sequence[float]) -> None:
        """Overwrite the proxy's position [m] and velocity [m/s]."""
        p, v = _vec3(position, "position"), _vec3(velocity, "velocity")
        self._p, self._v = p, v
        self._pending = None

    def set_collision(self, spheres: Sequence, gap: Sequence[float]) -> None:
        """The robot's collision spheres, 7 numbers each (`physical.CollisionModel`), and
        the finger pads' gap (3 numbers)."""
        rows = _sequence(spheres, "spheres")
        values = [tuple(_floats(row, 7, "spheres")) for row in rows]
        gx, gz_low, gz_high = _vec3(gap, "gap")
        self._scene.set_spheres(values, (gx, gz_low, gz_high))
        self._pending = None

    def set_objects(self, shapes: Sequence) -> None:
        """The objects' shapes, (kind, sx, sy, sz) each (`physical.Obstacle.kernel_shape`);
        they start at the origin, at rest, enabled."""
        rows = [_floats(row, 4, "shapes") for row in _sequence(shapes, "shapes")]
        for kind, *_ in rows:
            if kind not in (physical.SPHERE, physical.BOX):
                raise ValueError(f"shapes: kind must be 0 (sphere) or 1 (box), got {kind!r}")
        m = len(rows)
        sc = self._scene
        sc.kinds = [int(row[0]) for row in rows]
        sc.sizes = [(row[1], row[2], row[3]) for row in rows]
        sc.centers = [_ZERO3] * m
        sc.velocities = [_ZERO3] * m
        sc.accelerations = [_ZERO3] * m
        sc.enabled = [True] * m
        sc.between = [False] * m
        self._pending = None

    def set_object_centers(
        self, centers: Sequence, velocities: Sequence, accelerations: Sequence
    ) -> None:
        """The objects' centres [m], velocities [m/s] and accelerations [m/s^2]."""
        sc = self._scene
        m = len(sc.kinds)
        sc.centers, sc.velocities, sc.accelerations = (
            _rows3(centers, m, "centers"),
            _rows3(velocities, m, "velocities"),
            _rows3(accelerations, m, "accelerations"),
        )
        self._pending = None

    def set_object_enabled(self, flags: Sequence[object]) -> None:
        """Which objects are barriers: one truth value each."""
        values = [bool(f) for f in _sequence(flags, "flags")]
        if len(values) != len(self._scene.kinds):
            raise ValueError(f"flags must have {len(self._scene.kinds)} values, got {len(values)}")
        self._scene.enabled = values
        self._pending = None

    def set_limits(
        self,
        table: float,
        low: Sequence[float],
        high: Sequence[float],
        reach_center: Sequence[float],
        reach_radius: float,
    ) -> None:
        """The table's height (-inf: none), the workspace box's corners and the reach
        sphere (radius inf: none) [m] (`physical.Limits.kernel_limits`)."""
        values = (
            _as_float(table),
            _vec3(low, "low"),
            _vec3(high, "high"),
            _vec3(reach_center, "reach_center"),
            _as_float(reach_radius),
        )  # all read before any is set: a bad one leaves the state as it was
        sc = self._scene
        sc.table, sc.low, sc.high, sc.reach_center, sc.reach_radius = values
        self._pending = None

    def set_hand(
        self, yaw_before: float, yaw: float, yaw_after: float, opening: float, rate: float
    ) -> None:
        """The yaw at the last tick, now and at the next [rad], the gripper's opening [m]
        and its rate [m/s]."""
        yaws = (_as_float(yaw_before), _as_float(yaw), _as_float(yaw_after))
        opening, rate = _as_float(opening), _as_float(rate)  # all read before any is set
        sc = self._scene
        sc.yaws, sc.opening, sc.opening_rate = yaws, opening, rate
        self._pending = None

    @property
    def awaiting_method(self) -> bool:
        """The pending tick waits for the caller's method's input (`external`)."""
        return self._pending is not None and self._pending.method

    def reset(self, position: Sequence[float]) -> None:
        """Put the proxy at rest at `position` [m] and forget the reference history and the
        intention filter's (its low-passed inputs and h~, and Event 2's hysteresis)."""
        self._p = _vec3(position, "position")
        self._v = _ZERO3
        self._p_ref_prev, self._v_ref, self._a_ref = None, _ZERO3, _ZERO3
        self._u_lowpass = (_ZERO3, _ZERO3)
        self._h_lowpass = None
        self._e2 = [False] * self._n
        self._pending = None

    def intention(self) -> tuple[tuple, tuple, tuple, tuple, tuple]:
        """The `IntentionState` as (growing, c0, t, confidence, delta_h), n values each."""
        s = self._intention
        return (tuple(s.growing), tuple(s.c0), tuple(s.t), tuple(s.confidence), tuple(s.delta_h))

    def set_intention(
        self,
        growing: Sequence,
        c0: Sequence[float],
        t: Sequence[float],
        confidence: Sequence[float],
        delta_h: Sequence[float],
    ) -> None:
        """Overwrite the `IntentionState`, n values each."""
        n = self._n
        flags = [g != 0.0 for g in _floats(growing, n, "growing")]
        values = [
            _floats(x, n, name)
            for x, name in ((c0, "c0"), (t, "t"), (confidence, "confidence"), (delta_h, "delta_h"))
        ]
        s = self._intention
        s.growing = flags
        s.c0, s.t, s.confidence, s.delta_h = values
        self._pending = None

    @property
    def n(self) -> int:
        """Number of boundaries."""
        return self._n

    @property
    def dt(self) -> float:
        """Tick [s]."""
        return self._dt

    @property
    def position(self) -> tuple[float, float, float]:
        """Proxy position [m]."""
        return self._p

    @property
    def velocity(self) -> tuple[float, float, float]:
        """Proxy velocity [m/s]."""
        return self._v

    @property
    def centers(self) -> tuple[tuple[float, float, float], ...]:
        """n boundary centres [m]."""
        return tuple(self._centers)

    @property
    def object_centers(self) -> tuple[tuple[float, float, float], ...]:
        """The objects' centres [m]."""
        return tuple(self._scene.centers)

    @property
    def enabled(self) -> tuple[bool, ...]:
        """n flags: the boundary constrains the proxy."""
        return tuple(self._enabled)

    @property
    def r0(self) -> tuple[float, ...]:
        """n initial radii [m]."""
        return tuple(self._r0)

    @property
    def margins(self) -> tuple[float, ...]:
        """n radius growths [m]."""
        return tuple(self._margins)

    @property
    def radii(self) -> tuple[float, ...]:
        """n current radii r0 + margin - Delta h [m]."""
        return tuple(self._radii())

    def _radii(self) -> list[float]:
        return [
            r0 + m - dh
            for r0, m, dh in zip(self._r0, self._margins, self._intention.delta_h, strict=True)
        ]

    # -- the tick --------------------------------------------------------------------------

    def step(
        self, p_reference: Sequence[float], p_follower: Sequence[float] | None = None
    ) -> tuple | None:
        """One tick up to the safe input, then `finish`'s part when no solver is needed.

        The reference filter, the nominal input (eq. 10), the barrier rows, and the safe input
        by method: `ia-acbf` / `cbf` the free check, the closed-form projection and the
        active set, `apf` the repulsion, `none` u_no.

        Args:
            p_reference: (3,) operator reference p_r [m].
            p_follower: (3,) follower tool point p_f for Event 1 [m]; None: synchronised.

        Returns:
            The result tuple (`RESULT_FIELDS`), or None when the filter needs OSQP or the
            braking fallback (u_no unsafe and no closed form, or non-finite inputs): read
            `pending()` and call `finish`.
        """
        if not self._configured:
            raise RuntimeError("Kernel.configure must be called before step")
        rx, ry, rz = _vec3(p_reference, "p_reference")
        follower = None if p_follower is None else _vec3(p_follower, "p_follower")
        self._pending = None
        (vrx, vry, vrz), (arx, ary, arz) = self._update_reference(rx, ry, rz)
        (px, py, pz), (vx, vy, vz) = self._p, self._v
        kp, kd, mff = self._stiffness, self._damping, self._mff
        u_no = (  # eq. (10) with the reference acceleration a_r
            mff * arx + kd * (vrx - vx) + kp * (rx - px),
            mff * ary + kd * (vry - vy) + kp * (ry - py),
            mff * arz + kd * (vrz - vz) + kp * (rz - pz),
        )
        delta_h = tuple(self._intention.delta_h)
        radii = self._radii()
        rows = barrier_rows(
            self._p,
            self._v,
            self._centers,
            self._center_velocities,
            self._center_accelerations,
            radii,
            mass=self._model_mass,
            alpha1=self._alpha1,
            alpha2=self._alpha2,
            dt=self._dt,
        )
        tick = _Tick(u_no, rows, radii, delta_h, follower)
        method, on = self._method, self._enabled
        if method in ("ia-acbf", "cbf"):
            if all(map(math.isfinite, u_no)) and all(map(math.isfinite, rows.b)):
                if all(on):
                    A, b = rows.A, rows.b
                else:
                    A = [a for a, e in zip(rows.A, on, strict=True) if e]
                    b = [bi for bi, e in zip(rows.b, on, strict=True) if e]
                return self._settle(tick, u_no, A, b, True, "free")
            self._pending = _Solve(  # the braking fallback: the caller's
                tick, u_no, [], [], True, "free", None, 0.0, [], list(rows.A), list(rows.b)
            )
            return None
        if method == "external":  # the safe input is the caller's, then the physical rows'
            A = [a for a, e in zip(rows.A, on, strict=True) if e]
            b = [bi for bi, e in zip(rows.b, on, strict=True) if e]
            self._pending = _Solve(tick, u_no, [], [], False, "method", None, 0.0, [], A, b, True)
            return None
        if method == "apf":
            force = repulsion(
                [h for h, e in zip(rows.h_tilde, on, strict=True) if e],
                [n for n, e in zip(rows.normal, on, strict=True) if e],
                gain=self._apf_gain,
                influence=self._apf_influence,
            )
            u_p = (u_no[0] + force[0], u_no[1] + force[1], u_no[2] + force[2])
            return self._settle(tick, u_p, [], [], False, "free")
        return self._settle(tick, u_no, [], [], False, "free")  # none

    def _settle(
        self,
        tick: _Tick,
        target: tuple[float, float, float],
        A0: list,
        b0: list,
        box: bool,
        free_path: str,
        found: tuple[physical.Tick, float] | None = None,
    ) -> tuple | None:
        """Project `target` on the rows A0 u >= b0 and the physical rows in force, growing
        the bound U until the answer is within it (`physical`'s module docstring), and
        finish the tick; None when OSQP must decide (`pending`).

        `found`: the physical tick and its U, when resumed from `finish`."""
        u_max = self._u_max if box else None
        if not self._physical:
            if not A0 and u_max is None:
                return self._finish(tick, target, free_path, True, [])
            solution = solve_without_osqp(target, A0, b0, u_max=u_max, fast_path=self._fast_path)
            if solution is None:
                self._pending = _Solve(tick, target, A0, b0, box, free_path, None, 0.0, [], A0, b0)
                return None
            path = free_path if solution.path == "free" else solution.path
            return self._finish(tick, solution.u, path, True, [])
        sc, k, clearance = self._scene, self._consts, self._clearance
        if found is None:
            u_bound = _norm(target)
            phys = physical.tick(sc, self._p, self._v, k, clearance, u_bound)
        else:
            phys, u_bound = found
        while True:
            in_force = [r for r in phys.rows if r.u_drop < u_bound]
            if in_force:
                A = A0 + [r.a for r in in_force]
                b = b0 + [r.b for r in in_force]
            else:
                A, b = A0, b0
            if not A and u_max is None:
                solution = None
                u, path = target, free_path
            else:
                solution = solve_without_osqp(target, A, b, u_max=u_max, fast_path=self._fast_path)
                if solution is None:
                    self._pending = _Solve(
                        tick, target, A0, b0, box, free_path, phys, u_bound, in_force, A, b
                    )
                    return None
                u = solution.u
                path = free_path if solution.path == "free" else solution.path
            size = _norm(u)
            if size > u_bound:  # rows may join: project again
                u_bound = size * physical.U_GROWTH
                physical.grow(sc, phys, self._p, self._v, k, clearance, u_bound)
            elif size > phys.reach_bound and _has_reach(in_force):
                physical.bound_reach(sc, phys, self._p, self._v, k, size * physical.U_GROWTH)
            else:  # NaN too: no U holds it, growing would never end
                return self._finish(tick, u, path, True, in_force, phys.yaw_blocked)

    def pending(self) -> tuple[tuple, tuple, tuple]:
        """The tick waiting for `finish`: (target, A, b), the input to project [N] and the
        rows A u >= b in force (the adaptive, then the physical); while `awaiting_method`,
        u_no and the adaptive rows in force."""
        if self._pending is None:
            raise RuntimeError("no tick is waiting for finish()")
        solve = self._pending
        return solve.target, tuple(solve.A), tuple(solve.b)

    def finish(self, ux: float, uy: float, uz: float, solve_path: str, qp_ok: bool) -> tuple | None:
        """Complete the pending tick with the input u [N] found by the caller: its method's
        (then projected on the physical rows), or the projection `pending` asked for.

        Returns:
            The result tuple (`RESULT_FIELDS`), or None when the physical rows need the
            caller's solver again (`pending`).
        """
        if self._pending is None:
            raise RuntimeError("no tick is waiting for finish()")
        u = (_as_float(ux), _as_float(uy), _as_float(uz))
        if not isinstance(solve_path, str):
            raise TypeError(f"solve_path must be a str, got {solve_path!r}")
        solve = self._pending
        self._pending = None
        if solve.method and qp_ok:  # the method's input, then the physical rows
            return self._settle(solve.tick, u, [], [], False, solve_path)
        phys = solve.physical
        if phys is None or not qp_ok:  # the yaw stopped by `physical.tick` stays stopped
            blocked = phys is not None and phys.yaw_blocked
            return self._finish(solve.tick, u, solve_path, bool(qp_ok), solve.in_force, blocked)
        size, u_bound = _norm(u), solve.u_bound
        sc, k = self._scene, self._consts
        if size > u_bound:  # rows may join: project again
            u_bound = size * physical.U_GROWTH
            physical.grow(sc, phys, self._p, self._v, k, self._clearance, u_bound)
        elif size > phys.reach_bound and _has_reach(solve.in_force):
            physical.bound_reach(sc, phys, self._p, self._v, k, size * physical.U_GROWTH)
        else:  # NaN too
            return self._finish(solve.tick, u, solve_path, True, solve.in_force, phys.yaw_blocked)
        return self._settle(
            solve.tick,
            solve.target,
            solve.base_A,
            solve.base_b,
            solve.box,
            solve.free_path,
            (phys, u_bound),
        )

    def _points_inside(self, center: tuple[float, float, float], radius: float) -> bool:
        """Whether the operator's reference (this tick's) lies inside the plane that touches
        the boundary where the line from its centre to the proxy meets it: its projection on
        that line is shorter than the radius, (p_r - c) . (p_p - c) < r ||p_p - c||."""
        cx, cy, cz = center
        px, py, pz = self._p
        rx, ry, rz = self._p_ref_prev if self._p_ref_prev is not None else self._p
        dx, dy, dz = px - cx, py - cy, pz - cz
        along = (rx - cx) * dx + (ry - cy) * dy + (rz - cz) * dz
        return along < radius * math.sqrt(dx * dx + dy * dy + dz * dz)

    def _update_reference(
        self, rx: float, ry: float, rz: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Filtered finite-difference reference velocity and acceleration.

        The first sample has no difference: both stay as they are.
        """
        prev = self._p_ref_prev
        self._p_ref_prev = (rx, ry, rz)
        if prev is None:
            return self._v_ref, self._a_ref
        g, inv_dt = self._filter_gain, 1.0 / self._dt
        (vx, vy, vz), (ax, ay, az) = self._v_ref, self._a_ref
        nvx = vx + g * ((rx - prev[0]) * inv_dt - vx)
        nvy = vy + g * ((ry - prev[1]) * inv_dt - vy)
        nvz = vz + g * ((rz - prev[2]) * inv_dt - vz)
        self._a_ref = (
            ax + g * ((nvx - vx) * inv_dt - ax),
            ay + g * ((nvy - vy) * inv_dt - ay),
            az + g * ((nvz - vz) * inv_dt - az),
        )
        self._v_ref = (nvx, nvy, nvz)
        return self._v_ref, self._a_ref

    def _finish(
        self,
        tick: _Tick,
        u_p: Sequence[float],
        solve_path: str,
        qp_ok: bool,
        in_force: Sequence[physical.Row],
        yaw_blocked: bool = False,
    ) -> tuple:
        """Integration (eq. 9), the physical rows in force at the new state, Events 1-4 at
        the new state (eqs. 14-17), confidence and Delta h (eqs. 18-21), and the result
        tuple."""
        self._pending = None
        dt, s, u_no = self._dt, self._dt / self._proxy_mass, tick.u_nominal
        u_safe = (u_p[0], u_p[1], u_p[2])
        (px0, py0, pz0), (vx0, vy0, vz0) = self._p, self._v
        vx, vy, vz = vx0 + s * u_p[0], vy0 + s * u_p[1], vz0 + s * u_p[2]  # semi-implicit Euler
        px, py, pz = px0 + dt * vx, py0 + dt * vy, pz0 + dt * vz
        self._p, self._v = (px, py, pz), (vx, vy, vz)
        margin, active = math.inf, False
        if in_force:  # each row's relative position moved from the coasting one by this
            dx = px - (px0 + dt * vx0)
            dy = py - (py0 + dt * vy0)
            dz = pz - (pz0 + dt * vz0)
            ux, uy, uz = u_safe
            for row in in_force:
                ex, ey, ez = row.e_c
                h = physical.barrier(row.kind, row.size, row.radius, ex + dx, ey + dy, ez + dz)
                margin = h if h < margin else margin
                if not active:
                    ax, ay, az = row.a
                    slack = ax * ux + ay * uy + az * uz - row.b
                    active = slack <= _ACTIVE_TOL * (1.0 + abs(row.b))

        h_new = []  # h~ at the new position, with this tick's radii
        for (cx, cy, cz), r in zip(self._centers, tick.radii, strict=True):
            dx, dy, dz = px - cx, py - cy, pz - cz  # products, not ** 2 (libm pow: 1 ulp off)
            h_new.append(math.sqrt(dx * dx + dy * dy + dz * dz) - r)
        g = self._event_gain  # filters updated every tick, so that a switch finds them settled
        u_no_f, u_p_f = self._u_lowpass = (
            lowpass3(self._u_lowpass[0], u_no, g),
            lowpass3(self._u_lowpass[1], u_safe, g),
        )
        h_low = self._h_lowpass
        h_low = self._h_lowpass = (
            list(h_new)
            if h_low is None
            else [y + g * (h - y) for y, h in zip(h_low, h_new, strict=True)]
        )
        if self._filtered_events:  # Events 3-4 below the tremor band (Event 3 also on this
            # tick's u_no: it ends with the operator's pull, not a filter lag later), Event 2
            # with hysteresis, released when h~ and h~ low-passed are both past it
            events = detect(
                p_proxy=self._p,
                p_follower=tick.p_follower,
                h_tilde=h_new,
                u_nominal=u_no_f,
                u_safe=u_p_f,
                p_ref=self._p_ref,
                h_ref=self._h_ref,
                u_ref1=self._u_ref1,
                u_ref2=self._u_ref2,
                e2_held=self._e2,
                h_release=self._h_release,
                u_effective=u_no,
                h_lowpass=h_low,
            )
        else:  # the paper's eqs. (14)-(17)
            events = detect(
                p_proxy=self._p,
                p_follower=tick.p_follower,
                h_tilde=h_new,
                u_nominal=u_no,
                u_safe=u_safe,
                p_ref=self._p_ref,
                h_ref=self._h_ref,
                u_ref1=self._u_ref1,
                u_ref2=self._u_ref2,
            )
        self._e2 = list(events.e2)
        interaction = events.interaction
        if self._filtered_events:  # ours: and the operator points inside the boundary's plane
            interaction = tuple(
                i and self._points_inside(c, r)
                for i, c, r in zip(interaction, self._centers, tick.radii, strict=True)
            )
        if not all(self._enabled):  # a disabled boundary is never interacted with
            interaction = tuple(i and e for i, e in zip(interaction, self._enabled, strict=True))
        room = None  # recovery `safe`: how far each boundary may grow back this tick [m]
        if self._safe_recovery:  # h~ >= 0 and psi / alpha1 = h~ + dh~/dt / alpha1 >= 0 kept
            k_room = 1.0 / (self._alpha1 * dt)
            room = []
            for h, h0 in zip(h_new, tick.rows.h_tilde, strict=True):
                psi_room = h + (h - h0) * k_room
                r = h if h < psi_room else psi_room
                room.append(r if r > 0.0 else 0.0)
        state = self._intention
        state.update(interaction, self._params, dt, adapt=self._method == "ia-acbf", room=room)
        delta_h = tuple(state.delta_h)
        if delta_h != tick.delta_h:  # report h~ with the boundary as it now is
            h_new = [
                h + new - old for h, new, old in zip(h_new, delta_h, tick.delta_h, strict=True)
            ]
        return (
            u_no,
            u_safe,
            self._p,
            self._v,
            tuple(h_new),
            tuple(state.confidence),
            delta_h,
            interaction,
            *events,
            qp_ok,
            solve_path,
            margin,
            active,
            yaw_blocked,
        )


def _has_reach(rows: Sequence[physical.Row]) -> bool:
    """Whether the reach sphere's row is among `rows`."""
    return any(row.kind == physical.INSIDE for row in rows)


def _norm(u: Sequence[float]) -> float:
    return math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])


def _as_float(x: object) -> float:
    """A number as a float, as the C kernel reads one (a str is not a number)."""
    if type(x) is float:
        return x
    if isinstance(x, str | bytes | bytearray):
        raise TypeError(f"must be real number, not {type(x).__name__}")
    return float(x)  # type: ignore[arg-type]


def _sequence(value: object, what: str) -> Sequence:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, list | tuple):
        return value
    try:
        return list(value)  # type: ignore[call-overload]
    except TypeError:
        raise TypeError(f"{what} must be a sequence") from None


def _floats(value: object, n: int, what: str) -> list[float]:
    """Exactly n numbers as floats."""
    items = _sequence(value, what)
    if len(items) != n:
        raise ValueError(f"{what} must have {n} numbers, got {len(items)}")
    return [_as_float(x) for x in items]


def _vec3(value: object, what: str) -> tuple[float, float, float]:
    """A 3-vector as floats: a numpy array of shape (3,) or any sequence of 3 numbers."""
    items = value.tolist() if isinstance(value, np.ndarray) else value
    try:
        x, y, z = items  # type: ignore[misc]
    except TypeError:
        raise TypeError(f"{what} must be a sequence of 3 numbers") from None
    except ValueError:
        raise ValueError(f"{what} must have 3 numbers") from None
    return _as_float(x), _as_float(y), _as_float(z)


def _rows3(value: object, n: int, what: str) -> list[tuple[float, float, float]]:
    """n 3-vectors as tuples of floats."""
    rows = _sequence(value, what)
    if len(rows) != n:
        raise ValueError(f"{what} must have {n} rows, got {len(rows)}")
    return [_vec3(row, what) for row in rows]


_kernel = optional_extension("sandbox.safety._kernel")
if _kernel is not None and (
    getattr(_kernel, "RESULT_FIELDS", None) != RESULT_FIELDS
    or getattr(_kernel, "CONFIG_FIELDS", None) != CONFIG_FIELDS
    or getattr(_kernel, "METHODS", None) != KERNEL_METHODS
):
    raise ImportError(
        "sandbox.safety._kernel was built from another version of _kernel.c (its "
        "RESULT_FIELDS, CONFIG_FIELDS or METHODS differ): rebuild it (pip install ., or python setup.py "
        "build_ext --inplace), or set SANDBOX_PURE_PYTHON=1"
    )

#: Whether the C kernel is built and not disabled by SANDBOX_PURE_PYTHON.
KERNEL_AVAILABLE = _kernel is not None
#: The C kernel's type, None without it.
CKernel: type | None = None if _kernel is None else _kernel.Kernel
#: The kernel a SafetyLayer runs by default: the C one when available, else `PyKernel`.
Kernel: type = PyKernel if CKernel is None else CKernel
