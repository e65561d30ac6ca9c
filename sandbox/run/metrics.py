"""What a run measures: its `metrics.json` (every field: `docs/metrics.md`)."""

from __future__ import annotations

import numpy as np

from sandbox.run.tick import SOLVE_PATHS, Trace
from sandbox.scene import ObjectSpec, Scene

VIOLATION_TOLERANCE = 1e-3  # [m] h~ below minus this counts as a boundary violation
ADAPTED_M = 0.01  # a boundary that shrank by at least this has adapted (the object reached) [m]


def distance_to_polyline(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Distance of every point to a polyline.

    Args:
        points: (k, 3) [m].
        vertices: (m, 3) polyline vertices [m]; one vertex is a point.

    Returns:
        (k,) distances [m].
    """
    if len(vertices) == 1:
        return np.linalg.norm(points - vertices[0], axis=1)
    a, b = vertices[:-1], vertices[1:]  # (s, 3)
    ab = b - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    s = np.einsum("kij,ij->ki", points[:, None, :] - a[None], ab) / length2  # (k, s)
    s = np.clip(s, 0.0, 1.0)
    nearest = a[None] + s[..., None] * ab[None]  # (k, s, 3)
    return np.min(np.linalg.norm(points[:, None, :] - nearest, axis=2), axis=1)


def point_clearance(points: np.ndarray, obj: ObjectSpec, *, planar: bool = False) -> np.ndarray:
    """Signed distance of points to an object's true geometry (negative inside).

    Args:
        points: (k, 3) [m].
        obj: A sphere (a circle when `planar`), a box, axis-aligned, or a zone (its
            safety sphere, radius `boundary_radius`).
        planar: Ignore z (the point2d robot of Simulation 1).

    Returns:
        (k,) signed distances [m].
    """
    offset = points - obj.position
    if planar:
        offset = offset.copy()
        offset[:, 2] = 0.0
    if obj.shape in ("sphere", "zone"):
        radius = obj.radius if obj.shape == "sphere" else obj.boundary_radius
        assert radius is not None  # the scene loader requires it of a sphere, the session of a zone
        return np.linalg.norm(offset, axis=1) - float(radius)
    half = np.asarray(obj.size) / 2.0
    q = np.abs(offset) - half
    if planar:
        q[:, 2] = -np.inf
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside


def episodes(flags: np.ndarray) -> int:
    """Number of runs of True in a (k,) boolean array."""
    flags = np.asarray(flags, dtype=bool)
    if not len(flags):
        return 0
    return int(flags[0]) + int(np.count_nonzero(flags[1:] & ~flags[:-1]))


def adaptation_times(t: np.ndarray, h_tilde: np.ndarray, delta_h: np.ndarray, h_ref: float):
    """Per boundary, how long the proxy pressed on it before it yielded: from the first tick
    with h~ <= h_ref (Event 2: the proxy at the boundary) to the first with Delta h >=
    `ADAPTED_M` [s]; None where either never happens.

    Args:
        t: (k,) tick times [s].
        h_tilde: (k, n) adaptive barrier values [m].
        delta_h: (k, n) adaptations [m].
        h_ref: Event 2's threshold [m].
    """
    times: list[float | None] = []
    for i in range(h_tilde.shape[1] if h_tilde.ndim == 2 else 0):
        touched = np.flatnonzero(h_tilde[:, i] <= h_ref)
        adapted = np.flatnonzero(delta_h[:, i] >= ADAPTED_M)
        if not len(touched) or not len(adapted):
            times.append(None)
        else:
            times.append(float(t[adapted[0]] - t[touched[0]]))
    return times


def _stats(values: np.ndarray) -> dict[str, float]:
    if not len(values):
        return {"median": 0.0, "p99": 0.0}
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99))}


def compute_metrics(
    scene: Scene,
    trace: Trace,
    *,
    clearance: dict[str, np.ndarray],
    contact: dict[str, np.ndarray] | None,
    wall_time_s: float,
    task_success: bool | None = None,
    leader_faults: dict[str, int] | None = None,
    late_ticks: int | None = None,
    reference_path: np.ndarray | None = None,
    table: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """The `metrics.json` of a run.

    Args:
        scene: The scene that ran (with its overrides applied).
        trace: The run's trace.
        clearance: Per object, (k,) smallest distance robot - object per tick [m]
            (nan while the object is excluded, e.g. held).
        contact: Per object, (k,) whether the robot touched it in that tick; None when the
            robot's geometry is unknown (a real arm): `collisions` is then null.
        wall_time_s: Wall-clock duration of the run [s].
        task_success: The `sort_halves` judgement, if the scene has that task.
        leader_faults: The leader device's fault counters (bad lines, gaps, disconnects).
        late_ticks: Ticks that started over a period late, for runs paced to the wall.
        reference_path: (m, 3) the leader's reference path, the polyline the path errors
            are measured to [m]; None: the scene's leader waypoints.
        table: (k,) the height of the robot's links above the ground per tick [m] (its base
            left out) and (k,) whether they touched it; None: not judged (a point robot, a
            real arm): `table_contacts` and `min_table_clearance_m` are then null.

    Returns:
        The metrics as a JSON-ready dict (`docs/metrics.md`), among them `solve_paths`,
        `late_ticks` (None when not paced) and `leader`: its kind, `stale_ticks`,
        `stale_episodes`, `rejected_references` (non-finite references replaced by the held
        one) and the device's counters.
    """
    arrays = trace.arrays()
    p_f = arrays["p_follower"]
    leader = scene.leader
    path = leader.points if reference_path is None else reference_path
    path_error = distance_to_polyline(p_f, path) if len(path) else np.zeros(0)
    h = np.where(arrays["enabled"], arrays["h_tilde"], np.inf)  # a boundary off is no limit
    if h.size and not np.isfinite(h).any():
        h = h[:0]
    names = trace.names
    reached = None
    if scene.task is not None and scene.task.kind == "reach_goal" and len(p_f):
        goal = np.asarray(scene.task.goal, dtype=float)
        reached = bool(np.linalg.norm(p_f[-1] - goal) <= scene.task.tolerance)
    obstacles = [o.name for o in scene.objects if o.role == "obstacle"]
    return {
        "scene": scene.name,
        "robot": scene.robot,
        "method": scene.safety.method,
        "framework": scene.safety.framework,
        "duration_s": float(trace.length * scene.dt),
        "steps": int(trace.length),
        "reached_goal": reached,
        "task_success": task_success,
        "max_path_error_m": float(np.max(path_error, initial=0.0)),
        "mean_path_error_m": float(np.mean(path_error)) if len(path_error) else 0.0,
        "min_clearance_m": {
            name: float(np.nanmin(c)) if np.any(~np.isnan(c)) else None
            for name, c in clearance.items()
        },
        "collisions": None
        if contact is None
        else int(sum(episodes(contact[name]) for name in obstacles if name in contact)),
        "table_contacts": None if table is None else episodes(table[1]),
        "min_table_clearance_m": float(np.nanmin(table[0]))
        if table is not None and np.any(~np.isnan(table[0]))
        else None,
        "min_boundary_margin_m": float(np.min(h[np.isfinite(h)])) if h.size else None,
        "boundary_violations": int(np.count_nonzero(np.any(h < -VIOLATION_TOLERANCE, axis=1)))
        if h.size
        else 0,
        "physical_violations": int(
            np.count_nonzero(arrays["physical_margin"] < -VIOLATION_TOLERANCE)
        ),
        "min_physical_margin_m": float(np.min(physical))
        if (physical := arrays["physical_margin"][np.isfinite(arrays["physical_margin"])]).size
        else None,
        "qp_failures": int(np.count_nonzero(~arrays["qp_ok"])),
        "max_delta_h_m": {
            n: float(np.max(arrays["delta_h"][:, i], initial=0.0)) for i, n in enumerate(names)
        },
        "adaptation_time_s": dict(
            zip(
                names,
                adaptation_times(
                    arrays["t"], arrays["h_tilde"], arrays["delta_h"], scene.safety.h_ref
                ),
                strict=True,
            )
        ),
        "final_delta_h_m": {
            n: float(arrays["delta_h"][-1, i]) if trace.length else 0.0 for i, n in enumerate(names)
        },
        "solve_paths": {
            p: int(np.count_nonzero(arrays["solve_path"] == i)) for i, p in enumerate(SOLVE_PATHS)
        },
        "leader": {
            "kind": leader.kind,
            "stale_ticks": int(np.count_nonzero(arrays["stale"])),
            "stale_episodes": episodes(arrays["stale"]),
            "rejected_references": int(np.count_nonzero(arrays["rejected"])),
            **(leader_faults or {}),
        },
        "timing": {"tick_us": _stats(arrays["tick_us"]), "safety_us": _stats(arrays["safety_us"])},
        "late_ticks": late_ticks,
        "wall_time_s": float(wall_time_s),
    }
