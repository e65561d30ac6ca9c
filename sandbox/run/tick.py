"""One tick's record, the quantities it carries, and the trace of a run.

The control loop produces one `Tick` per control period: a frozen record of what the tick
computed (the leader's sample, the reference used, the safety step's result, the follower's
tool point, the haptic force, the tick's wall time). Everything downstream consumes it: the
`Trace` of a run, the MCAP recorder, the browser snapshot and the judges. A record lives for
its tick only: consumers copy what they keep.

`QUANTITIES` names every per-tick quantity once, with its shape, type, unit and how it is
read from a `Tick`: the trace's arrays, `trace.npz` and the recorder's `/loop` messages and
JSON Schema are all derived from it, so a new quantity is added here and nowhere else.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np

from sandbox.leader.base import LeaderSample

if TYPE_CHECKING:
    from sandbox.safety import StepResult

#: A 3-vector as the loop passes it: a numpy array or a tuple of floats [m].
Vec3 = Sequence[float] | np.ndarray

#: How a tick's filter found u_p (`StepResult.solve_path`); the trace stores the index.
SOLVE_PATHS = ("free", "closed-form", "osqp", "fallback", "active-set", "method")


class Tick(NamedTuple):
    """What one control tick computed (immutable).

    Attributes:
        k: Tick index since the loop started.
        t: Tick time k dt [s].
        sample: The leader's sample, as the source gave it.
        p_reference: (3,) the reference used: the sample's, or the held one [m].
        p_follower: (3,) tool point at the start of the tick [m].
        step: The safety step's result (proxy state after the step, inputs, boundaries).
        enabled: Per boundary, whether its row constrained the proxy this tick.
        gripper_closed: The gripper command in force.
        stale: The leader was stale: reference and gripper held.
        rejected: The sample's reference was not 3 finite numbers: the held one was used.
        f_feedback: (3,) haptic feedback force [N].
        tick_us: Wall time of the tick [us].
        safety_us: Wall time of the safety step [us].
        yaw: The proxy's gripper yaw about world z after the tick [rad].
    """

    k: int
    t: float
    sample: LeaderSample
    p_reference: Vec3
    p_follower: Vec3
    step: StepResult
    enabled: tuple[bool, ...]
    gripper_closed: bool
    stale: bool
    rejected: bool
    f_feedback: tuple[float, float, float]
    tick_us: float
    safety_us: float
    yaw: float


@dataclass(frozen=True)
class Quantity:
    """One per-tick quantity of the trace and the recordings.

    Attributes:
        name: Its name in `trace.npz`, `Trace.arrays()` and the `/loop` messages.
        shape: `scalar`, `vector` (3 values) or `boundaries` (one value per boundary).
        kind: `float`, `bool` or `path` (a solve path: the trace stores its index in
            `SOLVE_PATHS`, the recordings its name).
        unit: SI unit, `-` for none.
        description: What it is.
        value: Reads it from a tick.
        recorded: Whether `--record` writes it to the `/loop` topic.
    """

    name: str
    shape: Literal["scalar", "vector", "boundaries"]
    kind: Literal["float", "bool", "path"]
    unit: str
    description: str
    value: Callable[[Tick], Any]
    recorded: bool = True


def _step(field: str) -> Callable[[Tick], Any]:
    """Reads a field of the tick's safety step as the step produced it (no array built)."""
    return lambda tick: tick.step.raw(field)


def _event(index: int) -> Callable[[Tick], Any]:
    return lambda tick: tick.step.raw("events")[index]


QUANTITIES: tuple[Quantity, ...] = (
    Quantity("t", "scalar", "float", "s", "tick time", lambda tick: tick.t),
    Quantity(
        "p_reference",
        "vector",
        "float",
        "m",
        "reference used, held while stale",
        lambda tick: tick.p_reference,
    ),
    Quantity("p_proxy", "vector", "float", "m", "proxy position after the step", _step("position")),
    Quantity(
        "v_proxy", "vector", "float", "m/s", "proxy velocity after the step", _step("velocity")
    ),
    Quantity(
        "yaw",
        "scalar",
        "float",
        "rad",
        "the proxy's gripper yaw about world z after the tick",
        lambda tick: tick.yaw,
    ),
    Quantity(
        "p_follower",
        "vector",
        "float",
        "m",
        "tool point at the start of the tick",
        lambda tick: tick.p_follower,
    ),
    Quantity("u_nominal", "vector", "float", "N", "nominal input u_no", _step("u_nominal")),
    Quantity("u_safe", "vector", "float", "N", "input applied to the proxy u_p", _step("u_safe")),
    Quantity(
        "h_tilde",
        "boundaries",
        "float",
        "m",
        "adaptive barrier h~ after the step",
        _step("h_tilde"),
    ),
    Quantity("confidence", "boundaries", "float", "-", "confidence c_t", _step("confidence")),
    Quantity(
        "delta_h",
        "boundaries",
        "float",
        "m",
        "boundary adaptation (radius r0 - delta h)",
        _step("delta_h"),
    ),
    Quantity(
        "interaction",
        "boundaries",
        "bool",
        "-",
        "transient intention is interaction",
        _step("interaction"),
    ),
    Quantity(
        "enabled",
        "boundaries",
        "bool",
        "-",
        "the boundary constrained the proxy",
        lambda tick: tick.enabled,
        recorded=False,
    ),
    Quantity(
        "e1",
        "scalar",
        "bool",
        "-",
        "Event 1, proxy and follower synchronised",
        _event(0),
    ),
    Quantity("e2", "boundaries", "bool", "-", "Event 2, near the boundary", _event(1)),
    Quantity(
        "e3",
        "scalar",
        "bool",
        "-",
        "Event 3, a large enough nominal input",
        _event(2),
    ),
    Quantity(
        "e4",
        "scalar",
        "bool",
        "-",
        "Event 4, the filter blocks the input",
        _event(3),
    ),
    Quantity(
        "qp_ok", "scalar", "bool", "-", "false when the braking fallback was used", _step("qp_ok")
    ),
    Quantity(
        "physical_margin",
        "scalar",
        "float",
        "m",
        "smallest physical barrier in force after the step (inf: none)",
        _step("physical_margin"),
        recorded=False,
    ),
    Quantity(
        "physical_active",
        "scalar",
        "bool",
        "-",
        "a physical barrier shaped the input",
        _step("physical_active"),
        recorded=False,
    ),
    Quantity("solve_path", "scalar", "path", "-", "how the filter found u_p", _step("solve_path")),
    Quantity(
        "gripper_closed",
        "scalar",
        "bool",
        "-",
        "gripper command in force",
        lambda tick: tick.gripper_closed,
    ),
    Quantity(
        "stale",
        "scalar",
        "bool",
        "-",
        "the leader was stale: reference held",
        lambda tick: tick.stale,
    ),
    Quantity(
        "rejected",
        "scalar",
        "bool",
        "-",
        "a non-finite reference was replaced by the held one",
        lambda tick: tick.rejected,
    ),
    Quantity(
        "f_feedback", "vector", "float", "N", "haptic feedback force", lambda tick: tick.f_feedback
    ),
    Quantity(
        "tick_us",
        "scalar",
        "float",
        "us",
        "wall time of the tick",
        lambda tick: tick.tick_us,
        recorded=False,
    ),
    Quantity(
        "safety_us",
        "scalar",
        "float",
        "us",
        "wall time of the safety step",
        lambda tick: tick.safety_us,
        recorded=False,
    ),
)

