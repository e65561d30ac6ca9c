"""`python -m sandbox bench`: performance benchmarks, median and p99.

Timings on a shared machine are noisy: compare figures measured in the same run (ratios),
not against constants. Nothing here is asserted by the tests.
"""

from __future__ import annotations

import contextlib
import functools
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sandbox.errors import SandboxError, SceneError
from sandbox.registry import METHODS
from sandbox.safety import (
    Boundary,
    FilterInput,
    FilterMethod,
    SafetyConfig,
    SafetyLayer,
    barrier_rows,
)
from sandbox.safety.layer import KERNEL_AVAILABLE, KernelChoice
from sandbox.safety.methods import Method
from sandbox.safety.physical import Limits, Obstacle
from sandbox.safety.qp import QPFailure, SafetyQP
from sandbox.scene import Scene, scene_from_dict

WORKSPACE_CENTER = np.array([0.45, 0.0, 0.3])
LEG_S = 0.5  # [s] duration of one leg of the benchmark operator


@dataclass(frozen=True)
class SafetyTrace:
    """A fixed, seeded reference and boundary layout for the safety benchmark.

    Attributes:
        boundaries: The boundaries, placed on or near the reference path.
        references: (k, 3) reference per tick [m].
        dt: Tick [s].
        times: (w,) times of the waypoints the references interpolate [s].
        waypoints: (w, 3) the waypoints [m].
    """

    boundaries: tuple[Boundary, ...]
    references: np.ndarray
    dt: float
    times: np.ndarray
    waypoints: np.ndarray
    yaws: np.ndarray | None = None  # (k,) the yaw reference per tick [rad]
    obstacles: tuple[Obstacle, ...] = ()  # with the Panda's hand: the balls' true shapes


def safety_trace(
    n_boundaries: int, *, steps: int = 5000, seed: int = 7, dt: float = 0.002
) -> SafetyTrace:
    """An operator who alternately reaches into a boundary and back out to free space.

    Boundaries of radius 3-6 cm lie in a 0.4 x 0.5 x 0.3 m workspace; the reference moves
    in legs of `LEG_S` from a random free point to the centre of a random boundary, stays
    there pushing for a leg, and goes back out to another free point: it dives through
    boundaries, and the filter is active in roughly half the ticks.
    """
    rng = np.random.default_rng(seed)
    half = np.array([0.2, 0.25, 0.15])
    centers = WORKSPACE_CENTER + rng.uniform(-half, half, size=(n_boundaries, 3))
    radii = rng.uniform(0.03, 0.06, size=n_boundaries)
    boundaries = tuple(
        Boundary(name=f"b{i}", center=c, radius=float(r))
        for i, (c, r) in enumerate(zip(centers, radii, strict=True))
    )

    def free_point() -> np.ndarray:
        while True:
            p = WORKSPACE_CENTER + rng.uniform(-half, half)
            if np.all(np.linalg.norm(centers - p, axis=1) > radii + 0.02):
                return p

    waypoints = [free_point()]
    while len(waypoints) * LEG_S < steps * dt + LEG_S:
        target = centers[rng.integers(n_boundaries)]
        waypoints += [target, target, free_point()]  # reach in, push for a leg, back out
    times = np.arange(len(waypoints)) * LEG_S
    t = np.arange(steps) * dt
    points = np.array(waypoints)
    references = np.stack([np.interp(t, times, points[:, j]) for j in range(3)], 1)
    return SafetyTrace(boundaries, references, dt, times, points)


