"""The control loop every entry point shares: leader -> safety -> follower, one tick at a time.

    leader.sample(t) --p_r--> safety.step(p_r, p_f) --p_p, v_p--> follower.command() -> step()

In the `direct` framework there is no proxy: before each step the safety layer is given the
follower's own tool-point state, and the safe input, read through the nominal (unit) mass,
is the tool acceleration the follower is commanded.

The loop keeps a `Trace`: one row per tick of everything a run is judged and plotted by.
The clock is simulated (tick k is at t = k dt); `serve` and device runs pace the same ticks
to the wall (`sandbox.pacing`).

Faults never reach the safety layer: while the leader is stale the reference (and the
gripper command) are held, and a reference that is not three finite numbers is rejected,
counted and replaced by the held one. Every tick the loop computes the haptic feedback force
(`sandbox.leader.feedback`) and hands it to a leader that renders forces.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sandbox.follower.base import Follower
from sandbox.leader.base import Leader, LeaderSample
from sandbox.leader.feedback import feedback_force
from sandbox.safety import SafetyLayer, StepResult

if TYPE_CHECKING:
    from sandbox.recording import Recorder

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
    enabled: np.ndarray  # (k, n) whether each boundary constrained the proxy
    e1: np.ndarray
    e2: np.ndarray
    e3: np.ndarray
    e4: np.ndarray
    qp_ok: np.ndarray
    solve_path: np.ndarray  # index into SOLVE_PATHS
    gripper_closed: np.ndarray
    stale: np.ndarray
    rejected: np.ndarray  # the leader's reference was not finite: the held one was used
    f_feedback: np.ndarray  # haptic feedback force [N]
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
            delta_h=np.zeros(per), interaction=np.zeros(per, bool),
            enabled=np.ones(per, bool), e1=np.zeros(steps, bool),
            e2=np.zeros(per, bool), e3=np.zeros(steps, bool), e4=np.zeros(steps, bool),
            qp_ok=np.ones(steps, bool), solve_path=np.zeros(steps, np.int8),
            gripper_closed=np.zeros(steps, bool), stale=np.zeros(steps, bool),
            rejected=np.zeros(steps, bool), f_feedback=np.zeros(vec), tick_us=np.zeros(steps), safety_us=np.zeros(steps),
        )  # fmt: skip

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded rows of every per-tick array, by name."""
        skip = {"names", "length"}
        return {f.name: getattr(self, f.name)[: self.length] for f in fields(self)
                if f.name not in skip}  # fmt: skip

    def save(self, path: str | Path) -> None:
        """Write the trace as a compressed numpy archive (`numpy.load` reads it)."""
        np.savez_compressed(path, names=np.array(self.names), **self.arrays())


def _finite_number(value: object) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


