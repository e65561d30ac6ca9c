"""The safety layer: virtual proxy, nominal PD, barrier QP and IA-ACBF, one `step` per tick.

One tick (SPEC sections 2-5):

1. Reference velocity and acceleration: filtered finite differences of the leader samples.
2. Nominal input, eq. (10) as SPEC section 2 corrects it:
   u_no = M_p a_r + D_p (v_r - v_p) + K_p (p_r - p_p).
3. Safe input by method: `ia-acbf` and `cbf` project u_no on the barrier rows (eq. 5),
   `apf` adds the repulsion, `none` passes u_no through.
4. Proxy integration, semi-implicit Euler: v <- v + dt u_p / m_p, p <- p + dt v (eq. 9).
5. Intention detection at the new state, then confidence and Delta h (eqs. 14-21). The
   Delta h computed in tick k shapes the barrier of tick k + 1.

The tick works on plain Python floats: for 3-vectors and a handful of boundaries they are
several times faster than numpy calls (each costs ~1 us here). Arrays appear at the edges:
`StepResult` turns a field into a read-only numpy array when it is first read.

The C kernel. When the extension `sandbox.safety._kernel` is built (`pip install`, see
setup.py) the per-tick arithmetic runs in C (`_kernel.c`, a transcription of the code here,
same floats): steps 1-5 in one call, except the OSQP solve and the braking fallback, which
stay here (`_filter`). With it the per-tick state (proxy, reference filter, intention state)
lives in the kernel and the properties read it there; the code below is the reference and
the path taken without the extension or with `SafetyLayer(..., kernel="python")`.

When the QP has no solution (or its inputs are not finite) the proxy brakes: the safe input
is the one that stops it within the tick, u = -m_p v / dt, clipped to `u_max` if set. A
stopped proxy stays where it is, which is safe for fixed boundaries. The tick is flagged
(`qp_ok = False`) and counted in `qp_failures`; the next tick tries the QP again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from sandbox.errors import ConfigError
from sandbox.safety.apf import repulsion
from sandbox.safety.barrier import Boundary, barrier_rows
from sandbox.safety.config import ADAPTATION_FIELDS, SafetyConfig, check_adaptation
from sandbox.safety.intention import AdaptationParams, Events, IntentionState, detect
from sandbox.safety.qp import QPFailure, SafetyQP, SolvePath

try:
    from sandbox.safety import _kernel
except ImportError:  # not built (an install without a compiler): the pure-Python path
    _kernel = None

#: Which implementation of the tick a SafetyLayer runs: `auto` (C when built), `python`, `c`.
KernelChoice = Literal["auto", "python", "c"]
KERNELS: tuple[str, ...] = ("auto", "python", "c")
KERNEL_AVAILABLE = _kernel is not None


class _Field:
    """A StepResult attribute: item `index` of the result's raw tuple, cached when first read."""

    def __init__(self, index: int | slice) -> None:
        self.index = index

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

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
    """StepResult.events, an `Events` built from the raw e1, e2, e3, e4, rho (cached)."""

    def convert(self, raw: tuple) -> Events:
        return Events._make(raw)