def hand_trace(*, steps: int = 5000, seed: int = 7, dt: float = 0.002) -> SafetyTrace:
    """The ball task's four balls (`studies.exp2.LAYOUT`, r0 = 0.05 m) and an operator who
    alternately reaches into a ball's centre, pushes there for a leg and goes back out to a
    free point above the table, turning the hand to a new yaw every leg: the safety step
    with the Panda hand's physical barriers (its spheres against the four balls, the table,
    the workspace box and the reach sphere), the fingers open."""
    from sandbox.studies.exp2 import LAYOUT

    rng = np.random.default_rng(seed)
    centers = np.array([[b.x, b.y, b.radius] for b in LAYOUT])
    boundaries = tuple(
        Boundary(name=b.name, center=c, radius=0.05) for b, c in zip(LAYOUT, centers, strict=True)
    )
    obstacles = tuple(
        Obstacle(b.name, "sphere", c, b.radius) for b, c in zip(LAYOUT, centers, strict=True)
    )
    low, high = np.array([0.35, -0.25, 0.08]), np.array([0.65, 0.25, 0.3])
    waypoints, yaws = [rng.uniform(low, high)], [0.0]
    while len(waypoints) * LEG_S < steps * dt + LEG_S:
        target = centers[rng.integers(len(centers))]
        waypoints += [target, target, rng.uniform(low, high)]
        yaw = float(rng.uniform(-1.5, 1.5))
        yaws += [yaw, yaw, yaw]
    times = np.arange(len(waypoints)) * LEG_S
    t = np.arange(steps) * dt
    points = np.array(waypoints)
    references = np.stack([np.interp(t, times, points[:, j]) for j in range(3)], 1)
    return SafetyTrace(
        boundaries, references, dt, times, points, np.interp(t, times, yaws), obstacles
    )


def _stats(samples_s: list[float]) -> dict[str, float]:
    """Median, p99, p99.9 and the largest of samples [s], in us, and their count."""
    us = np.asarray(samples_s) * 1e6
    return {
        "median": float(np.median(us)),
        "p99": float(np.percentile(us, 99)),
        "p99.9": float(np.percentile(us, 99.9)),
        "max": float(us.max()),
        "n": len(us),
    }


def bench_safety(
    n_boundaries: int,
    *,
    steps: int = 100_000,
    python_steps: int = 10_000,
    method: str = "ia-acbf",
    kernels: tuple[KernelChoice, ...] | None = None,
    hand: bool = False,
) -> dict:
    """Time whole safety steps on each path of the tick, and OSQP alone on the same rows.

    Args:
        n_boundaries: Boundaries of `safety_trace`; with `hand`, ignored (the ball task's 4).
        hand: The ball task with the Panda hand's physical barriers (`hand_trace`); OSQP
            is not timed alone.
        steps: Ticks of the trace (the worst case needs many: 10^5 by default).
        python_steps: Ticks the Python kernel is timed on (the trace's first ones).
        kernels: The paths to time, `c` (the compiled kernel; OSQP is timed on its ticks)
            and `python` (the reference); None: both, or `python` alone when the kernel is
            not built.

    Returns:
        `step_us` (one `SafetyLayer.step`: nominal input, filter, intention modules,
        integration) on the path a SafetyLayer takes by default, named by `kernel`;
        `step_us_by_kernel` (each path's), `python_over_c` (the ratio of their medians, None
        without both), `osqp_us` (OSQP update + solve on the rows of the ticks where u_no
        was not safe), and the share of ticks where the filter changed u_no.
    """
    if kernels is None:
        available: tuple[KernelChoice, ...] = ("c", "python") if KERNEL_AVAILABLE else ("python",)
        kernels = available
    trace = hand_trace(steps=steps) if hand else safety_trace(n_boundaries, steps=steps)
    n_boundaries = len(trace.boundaries)
    config = SafetyConfig(method=method)
    osqp = None if hand else SafetyQP(n_boundaries, eps=config.qp_eps, fast_path=False)
    by_kernel, osqp_times, active = {}, [], 0
    for i, kernel in enumerate(kernels):  # the same trace on each path, OSQP on the first
        limit = python_steps if kernel == "python" else steps
        step_times, osqp_times_k, active_k = _time_steps(
            trace, config, kernel, osqp if i == 0 else None, limit
        )
        by_kernel[kernel] = _stats(step_times)
        if i == 0:
            osqp_times, active = osqp_times_k, active_k
    default = "c" if KERNEL_AVAILABLE and "c" in by_kernel else kernels[0]
    both = "c" in by_kernel and "python" in by_kernel
    return {
        "boundaries": f"{n_boundaries} + hand" if hand else n_boundaries,
        "ticks": steps,
        "filter_active_share": active / steps,
        "kernel": default,
        "step_us": by_kernel[default],
        "step_us_by_kernel": by_kernel,
        "python_over_c": (
            by_kernel["python"]["median"] / by_kernel["c"]["median"] if both else None
        ),
        "osqp_us": _stats(osqp_times) if osqp_times else None,
    }


