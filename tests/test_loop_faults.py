"""The loop under leader faults: stale samples hold, non-finite references are rejected and
counted; the feedback force; pacing to the wall clock."""

from __future__ import annotations

import gc
import math
import time
import weakref

import numpy as np
import pytest

from sandbox.errors import ConfigError
from sandbox.leader.base import LeaderSample
from sandbox.leader.feedback import feedback_force
from sandbox.pacing import Pacer
from sandbox.run.loop import ControlLoop
from sandbox.run.metrics import compute_metrics
from sandbox.run.session import Session
from sandbox.safety import Boundary
from sandbox.scene import scene_from_dict

DT = 0.002


class FaultyLeader:
    """Moves along +x at 0.1 m/s; gives NaN, inf, a wrong shape or things that are not
    numbers at some ticks and is stale (while still reporting a moving position) between
    0.4 s and 0.8 s."""

    BAD_ARRAYS = {100: [math.nan, 0.0, 0.0], 101: [0.0, math.inf, 0.0], 150: [0.1, 0.0]}
    BAD_TUPLES = {
        120: ("0.1", 0.0, 0.0),
        130: (0.0, None, 0.0),
        140: (0.0, 0.0, 0.0, 0.0),
        141: (0.0, 1j, 0.0),
    }

    def sample(self, t: float) -> LeaderSample:
        k = round(t / DT)
        if k in self.BAD_TUPLES:
            return LeaderSample(position=self.BAD_TUPLES[k], t=t)  # type: ignore[arg-type]
        position = np.array(self.BAD_ARRAYS.get(k, [0.1 * t, 0.0, 0.0]), dtype=float)
        return LeaderSample(position=position, gripper_closed=t > 0.5, stale=0.4 <= t < 0.8, t=t)


def loop_of(leader, boundaries: tuple[Boundary, ...] = (), **leader_keys) -> ControlLoop:
    """The loop of a point2d scene with `boundaries` around small balls (CBF), driven by
    `leader` instead of the scene's."""
    objects = [
        {
            "name": b.name,
            "shape": "sphere",
            "radius": 0.01,
            "position": b.center.tolist(),
            "boundary_radius": b.radius,
        }
        for b in boundaries
    ]
    scene = scene_from_dict(
        {
            "version": 1,
            "name": "faults",
            "robot": "point2d",
            "safety": {"method": "cbf"},
            "leader": {
                "kind": "scripted",
                "waypoints": [{"t": 0.0, "p": [0.0, 0.0, 0.0]}],
                **leader_keys,
            },
            "objects": objects,
        },
        "inline",
    )
    session = Session.from_scene(scene, leader=lambda start: leader)
    return session.loop


def test_bad_references_are_rejected_and_counted_and_stale_ones_held():
    loop = loop_of(FaultyLeader())
    trace = loop.run(600)
    a = trace.arrays()
    assert loop.rejected_references == 7
    assert np.flatnonzero(a["rejected"]).tolist() == [100, 101, 120, 130, 140, 141, 150]
    assert np.all(np.isfinite(a["p_proxy"])) and a["qp_ok"].all()
    np.testing.assert_array_equal(a["p_reference"][100], a["p_reference"][99])  # held
    np.testing.assert_array_equal(a["p_reference"][150], a["p_reference"][149])
    stale = np.flatnonzero(a["stale"])
    assert (stale[0], stale[-1], loop.stale_ticks) == (200, 399, 200)
    held = a["p_reference"][200:400]
    assert np.all(held == a["p_reference"][199])
    assert not a["gripper_closed"][200:400].any()  # the gripper command is held too
    assert a["gripper_closed"][400:].all()
    assert np.linalg.norm(a["v_proxy"][399]) < 0.002  # came to rest on the held reference
    assert np.linalg.norm(a["p_proxy"][399] - held[0]) < 0.001
    scene = scene_from_dict(
        {"version": 1, "name": "f", "robot": "point2d", "leader": {"kind": "gizmo"}}, "inline"
    )
    metrics = compute_metrics(
        scene, trace, clearance={}, contact={}, wall_time_s=0.0, leader_faults={"bad_checksum": 2}
    )
    assert metrics["leader"] == {
        "kind": "gizmo",
        "stale_ticks": 200,
        "stale_episodes": 1,
        "rejected_references": 7,
        "bad_checksum": 2,
    }


class ForceSink:
    """A still leader inside a boundary that takes the forces it is given."""

    def __init__(self) -> None:
        self.forces: list[tuple[float, float, float]] = []

    def sample(self, t: float) -> LeaderSample:
        return LeaderSample(position=np.array([0.1, 0.0, 0.0]), t=t)

    def send_force(self, force) -> None:
        self.forces.append(force)


