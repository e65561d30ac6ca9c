"""Configuration of the safety layer: every parameter of the paper, with its unit and default.

Where the paper gives a value it is the default and the docstring says so. Where it is silent
(the nominal gains, the barrier rates, r, D, k, c1, c2 and the saturations), the default is
ours, chosen to reproduce the paper's behaviour; `docs/safety.md` gives the measurements
behind each choice.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

from sandbox.errors import ConfigError
from sandbox.registry import METHODS

IntentionFilter = Literal["none", "lowpass-hysteresis"]
Recovery = Literal["safe", "paper"]
Framework = Literal["proxy", "direct"]

FRAMEWORKS: tuple[str, ...] = ("proxy", "direct")
INTENTION_FILTERS: tuple[str, ...] = ("none", "lowpass-hysteresis")
RECOVERIES: tuple[str, ...] = ("safe", "paper")

#: Parameters of the intention quantification and adaptation that a boundary may override.
ADAPTATION_FIELDS: tuple[str, ...] = (
    "growth_rate",
    "decay_rate",
    "learning_gain",
    "c1",
    "c2",
    "delta_h_min",
    "delta_h_max",
)


class Range(NamedTuple):
    """The allowed values of a number: from `low` (excluded with `low_open`) to `high`
    (included); None: unbounded."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False


_POSITIVE = Range(low=0.0, low_open=True)
_NON_NEGATIVE = Range(low=0.0)

#: The range of every numeric field that has one, checked in this order by `SafetyConfig`; a
#: field that may be None is checked when it is set. `check_adaptation` checks c1 and c2 (also
#: for per-boundary values) and that `delta_h_min` and `delta_h_max` are finite, in order.
FIELD_RANGES: dict[str, Range] = {
    **dict.fromkeys(
        ("proxy_mass", "reference_filter_hz", "alpha1", "alpha2", "intention_filter_hz", "qp_eps"),
        _POSITIVE,
    ),
    **dict.fromkeys(
        (
            "stiffness",
            "damping",
            "p_ref",
            "h_ref",
            "u_ref1",
            "u_ref2",
            "h_ref_hysteresis",
            "growth_rate",
            "decay_rate",
            "learning_gain",
            "apf_gain",
            "apf_influence",
            "clearance",
        ),
        _NON_NEGATIVE,
    ),
    "u_max": _POSITIVE,
    "barrier_mass": _POSITIVE,
    "c1": Range(low=0.0, high=1.0),
    "c2": Range(low=0.0, high=1.0),
}