def _time_steps(
    trace: SafetyTrace,
    config: SafetyConfig,
    kernel: KernelChoice,
    osqp: SafetyQP | None,
    limit: int,
) -> tuple[list[float], list[float], int]:
    """Step times [s] over the trace's first `limit` ticks; with `osqp`: also OSQP's on the
    active ticks' rows."""
    n_boundaries = len(trace.boundaries)
    collision, limits = None, None
    if trace.obstacles:  # the Panda's hand among the balls, on the table, in its workspace
        from sandbox.follower.hand import collision_model
        from sandbox.follower.robots import PANDA_REACH, PANDA_WORKSPACE

        low, high = PANDA_WORKSPACE
        collision = collision_model()
        limits = Limits(0.0, low, high, PANDA_REACH[0], PANDA_REACH[1])
    layer = SafetyLayer(
        config,
        trace.boundaries,
        trace.references[0],
        dt=trace.dt,
        kernel=kernel,
        collision=collision,
        obstacles=trace.obstacles,
        limits=limits,
    )
    if collision is not None:
        layer.set_opening(0.04)
    yaws = trace.yaws if trace.yaws is not None else np.full(len(trace.references), None)
    step_times, osqp_times, active = [], [], 0
    clock = time.perf_counter
    zeros = [(0.0, 0.0, 0.0)] * n_boundaries
    for p_ref, yaw in zip(trace.references[:limit], yaws[:limit].tolist(), strict=False):
        if osqp is not None:
            p, v = layer.position.tolist(), layer.velocity.tolist()
            radii = layer.radii.tolist()
            centers = layer.centers.tolist()
        t0 = clock()
        out = layer.step(p_ref, None, yaw)
        step_times.append(clock() - t0)
        if out.solve_path == "free":
            continue
        active += 1
        if osqp is None:
            continue
        rows = barrier_rows(
            p,
            v,
            centers,
            zeros,
            zeros,
            radii,
            mass=config.model_mass,
            alpha1=config.alpha1,
            alpha2=config.alpha2,
            dt=trace.dt,
        )
        u_no = out.u_nominal.tolist()
        t0 = clock()
        with contextlib.suppress(QPFailure):
            osqp.solve(u_no, rows.A, rows.b)
        osqp_times.append(clock() - t0)
    return step_times, osqp_times, active


class _Passthrough:
    """A Python method that hands u_no through: what the Python-method path itself costs."""

    def filter(self, x: FilterInput) -> np.ndarray:
        return x.nominal


class _Damper:
    """A small numpy method: the nominal input's pull toward every boundary within 5 cm of
    the proxy scaled down by its distance (the example plugin's idea, without its rows)."""

    def filter(self, x: FilterInput) -> np.ndarray:
        offset = x.position - x.centers  # (n, 3)
        distance = np.linalg.norm(offset, axis=1)
        normal = offset / distance[:, None]
        h = distance - x.radii
        u = x.nominal.copy()
        for n_i, h_i in zip(normal, h, strict=True):
            toward = float(u @ n_i)
            if toward < 0.0 and h_i < 0.05:
                u -= (1.0 - max(h_i, 0.0) / 0.05) * toward * n_i
        return u