class StepResult:
    """What one safety step computed.

    Attributes:
        u_nominal: (3,) nominal input u_no [N].
        u_safe: (3,) input applied to the proxy u_p [N].
        position: (3,) proxy position after the step [m].
        velocity: (3,) proxy velocity after the step [m/s].
        h_tilde: (n,) adaptive barrier h~ at the new position, with the new Delta h [m].
        confidence: (n,) confidence c_t [-].
        delta_h: (n,) boundary adaptation Delta h [m] (radius r0 - Delta h).
        interaction: (n,) transient intention, True = object interaction.
        events: Events 1-4 of this tick.
        qp_ok: False when the braking fallback was used.
        solve_path: `free` (u_no was safe or no filter), `closed-form`, `osqp` or `fallback`.

    Every field is kept in one tuple `_raw` (the C kernel returns it as is) and converted
    when first read.
    """

    u_nominal = _ArrayField(0)
    u_safe = _ArrayField(1)
    position = _ArrayField(2)
    velocity = _ArrayField(3)
    h_tilde = _ArrayField(4)
    confidence = _ArrayField(5)
    delta_h = _ArrayField(6)
    interaction = _ArrayField(7)
    events = _EventsField(slice(8, 13))  # e1, e2, e3, e4, rho
    qp_ok = _Field(13)
    solve_path = _Field(14)

    def __init__(
        self, *, u_nominal: tuple, u_safe: tuple, position: tuple, velocity: tuple,
        h_tilde: tuple, confidence: tuple, delta_h: tuple, interaction: tuple, events: Events,
        qp_ok: bool, solve_path: SolvePath,
    ) -> None:  # fmt: skip
        self._raw = (u_nominal, u_safe, position, velocity, h_tilde, confidence, delta_h,
                     interaction, *events, qp_ok, solve_path)  # fmt: skip
        self.events = events

    def raw(self, field: str) -> Any:
        """A field as the step produced it: tuples of floats (bools) instead of arrays, the
        events as their 5-tuple (e1, e2, e3, e4, rho). Cheap: nothing is built."""
        return self._raw[_RAW_INDEX[field]]

    def proxy_state(self) -> tuple[Sequence[float], Sequence[float]]:
        """`position` and `velocity`, (3,) each, as the step produced them (tuples of floats),
        without building the arrays: the control loop's path to the follower."""
        return self._raw[2], self._raw[3]

    @classmethod
    def _from_raw(cls, raw: tuple) -> StepResult:
        """The result of a kernel tick: `raw` in the order of the fields above."""
        self = cls.__new__(cls)
        self._raw = raw
        return self


_RAW_INDEX = {
    name: field.index for name, field in vars(StepResult).items() if isinstance(field, _Field)
}