@dataclass(frozen=True)
class SafetyConfig:
    """Parameters of the safety layer (`docs/safety.md`).

    Attributes:
        method: `ia-acbf` (adaptive boundaries), `cbf` (fixed boundaries), `apf`
            (potential field added to the nominal input), `none` (no filter), or an
            installed plugin's method (`python -m sandbox plugins`).
        framework: `proxy` (the filter acts on the virtual proxy, paper Sec. III) or
            `direct` (the filter acts on the robot's own state through its nominal model,
            the paper's "classical CBF" cases). The layer itself is the same; the control
            loop decides whose state it is given.
        proxy_mass: M_p = m_p I3 [kg]. Paper Tables I and II: 1.
        physical_barriers: Keep the robot's collision spheres off every object's true
            shape and the table, and the tool point in the workspace (barriers intention
            never adapts, acting after any method); false: the paper's layer alone. Ours.
        clearance: Margin of the physical barriers [m]. Ours.
        workspace: The tool point's box, {min: [x, y, z], max: [x, y, z]} [m]; null: the
            robot's own (inside the arm's reach with the gripper down).
        barrier_mass: The mass the barrier rows assume [kg]; None: the proxy's own, which
            keeps the boundaries exactly. A smaller value models a barrier designed for a
            lighter proxy than the one it filters, as in the paper's Experiment 1, case 4:
            the heavier proxy then brakes later than the barrier expects and comes closer
            (the paper's remedy is to raise the barrier gains with the mass).
        stiffness: K_p of the nominal PD, eq. (10) [N/m]. Ours.
        damping: D_p of the nominal PD, eq. (10) [N s/m]. Ours: critical damping for 1 kg.
        reference_filter_hz: Cut-off of the first-order filter on the finite-difference
            reference velocity and acceleration [Hz]. Ours.
        reference_acceleration: Use the filtered reference acceleration as the
            feed-forward term M_p a_r of eq. (10); False (ours, the default) uses 0: a
            step of the reference makes that term a doublet whose second lobe, once a
            barrier has clipped the first, drives the proxy against the step.
        alpha1: Rate of the first barrier order, psi = dh/dt + alpha1 h [1/s]. Ours: the
            proxy may approach a boundary at up to alpha1 h.
        alpha2: Rate of the second order, dpsi/dt + alpha2 psi >= 0 [1/s]. Ours.
        u_max: Optional bound on each component of the safe input [N]; None: unbounded.
        p_ref: Event 1 tracking-error threshold, eq. (14) [m]. Paper: 0.02.
        h_ref: Event 2 boundary threshold, eq. (15) [m]. Paper: 0.0025.
        u_ref1: Event 3 input threshold on ||u_no||, eq. (16) [N]. Paper: 0.5.
        u_ref2: Event 4 threshold on rho = u_p.u_no / ||u_no||^2, eq. (17) [-]. Paper: 0.4.
        intention_filter: How the events are evaluated. `none`: the paper's eqs. (14)-(17)
            on this tick's signals, exactly. `lowpass-hysteresis` (ours, the default), so
            that an operator's tremor (8-12 Hz) neither makes the events flicker nor ends
            them while a boundary shrinks (`docs/safety.md`, "Intention detection under
            tremor"): Events 3 and 4 on u_no and u_p low-passed at `intention_filter_hz`
            (Event 3 also on this tick's ||u_no||); Event 2 held from h~ <= h_ref until
            both h~ and h~ low-passed exceed h_ref + `h_ref_hysteresis`; and the interaction
            with a boundary also needs the operator's reference inside the plane that
            touches it where the line from its centre to the proxy meets it (a boundary
            shrinks no further than where the operator points).
        intention_filter_hz: Cut-off of the first-order low-pass filters on u_no, u_p and h~
            with `lowpass-hysteresis` [Hz]. Ours: a decade below the tremor band, with a lag
            a quarter of the time the confidence needs to reach c2.
        h_ref_hysteresis: Width of Event 2's hysteresis with `lowpass-hysteresis` [m]: a held
            Event 2 ends when h~ and h~ low-passed are both > h_ref + this. Ours.
        recovery: How a shrunk boundary grows back (Delta h decreasing, eq. 20). `safe`
            (the default, ours): by at most k a tick and only as far as the proxy leaves
            room, so that h~ >= 0 and the barrier's psi = dh~/dt + alpha1 h~ >= 0 still hold
            at the proxy's new state (the invariance the barrier keeps for fixed boundaries
            then holds while it recovers); `paper`: by k a tick wherever the proxy is, which
            can put the proxy inside the boundary, which then pushes it out
            (`docs/safety.md`, "Recovery").
        growth_rate: r of the confidence growth, eq. (18) [1/s]. Ours: c reaches c2 = 0.95
            after 0.6 s of continuous interaction.
        decay_rate: D of the confidence decay, eq. (19) [1/s]. Ours: 1 -> c1 in 1 s.
        learning_gain: k of the boundary adaptation, eq. (20) [m per tick]. Ours: the
            boundary shrinks at 0.04 m/s at 500 Hz, slower than a proxy held within h_ref of
            it can follow (alpha1 h_ref = 0.05 m/s), so Event 2 holds while it shrinks.
        c1: Confidence at or below which the boundary recovers, eq. (20) [-]. Ours.
        c2: Confidence at or above which the boundary shrinks, eq. (20) [-]. Ours.
        delta_h_min: Lower saturation of Delta h, eq. (21) [m]. Ours: 0, the boundary never
            grows past its initial radius.
        delta_h_max: Upper saturation of Delta h, eq. (21) [m]; None: the boundary's own
            initial radius r0 (it may shrink to a point, so an object can be grasped).
        apf_gain: eta of the Khatib repulsion eta (1/rho - 1/rho0) / rho^2 [N m^3]. Ours.
        apf_influence: rho0, the distance from the boundary surface within which the
            repulsion acts [m]. Ours.
        qp_eps: Absolute and relative tolerance of OSQP. 1e-8 makes it exact enough that the
            barrier is not violated by the solver (`docs/safety.md`).
        fast_path: Solve the QP in closed form when at most two rows are active, checked by
            the KKT conditions, else by the exact active set (`qp.solve_active_set`), and
            call OSQP only when that reports infeasible or degenerate rows or an answer
            leaves the box. Same result within 1e-6. False: OSQP on every unsafe u_no.
        options: A plugin method's own parameters, handed to its factory (the built-in
            methods take none and ignore them).
    """

    method: str = "ia-acbf"
    framework: Framework = "proxy"
    proxy_mass: float = 1.0
    physical_barriers: bool = True
    clearance: float = 0.005
    workspace: Mapping[str, Any] | None = None
    barrier_mass: float | None = None
    stiffness: float = 400.0
    damping: float = 40.0
    reference_filter_hz: float = 20.0
    reference_acceleration: bool = False
    alpha1: float = 20.0
    alpha2: float = 20.0
    u_max: float | None = None
    p_ref: float = 0.02
    h_ref: float = 0.0025
    u_ref1: float = 0.5
    u_ref2: float = 0.4
    intention_filter: IntentionFilter = "lowpass-hysteresis"
    intention_filter_hz: float = 1.0
    h_ref_hysteresis: float = 0.01
    recovery: Recovery = "safe"
    growth_rate: float = 5.0
    decay_rate: float = 2.3
    learning_gain: float = 8e-5
    c1: float = 0.1
    c2: float = 0.95
    delta_h_min: float = 0.0
    delta_h_max: float | None = None
    apf_gain: float = 1e-5
    apf_influence: float = 0.05
    qp_eps: float = 1e-8
    fast_path: bool = True
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        METHODS.get_entry(self.method)
        if not isinstance(self.options, Mapping):
            raise ConfigError(f"options must be a mapping, got {self.options!r}")
        if self.intention_filter not in INTENTION_FILTERS:
            raise ConfigError(
                f"intention_filter must be one of {', '.join(INTENTION_FILTERS)}, "
                f"got {self.intention_filter!r}"
            )
        if self.recovery not in RECOVERIES:
            raise ConfigError(
                f"recovery must be one of {', '.join(RECOVERIES)}, got {self.recovery!r}"
            )
        if self.framework not in FRAMEWORKS:
            raise ConfigError(
                f"framework must be one of {', '.join(FRAMEWORKS)}, got {self.framework!r}"
            )
        for name, allowed in FIELD_RANGES.items():
            value = getattr(self, name)
            if value is not None or name not in _OPTIONAL:
                _check_range(
                    name, value, low=allowed.low, high=allowed.high, low_open=allowed.low_open
                )
        check_adaptation(self.c1, self.c2, self.delta_h_min, self.delta_h_max)
        if self.workspace is not None:
            workspace_box(self.workspace)

    @property
    def model_mass(self) -> float:
        """The mass the barrier rows use [kg]: `barrier_mass`, else `proxy_mass`."""
        return self.proxy_mass if self.barrier_mass is None else self.barrier_mass

    def replace(self, **changes: Any) -> SafetyConfig:
        """A copy with some fields changed (validated like a new one)."""
        return dataclasses.replace(self, **changes)


