"""The control loop every entry point shares: leader -> safety -> follower, one tick at a time.

    leader.sample(t) --p_r--> safety.step(p_r, p_f) --p_p, v_p--> follower.command() -> step()

In the `direct` framework there is no proxy: before each step the safety layer is given the
follower's own tool-point state, and the safe input, read through the nominal (unit) mass,
is the tool acceleration the follower is commanded.

The loop keeps a `Trace`: one row per tick of everything a run is judged and plotted by.
The clock is simulated (tick k is at t = k dt); `serve` paces the same ticks to the wall.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from sandbox.follower.base import Follower
from sandbox.leader.base import Leader
from sandbox.safety import SafetyLayer, StepResult

SOLVE_PATHS = ("free", "closed-form", "osqp", "fallback")


@dataclass
class Trace:
    """Per-tick record of a run; row k is tick k. Shapes: (k,), (k, 3) or (k, n) boundaries."""

    names: tuple[str, ...]
    t: np.ndarray
    p_reference: np.ndarray
    p_proxy: np.ndarray
    v_proxy: np.ndarray
    p_follower: np.ndarray
    u_nominal: np.ndarray
    u_safe: np.ndarray
    h_tilde: np.ndarray
    confidence: np.ndarray
    delta_h: np.ndarray
    interaction: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    e3: np.ndarray
    e4: np.ndarray
    qp_ok: np.ndarray
    solve_path: np.ndarray  # index into SOLVE_PATHS
    gripper_closed: np.ndarray
    stale: np.ndarray
    tick_us: np.ndarray
    safety_us: np.ndarray
    length: int = field(default=0)

    @classmethod
    def allocate(cls, steps: int, names: tuple[str, ...]) -> Trace:
        n = len(names)
        vec, per = (steps, 3), (steps, n)
        return cls(
            names=names, t=np.zeros(steps), p_reference=np.zeros(vec), p_proxy=np.zeros(vec),
            v_proxy=np.zeros(vec), p_follower=np.zeros(vec), u_nominal=np.zeros(vec),
            u_safe=np.zeros(vec), h_tilde=np.zeros(per), confidence=np.zeros(per),
            delta_h=np.zeros(per), interaction=np.zeros(per, bool), e1=np.zeros(steps, bool),
            e2=np.zeros(per, bool), e3=np.zeros(steps, bool), e4=np.zeros(steps, bool),
            qp_ok=np.ones(steps, bool), solve_path=np.zeros(steps, np.int8),
            gripper_closed=np.zeros(steps, bool), stale=np.zeros(steps, bool),
            tick_us=np.zeros(steps), safety_us=np.zeros(steps),
        )  # fmt: skip

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded rows of every per-tick array, by name."""
        skip = {"names", "length"}
        return {f.name: getattr(self, f.name)[: self.length] for f in fields(self)
                if f.name not in skip}  # fmt: skip

    def save(self, path: str | Path) -> None:
        """Write the trace as a compressed numpy archive (`numpy.load` reads it)."""
        np.savez_compressed(path, names=np.array(self.names), **self.arrays())


class ControlLoop:
    """One tick: sample the leader, step the safety layer, command and step the follower.

    Args:
        safety: The safety layer (its config's framework decides proxy or direct).
        follower: The robot.
        leader: The reference source.
        dt: Control period [s]; must equal the safety layer's.
        on_tick: Called after every tick with the tick index (e.g. clearance bookkeeping).
    """

    def __init__(
        self,
        *,
        safety: SafetyLayer,
        follower: Follower,
        leader: Leader,
        dt: float,
        on_tick: Callable[[int], None] | None = None,
    ) -> None:
        if abs(dt - safety.dt) > 1e-12:
            raise ValueError(f"loop dt {dt} differs from the safety layer's {safety.dt}")
        self.safety, self.follower, self.leader = safety, follower, leader
        self.dt = dt
        self.on_tick = on_tick
        self.k = 0
        self.direct = safety.config.framework == "direct"
        self.last: StepResult | None = None
        self.last_tick_us = self.last_safety_us = 0.0  # wall time of the last tick [us]
        self.gripper_closed = False

    def tick(self, trace: Trace | None = None) -> StepResult:
        """Advance one control period; record it in `trace` if given."""
        t0 = time.perf_counter_ns()
        t = self.k * self.dt
        sample = self.leader.sample(t)
        follower = self.follower
        p_f = follower.tool_point()
        if self.direct:
            self.safety.set_state(p_f, follower.tool_velocity())
        t1 = time.perf_counter_ns()
        out = self.safety.step(sample.position, p_f)
        t2 = time.perf_counter_ns()
        if self.direct:
            follower.command_acceleration(out.u_safe / self.safety.config.proxy_mass)
        else:
            follower.command(out.position, out.velocity)
        if sample.gripper_closed != self.gripper_closed and hasattr(follower, "set_gripper"):
            follower.set_gripper(sample.gripper_closed)
        self.gripper_closed = sample.gripper_closed
        follower.step()
        t3 = time.perf_counter_ns()
        self.last_tick_us, self.last_safety_us = (t3 - t0) * 1e-3, (t2 - t1) * 1e-3
        if trace is not None:
            self._record(trace, t, sample.position, p_f, out, sample.stale)
            trace.tick_us[self.k] = self.last_tick_us
            trace.safety_us[self.k] = self.last_safety_us
            trace.length = self.k + 1
        if self.on_tick is not None:
            self.on_tick(self.k)
        self.k += 1
        self.last = out
        return out

    def run(self, steps: int, progress: Callable[[int, int], None] | None = None) -> Trace:
        """Run `steps` ticks from the current state and return their trace."""
        trace = Trace.allocate(self.k + steps, self.safety.names)
        for i in range(steps):
            self.tick(trace)
            if progress is not None:
                progress(i + 1, steps)
        return trace

    def _record(
        self, trace: Trace, t: float, p_r: np.ndarray, p_f: np.ndarray, out: StepResult,
        stale: bool,
    ) -> None:  # fmt: skip
        k = self.k
        trace.t[k] = t
        trace.p_reference[k] = p_r
        trace.p_proxy[k] = out.position
        trace.v_proxy[k] = out.velocity
        trace.p_follower[k] = p_f
        trace.u_nominal[k] = out.u_nominal
        trace.u_safe[k] = out.u_safe
        if trace.h_tilde.shape[1]:
            trace.h_tilde[k] = out.h_tilde
            trace.confidence[k] = out.confidence
            trace.delta_h[k] = out.delta_h
            trace.interaction[k] = out.interaction
            trace.e2[k] = out.events.e2
        trace.e1[k], trace.e3[k], trace.e4[k] = out.events.e1, out.events.e3, out.events.e4
        trace.qp_ok[k] = out.qp_ok
        trace.solve_path[k] = SOLVE_PATHS.index(out.solve_path)
        trace.gripper_closed[k] = self.gripper_closed
        trace.stale[k] = stale