#: The Python methods `bench safety` times, registered under these names for the run.
PYTHON_METHODS = {"bench-passthrough": _Passthrough, "bench-damper": _Damper}


def _make(cls: type, options: Mapping[str, Any]) -> FilterMethod:
    return cls()


def bench_python_method(n_boundaries: int = 4, *, steps: int = 20_000) -> list[dict]:
    """Time whole safety steps of Python methods (`docs/plugins.md`) against the C kernel's
    `none`, the same step without a filter, on the same trace.

    Returns:
        One row per method: `method`, `step_us` (its whole safety step), `over_none_us` (the
        medians' difference: what the Python path adds to a tick).
    """
    for name, cls in PYTHON_METHODS.items():
        if name not in METHODS:
            METHODS.register(Method(name, cls.__doc__ or "", make=functools.partial(_make, cls)))
    trace = safety_trace(n_boundaries, steps=steps)
    rows = []
    baseline = _stats(_time_steps(trace, SafetyConfig(method="none"), "auto", None, steps)[0])
    for name in ("none", *PYTHON_METHODS):
        config = SafetyConfig(method=name)
        step = (
            baseline
            if name == "none"
            else _stats(_time_steps(trace, config, "auto", None, steps)[0])
        )
        rows.append(
            {
                "method": name,
                "boundaries": n_boundaries,
                "step_us": step,
                "over_none_us": step["median"] - baseline["median"],
            }
        )
    return rows


def run_safety_benchmarks(counts: tuple[int, ...] = (1, 4, 16, 64)) -> list[dict]:
    """`bench_safety` for each boundary count, and the ball task with the hand's physical
    barriers after the 4-boundary row."""
    rows = [bench_safety(n) for n in counts]
    at = counts.index(4) + 1 if 4 in counts else len(rows)
    return [*rows[:at], bench_safety(4, hand=True), *rows[at:]]


def format_python_methods(rows: list[dict]) -> str:
    lines = [
        f"Python methods: whole safety step at 500 Hz, {rows[0]['boundaries']} boundaries [us]",
        f"{'method':>18} {'median':>8} {'p99':>8} {'p99.9':>8} {'max':>8} {'over none':>10}",
    ]
    for r in rows:
        s = r["step_us"]
        lines.append(
            f"{r['method']:>18} {s['median']:>8.1f} {s['p99']:>8.1f} {s['p99.9']:>8.1f} "
            f"{s['max']:>8.1f} {r['over_none_us']:>10.1f}"
        )
    return "\n".join(lines)


def format_safety(results: list[dict]) -> str:
    lines = [
        "safety step (nominal input, filter, intention, integration) and OSQP alone [us]",
        f"{'boundaries':>10} {'active':>7} {'kernel':>7} {'ticks':>7} {'median':>8} "
        f"{'p99':>8} {'p99.9':>8} {'max':>8} {'osqp median':>12} {'osqp p99':>9}",
    ]
    for r in results:
        o = r["osqp_us"] or {"median": math.nan, "p99": math.nan}
        for kernel, step in r["step_us_by_kernel"].items():
            lines.append(
                f"{r['boundaries']:>10} {r['filter_active_share']:>7.0%} {kernel:>7} "
                f"{step['n']:>7} {step['median']:>8.1f} {step['p99']:>8.1f} "
                f"{step['p99.9']:>8.1f} {step['max']:>8.1f} {o['median']:>12.1f} {o['p99']:>9.1f}"
            )
    ratios = [
        f"{r['boundaries']}: {r['python_over_c']:.1f}x"
        for r in results
        if r["python_over_c"] is not None
    ]  # "4 + hand": the ball task's 4 balls, the hand's spheres, the table and the workspace
    if ratios:
        lines.append(f"kernel: step median python / c  {', '.join(ratios)}")
    else:
        lines.append("kernel: the C kernel is not built; python only")
    lines.append("(paper: 4.54 us per safety step on a 4.7 GHz desktop)")
    return "\n".join(lines)