def test_the_feedback_force_is_sent_once_per_tick_and_pushes_out_of_the_boundary():
    sink = ForceSink()
    wall = Boundary(name="b", center=np.array([0.1, 0.0, 0.0]), radius=0.05)
    loop = loop_of(sink, (wall,), feedback_scale=0.5, feedback_limit=3.0)
    trace = loop.run(500)
    assert len(sink.forces) == 500
    np.testing.assert_array_equal(trace.f_feedback, sink.forces)
    fx = np.array(sink.forces)[:, 0]
    assert fx.min() == pytest.approx(-3.0)  # saturated while the filter holds the proxy back
    assert np.all(fx <= 1e-12)  # always back toward the operator, never into the boundary


def test_feedback_force_definition():
    assert feedback_force([1.0, 2.0, 0.0], [1.0, 2.0, 0.0], scale=1.0, limit=5.0) == (0, 0, 0)
    assert feedback_force([4.0, 0.0, 0.0], [1.0, 0.0, 0.0], scale=0.5, limit=5.0) == (-1.5, 0, 0)
    fx, fy, fz = feedback_force([0.0, 0.0, 0.0], [30.0, 40.0, 0.0], scale=1.0, limit=5.0)
    assert (fx, fy, fz) == pytest.approx((3.0, 4.0, 0.0))  # norm-saturated, direction kept
    assert feedback_force([math.nan, 0, 0], [0, 0, 0], scale=1.0, limit=5.0) == (0, 0, 0)


def test_a_pacer_needs_a_positive_period():
    for period in (0.0, -0.002, math.nan):
        with pytest.raises(ConfigError) as info:
            Pacer(period)
        assert str(info.value) == f"Pacer: period must be > 0 [s], got {period}"


def test_pacer_keeps_the_period_and_counts_a_stall():
    """Judged on the schedule, not on how long the waits took: ticks never start before
    their deadline, the deadlines keep the period through a short stall (the late ticks
    catch up and are counted), and a long stall restarts the schedule."""
    period = 0.002
    pacer = Pacer(period)
    pacer.wait()
    due, starts = [], []
    for k in range(1, 121):
        if k == 100:
            time.sleep(0.02)  # a 20 ms stall: ten ticks late, caught up
        due.append(pacer.deadline)
        starts.append(pacer.wait())
    assert all(start >= deadline for start, deadline in zip(starts, due, strict=True))
    np.testing.assert_allclose(np.diff(due), period, rtol=0, atol=1e-9)  # one schedule
    assert pacer.late_ticks >= 1
    time.sleep(0.3)  # a long stall: the schedule restarts instead of bursting
    start = pacer.wait()
    assert pacer.deadline == pytest.approx(start + period, abs=1e-9)
    assert pacer.late_ticks >= 2


class CycleMaker:
    """A listener that leaves cyclic garbage behind on every tick, enough to trigger the
    collector's automatic passes inside it, and notes every pass that starts meanwhile."""

    def __init__(self) -> None:
        self.inside = False
        self.passes_inside = 0
        self.passes_between = 0
        self.last_cycle = None

    def __call__(self, tick) -> None:
        self.inside = True
        for _ in range(1000):
            a: list = []
            a.append(a)
        self.last_cycle = weakref.ref(CycleNode())
        self.inside = False

    def on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            if self.inside:
                self.passes_inside += 1
            else:
                self.passes_between += 1


class CycleNode:
    def __init__(self) -> None:
        self.me = self


def test_collector_passes_run_between_ticks_only_and_free_the_cycles():
    loop = loop_of(FaultyLeader())
    maker = CycleMaker()
    loop.listeners.append(maker)
    was_enabled = gc.isenabled()
    gc.callbacks.append(maker.on_gc)
    try:
        loop.run(1200)  # 2.4 s of ticks: a pass every 500 ticks
    finally:
        gc.callbacks.remove(maker.on_gc)
    assert maker.passes_inside == 0
    assert maker.passes_between >= 2  # one a second; automatic ones may follow the run
    assert gc.isenabled() == was_enabled and gc.get_freeze_count() == 0
    gc.collect()
    assert maker.last_cycle is not None and maker.last_cycle() is None


def test_collector_automatic_passes_would_fall_inside_the_ticks():
    # The same listener with the collector left as Python has it: passes start inside it.
    loop = loop_of(FaultyLeader())
    maker = CycleMaker()
    gc.callbacks.append(maker.on_gc)
    try:
        for _ in range(50):
            maker(loop.tick())
    finally:
        gc.callbacks.remove(maker.on_gc)
    assert not gc.isenabled() or maker.passes_inside > 0
