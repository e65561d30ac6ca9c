"""The control loop every entry point shares: leader -> safety -> follower, one tick at a time.

    leader.sample(t) --p_r--> safety.step(p_r, p_f) --p_p, v_p--> follower.command() -> step()

In the `direct` framework there is no proxy: before each step the safety layer is given the
follower's own tool-point state, and the safe input, read through the nominal (unit) mass,
is the tool acceleration the follower is commanded.

Every tick ends with one `Tick` record (`sandbox.run.tick`), handed to the loop's listeners:
the run's `Trace`, the recorder, the object handling and the judges. The clock is simulated (tick k is at t = k dt); `serve` and device runs pace the same ticks
to the wall (`sandbox.pacing`).

Faults never reach the safety layer: while the leader is stale the reference (and the
gripper command) are held, and a reference that is not three finite numbers is rejected,
counted and replaced by the held one. Every tick the loop computes the haptic feedback force
(`sandbox.leader.feedback`) and hands it to a leader that renders forces.

While ticks run, Python's cyclic garbage collector is kept off them (`QuietCollector`): what
exists at the start is frozen out of its scans, automatic passes are off, and a pass over what
was made since runs between two ticks once a second. An automatic pass starts on whichever
allocation crosses its threshold, inside a tick, and a pass over a grown heap took 15-30 ms.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Sequence
from math import isfinite, nan

import numpy as np

from sandbox.errors import ConfigError
from sandbox.follower.base import Follower
from sandbox.leader.base import Leader, LeaderSample
from sandbox.leader.feedback import feedback_force
from sandbox.run.tick import Tick, Trace, Vec3
from sandbox.safety import SafetyLayer

#: Called with every tick's record once the tick is done (trace, recorder, judges, ...).
Listener = Callable[[Tick], object]

_new_tick = tuple.__new__
#: [m] and [m/s]: the gripper's opening is sent to the safety layer when it changed by more
OPENING_TOLERANCE = 1e-4
OPENING_RATE_TOLERANCE = 1e-3
COLLECT_EVERY_S = 1.0  # the collector's pass between ticks, at most this far apart [s]


class QuietCollector:
    """Keeps the garbage collector's passes out of the ticks, as a context manager.

    On entry everything alive is frozen (`gc.freeze`: never scanned again) and automatic
    collection is switched off; `between_ticks()`, called after each
    tick, collects what was made since, every `every` calls. On exit the frozen objects are
    handed back to the collector and automatic collection is restored as it was. Nesting is
    allowed (a run inside a run keeps the outer one's state). Reference counting still frees
    acyclic garbage at once; the tick allocates no cycles, so the passes find little.

    Args:
        every: Ticks between two passes (>= 1).
    """

    _depth = 0  # open contexts in this process

    def __init__(self, every: int) -> None:
        self.every = max(int(every), 1)
        self._count = 0
        self._enabled = False

    def __enter__(self) -> QuietCollector:
        if QuietCollector._depth == 0:
            self._enabled = gc.isenabled()
            gc.disable()
            gc.freeze()
        QuietCollector._depth += 1
        return self

    def __exit__(self, *exc: object) -> None:
        QuietCollector._depth -= 1
        if QuietCollector._depth == 0:
            gc.unfreeze()
            if self._enabled:
                gc.enable()

    def between_ticks(self) -> None:
        """Count a tick; collect once every `every` of them."""
        self._count += 1
        if self._count >= self.every:
            self._count = 0
            gc.collect()


class ControlLoop:
    """One tick: sample the leader, step the safety layer, command and step the follower.

    Args:
        safety: The safety layer (its config's framework decides proxy or direct).
        follower: The robot.
        leader: The reference source.
        dt: Control period [s]; must equal the safety layer's.
        listeners: Called in order with every tick's `Tick` after the follower's step
            (object handling, judges, a recorder).
        feedback_scale: Haptic feedback gain [-] (`leader.feedback_scale`); 0: none.
        feedback_limit: Largest feedback force [N] (`leader.feedback_limit`).

    Raises:
        ConfigError: `dt` differs from the safety layer's.
    """

    def __init__(
        self,
        *,
        safety: SafetyLayer,
        follower: Follower,
        leader: Leader,
        dt: float,
        listeners: Sequence[Listener] = (),
        feedback_scale: float = 0.0,
        feedback_limit: float = 0.0,
    ) -> None:
        if abs(dt - safety.dt) > 1e-12:
            raise ConfigError(f"the loop's dt {dt} s differs from the safety layer's {safety.dt} s")
        self.safety, self.follower, self.leader = safety, follower, leader
        self.dt = dt
        self.listeners: list[Listener] = list(listeners)
        self.feedback_scale, self.feedback_limit = feedback_scale, feedback_limit
        self._send_force = getattr(leader, "send_force", None)
        self.k = 0
        self.direct = safety.config.framework == "direct"
        self.last: Tick | None = None
        self.gripper_closed = False
        self.p_reference: Vec3 = safety.position  # in use, held while stale [m]
        self.force_feedback = (0.0, 0.0, 0.0)  # of the last tick [N]
        self.stale = self.rejected = False  # of the last tick
        self.stale_ticks = self.rejected_references = 0
        self._set_yaw = getattr(follower, "set_yaw", None)  # a gripper that turns
        self._yaw_sent = safety.yaw
        self._opening = getattr(follower, "opening", None)  # a gripper that says how wide
        self._opening_sent = (nan, nan)

    def tick(self) -> Tick:
        """Advance one control period and hand its record to the listeners."""
        t0 = time.perf_counter_ns()
        t = self.k * self.dt
        sample = self.leader.sample(t)
        p_r = self._reference(sample)
        follower = self.follower
        p_f = follower.tool_point()
        if self.direct:
            self.safety.set_state(p_f, follower.tool_velocity())
        if self._opening is not None:
            self._send_opening(*self._opening())
        t1 = time.perf_counter_ns()
        out = self.safety.step(p_r, p_f, None if sample.stale else sample.yaw)
        t2 = time.perf_counter_ns()
        if self.direct:
            follower.command_acceleration(out.u_safe / self.safety.config.proxy_mass)
        else:
            follower.command(*out.proxy_state())
        yaw = self.safety.yaw
        if yaw != self._yaw_sent and self._set_yaw is not None:
            self._set_yaw(yaw)
            self._yaw_sent = yaw
        closed = self.gripper_closed if sample.stale else sample.gripper_closed
        if closed != self.gripper_closed:
            follower.set_gripper(closed)
        self.gripper_closed = closed
        if self.feedback_scale > 0.0:
            self.force_feedback = feedback_force(
                out.raw("u_nominal"),
                out.raw("u_safe"),
                scale=self.feedback_scale,
                limit=self.feedback_limit,
            )
            if self._send_force is not None:
                self._send_force(self.force_feedback)
        follower.step()
        t3 = time.perf_counter_ns()
        tick = self.last = _new_tick(
            Tick,
            (  # Tick(...) without its __new__: half the cost
                self.k,
                t,
                sample,
                p_r,
                p_f,
                out,
                self.safety.enabled_flags,
                closed,
                self.stale,
                self.rejected,
                self.force_feedback,
                (t3 - t0) * 1e-3,
                (t2 - t1) * 1e-3,
                yaw,
            ),
        )
        for listener in self.listeners:
            listener(tick)
        self.k += 1
        return tick

    def _send_opening(self, opening: float, rate: float) -> None:
        """Tell the safety layer the gripper's opening when it changed by more than
        OPENING_TOLERANCE (or its rate by OPENING_RATE_TOLERANCE): the fingers' spheres
        follow it."""
        sent, sent_rate = self._opening_sent
        if not (
            abs(opening - sent) <= OPENING_TOLERANCE
            and abs(rate - sent_rate) <= OPENING_RATE_TOLERANCE
        ):
            self.safety.set_opening(opening, rate)
            self._opening_sent = (opening, rate)

    def _reference(self, sample: LeaderSample) -> Vec3:
        """The reference of this tick: the sample's, or the held one (stale or rejected)."""
        self.stale, self.rejected = sample.stale, False
        if sample.stale:
            self.stale_ticks += 1
            return self.p_reference
        p_r = sample.position
        values = p_r.tolist() if isinstance(p_r, np.ndarray) else p_r  # floats: ~10x cheaper
        try:
            x, y, z = values
            finite = isfinite(x) and isfinite(y) and isfinite(z)
        except (TypeError, ValueError):  # not three numbers
            finite = False
        if not finite:
            self.rejected = True
            self.rejected_references += 1
            return self.p_reference
        self.p_reference = p_r
        return p_r

    def run(
        self,
        steps: int,
        progress: Callable[[int, int], None] | None = None,
        pace: Callable[[], object] | None = None,
        until: Callable[[], bool] | None = None,
    ) -> Trace:
        """Run `steps` ticks from the current state and return their trace.

        Args:
            steps: Ticks to run.
            progress: Called as progress(done, steps) after every tick.
            pace: Called before every tick, returning when it is due (e.g. `Pacer.wait`);
                None: as fast as possible.
            until: Called after every tick; True ends the run there (a real arm that
                stopped): the trace then holds the ticks run.
        """
        trace = Trace(self.safety.names, steps)
        self.listeners.insert(0, trace)
        try:
            with self.quiet_collector() as collector:
                for i in range(steps):
                    if pace is not None:
                        pace()
                    self.tick()
                    collector.between_ticks()
                    if progress is not None:
                        progress(i + 1, steps)
                    if until is not None and until():
                        break
        finally:
            self.listeners.remove(trace)
        return trace

    def quiet_collector(self) -> QuietCollector:
        """The garbage collector kept off this loop's ticks (`QuietCollector`), with a pass
        every `COLLECT_EVERY_S` of ticks."""
        return QuietCollector(round(COLLECT_EVERY_S / self.dt))