def bench_scene(trace: SafetyTrace) -> Scene:
    """The Panda among the trace's boundaries (keep-out zones: no bodies, so PyBullet costs
    what it costs in free space), driven along the trace's waypoints by a scripted leader."""
    data = {
        "version": 1,
        "name": "bench-tick",
        "robot": "panda",
        "rate_hz": 1.0 / trace.dt,
        "duration_s": len(trace.references) * trace.dt,
        "leader": {  # a script renders no force: no haptic feedback computed
            "kind": "scripted",
            "feedback_scale": 0.0,
            "waypoints": [
                {"t": float(t), "p": p.tolist()}
                for t, p in zip(trace.times, trace.waypoints, strict=True)
            ],
        },
        "objects": [
            {
                "name": b.name,
                "shape": "zone",
                "position": b.center.tolist(),
                "role": "obstacle",
                "boundary_radius": b.radius,
            }
            for b in trace.boundaries
        ],
    }
    return scene_from_dict(data, "bench tick")


def _reachable_trace(steps: int) -> tuple[SafetyTrace, Scene]:
    """A 4-boundary trace (and its bench scene) whose waypoints the Panda reaches: the
    first seed from 7 on that gives one (a long trace may draw a point out of reach)."""
    from sandbox.run.session import check_scene

    for seed in range(7, 57):
        trace = safety_trace(4, steps=steps, seed=seed)
        scene = bench_scene(trace)
        try:
            check_scene(scene)
        except SceneError:
            continue
        return trace, scene
    raise SandboxError(f"bench tick: no seed in 7..56 gives a reachable trace of {steps} ticks")


def bench_tick(*, steps: int = 100_000, block: int = 1000) -> dict:
    """Time one full Panda tick with 4 boundaries against the PyBullet floor, interleaved.

    A full tick is what a run's tick is (`Session.loop.tick`, without the trace and the
    judges): leader sample, safety step, inverse kinematics, joint PD torque, the physics
    step and the object handling. The floor is what PyBullet alone costs for the same
    physics: after each block of `block` ticks, the world goes back to the block's start and
    the block's torques are replayed, per physics step one joint-state read, one torque
    write and one `stepSimulation` (the same states, contacts and joint limits the ticks
    met); then the world is put back where the ticks left it, so the ticks run on as one
    uninterrupted run. The blocks alternate, so both see the same load; the first tick after
    a switch is slower (its caches are cold), which at 1000 ticks a block stays under the
    p99.9.
    """
    from sandbox.follower.panda import ARM_JOINTS, JOINTS, PandaFollower
    from sandbox.follower.robots import PANDA_SUBSTEPS
    from sandbox.run.session import Session
    from sandbox.sim.bullet import pybullet

    if PANDA_SUBSTEPS != 1:  # the replay reads one applied torque per tick
        raise SandboxError("bench tick replays one physics step per tick")
    trace, scene = _reachable_trace(steps)
    with Session.from_scene(scene, judge=False) as session:
        loop, arm, world = session.loop, session.follower, session.world
        assert isinstance(arm, PandaFollower) and world is not None
        body, cid = arm.body_id, world.client_id
        full: list[float] = []
        floor: list[float] = []
        clock = time.perf_counter
        with loop.quiet_collector() as collector:  # as in a run: passes between ticks
            while len(full) < steps:
                start = pybullet.saveState(physicsClientId=cid)
                torques = []
                for _ in range(min(block, steps - len(full))):
                    t0 = clock()
                    loop.tick()
                    full.append(clock() - t0)
                    torques.append(arm.joint_torques)
                    collector.between_ticks()
                end = pybullet.saveState(physicsClientId=cid)
                pybullet.restoreState(stateId=start, physicsClientId=cid)
                for tau in torques:
                    t0 = clock()
                    pybullet.getJointStates(body, JOINTS, physicsClientId=cid)
                    pybullet.setJointMotorControlArray(
                        body, ARM_JOINTS, pybullet.TORQUE_CONTROL, forces=tau, physicsClientId=cid
                    )
                    pybullet.stepSimulation(physicsClientId=cid)
                    floor.append(clock() - t0)
                pybullet.restoreState(stateId=end, physicsClientId=cid)
                for state in (start, end):
                    pybullet.removeState(state, physicsClientId=cid)
    full_stats, floor_stats = _stats(full), _stats(floor)
    return {
        "boundaries": 4,
        "physics_steps": PANDA_SUBSTEPS,
        "tick_us": full_stats,
        "pybullet_floor_us": floor_stats,
        "ratio_median": full_stats["median"] / floor_stats["median"],
        "realtime_factor": trace.dt / (full_stats["median"] * 1e-6),
    }