def workspace_box(workspace: Mapping[str, Any]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The (low, high) corners of a `workspace` value {min: [x, y, z], max: [x, y, z]} [m].

    Raises:
        ConfigError: Other keys, not 3 finite numbers each, or min not below max on every
            axis.
    """
    if not isinstance(workspace, Mapping) or set(workspace) != {"min", "max"}:
        raise ConfigError(f"workspace must be a mapping with keys min and max, got {workspace!r}")
    corners = []
    for name in ("min", "max"):
        value = workspace[name]
        if (
            not isinstance(value, list | tuple)
            or len(value) != 3
            or not all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in value
            )
        ):
            raise ConfigError(f"workspace.{name} must be 3 finite numbers [m], got {value!r}")
        corners.append(tuple(float(x) for x in value))
    low, high = corners
    if not all(a < b for a, b in zip(low, high, strict=True)):
        raise ConfigError(
            f"workspace.min {list(low)} must be below workspace.max {list(high)} on every axis"
        )
    return low, high


_OPTIONAL = frozenset(f.name for f in dataclasses.fields(SafetyConfig) if f.default is None)


def field_names() -> tuple[str, ...]:
    """Names of every `SafetyConfig` field, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(SafetyConfig))


def _check_range(
    name: str,
    value: float,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ConfigError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {value!r}")
    if high is not None and value > high:
        raise ConfigError(f"{name} must be <= {high:g}, got {value!r}")


def check_adaptation(c1: float, c2: float, dh_min: float, dh_max: float | None) -> None:
    """Check the confidence thresholds and saturations of eqs. (20)-(21)."""
    _check_range("c1", c1, low=FIELD_RANGES["c1"].low, high=FIELD_RANGES["c1"].high)
    _check_range("c2", c2, low=FIELD_RANGES["c2"].low, high=FIELD_RANGES["c2"].high)
    if c1 >= c2:
        raise ConfigError(f"c1 must be below c2, got c1={c1!r}, c2={c2!r}")
    _check_range("delta_h_min", dh_min)
    if dh_max is not None:
        _check_range("delta_h_max", dh_max)
        if dh_max < dh_min:
            raise ConfigError(f"delta_h_max must be >= delta_h_min, got {dh_max!r} < {dh_min!r}")
