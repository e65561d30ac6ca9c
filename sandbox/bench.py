"""`python -m sandbox bench`: performance benchmarks, median and p99.

Timings on a shared machine are noisy: compare figures measured in the same run (ratios),
not against constants. Nothing here is asserted by the tests.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass

import numpy as np

from sandbox.safety import Boundary, SafetyConfig, SafetyLayer, barrier_rows
from sandbox.safety.qp import QPFailure, SafetyQP

WORKSPACE_CENTER = np.array([0.45, 0.0, 0.3])
LEG_S = 0.5  # [s] duration of one leg of the benchmark operator


@dataclass(frozen=True)
class SafetyTrace:
    """A fixed, seeded reference and boundary layout for the safety benchmark.

    Attributes:
        boundaries: The boundaries, placed on or near the reference path.
        references: (k, 3) reference per tick [m].
        dt: Tick [s].
    """

    boundaries: tuple[Boundary, ...]
    references: np.ndarray
    dt: float


def safety_trace(n_boundaries: int, *, steps: int = 5000, seed: int = 7, dt: float = 0.002
                 ) -> SafetyTrace:  # fmt: skip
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
    boundaries = tuple(Boundary(name=f"b{i}", center=c, radius=float(r))
                       for i, (c, r) in enumerate(zip(centers, radii, strict=True)))  # fmt: skip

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
    references = np.stack([np.interp(t, times, np.array(waypoints)[:, j]) for j in range(3)], 1)
    return SafetyTrace(boundaries, references, dt)


def _stats(samples_s: list[float]) -> dict[str, float]:
    us = np.asarray(samples_s) * 1e6
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "n": len(us)}


def bench_safety(n_boundaries: int, *, steps: int = 5000, method: str = "ia-acbf") -> dict:
    """Time whole safety steps, and OSQP alone on the same rows.

    Returns:
        `step_us` (one `SafetyLayer.step`: nominal input, filter, intention modules,
        integration), `osqp_us` (OSQP update + solve on the rows of the ticks where u_no
        was not safe), and the share of ticks where the filter changed u_no.
    """
    trace = safety_trace(n_boundaries, steps=steps)
    config = SafetyConfig(method=method)
    layer = SafetyLayer(config, trace.boundaries, trace.references[0], dt=trace.dt)
    osqp = SafetyQP(n_boundaries, eps=config.qp_eps, fast_path=False)
    step_times, osqp_times, active = [], [], 0
    clock = time.perf_counter
    for p_ref in trace.references:
        p, v = layer.position.tolist(), layer.velocity.tolist()
        radii = layer.radii.tolist()
        centers = layer.centers.tolist()
        zeros = [(0.0, 0.0, 0.0)] * n_boundaries
        t0 = clock()
        out = layer.step(p_ref)
        step_times.append(clock() - t0)
        if out.solve_path == "free":
            continue
        active += 1
        rows = barrier_rows(p, v, centers, zeros, zeros, radii, mass=config.proxy_mass,
                            alpha1=config.alpha1, alpha2=config.alpha2, dt=trace.dt)  # fmt: skip
        u_no = out.u_nominal.tolist()
        t0 = clock()
        with contextlib.suppress(QPFailure):
            osqp.solve(u_no, rows.A, rows.b)
        osqp_times.append(clock() - t0)
    return {
        "boundaries": n_boundaries,
        "ticks": steps,
        "filter_active_share": active / steps,
        "step_us": _stats(step_times),
        "osqp_us": _stats(osqp_times) if osqp_times else None,
    }


def run_safety_benchmarks(counts: tuple[int, ...] = (1, 4, 16)) -> list[dict]:
    return [bench_safety(n) for n in counts]


def format_safety(results: list[dict]) -> str:
    lines = [
        "safety step (nominal input, filter, intention, integration) and OSQP alone [us]",
        f"{'boundaries':>10} {'active':>7} {'step median':>12} {'step p99':>9} "
        f"{'osqp median':>12} {'osqp p99':>9} {'osqp/step':>10}",
    ]
    for r in results:
        o = r["osqp_us"] or {"median": math.nan, "p99": math.nan}
        lines.append(
            f"{r['boundaries']:>10} {r['filter_active_share']:>7.0%} "
            f"{r['step_us']['median']:>12.1f} {r['step_us']['p99']:>9.1f} "
            f"{o['median']:>12.1f} {o['p99']:>9.1f} {o['median'] / r['step_us']['median']:>10.2f}"
        )
    lines.append("(paper: 4.54 us per safety step on a 4.7 GHz desktop)")
    return "\n".join(lines)


def bench_tick(*, steps: int = 3000, block: int = 100) -> dict:
    """Time one full Panda tick with 4 boundaries against the PyBullet floor, interleaved.

    A full tick is leader sample, safety step, inverse kinematics, joint PD torques and two
    physics substeps (`ControlLoop.tick` without recording). The floor is what PyBullet
    alone costs per tick: per substep one joint-state read, one torque write and one
    `stepSimulation`. Blocks of `block` ticks of each alternate, so both see the same load.
    """
    from sandbox._pybullet import pybullet
    from sandbox.follower.panda import ARM_JOINTS, JOINTS, PandaFollower
    from sandbox.leader.scripted import ScriptedLeader
    from sandbox.loop import ControlLoop
    from sandbox.runner import PANDA_SUBSTEPS
    from sandbox.world import World

    trace = safety_trace(4, steps=steps)
    world = World((), dt_physics=trace.dt / PANDA_SUBSTEPS)
    try:
        follower = PandaFollower(world, rate_hz=1.0 / trace.dt, substeps=PANDA_SUBSTEPS)
        follower.reset(trace.references[0])
        times = np.arange(steps) * trace.dt
        leader = ScriptedLeader(times, trace.references)
        layer = SafetyLayer(SafetyConfig(), trace.boundaries, trace.references[0], dt=trace.dt)
        loop = ControlLoop(safety=layer, follower=follower, leader=leader, dt=trace.dt)
        body, cid = follower.body_id, world.client_id
        hold = [0.0] * len(ARM_JOINTS)
        full, floor = [], []
        clock = time.perf_counter
        while len(full) < steps:
            for _ in range(min(block, steps - len(full))):
                t0 = clock()
                loop.tick()
                full.append(clock() - t0)
            hold = [s[3] for s in pybullet.getJointStates(body, ARM_JOINTS, physicsClientId=cid)]
            for _ in range(block):
                t0 = clock()
                for _ in range(PANDA_SUBSTEPS):
                    pybullet.getJointStates(body, JOINTS, physicsClientId=cid)
                    pybullet.setJointMotorControlArray(body, ARM_JOINTS, pybullet.TORQUE_CONTROL,
                                                       forces=hold, physicsClientId=cid)  # fmt: skip
                    pybullet.stepSimulation(physicsClientId=cid)
                floor.append(clock() - t0)
    finally:
        world.close()
    full_stats, floor_stats = _stats(full), _stats(floor)
    return {
        "boundaries": 4,
        "tick_us": full_stats,
        "pybullet_floor_us": floor_stats,
        "ratio_median": full_stats["median"] / floor_stats["median"],
        "realtime_factor": trace.dt / (full_stats["median"] * 1e-6),
    }


def format_tick(result: dict) -> str:
    t, f = result["tick_us"], result["pybullet_floor_us"]
    return "\n".join([
        "full Panda tick (leader, safety with 4 boundaries, IK, torque, 2 physics substeps) [us]",
        f"  tick            median {t['median']:7.1f}   p99 {t['p99']:7.1f}",
        f"  PyBullet floor  median {f['median']:7.1f}   p99 {f['p99']:7.1f}",
        f"  ratio tick / floor (medians) {result['ratio_median']:.2f}; "
        f"{result['realtime_factor']:.1f}x real time at 500 Hz",
    ])  # fmt: skip