class SafetyLayer:
    """Point-mass virtual proxy behind a barrier filter with IA-ACBF boundary adaptation.

    Python, numpy and OSQP, and the optional C kernel: no simulator or viewer is needed to
    run it.

    Args:
        config: Parameters (SPEC defaults).
        boundaries: The spherical safety boundaries; the layer knows nothing else about the
            objects (not which are to be grasped).
        initial_position: (3,) proxy start, at rest [m].
        dt: Tick [s]; `config.alpha2 * dt` must be below 1.
        kernel: `auto` runs the tick in the C kernel when it is built and in Python
            otherwise; `python` or `c` choose (`c` fails when it is not built).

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
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt must be a positive number of seconds, got {dt!r}")
        if kernel not in KERNELS:
            raise ConfigError(f"kernel must be one of {', '.join(KERNELS)}, got {kernel!r}")
        if kernel == "c" and _kernel is None:
            raise ConfigError(
                "kernel='c' but the extension sandbox.safety._kernel is not built (pip install "
                "needs a C compiler); use 'auto' or 'python'"
            )
        self.dt = dt
        self.boundaries = tuple(boundaries)
        self.names = tuple(b.name for b in self.boundaries)
        if len(set(self.names)) != len(self.names):
            raise ConfigError(f"boundary names must be unique, got {list(self.names)}")
        n = len(self.boundaries)
        self._radii0 = [float(b.radius) for b in self.boundaries]
        self._centers = [tuple(b.center.tolist()) for b in self.boundaries]
        self._center_velocities = [(0.0, 0.0, 0.0)] * n
        self._center_accelerations = [(0.0, 0.0, 0.0)] * n
        self._enabled = [True] * n
        self._enabled_flags = (True,) * n
        self._margins = [0.0] * n  # radius growth of each boundary [m], set_boundary_margin
        if _kernel is not None and kernel != "python":
            self._kernel = _kernel.Kernel(self._radii0)  # owns the per-tick state
            self._kernel.set_centers(self._centers, self._center_velocities,
                                     self._center_accelerations)  # fmt: skip
        else:
            self._kernel = None
            self._intention = IntentionState(n)
        self.qp: SafetyQP | None = None
        self.qp_failures = 0
        self.ticks = 0
        self._config = config
        self._apply_config(config, previous=None)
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
        values: dict[str, list[float]] = {name: [] for name in ADAPTATION_FIELDS}
        for boundary in self.boundaries:
            for name in ADAPTATION_FIELDS:
                value = boundary.adaptation.get(name, getattr(config, name))
                if name == "delta_h_max" and value is None:
                    value = boundary.radius
                values[name].append(float(value))
            i = len(values["c1"]) - 1
            try:
                check_adaptation(values["c1"][i], values["c2"][i], values["delta_h_min"][i],
                                 values["delta_h_max"][i])  # fmt: skip
            except ConfigError as e:
                raise ConfigError(f"boundary {boundary.name!r}: {e}") from e
            values["delta_h_min"][i] -= self._margins[i]  # a margin is a shift of Delta h
            values["delta_h_max"][i] -= self._margins[i]
        self.params = AdaptationParams(**{k: tuple(v) for k, v in values.items()})
        solver_keys = ("u_max", "qp_eps", "fast_path")
        if previous is None or any(getattr(previous, k) != getattr(config, k) for k in solver_keys):
            self.qp = SafetyQP(len(self.boundaries), u_max=config.u_max, eps=config.qp_eps,
                               fast_path=config.fast_path)  # fmt: skip
        self._filter_gain = 1.0 - math.exp(-2.0 * math.pi * config.reference_filter_hz * self.dt)
        if self._kernel is not None:
            self._kernel.configure(
                dt=self.dt, proxy_mass=config.proxy_mass,
                barrier_mass=config.model_mass, stiffness=config.stiffness,
                damping=config.damping, reference_acceleration=config.reference_acceleration,
                alpha1=config.alpha1, alpha2=config.alpha2, filter_gain=self._filter_gain,
                method=config.method, u_max=config.u_max, fast_path=config.fast_path,
                p_ref=config.p_ref, h_ref=config.h_ref, u_ref1=config.u_ref1,
                u_ref2=config.u_ref2, apf_gain=config.apf_gain,
                apf_influence=config.apf_influence,
            )  # fmt: skip
            self._kernel.set_params(*self.params)
        if config.method != "ia-acbf":
            intention = self._internal_intention()
            intention.delta_h[:] = [0.0 - m for m in self._margins]  # never -0.0
            self._write_intention(intention)

    # -- state -----------------------------------------------------------------------------

    @property
    def kernel(self) -> str:
        """`c` when the tick runs in the C kernel, else `python`."""
        return "python" if self._kernel is None else "c"

    @property
    def intention(self) -> IntentionState:
        """Confidence and Delta h of every boundary. With the C kernel, or while a boundary
        has a margin (`set_boundary_margin`), a copy: changing it does not change the layer."""
        state = self._internal_intention()
        if not any(self._margins):
            return state
        shown = IntentionState(len(self.boundaries))
        shown.growing, shown.c0, shown.t = list(state.growing), list(state.c0), list(state.t)
        shown.confidence = list(state.confidence)
        shown.delta_h = [d + m for d, m in zip(state.delta_h, self._margins, strict=True)]
        return shown

    def _internal_intention(self) -> IntentionState:
        """The intention state as the tick sees it: Delta h shifted by minus the margins."""
        if self._kernel is None:
            return self._intention
        state = IntentionState(len(self.boundaries))
        growing, c0, t, confidence, delta_h = self._kernel.intention()
        state.growing, state.c0, state.t = list(growing), list(c0), list(t)
        state.confidence, state.delta_h = list(confidence), list(delta_h)
        return state

    def _write_intention(self, state: IntentionState) -> None:
        if self._kernel is not None:  # `state` is a copy of the kernel's: write it back
            self._kernel.set_intention(state.growing, state.c0, state.t, state.confidence,
                                       state.delta_h)  # fmt: skip

    def reset(self, position: np.ndarray | Sequence[float]) -> None:
        """Put the proxy at rest at `position` and forget the reference history."""
        if self._kernel is not None:
            self._kernel.reset(_vec3(position, "position"))
            return
        self._p = _vec3(position, "position")
        self._v = (0.0, 0.0, 0.0)
        self._p_ref_prev: tuple[float, float, float] | None = None
        self._v_ref = (0.0, 0.0, 0.0)
        self._a_ref = (0.0, 0.0, 0.0)

    def set_state(self, position: np.ndarray | Sequence[float],
                  velocity: np.ndarray | Sequence[float]) -> None:  # fmt: skip
        """Overwrite the state the barrier acts on (the `direct` framework: the robot's own)."""
        if self._kernel is not None:
            self._kernel.set_state(_vec3(position, "position"), _vec3(velocity, "velocity"))
            return
        self._p = _vec3(position, "position")
        self._v = _vec3(velocity, "velocity")

    @property
    def position(self) -> np.ndarray:
        """(3,) proxy position [m]."""
        return np.array(self._p if self._kernel is None else self._kernel.position)

    @property
    def velocity(self) -> np.ndarray:
        """(3,) proxy velocity [m/s]."""
        return np.array(self._v if self._kernel is None else self._kernel.velocity)

    @property
    def centers(self) -> np.ndarray:
        """(n, 3) boundary centres [m]."""
        return np.array(self._centers, dtype=float).reshape(len(self.boundaries), 3)

    @property
    def radii(self) -> np.ndarray:
        """(n,) current boundary radii r0 + margin - Delta h [m]."""
        return np.array(self._radii0) - np.array(self._internal_intention().delta_h)

    @property
    def margins(self) -> np.ndarray:
        """(n,) radius growth of every boundary (`set_boundary_margin`) [m]."""
        return np.array(self._margins)

    @property
    def enabled(self) -> np.ndarray:
        """(n,) which boundaries constrain the proxy."""
        return np.array(self._enabled, dtype=bool)

    def set_boundary_centers(
        self,
        centers: np.ndarray,
        velocities: np.ndarray | None = None,
        accelerations: np.ndarray | None = None,
    ) -> None:
        """Move the boundaries (perception, a carried object).

        Args:
            centers: (n, 3) new centres [m].
            velocities: (n, 3) their velocities [m/s]; None: at rest.
            accelerations: (n, 3) their accelerations [m/s^2]; None: zero.
        """
        n = len(self.boundaries)
        self._centers = _rows3(centers, n, "centers")
        zero = [(0.0, 0.0, 0.0)] * n
        self._center_velocities = zero if velocities is None else _rows3(velocities, n,
                                                                          "velocities")  # fmt: skip
        self._center_accelerations = (
            zero if accelerations is None else _rows3(accelerations, n, "accelerations")
        )
        if self._kernel is not None:
            self._kernel.set_centers(self._centers, self._center_velocities,
                                     self._center_accelerations)  # fmt: skip

    @property
    def enabled_flags(self) -> tuple[bool, ...]:
        """`enabled` as a tuple of bools (nothing built: the control loop's per-tick read)."""
        return self._enabled_flags

    def set_boundary_enabled(self, name: str, enabled: bool) -> None:
        """Switch a boundary's row on or off (off: it no longer constrains the proxy)."""
        self._enabled[self._index(name)] = bool(enabled)
        self._enabled_flags = tuple(self._enabled)
        if self._kernel is not None:
            self._kernel.set_enabled(self._enabled)

    def set_boundary_margin(self, name: str, margin: float) -> None:
        """Grow a boundary's radius by `margin` on top of r0 (e.g. the radius of a held ball).

        The radius becomes r0 + margin - Delta h; the adaptation keeps its state and bounds
        relative to r0, and `delta_h` is still reported relative to r0. Implemented as a shift
        of the boundary's Delta h and of its saturations [Delta h_min, Delta h_max] by
        -margin, which both the Python tick and the C kernel already evaluate, so the two
        stay bitwise equal without a kernel change.

        Args:
            name: The boundary.
            margin: Radius growth, >= 0 [m].

        Raises:
            ConfigError: No such boundary, or a negative or non-finite margin.
        """
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ConfigError(f"margin must be a finite number >= 0 m, got {margin!r}")
        i = self._index(name)
        change = float(margin) - self._margins[i]
        if change == 0.0:
            return
        state = self._internal_intention()
        state.delta_h[i] -= change
        self._write_intention(state)
        self._margins[i] = float(margin)
        self._apply_config(self._config, previous=self._config)

    def _index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigError(
                f"no boundary named {name!r}; boundaries: {', '.join(self.names)}"
            ) from None

    # -- the tick --------------------------------------------------------------------------

    def step(
        self, p_reference: np.ndarray | Sequence[float],
        p_follower: np.ndarray | Sequence[float] | None = None,
    ) -> StepResult:  # fmt: skip
        """Advance the safety layer one tick.

        Args:
            p_reference: (3,) operator reference p_r [m].
            p_follower: (3,) follower tool point p_f for Event 1 [m]; None: synchronised.

        Returns:
            What the step computed; the layer's state is updated.
        """
        if self._kernel is not None:  # the same tick in C; OSQP and the fallback in _filter
            raw = self._kernel.step(p_reference, p_follower)
            if raw is None:
                u_no, A, b = self._kernel.pending()
                u_p, path, qp_ok = self._filter(u_no, A, b, self._kernel.velocity,
                                                force_osqp=True)  # fmt: skip
                raw = self._kernel.finish(*u_p, path, qp_ok)
            self.ticks += 1
            if any(self._margins):  # report Delta h relative to r0
                raw = (*raw[:6], tuple(d + m for d, m in zip(raw[6], self._margins,
                                                             strict=True)), *raw[7:])  # fmt: skip
            return StepResult._from_raw(raw)
        cfg, dt, m = self._config, self.dt, self._config.proxy_mass
        rx, ry, rz = p_reference.tolist() if isinstance(p_reference, np.ndarray) else p_reference
        if isinstance(p_follower, np.ndarray):
            p_follower = p_follower.tolist()
        (vrx, vry, vrz), (arx, ary, arz) = self._update_reference(rx, ry, rz)
        (px, py, pz), (vx, vy, vz) = self._p, self._v
        kp, kd, mff = cfg.stiffness, cfg.damping, (m if cfg.reference_acceleration else 0.0)
        u_no = (  # eq. (10) with the reference acceleration
            mff * arx + kd * (vrx - vx) + kp * (rx - px),
            mff * ary + kd * (vry - vy) + kp * (ry - py),
            mff * arz + kd * (vrz - vz) + kp * (rz - pz),
        )

        delta_h = tuple(self._intention.delta_h)
        radii = [r0 - dh for r0, dh in zip(self._radii0, delta_h, strict=True)]
        rows = barrier_rows(
            self._p, self._v, self._centers, self._center_velocities,
            self._center_accelerations, radii, mass=cfg.model_mass, alpha1=cfg.alpha1,
            alpha2=cfg.alpha2,
            dt=dt,
        )  # fmt: skip
        qp_ok, path = True, "free"
        if cfg.method in ("ia-acbf", "cbf"):
            u_p, path, qp_ok = self._filter(u_no, rows.A, rows.b, self._v)
        elif cfg.method == "apf":
            on = self._enabled
            force = repulsion(
                [h for h, e in zip(rows.h_tilde, on, strict=True) if e],
                [n for n, e in zip(rows.normal, on, strict=True) if e],
                gain=cfg.apf_gain, influence=cfg.apf_influence,
            )  # fmt: skip
            u_p = (u_no[0] + force[0], u_no[1] + force[1], u_no[2] + force[2])
        else:
            u_p = u_no

        # Semi-implicit Euler, eq. (9).
        s = dt / m
        vx, vy, vz = vx + s * u_p[0], vy + s * u_p[1], vz + s * u_p[2]
        px, py, pz = px + dt * vx, py + dt * vy, pz + dt * vz
        self._p, self._v = (px, py, pz), (vx, vy, vz)

        h_new = []
        for (cx, cy, cz), r in zip(self._centers, radii, strict=True):
            dx, dy, dz = px - cx, py - cy, pz - cz  # products, not ** 2 (libm pow: 1 ulp off)
            h_new.append(math.sqrt(dx * dx + dy * dy + dz * dz) - r)
        events = detect(
            p_proxy=self._p, p_follower=p_follower, h_tilde=h_new, u_nominal=u_no, u_safe=u_p,
            p_ref=cfg.p_ref, h_ref=cfg.h_ref, u_ref1=cfg.u_ref1, u_ref2=cfg.u_ref2,
        )  # fmt: skip
        interaction = events.interaction
        if not all(self._enabled):  # a disabled boundary is never interacted with
            interaction = tuple(i and e for i, e in zip(interaction, self._enabled, strict=True))
        self._intention.update(interaction, self.params, dt, adapt=cfg.method == "ia-acbf")
        new_delta_h = tuple(self._intention.delta_h)
        if new_delta_h != delta_h:  # report h~ with the boundary as it now is
            h_new = [h + new - old for h, new, old in zip(h_new, new_delta_h, delta_h,
                                                          strict=True)]  # fmt: skip
        self.ticks += 1
        return StepResult(
            u_nominal=u_no,
            u_safe=u_p,
            position=self._p,
            velocity=self._v,
            h_tilde=tuple(h_new),
            confidence=tuple(self._intention.confidence),
            delta_h=new_delta_h
            if not any(self._margins)
            else tuple(d + m for d, m in zip(new_delta_h, self._margins, strict=True)),
            interaction=interaction,
            events=events,
            qp_ok=qp_ok,
            solve_path=path,
        )

    def _update_reference(
        self, rx: float, ry: float, rz: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Filtered finite-difference reference velocity and acceleration (SPEC section 2)."""
        prev = self._p_ref_prev
        self._p_ref_prev = (rx, ry, rz)
        if prev is None:
            return self._v_ref, self._a_ref
        g, inv_dt = self._filter_gain, 1.0 / self.dt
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

    def _filter(
        self, u_no: Sequence[float], A: Sequence, b: Sequence[float], v: Sequence[float],
        force_osqp: bool = False,
    ) -> tuple[tuple[float, float, float], SolvePath, bool]:  # fmt: skip
        """The safe input u_p, its solve path and whether it is not the fallback.

        `force_osqp`: the C kernel already found u_no unsafe and no closed form.
        """
        assert self.qp is not None
        if all(map(math.isfinite, u_no)) and all(map(math.isfinite, b)):
            try:
                solution = self.qp.solve(u_no, A, b, self._enabled, force_osqp=force_osqp)
                return solution.u, solution.path, True
            except QPFailure:
                pass
        self.qp_failures += 1
        k, u_max = -self._config.proxy_mass / self.dt, self._config.u_max
        brake = (k * v[0], k * v[1], k * v[2])
        if u_max is not None:
            brake = tuple(min(max(x, -u_max), u_max) for x in brake)
        return brake, "fallback", False


def _vec3(value: np.ndarray | Sequence[float], name: str) -> tuple[float, float, float]:
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.shape != (3,) or not np.all(np.isfinite(out)):
        raise ConfigError(f"{name} must be 3 finite numbers, got {value!r}")
    x, y, z = out.tolist()
    return x, y, z


def _rows3(value: np.ndarray, n: int, name: str) -> list[tuple[float, float, float]]:
    out = np.asarray(value, dtype=float)
    if out.shape != (n, 3) or not np.all(np.isfinite(out)):
        raise ConfigError(f"{name} must be ({n}, 3) finite numbers, got shape {out.shape}")
    return [tuple(row) for row in out.tolist()]
