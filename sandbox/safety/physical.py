"""Physical barriers: the robot's collision spheres off the objects' true shapes, the table and
the workspace; intention never adapts them (`docs/safety.md`, "Two kinds of barrier").

The robot is seen as spheres fixed in the tool frame (`CollisionModel`); the proxy is its tool
point p and carries the gripper's yaw psi. Sphere k sits at p + s_k with

    s_k = Rz(psi) (b_k + q d_k)

in the *yaw-0 frame* (world axes turned by -psi): b_k its centre at opening 0, q the gripper's
opening [m] and d_k the direction the sphere moves as the gripper opens (0 for the hand's,
a unit vector for a finger's). Every barrier is a function of p alone once psi and q are
given for the tick, so each is a barrier on the proxy point like a spherical boundary:

- **object j, sphere k**: h = sdf_j(p - C) - (rho_k + clearance), with C = c_j - s_k the
  object's centre seen from the tool point and sdf_j the signed distance to its true shape
  (a sphere's `||x|| - r_j`, an axis-aligned box's);
- **the table**: h = p_z - (table_z + clearance - min_k (s_k,z - rho_k)), a half-space (the
  lowest sphere decides);
- **the workspace**: the tool point inside an axis-aligned box (six half-spaces) and inside
  the reach sphere about the shoulder, h = R - ||p - c||.

**The row.** Each is enforced like `barrier.barrier_rows`, on the step the integrator takes:
with e_{k-1}, e_k and e_c the proxy's position relative to C at the last tick, now, and after
a coasting step (C at the next tick: the object's centre predicted by its velocity and
acceleration, s_k at the next tick's yaw and opening), g the barrier's function and
psi_k = (g(e_k) - g(e_{k-1})) / dt + alpha1 g(e_k),

    n_c . u / m >= (lambda psi_k + g(e_k) / dt) / ((1 + alpha1 dt) dt) - g_low / dt^2,

where n_c is g's gradient at e_c and g_low + n_c . dt^2 u / m a lower bound of g at the new
position: g(e_c) itself for the convex functions (a sphere's and a box's signed distance, a
plane's), and for the reach sphere's concave R - ||x|| the bound
R - ||e_c|| - (dt^2 U / m)^2 / (2 ||e_c||), with U >= ||u|| (below). So psi_{k+1} >= lambda
psi_k and every barrier keeps h >= 0 in discrete time, as a fixed spherical boundary does;
the turning and opening hand moves C exactly as it will move.

**Rows left out.** Every barrier here is 1-Lipschitz in p - C, so with W the displacement
||e_{k+1} - e_k|| / dt <= ||e_c - e_k|| / dt + dt ||u|| / m,

    psi_{k+1} >= alpha1 h_{k+1} - W >= alpha1 h_k - (1 + alpha1 dt) W.

A row with alpha1 h_k >= (1 + alpha1 dt) (||e_c - e_k|| / dt + dt U / m) therefore ends the
tick with psi >= 0 and h >= 0 whatever input of norm <= U the proxy gets: it is in the set
its row keeps invariant, and may be left out of this tick's QP. `Row.u_drop` is the largest
U for which that holds. The kernel projects with the rows whose `u_drop` is below U = ||u_no||
and, when the answer is longer than U, grows U and projects again with the rows that then
join, so the input applied never exceeds the U its rows were chosen for. Whole objects are
left out the same way with a lower bound of their barriers (the distance to the tool point
less the model's bounding radius) and an upper bound of their displacement, so the spheres
of far objects are never looked at.

**The yaw** turns the spheres, and a turn may push the hand against an object faster than
the proxy can give way. So the yaw's input is limited on its own, before the position's QP:
if the turn of this tick would bring any sphere closer to an object it is within
`YAW_GUARD` of, the yaw does not turn this tick (its rate stops). The position's rows then
treat the turning spheres as moving boundaries, exactly. This costs one pass over the near
spheres and keeps the QP three-dimensional; it is conservative only near objects, where a
person turns the hand slowly anyway.

**The gap between the finger pads** is free: an object whose centre lies between the pads
(`CollisionModel.gap`) is not a barrier to the fingers' spheres, only to the hand's, so the
gripper can close on a ball; it stays so after it leaves the gap until no finger is within
its clearance of it (else a ball leaving the gap would find a finger already inside its
barrier). A held object joins the model as a sphere (`SafetyLayer.hold`).

`PyKernel` calls `rows` below; `_kernel.c` transcribes it operation for operation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from sandbox.errors import ConfigError

#: [m] a turn of the yaw stops when it would bring a sphere closer to an object it is this
#: close to.
YAW_GUARD = 0.01
#: When the projected input is longer than the bound U its rows were chosen for, U grows to
#: this many times its length.
U_GROWTH = 1.25
SPHERE, BOX = 0, 1
#: Row kinds: an object's (its shape), a half-space, the inside of the reach sphere.
PLANE, INSIDE = 2, 3

Shape = Literal["sphere", "box"]
SHAPES: tuple[str, ...] = ("sphere", "box")


@dataclass(frozen=True)
class Obstacle:
    """An object's true shape, as the physical barriers keep the robot off it.

    Attributes:
        name: Unique name (the object's).
        shape: `sphere` or `box` (axis-aligned).
        center: (3,) initial centre [m].
        size: A sphere's radius [m], or a box's full extents (3,) [m].
    """

    name: str
    shape: Shape
    center: np.ndarray
    size: float | np.ndarray

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ConfigError(f"obstacle {self.name!r}: shape must be sphere or box")
        center = np.array(self.center, dtype=float).reshape(-1)
        size = np.array(self.size, dtype=float).reshape(-1)
        expected = 1 if self.shape == "sphere" else 3
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise ConfigError(f"obstacle {self.name!r}: center must be 3 finite numbers")
        if size.shape != (expected,) or not np.all(np.isfinite(size)) or not np.all(size > 0):
            raise ConfigError(f"obstacle {self.name!r}: size must be {expected} positive number(s)")
        center.setflags(write=False)
        object.__setattr__(self, "center", center)

    def kernel_shape(self) -> tuple[float, float, float, float]:
        """(kind, sx, sy, sz) as the kernels take it: a sphere's radius, a box's half extents."""
        size = np.array(self.size, dtype=float).reshape(-1)
        if self.shape == "sphere":
            return (float(SPHERE), float(size[0]), 0.0, 0.0)
        hx, hy, hz = (0.5 * size).tolist()
        return (float(BOX), hx, hy, hz)


@dataclass(frozen=True)
class CollisionModel:
    """The robot as spheres in its tool frame (`follower.robots.Robot.collision`).

    Attributes:
        spheres: (k, 7) each sphere's centre at opening 0 in the yaw-0 frame (3) [m], its
            radius [m] and the direction it moves as the gripper opens (3), 0 for the hand's.
        gap: (half width along x, lowest z, highest z) [m] of the space between the finger
            pads in the yaw-0 frame; an object centred there (|y| within the opening, x and
            z within the gap grown by a ball's radius) is no barrier to the spheres that
            move with the opening.
        max_opening: The gripper's largest opening [m].
    """

    spheres: np.ndarray
    gap: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_opening: float = 0.0

    def __post_init__(self) -> None:
        spheres = np.array(self.spheres, dtype=float).reshape(-1, 7)
        if not np.all(np.isfinite(spheres)) or np.any(spheres[:, 3] < 0.0):
            raise ConfigError("collision spheres must be finite, with radii >= 0")
        spheres.setflags(write=False)
        object.__setattr__(self, "spheres", spheres)

    @classmethod
    def point(cls) -> CollisionModel:
        """A point robot's model: its point."""
        return cls(np.zeros((1, 7)))

    def with_held(self, center: Sequence[float], radius: float) -> CollisionModel:
        """The model with a held object's sphere (its centre in the yaw-0 frame) added."""
        row = np.array([[*center, radius, 0.0, 0.0, 0.0]], dtype=float)
        return CollisionModel(np.concatenate([self.spheres, row]), self.gap, self.max_opening)


@dataclass(frozen=True)
class Limits:
    """Where the tool point and the spheres may be.

    Attributes:
        table: Height of the table's top [m]; None: no table.
        low: (3,) the workspace box's low corner for the tool point [m] (-inf: open).
        high: (3,) its high corner [m] (inf: open).
        reach_center: (3,) the reach sphere's centre [m] (the shoulder).
        reach_radius: Its radius [m]; None: no reach limit.
    """

    table: float | None = None
    low: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    high: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    reach_center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    reach_radius: float | None = None

    def kernel_limits(self) -> tuple:
        """(table_z, low, high, reach_center, reach_radius) as the kernels take them: no
        table is -inf, no reach limit inf."""
        return (
            -math.inf if self.table is None else float(self.table),
            tuple(np.asarray(self.low, float).tolist()),
            tuple(np.asarray(self.high, float).tolist()),
            tuple(np.asarray(self.reach_center, float).tolist()),
            math.inf if self.reach_radius is None else float(self.reach_radius),
        )


class Row(NamedTuple):
    """One physical barrier's row `a . u >= b` and what finishing the tick needs of it.

    Attributes:
        a: (3,) n_c / m [1/kg].
        b: Bound [m/s^2].
        h: The barrier's value now [m].
        u_drop: The largest ||u|| [N] for which the row may be left out (module docstring).
        kind: SPHERE or BOX (an object's), PLANE, INSIDE.
        size: (3,) a sphere's radius, a box's half extents, a plane's normal, the reach
            sphere's radius (INSIDE).
        radius: What the barrier subtracts from the shape's function: rho_k + clearance for
            an object, the plane's offset along its normal [m].
        e_c: (3,) the position relative to the row's centre after a coasting step.
        normal: (3,) n_c.
    """

    a: tuple[float, float, float]
    b: float
    h: float
    u_drop: float
    kind: int
    size: tuple[float, float, float]
    radius: float
    e_c: tuple[float, float, float]
    normal: tuple[float, float, float]


@dataclass
class Tick:
    """The physical rows of one tick: `rows` of the objects expanded so far, the objects
    left out whole (index, their u_drop), whether the yaw's turn was stopped, and the input
    bound the reach sphere's row holds for [N]."""

    rows: list[Row]
    skipped: list[tuple[int, float]]
    yaw_blocked: bool
    reach_bound: float = 0.0


_Vec3 = tuple[float, float, float]


def box_sdf(x: float, y: float, z: float, hx: float, hy: float, hz: float) -> tuple[float, _Vec3]:
    """Signed distance of (x, y, z) to the box |x| <= hx, |y| <= hy, |z| <= hz, and its
    gradient (inside: the nearest face's normal; the first axis of equals)."""
    qx, qy, qz = abs(x) - hx, abs(y) - hy, abs(z) - hz
    sx = 1.0 if x >= 0.0 else -1.0
    sy = 1.0 if y >= 0.0 else -1.0
    sz = 1.0 if z >= 0.0 else -1.0
    if qx > 0.0 or qy > 0.0 or qz > 0.0:  # outside: the distance to the nearest point
        ox = qx if qx > 0.0 else 0.0
        oy = qy if qy > 0.0 else 0.0
        oz = qz if qz > 0.0 else 0.0
        d = math.sqrt(ox * ox + oy * oy + oz * oz)
        return d, (sx * ox / d, sy * oy / d, sz * oz / d)
    if qx >= qy and qx >= qz:
        return qx, (sx, 0.0, 0.0)
    if qy >= qz:
        return qy, (0.0, sy, 0.0)
    return qz, (0.0, 0.0, sz)


def distance(kind: int, size: Sequence[float], x: float, y: float, z: float) -> float:
    """The object's signed distance at (x, y, z) relative to its centre (SPHERE, BOX)."""
    if kind == SPHERE:
        return math.sqrt(x * x + y * y + z * z) - size[0]
    return box_sdf(x, y, z, size[0], size[1], size[2])[0]


def barrier(kind: int, size: Sequence[float], radius: float, x: float, y: float, z: float) -> float:
    """A row's barrier function g at (x, y, z), the position relative to its centre [m]."""
    if kind == PLANE:
        return size[0] * x + size[1] * y + size[2] * z - radius
    if kind == INSIDE:
        return size[0] - math.sqrt(x * x + y * y + z * z)
    return distance(kind, size, x, y, z) - radius


def _gradient(kind: int, size: Sequence[float], x: float, y: float, z: float) -> _Vec3:
    """g's gradient at (x, y, z) (at a sphere's very centre: up)."""
    if kind == PLANE:
        return size[0], size[1], size[2]
    if kind == BOX:
        return box_sdf(x, y, z, size[0], size[1], size[2])[1]
    d = math.sqrt(x * x + y * y + z * z)
    if d > 1e-12:
        if kind == INSIDE:
            return -x / d, -y / d, -z / d
        return x / d, y / d, z / d
    return 0.0, 0.0, 1.0


class Consts(NamedTuple):
    """What every row of a tick shares."""

    dt: float
    alpha1: float
    lam: float  # 1 - alpha2 dt
    k_psi: float  # 1 / ((1 + alpha1 dt) dt)
    inv_dt: float
    inv_dt2: float
    inv_m: float
    mass: float  # the barrier's (model) mass [kg]
    drop: float  # 1 / (1 + alpha1 dt)


def consts(dt: float, alpha1: float, alpha2: float, mass: float) -> Consts:
    """The row constants for the tick dt [s], rates alpha1, alpha2 [1/s] and mass [kg]."""
    return Consts(
        dt,
        alpha1,
        1.0 - alpha2 * dt,
        1.0 / ((1.0 + alpha1 * dt) * dt),
        1.0 / dt,
        1.0 / (dt * dt),
        1.0 / mass,
        mass,
        1.0 / (1.0 + alpha1 * dt),
    )


def make_row(
    k: Consts,
    kind: int,
    size: _Vec3,
    radius: float,
    back: _Vec3,
    e: _Vec3,
    f: _Vec3,
    u_bound: float,
) -> Row:
    """The row of one barrier from the relative positions at the last tick (`back`), now
    (`e`) and after a coasting step (`f`); `u_bound`: the input bound [N] the reach sphere's
    (INSIDE) row holds for, unused by the others."""
    h = barrier(kind, size, radius, e[0], e[1], e[2])
    h_prev = barrier(kind, size, radius, back[0], back[1], back[2])
    psi = (h - h_prev) * k.inv_dt + k.alpha1 * h
    g_c = barrier(kind, size, radius, f[0], f[1], f[2])
    nx, ny, nz = _gradient(kind, size, f[0], f[1], f[2])
    if kind == INSIDE:  # R - ||x|| is concave: its tangent is not a lower bound
        d_c = size[0] - g_c
        step = k.dt * k.dt * u_bound * k.inv_m
        g_c = g_c - (step * step / (2.0 * d_c) if d_c > 1e-12 else step)
    b = k.k_psi * (k.lam * psi + h * k.inv_dt) - g_c * k.inv_dt2
    mx, my, mz = f[0] - e[0], f[1] - e[1], f[2] - e[2]
    moved = math.sqrt(mx * mx + my * my + mz * mz)
    u_drop = k.mass * (k.alpha1 * h * k.drop - moved * k.inv_dt) * k.inv_dt
    return Row(
        (nx * k.inv_m, ny * k.inv_m, nz * k.inv_m),
        b,
        h,
        u_drop,
        kind,
        size,
        radius,
        f,
        (nx, ny, nz),
    )


class Scene:
    """The geometry the physical barriers see, as the kernel holds it (plain floats).

    Attributes:
        spheres: The collision spheres, 7 floats each (`CollisionModel.spheres`).
        gap: The finger pads' gap (`CollisionModel.gap`).
        kinds, sizes: Every object's SPHERE or BOX and its size (radius, or half extents).
        centers, velocities, accelerations: Every object's motion (3-tuples).
        enabled: Every object's flag (off: held, or not an obstacle).
        table, low, high, reach_center, reach_radius: `Limits.kernel_limits`.
        yaws: The yaw at the last tick, now and at the next tick [rad].
        opening, opening_rate: The gripper's opening [m] and its rate [m/s].
    """

    def __init__(self) -> None:
        self.spheres: list[tuple[float, ...]] = []
        self.gap: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.bound_fixed = self.bound_moving = -math.inf  # max ||b_k|| + rho_k [m]
        self.kinds: list[int] = []
        self.sizes: list[_Vec3] = []
        self.centers: list[_Vec3] = []
        self.velocities: list[_Vec3] = []
        self.accelerations: list[_Vec3] = []
        self.enabled: list[bool] = []
        self.between: list[bool] = []  # each object between the finger pads (no barrier to them)
        self.table = -math.inf
        self.low: _Vec3 = (-math.inf, -math.inf, -math.inf)
        self.high: _Vec3 = (math.inf, math.inf, math.inf)
        self.reach_center: _Vec3 = (0.0, 0.0, 0.0)
        self.reach_radius = math.inf
        self.yaws: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.opening = self.opening_rate = 0.0

    def set_spheres(self, spheres: list[tuple[float, ...]], gap: _Vec3) -> None:
        self.spheres, self.gap = spheres, gap
        fixed, moving = -math.inf, -math.inf
        for bx, by, bz, r, dx, dy, dz in spheres:
            reach = math.sqrt(bx * bx + by * by + bz * bz) + r
            if dx == 0.0 and dy == 0.0 and dz == 0.0:
                fixed = reach if reach > fixed else fixed
            else:
                moving = reach if reach > moving else moving
        self.bound_fixed, self.bound_moving = fixed, moving


def _offsets(spheres: list[tuple[float, ...]], yaw: float, q: float) -> list[_Vec3]:
    """Every sphere's centre relative to the tool point at `yaw` and opening `q`."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for bx, by, bz, _r, dx, dy, dz in spheres:
        x, y, z = bx + q * dx, by + q * dy, bz + q * dz
        out.append((c * x - s * y, s * x + c * y, z))
    return out


class _Motion(NamedTuple):
    """The hand's spheres at the last tick, now, at the next tick; the next tick's at this
    tick's opening (to judge the yaw's turn alone); the bounding radius and how far a sphere
    can move in the tick through the turn and the opening [m]."""

    before: list[_Vec3]
    now: list[_Vec3]
    after: list[_Vec3]
    turned: list[_Vec3]
    bound: float
    sweep: float


def _motion(sc: Scene, dt: float) -> _Motion:
    yaw_before, yaw, yaw_after = sc.yaws
    q = sc.opening
    q_before, q_after = q - dt * sc.opening_rate, q + dt * sc.opening_rate
    widest = abs(q)
    widest = abs(q_before) if abs(q_before) > widest else widest
    widest = abs(q_after) if abs(q_after) > widest else widest
    moving = sc.bound_moving + widest
    bound = sc.bound_fixed if sc.bound_fixed > moving else moving
    sweep = abs(yaw_after - yaw) * bound + abs(q_after - q)
    return _Motion(
        _offsets(sc.spheres, yaw_before, q_before),
        _offsets(sc.spheres, yaw, q),
        _offsets(sc.spheres, yaw_after, q_after),
        _offsets(sc.spheres, yaw_after, q) if yaw_after != yaw else [],
        bound,
        sweep,
    )


def tick(
    sc: Scene,
    p: _Vec3,
    v: _Vec3,
    k: Consts,
    clearance: float,
    u_bound: float,
) -> Tick:
    """The physical rows of a tick at proxy state (p, v) for inputs up to `u_bound` [N]:
    every near object's, the table's and the workspace's (module docstring). May stop the
    yaw's turn: then `sc.yaws` has its next yaw set to the current one."""
    motion = _motion(sc, k.dt)
    blocked = False
    if motion.turned:
        rows, skipped, blocked = _objects(sc, p, v, k, clearance, u_bound, motion)
        if blocked:  # the turn of this tick stops: the spheres stay as they are
            yaw_before, yaw, _ = sc.yaws
            sc.yaws = (yaw_before, yaw, yaw)
            motion = _motion(sc, k.dt)
    if not motion.turned:
        rows, skipped, _ = _objects(sc, p, v, k, clearance, u_bound, motion)
    rows.extend(_limits(sc, p, v, k, clearance, motion))
    return Tick(rows, skipped, blocked)


def _objects(
    sc: Scene,
    p: _Vec3,
    v: _Vec3,
    k: Consts,
    clearance: float,
    u_bound: float,
    motion: _Motion,
) -> tuple[list[Row], list[tuple[int, float]], bool]:
    """The rows of the objects near enough (and the others' index and u_drop), and whether
    the yaw's turn must stop."""
    rows: list[Row] = []
    skipped: list[tuple[int, float]] = []
    blocked = False
    dt = k.dt
    px, py, pz = p
    vx, vy, vz = v
    for j in range(len(sc.kinds)):
        if not sc.enabled[j]:
            continue
        (cx, cy, cz), (wx, wy, wz) = sc.centers[j], sc.velocities[j]
        ax, ay, az = sc.accelerations[j]
        kind, size = sc.kinds[j], sc.sizes[j]
        h_bound = distance(kind, size, px - cx, py - cy, pz - cz) - motion.bound - clearance
        mx = dt * (vx - wx) - dt * dt * ax
        my = dt * (vy - wy) - dt * dt * ay
        mz = dt * (vz - wz) - dt * dt * az
        moved = math.sqrt(mx * mx + my * my + mz * mz) + motion.sweep
        u_drop = k.mass * (k.alpha1 * h_bound * k.drop - moved * k.inv_dt) * k.inv_dt
        if u_drop >= u_bound and h_bound >= YAW_GUARD:
            skipped.append((j, u_drop))
            sc.between[j] = False  # too far for a finger to touch it
            continue
        blocked = _expand(sc, j, p, v, k, clearance, motion, rows) or blocked
    return rows, skipped, blocked


def _expand(
    sc: Scene,
    j: int,
    p: _Vec3,
    v: _Vec3,
    k: Consts,
    clearance: float,
    motion: _Motion,
    rows: list[Row],
) -> bool:
    """Append object j's rows, one per sphere; returns whether the yaw's turn would bring a
    sphere within YAW_GUARD of it closer."""
    dt = k.dt
    px, py, pz = p
    vx, vy, vz = v
    (cx, cy, cz), (wx, wy, wz) = sc.centers[j], sc.velocities[j]
    ax, ay, az = sc.accelerations[j]
    kind, size = sc.kinds[j], sc.sizes[j]
    # the object's centre at the last tick and, predicted, at the next
    bx_, by_, bz_ = cx - dt * wx, cy - dt * wy, cz - dt * wz
    nx_ = cx + dt * (wx + dt * ax)
    ny_ = cy + dt * (wy + dt * ay)
    nz_ = cz + dt * (wz + dt * az)
    # between the finger pads? (the centre in the yaw-0 frame, relative to the tool point)
    yaw = sc.yaws[1]
    c, s = math.cos(yaw), math.sin(yaw)
    rx, ry, rz = cx - px, cy - py, cz - pz
    lx, ly = c * rx + s * ry, c * ry - s * rx
    gx, gz_low, gz_high = sc.gap
    extent = size[0] if kind == SPHERE else 0.0  # a ball overlapping the pads' width or ends
    in_gap = (
        abs(lx) <= gx + extent
        and abs(ly) <= sc.opening
        and gz_low - extent <= rz <= gz_high + extent
    )
    # and it stays so, once there, until no finger is within its clearance of it
    between = in_gap or sc.between[j]
    blocked, touching = False, False
    back_px, back_py, back_pz = px - dt * vx, py - dt * vy, pz - dt * vz
    next_px, next_py, next_pz = px + dt * vx, py + dt * vy, pz + dt * vz
    for i, sphere in enumerate(sc.spheres):
        finger = sphere[4] != 0.0 or sphere[5] != 0.0 or sphere[6] != 0.0
        if finger and in_gap:
            continue
        (sbx, sby, sbz), (snx, sny, snz) = motion.before[i], motion.now[i]
        sax, say, saz = motion.after[i]
        e = (px - (cx - snx), py - (cy - sny), pz - (cz - snz))
        row = make_row(
            k,
            kind,
            size,
            sphere[3] + clearance,
            (back_px - (bx_ - sbx), back_py - (by_ - sby), back_pz - (bz_ - sbz)),
            e,
            (next_px - (nx_ - sax), next_py - (ny_ - say), next_pz - (nz_ - saz)),
            0.0,
        )
        if finger and between:
            touching = touching or row.h < 0.0
            continue
        rows.append(row)
        if motion.turned and row.h < YAW_GUARD and not blocked:
            tx, ty, tz = motion.turned[i]
            turned = barrier(
                kind,
                size,
                row.radius,
                e[0] + (tx - snx),
                e[1] + (ty - sny),
                e[2] + (tz - snz),
            )
            blocked = turned < row.h
    sc.between[j] = in_gap or touching
    return blocked


def _limits(
    sc: Scene,
    p: _Vec3,
    v: _Vec3,
    k: Consts,
    clearance: float,
    motion: _Motion,
) -> list[Row]:
    """The rows of the table (the lowest sphere above it), of the workspace box's finite
    faces and of the reach sphere, for the tool point."""
    dt = k.dt
    px, py, pz = p
    vx, vy, vz = v
    back = (px - dt * vx, py - dt * vy, pz - dt * vz)
    after = (px + dt * vx, py + dt * vy, pz + dt * vz)
    rows = []
    if sc.table > -math.inf and sc.spheres:
        lowest = []  # the spheres' lowest point below the tool point, at the three ticks
        for offsets in (motion.before, motion.now, motion.after):
            z = math.inf
            for (_x, _y, oz), sphere in zip(offsets, sc.spheres, strict=True):
                bottom = oz - sphere[3]
                z = bottom if bottom < z else z
            lowest.append(sc.table + clearance - z)
        rows.append(
            make_row(
                k,
                PLANE,
                (0.0, 0.0, 1.0),
                0.0,
                (back[0], back[1], back[2] - lowest[0]),
                (px, py, pz - lowest[1]),
                (after[0], after[1], after[2] - lowest[2]),
                0.0,
            )
        )
    for axis in range(3):
        for bound, sign in ((sc.low[axis], 1.0), (sc.high[axis], -1.0)):
            if not math.isfinite(bound):
                continue
            normal = [0.0, 0.0, 0.0]
            normal[axis] = sign
            rows.append(
                make_row(
                    k,
                    PLANE,
                    (normal[0], normal[1], normal[2]),
                    0.0,
                    _shifted(back, axis, bound),
                    _shifted(p, axis, bound),
                    _shifted(after, axis, bound),
                    0.0,
                )
            )
    if sc.reach_radius < math.inf:
        rows.append(_reach_row(sc, p, v, k, 0.0))
    return rows


def _reach_row(sc: Scene, p: _Vec3, v: _Vec3, k: Consts, u_bound: float) -> Row:
    """The reach sphere's row, for inputs up to `u_bound` [N]."""
    dt = k.dt
    cx, cy, cz = sc.reach_center
    return make_row(
        k,
        INSIDE,
        (sc.reach_radius, 0.0, 0.0),
        0.0,
        (p[0] - dt * v[0] - cx, p[1] - dt * v[1] - cy, p[2] - dt * v[2] - cz),
        (p[0] - cx, p[1] - cy, p[2] - cz),
        (p[0] + dt * v[0] - cx, p[1] + dt * v[1] - cy, p[2] + dt * v[2] - cz),
        u_bound,
    )


def _shifted(x: _Vec3, axis: int, bound: float) -> _Vec3:
    """x with `bound` subtracted from one axis (the position relative to a face)."""
    if axis == 0:
        return (x[0] - bound, x[1], x[2])
    if axis == 1:
        return (x[0], x[1] - bound, x[2])
    return (x[0], x[1], x[2] - bound)


def grow(
    sc: Scene,
    t: Tick,
    p: _Vec3,
    v: _Vec3,
    k: Consts,
    clearance: float,
    u_bound: float,
) -> None:
    """Bring tick t up to inputs of `u_bound` [N]: expand the skipped objects it reaches."""
    motion = _motion(sc, k.dt)._replace(turned=[])
    keep = []
    for j, u_drop in t.skipped:
        if u_drop < u_bound:
            _expand(sc, j, p, v, k, clearance, motion, t.rows)
        else:
            keep.append((j, u_drop))
    t.skipped[:] = keep


def bound_reach(sc: Scene, t: Tick, p: _Vec3, v: _Vec3, k: Consts, u_bound: float) -> None:
    """Rebuild tick t's reach row for inputs up to `u_bound` [N]. It starts at 0 (the
    tangent plane); the kernel calls this when an input longer than the bound its row was
    built for comes out, then projects again, so the applied input is always within it."""
    t.reach_bound = u_bound
    for i, row in enumerate(t.rows):
        if row.kind == INSIDE:
            t.rows[i] = _reach_row(sc, p, v, k, u_bound)