_DTYPES = {"float": np.float64, "bool": np.bool_, "path": np.int8}


class Trace:
    """Every quantity of `QUANTITIES` for every tick of a run; row k is tick k.

    A listener of the loop: each tick is written into preallocated arrays as it comes (it
    holds no tick record past its tick: records that outlive their tick fill the garbage
    collector's old generations, whose passes then stall the tick for tens of ms). Shapes:
    (k,), (k, 3) or (k, n) for n boundaries.

    Args:
        names: Boundary names, in the safety layer's order.
        capacity: Ticks to allocate for (it grows if more come).
    """

    def __init__(self, names: Sequence[str], capacity: int = 0) -> None:
        self.names = tuple(names)
        self._arrays = {q.name: self._allocate(q, max(capacity, 1)) for q in QUANTITIES}
        self._columns = [(q.value, self._arrays[q.name], q.kind == "path") for q in QUANTITIES]
        self.length = 0

    def _allocate(self, q: Quantity, rows: int) -> np.ndarray:
        shape = {"scalar": (rows,), "vector": (rows, 3), "boundaries": (rows, len(self.names))}
        return np.zeros(shape[q.shape], dtype=_DTYPES[q.kind])

    def __call__(self, tick: Tick) -> None:
        """Record one tick (the loop's listener interface)."""
        k = self.length
        if k == len(self._columns[0][1]):
            self._grow()
        for value, array, path in self._columns:
            v = value(tick)
            array[k] = SOLVE_PATHS.index(v) if path else v
        self.length = k + 1

    def _grow(self) -> None:
        for q in QUANTITIES:
            old = self._arrays[q.name]
            new = self._allocate(q, 2 * len(old))
            new[: len(old)] = old
            self._arrays[q.name] = new
        self._columns = [(q.value, self._arrays[q.name], q.kind == "path") for q in QUANTITIES]

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded rows of every per-tick array, by name."""
        return {name: array[: self.length] for name, array in self._arrays.items()}

    def __getattr__(self, name: str) -> np.ndarray:
        """A quantity's recorded rows, e.g. `trace.p_follower` (k, 3)."""
        if name.startswith("_") or name not in self.__dict__.get("_arrays", {}):
            raise AttributeError(name)
        return self._arrays[name][: self.length]

    def save(self, path: str | Path) -> None:
        """Write the trace as a compressed numpy archive (`numpy.load` reads it)."""
        arrays: dict[str, Any] = self.arrays()
        np.savez_compressed(path, names=np.array(self.names), **arrays)


def json_value(q: Quantity, value: Any) -> Any:
    """A quantity's value as the recordings write it: floats (null where not finite), bools,
    a solve path's name."""
    if q.kind == "path":
        return value
    if q.kind == "bool":
        return bool(value) if q.shape == "scalar" else [bool(v) for v in value]
    if q.shape == "scalar":
        value = float(value)
        return value if math.isfinite(value) else None
    return [v if math.isfinite(v) else None for v in map(float, value)]


def json_schema(q: Quantity) -> dict[str, Any]:
    """The JSON Schema of a quantity in the recordings."""
    items: dict[str, dict[str, Any]] = {
        "float": {"type": ["number", "null"]},
        "bool": {"type": "boolean"},
        "path": {"type": "string", "enum": list(SOLVE_PATHS)},
    }
    item = items[q.kind]
    schema: dict[str, Any] = dict(item)
    if q.shape == "vector":
        schema = {"type": "array", "items": item, "minItems": 3, "maxItems": 3}
    elif q.shape == "boundaries":
        schema = {"type": "array", "items": item}
    unit = "" if q.unit == "-" else f" [{q.unit}]"
    return {**schema, "description": f"{q.description}{unit}"}