def format_tick(result: dict) -> str:
    t, f = result["tick_us"], result["pybullet_floor_us"]
    return "\n".join(
        [
            f"full Panda tick (leader, safety with 4 boundaries, IK, torque, {result['physics_steps']}"
            " physics step per tick) [us]",
            f"  tick            median {t['median']:7.1f}   p99 {t['p99']:7.1f}   p99.9 "
            f"{t['p99.9']:7.1f}   max {t['max']:8.1f}   ({t['n']} ticks)",
            f"  PyBullet floor  median {f['median']:7.1f}   p99 {f['p99']:7.1f}   p99.9 "
            f"{f['p99.9']:7.1f}   max {f['max']:8.1f}",
            f"  tick p99 / median {t['p99'] / t['median']:.2f}",
            f"  ratio tick / floor (medians) {result['ratio_median']:.2f}; "
            f"{result['realtime_factor']:.1f}x real time at 500 Hz",
        ]
    )


def bench_serve(
    *,
    seconds: float = 30.0,
    port: int = 0,
    browser: bool = False,
    pin: bool = True,
    realtime: bool = True,
    foxglove: bool = False,
    record: bool = False,
) -> dict:
    """The loop's timing with the viser server running and one websocket client watching.

    The client is a `ViewerProbe` (viser's own protocol, like a browser tab); it drags the
    gizmo round a 5 cm circle at 30 Hz so the robot, and so the page, keep moving. With
    `browser`, a headless Chromium page (`sandbox.ui.chromium`, software rendering) shows the
    page as well, kept off the loop's core when `pin`. `pin`: the loop keeps a core
    (`SandboxApp(pin_loop=...)`); `realtime`: it asks for a real-time priority (as root it
    gets one; False measures what a user without the privilege gets). `foxglove`: `serve
    --foxglove` with a Foxglove client (`FoxgloveProbe`) subscribed to every topic;
    `record`: `serve --record` to a temporary file.

    Returns:
        The share of ticks on time (started within one period of their deadline), the tick
        p99 (median and worst of the per-second p99s; a tick's time includes the loop's
        listeners: the recorder, the Foxglove stream), and the rate at which the client
        received tool-point updates; with `foxglove`, the rate of each topic's messages the
        Foxglove client received.
    """
    import socket
    import tempfile
    import threading
    from pathlib import Path

    from sandbox.paths import DEFAULT_SCENE, SCENES_DIR
    from sandbox.ui.app import SandboxApp
    from sandbox.ui.probe import FoxgloveProbe, ViewerProbe

    def free_port() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    if port == 0:
        port = free_port()
    folder = tempfile.TemporaryDirectory() if record else None
    app = SandboxApp(
        DEFAULT_SCENE,
        SCENES_DIR,
        host="127.0.0.1",
        port=port,
        pin_loop=pin,
        realtime=realtime,
        record=str(Path(folder.name) / "bench.mcap") if folder is not None else None,
        foxglove=free_port() if foxglove else None,
    )
    viewer = threading.Thread(target=app.serve_forever, name="viewer", daemon=True)
    viewer.start()
    probe = page = counter = None
    topic_rates: dict[str, float] = {}
    try:
        if app.foxglove_port is not None:
            counter = FoxgloveProbe(f"ws://127.0.0.1:{app.foxglove_port}", subscribe_all=True)
        while app.last_snapshot is None:  # the loop process is up and publishing
            time.sleep(0.1)
        if browser:
            from sandbox.ui.chromium import Browser

            page = Browser(cpus=app.cpus[1] if app.cpus is not None else None)
            page.goto(f"http://127.0.0.1:{port}")
            page.wait_for("document.querySelectorAll('canvas').length > 0")
        probe = ViewerProbe(f"ws://127.0.0.1:{port}")
        if page is not None:  # the page connected first and drives: the probe takes over
            from sandbox.ui.tabs import DRIVING, WATCHING

            deadline = time.monotonic() + 30.0
            while not any(t in (DRIVING, WATCHING) for t in probe.texts()):
                if time.monotonic() > deadline:
                    raise SandboxError("bench serve: the probe never learnt its tab's role")
                time.sleep(0.05)
            if WATCHING in probe.texts():
                probe.set_gui("take control", True)
        start = app.last_snapshot.status
        center = np.array([0.45, 0.0, 0.25])
        p99s, t0 = [], time.monotonic()
        n_updates0 = 0
        while (elapsed := time.monotonic() - t0) < seconds:
            angle = 2.0 * math.pi * elapsed / 4.0
            probe.drag_gizmo(tuple(center + 0.05 * np.array([math.cos(angle), math.sin(angle), 0])))
            time.sleep(1.0 / 30.0)
            if int(elapsed * 2) != int((elapsed - 1 / 30) * 2):  # twice a second
                p99s.append(app.last_snapshot.status["tick_p99_us"])
            if elapsed < 1.0:
                n_updates0 = probe.updates["/tool"]
                counts0 = counter.counts() if counter is not None else {}
        end = app.last_snapshot.status
        ticks = end["ticks"] - start["ticks"]
        late = end["late_ticks"] - start["late_ticks"]
        rate = (probe.updates["/tool"] - n_updates0) / (seconds - 1.0)
        if counter is not None:
            topic_rates = {
                topic: (n - counts0.get(topic, 0)) / (seconds - 1.0)
                for topic, n in counter.counts().items()
            }
    finally:
        if counter is not None:
            counter.close()
        if probe is not None:
            probe.close()
        if page is not None:
            page.close()
        app.close()
        if folder is not None:
            folder.cleanup()
    return {
        "seconds": seconds,
        "browser": browser,
        "pinned": app.cpus is not None,
        "realtime": realtime,
        "ticks": int(ticks),
        "on_time_share": 1.0 - late / max(ticks, 1),
        "tick_p99_us": {"median": float(np.median(p99s)), "max": float(np.max(p99s))},
        "tick_median_us": end["tick_us"],
        "viewer_updates_hz": rate,
        "record": record,
        "foxglove": foxglove,
        "foxglove_hz": topic_rates,
    }