class ControlLoop:
    """One tick: sample the leader, step the safety layer, command and step the follower.

    Args:
        safety: The safety layer (its config's framework decides proxy or direct).
        follower: The robot.
        leader: The reference source.
        dt: Control period [s]; must equal the safety layer's.
        on_tick: Called after every tick with the tick index (e.g. clearance bookkeeping).
        feedback_scale: Haptic feedback gain [-] (`leader.feedback_scale`); 0: none.
        feedback_limit: Largest feedback force [N] (`leader.feedback_limit`).
        recorder: Given every tick (`sandbox.recording`), if any.
    """

    def __init__(
        self,
        *,
        safety: SafetyLayer,
        follower: Follower,
        leader: Leader,
        dt: float,
        on_tick: Callable[[int], None] | None = None,
        feedback_scale: float = 0.0,
        feedback_limit: float = 0.0,
        recorder: Recorder | None = None,
    ) -> None:
        if abs(dt - safety.dt) > 1e-12:
            raise ValueError(f"loop dt {dt} differs from the safety layer's {safety.dt}")
        self.safety, self.follower, self.leader = safety, follower, leader
        self.dt = dt
        self.on_tick = on_tick
        self.feedback_scale, self.feedback_limit = feedback_scale, feedback_limit
        self.recorder = recorder
        self._send_force = getattr(leader, "send_force", None)
        self.k = 0
        self.direct = safety.config.framework == "direct"
        self.last: StepResult | None = None
        self.last_tick_us = self.last_safety_us = 0.0  # wall time of the last tick [us]
        self.gripper_closed = False
        self.p_reference = safety.position  # (3,) the reference in use, held while stale [m]
        self.p_follower = safety.position  # (3,) tool point at the start of the last tick [m]
        self.force_feedback = (0.0, 0.0, 0.0)  # of the last tick [N]
        self.stale = self.rejected = False  # of the last tick
        self.stale_ticks = self.rejected_references = 0

    def tick(self, trace: Trace | None = None) -> StepResult:
        """Advance one control period; record it in `trace` if given."""
        t0 = time.perf_counter_ns()
        t = self.k * self.dt
        sample = self.leader.sample(t)
        p_r = self._reference(sample)
        follower = self.follower
        p_f = follower.tool_point()
        if self.direct:
            self.safety.set_state(p_f, follower.tool_velocity())
        t1 = time.perf_counter_ns()
        out = self.safety.step(p_r, p_f)
        t2 = time.perf_counter_ns()
        if self.direct:
            follower.command_acceleration(out.u_safe / self.safety.config.proxy_mass)
        else:
            follower.command(*out.proxy_state())
        closed = self.gripper_closed if sample.stale else sample.gripper_closed
        if closed != self.gripper_closed and hasattr(follower, "set_gripper"):
            follower.set_gripper(closed)
        self.gripper_closed = closed
        if self.feedback_scale > 0.0:
            self.force_feedback = feedback_force(out.u_nominal, out.u_safe,
                                                 scale=self.feedback_scale,
                                                 limit=self.feedback_limit)  # fmt: skip
            if self._send_force is not None:
                self._send_force(self.force_feedback)
        follower.step()
        t3 = time.perf_counter_ns()
        self.last_tick_us, self.last_safety_us = (t3 - t0) * 1e-3, (t2 - t1) * 1e-3
        self.p_follower = p_f
        if trace is not None:
            self._record(trace, t, out)
            trace.tick_us[self.k] = self.last_tick_us
            trace.safety_us[self.k] = self.last_safety_us
            trace.length = self.k + 1
        if self.recorder is not None:
            self.recorder.record(self, t, sample, out)
        if self.on_tick is not None:
            self.on_tick(self.k)
        self.k += 1
        self.last = out
        return out

    def _reference(self, sample: LeaderSample) -> np.ndarray:
        """The reference of this tick: the sample's, or the held one (stale or rejected)."""
        self.stale, self.rejected = sample.stale, False
        if sample.stale:
            self.stale_ticks += 1
            return self.p_reference
        p_r = sample.position
        values = p_r.tolist() if isinstance(p_r, np.ndarray) else p_r  # floats: ~10x cheaper
        if len(values) != 3 or not all(map(_finite_number, values)):
            self.rejected = True
            self.rejected_references += 1
            return self.p_reference
        self.p_reference = p_r
        return p_r

    def run(
        self, steps: int, progress: Callable[[int, int], None] | None = None,
        pace: Callable[[], object] | None = None,
    ) -> Trace:  # fmt: skip
        """Run `steps` ticks from the current state and return their trace.

        Args:
            steps: Ticks to run.
            progress: Called as progress(done, steps) after every tick.
            pace: Called before every tick, returning when it is due (e.g. `Pacer.wait`);
                None: as fast as possible.
        """
        trace = Trace.allocate(self.k + steps, self.safety.names)
        for i in range(steps):
            if pace is not None:
                pace()
            self.tick(trace)
            if progress is not None:
                progress(i + 1, steps)
        return trace

    def _record(self, trace: Trace, t: float, out: StepResult) -> None:
        k = self.k
        trace.t[k] = t
        trace.p_reference[k] = self.p_reference
        trace.p_proxy[k] = out.position
        trace.v_proxy[k] = out.velocity
        trace.p_follower[k] = self.p_follower
        trace.u_nominal[k] = out.u_nominal
        trace.u_safe[k] = out.u_safe
        if trace.h_tilde.shape[1]:
            trace.h_tilde[k] = out.h_tilde
            trace.confidence[k] = out.confidence
            trace.delta_h[k] = out.delta_h
            trace.interaction[k] = out.interaction
            trace.enabled[k] = self.safety.enabled
            trace.e2[k] = out.events.e2
        trace.e1[k], trace.e3[k], trace.e4[k] = out.events.e1, out.events.e3, out.events.e4
        trace.qp_ok[k] = out.qp_ok
        trace.solve_path[k] = SOLVE_PATHS.index(out.solve_path)
        trace.gripper_closed[k] = self.gripper_closed
        trace.stale[k] = self.stale
        trace.rejected[k] = self.rejected
        trace.f_feedback[k] = self.force_feedback