def format_serve(result: dict) -> str:
    p99 = result["tick_p99_us"]
    return "\n".join(
        [
            f"serve: {result['seconds']:.0f} s with the viser server and one websocket client"
            + (", a Chromium page attached" if result["browser"] else "")
            + ("; the loop on a core of its own" if result["pinned"] else "; no pinning")
            + ("" if result["realtime"] else "; no real-time priority")
            + ("; recording" if result.get("record") else "")
            + (
                "; --foxglove, one Foxglove client on every topic" if result.get("foxglove") else ""
            ),
            f"  ticks on time {result['on_time_share']:.2%} of {result['ticks']} (target 99.9%)",
            f"  tick median {result['tick_median_us']:.0f} us; p99 per second: median "
            f"{p99['median']:.0f} us, worst {p99['max']:.0f} us",
            f"  viewer updates {result['viewer_updates_hz']:.1f} Hz (target 25 Hz)",
            *(
                ["  Foxglove messages " + ", ".join(f"{t} {hz:.0f} Hz" for t, hz in rates.items())]
                if (rates := result.get("foxglove_hz"))
                else []
            ),
        ]
    )


def bench_sweep(*, runs: int = 24, workers: tuple[int, ...] = (1, 2)) -> dict:
    """Sweep throughput and per-run overhead, on Simulation 3's scene (jittered boxes).

    Each backend and worker count runs the same sweep of `runs` runs. Throughput is runs
    over the sweep's whole wall time (start-up included: spawning the workers, a local Ray
    instance with that many CPUs). The overhead of a run is measured in its worker: its
    wall time beyond its own ticks (`wall_time_s` of its metrics), i.e. reading the scene,
    building the session, judging; passing the task and the row costs the parent the rest.

    Returns:
        Per backend: entries with `workers`, `seconds`, `runs_per_s`, `run_ticks_s` (the
        median run's ticks), `overhead_s` (median, in the worker) and `overhead_share`; the
        Ray entry is None when Ray is not installed.
    """
    import tempfile
    from pathlib import Path

    from sandbox.paths import SCENES_DIR
    from sandbox.sweep import sweep

    def line(tmp: Path, backend: str, w: int) -> dict:
        spec = tmp / f"bench-{backend}-{w}.yaml"
        spec.write_text(
            f"version: 1\nname: {spec.stem}\nscene: {SCENES_DIR / 'sim3_separated.yaml'}\n"
            f"runs: {runs}\nseed: 1\nrandom:\n  objects.o1.position: {{jitter: [0.002, 0.002, 0.0]}}\n"
        )
        t0 = time.perf_counter()
        rows = sweep(spec, backend=backend, workers=w, out_dir=tmp / "out").rows
        seconds = time.perf_counter() - t0
        ticks = float(np.median([float(r["wall_time_s"]) for r in rows]))
        overhead = float(np.median([float(r["task_s"]) - float(r["wall_time_s"]) for r in rows]))
        return {
            "workers": w,
            "seconds": seconds,
            "runs_per_s": runs / seconds,
            "run_ticks_s": ticks,
            "overhead_s": overhead,
            "overhead_share": overhead / ticks,
        }

    out: dict = {"scene": "sim3_separated.yaml", "runs": runs}
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        out["local"] = [line(tmp, "local", w) for w in workers]
        try:
            import ray  # noqa: F401
        except ImportError:
            out["ray"] = None
        else:
            out["ray"] = [line(tmp, "ray", w) for w in workers]
    for backend in ("local", "ray"):
        entries = {e["workers"]: e for e in out[backend] or ()}
        if 1 in entries and 2 in entries:
            out[f"{backend}_speedup_2_over_1"] = entries[2]["runs_per_s"] / entries[1]["runs_per_s"]
    return out


def format_sweep(result: dict) -> str:
    lines = [
        f"sweep: {result['scene']} (jittered), {result['runs']} runs per line; throughput"
        " over the whole sweep, start-up included; overhead measured in the worker"
    ]
    for backend in ("local", "ray"):
        entries = result.get(backend)
        if entries is None:
            lines.append(f'  {backend:5}  not installed (pip install -e ".[cluster]")')
            continue
        for e in entries:
            lines.append(
                f"  {backend:5} {e['workers']} worker{'s' if e['workers'] > 1 else ' '}  "
                f"{e['runs_per_s']:5.2f} runs/s ({e['seconds']:5.1f} s); a run: "
                f"{e['run_ticks_s'] * 1e3:4.0f} ms of ticks + {e['overhead_s'] * 1e3:3.0f} ms "
                f"({e['overhead_share']:.1%})"
            )
        if f"{backend}_speedup_2_over_1" in result:
            lines.append(
                f"  {backend:5} 2 workers / 1: {result[f'{backend}_speedup_2_over_1']:.2f}x"
                " (target 1.8x)"
            )
    return "\n".join(lines)
