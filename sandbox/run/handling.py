"""Objects in the loop: grasp assist, boundaries that follow the objects, held-object rules.

A listener of the control loop (`ControlLoop(listeners=...)`, built by `sandbox.run.session`
for headless runs and `serve` alike), called after every tick, it keeps the safety layer's
boundaries in step with the PyBullet world:

- **Grasp assist.** When the gripper is closed and both fingers touch a movable object, the
  object is held by a fixed constraint to the hand where it is (`World.attach`); opening the
  gripper removes it and the object is free where it is. Friction alone would hold a ball
  too, but not reliably in a 1 kHz simulation with position-controlled fingers; the
  constraint makes a grasp the operator's decision (close around it) rather than a matter of
  contact parameters.
- **Moving boundaries.** Every tick the boundary centres are set to the objects' true
  centres and velocities (`SafetyLayer.set_boundary_centers`), or, with `perception.source:
  camera`, to what the perception pipeline last reported (`centers_source`).
- **Moving obstacles** (`sandbox.run.motion`). An object with `waypoints` follows them, and in
  `serve` an object dragged by its gizmo follows the drag (`drag`): every tick its body is
  put where its path is on the next tick, and its boundary gets the centre's velocity and
  acceleration as finite differences of the path, which the barrier's prediction of the
  centre then matches.
- **A held object is not an obstacle to the hand that holds it.** Its boundary is switched
  off while held (`set_boundary_enabled`). After release it comes back only once the proxy
  is outside it (h~ >= 0), so re-enabling never pushes the proxy: no jolt.
- **The physical barriers see the objects' true shapes** (`SafetyLayer.set_obstacle_centers`):
  every tick an object moved, its obstacle gets its centre, velocity and acceleration as its
  boundary does (with a camera, the camera's centre for an object it tracks). A held
  object is no obstacle: it joins the collision model as a sphere (`SafetyLayer.hold`),
  grown to its radius as far as the room around it allows (at the grasp a ball still
  touches the table), and after release it is an obstacle again once the hand is clear of
  it (`SafetyLayer.obstacle_margin` >= 0).
- **A held object may no more hit an obstacle than the gripper may.** With the physical
  barriers, its sphere in the collision model sees to that, and the boundaries (caution for
  the tool point) stay as they are. With the paper's layer alone (`physical_barriers:
  false`), while an object is held every other boundary grows by the object's extent from
  the tool point: its radius
  plus the distance of its centre from the tool point at the grasp (`set_boundary_margin`).
  The proxy then keeps the object's surface as far from the obstacles as it keeps the tool
  point without it. A margin never swallows the proxy: on grasp each grows at once as far as
  the proxy is outside that boundary, and on every tick after as far as the proxy has moved
  away, up to the extent (a grasp next to another ball, or a hand shaking at the grasp,
  would otherwise put the proxy inside a grown boundary, which then pushes it out with a
  jolt). The margins are removed at once on release.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from sandbox.follower.base import Follower, RobotBody
from sandbox.run.motion import DragPath, ObjectPath, Vec3, finite_differences
from sandbox.run.tick import Tick
from sandbox.safety import SafetyLayer
from sandbox.scene import Scene
from sandbox.sim.world import World

MOVE_TOLERANCE = 1e-5  # [m] a ball that moved less keeps its boundary where it was
UPRIGHT = (0.0, 0.0, 0.0, 1.0)  # the orientation objects are created with (x, y, z, w)
ZERO3 = (0.0, 0.0, 0.0)

#: A source of boundary centres other than the world's truth: called with the tick index,
#: returns (centres (n, 3), velocities (n, 3)) in boundary order, or None to keep the last.
CentersSource = Callable[[int], "tuple[np.ndarray, np.ndarray] | None"]


class ObjectHandling:
    """Grasp assist and boundary bookkeeping for a Panda scene (module docstring).

    Args:
        scene: The scene (objects and their boundaries).
        world: Its PyBullet world.
        follower: The robot; it must have a body in `world` (`Follower.body`).
        safety: The safety layer whose boundaries are the scene's `boundary_radius` objects.
        centers_source: Where boundary centres come from; None: the world's truth.
    """

    def __init__(
        self,
        scene: Scene,
        world: World,
        follower: Follower,
        safety: SafetyLayer,
        *,
        centers_source: CentersSource | None = None,
    ) -> None:
        if follower.body is None:
            raise TypeError("object handling needs a robot with a body in the world")
        self.world, self.follower, self.safety = world, follower, safety
        self.robot: RobotBody = follower.body
        self.body_id = self.robot.body_id
        self.boundary_names = safety.names
        self.movable = frozenset(o.name for o in scene.objects if o.movable)
        self.radius = {
            o.name: float(o.radius) if o.radius is not None else 0.0 for o in scene.objects
        }
        self.centers_source = centers_source
        self.dt = scene.dt
        self.paths = {o.name: ObjectPath.of(o, scene.dt) for o in scene.objects if o.waypoints}
        self.drags: dict[str, DragPath] = {}  # objects dragged by their gizmo (`serve`)
        self._centre: dict[str, Vec3] = {}  # each dragged object's centre on the last tick
        self._orientation: dict[str, tuple[float, float, float, float]] = {}
        self._index = {name: i for i, name in enumerate(self.boundary_names)}
        self._moving: dict[str, tuple[Vec3, Vec3, Vec3]] = {}  # this tick's (c, c', c'')
        self._moved: dict[str, tuple[Vec3, Vec3, Vec3]] = {}  # the last tick's
        # Static objects never move: with no movable one among the boundaries, the centres
        # are set once, on the first tick.
        self._static = not (self.movable | set(self.paths)).intersection(self.boundary_names)
        self.held: str | None = None
        self._constraint: int | None = None
        self._returning: set[str] = set()  # released, boundary off until the proxy is out
        self.grasps = 0  # objects grasped over the run
        self._last_centers: list | None = None  # as last given to the safety layer
        self._force_update = True
        self.obstacle_names = safety.obstacle_names
        self._obstacle_of_boundary = [
            (safety.obstacle_names.index(n), i)
            for i, n in enumerate(self.boundary_names)
            if n in safety.obstacle_names
        ]
        self._last_obstacles: list | None = None  # as last given to the safety layer
        self._seen: dict[str, Vec3] = {}  # positions `_update_centers` read this tick
        self._held_offset = ZERO3  # the held object's centre from the tool point [m]
        self._held_radius = 0.0  # its sphere's radius in the collision model so far [m]
        self._obstacles_returning: set[str] = set()
        self._extent = 0.0  # how far the held object reaches from the tool point [m]
        self._growing = False  # a margin below the extent while an object is held
        for name, path in self.paths.items():  # tick 0 predicts the centre of tick 1
            self._drive(name, path.at(-1), path.at(0), path.at(1))
        if not self._moving.keys().isdisjoint(self._index) and centers_source is None:
            self._set_centers(self.world.object_positions(self.boundary_names))

    def drag(self, name: str, target: Sequence[float]) -> None:
        """Drag object `name` (one with a body) towards `target` [m]: from now on it follows
        the drag, not its waypoints or the physics, until `release_drags`. The object in the
        hand is left to the hand."""
        if name == self.held:
            return
        drag = self.drags.get(name)
        if drag is None:
            self.paths.pop(name, None)
            start = self.world.object_positions((name,))[0]
            drag = self.drags[name] = DragPath(start, self.dt)
            self._centre[name] = start
            self._orientation[name] = self.world.orientation(name)
            self._static = False
        drag.target = (float(target[0]), float(target[1]), float(target[2]))

    def release_drags(self) -> None:
        """Let go of every dragged object, at rest where it is: the physics moves it again."""
        for name in self.drags:
            self.world.move(name, self._centre[name], ZERO3, self._orientation[name])
        self.drags.clear()
        self._moving.clear()
        self._force_update = True

    def __call__(self, tick: Tick) -> None:
        closed = self.follower.gripper_closed
        if self.held is not None and not closed:
            self._release()
        elif self.held is None and closed:
            self._try_grasp()
        if self.paths or self.drags:
            self._move(tick.k)
        self._update_centers(tick.k)
        self._update_obstacles()
        if self._growing:
            self._grow_margins()
        if self.held is not None and self._held_radius < self.radius[self.held]:
            self._grow_held()
        if self._returning:
            self._reenable()
        if self._obstacles_returning:
            self._reenable_obstacles()

    def _try_grasp(self) -> None:
        world, body, (left_finger, right_finger) = self.world, self.body_id, self.robot.finger_links
        left = world.link_contacts(body, left_finger) & self.movable
        if not left:
            return
        both = left & world.link_contacts(body, right_finger)
        if not both:
            return
        name = min(both)  # two objects between the fingers: either, deterministically
        self._constraint = world.attach(name, body, self.robot.hand_link)
        self.held = name
        self.grasps += 1
        self.drags.pop(name, None)  # the hand has it now
        self._returning.discard(name)
        safety = self.safety
        if name in self.boundary_names:
            safety.set_boundary_enabled(name, False)
        # The held ball reaches this far from the tool point (= the proxy, synchronised).
        centre = np.array(self.world.object_positions((name,))[0])
        offset = centre - self.follower.tool_point()
        self._extent = self.radius[name] + float(np.linalg.norm(offset))
        self._obstacles_returning.discard(name)
        if name in self.obstacle_names and safety.config.physical_barriers:
            x, y, z = offset.tolist()
            self._held_offset = (x, y, z)
            self._held_radius = -1.0  # grown from nothing by _grow_held
            self._grow_held()
        else:  # the paper's layer alone: the other boundaries grow by the held ball's extent
            self._held_radius = math.inf  # and no sphere joins the model
            self._growing = True
            self._grow_margins()

    def _release(self) -> None:
        assert self._constraint is not None and self.held is not None
        self.world.detach(self._constraint)
        name, self.held, self._constraint = self.held, None, None
        self._growing = False
        if name in self.obstacle_names and self.safety.config.physical_barriers:
            self.safety.hold(None)
            self._obstacles_returning.add(name)
        for other in self.boundary_names:
            self.safety.set_boundary_margin(other, 0.0)
        if name in self.boundary_names:
            self._returning.add(name)
        self._force_update = True  # the held ball's boundary is up to date when it returns

    def _move(self, k: int) -> None:
        """Put every object with a path where it is on tick k + 1 (set after tick k)."""
        self._moving, self._moved = self._moved, self._moving
        self._moving.clear()
        for name, path in self.paths.items():
            if k <= path.end:  # after it, at rest at its last point
                self._drive(name, path.at(k), path.at(k + 1), path.at(k + 2))
        for name, drag in self.drags.items():
            previous = self._centre[name]
            centre, after = drag.step()
            self._drive(name, previous, centre, after)
            self._centre[name] = centre

    def _drive(self, name: str, previous: Vec3, centre: Vec3, after: Vec3) -> None:
        velocity, acceleration = finite_differences(previous, centre, after, self.dt)
        if (
            velocity == ZERO3
            and acceleration == ZERO3
            and name not in self._moved
            and name not in self.movable
        ):
            return  # at rest, its boundary already told so, and no gravity to hold it against
        self.world.move(name, centre, velocity, self._orientation.get(name, UPRIGHT))
        self._moving[name] = (centre, velocity, acceleration)

    def _set_centers(self, centers: list) -> None:
        """All boundary centres: the world's truth, with the moving obstacles' own."""
        self._seen = dict(zip(self.boundary_names, centers, strict=True))
        velocities = self.world.object_velocities(self.boundary_names)
        accelerations = [ZERO3] * len(centers)
        index = self._index
        for name, (centre, velocity, acceleration) in self._moving.items():
            i = index.get(name)
            if i is not None:
                centers[i], velocities[i], accelerations[i] = centre, velocity, acceleration
        self.safety.set_boundary_centers(centers, velocities, accelerations)
        self._last_centers = centers

    def _update_centers(self, k: int) -> None:
        names = self.boundary_names
        if not names:
            return
        if self.centers_source is not None:
            perceived = self.centers_source(k)
            if perceived is not None:
                self.safety.set_boundary_centers(*perceived)
            return
        if self._moving and not self._moving.keys().isdisjoint(self._index):
            self._set_centers(self.world.object_positions(names))
            self._force_update = True  # once they stop, the rest is set from the truth
            return
        # The truth: re-set the boundaries only when a ball other than the held one (whose
        # boundary is off) moved by more than MOVE_TOLERANCE, ~10 us a tick when all rest.
        if self._static and not self._force_update:
            return
        centers = self.world.object_positions(names)
        self._seen = dict(zip(names, centers, strict=True))
        last = self._last_centers
        if (
            last is not None
            and not self._force_update
            and not self._any_moved(names, centers, last)
        ):
            return
        velocities = self.world.object_velocities(names)
        self.safety.set_boundary_centers(centers, velocities)
        self._last_centers, self._force_update = centers, False

    def _any_moved(self, names: Sequence[str], centers: list, last: list) -> bool:
        """Whether an object other than the held one moved by more than MOVE_TOLERANCE."""
        held, tol = self.held, MOVE_TOLERANCE
        return not all(
            name == held
            or (abs(a[0] - b[0]) <= tol and abs(a[1] - b[1]) <= tol and abs(a[2] - b[2]) <= tol)
            for name, a, b in zip(names, centers, last, strict=True)
        )

    def _grow_held(self) -> None:
        """Grow the held object's sphere in the collision model towards its radius, as far
        as the room around it allows (every physical barrier it has stays >= 0)."""
        assert self.held is not None
        target = self.radius[self.held]
        grown = min(target, self.safety.room(self._held_offset))
        if grown > max(self._held_radius, 0.0):  # joins once its centre has room around it
            self._held_radius = grown
            self.safety.hold(self.held, self._held_offset, grown)

    def _reenable_obstacles(self) -> None:
        """A released object is an obstacle again once the hand is clear of it."""
        safety = self.safety
        for name in tuple(self._obstacles_returning):
            safety.set_obstacle_enabled(name, True)
            if safety.obstacle_margin(name) >= 0.0:
                self._obstacles_returning.discard(name)
            else:
                safety.set_obstacle_enabled(name, False)

    def _update_obstacles(self) -> None:
        """The obstacles' centres: the world's truth with the moving obstacles' own motion,
        or the camera's centre for an object it tracks; set when an object moved by more
        than MOVE_TOLERANCE (or moves by a path). Objects that cannot move are read once;
        the others' positions are the ones `_update_centers` read this tick where it did."""
        names = self.obstacle_names
        if not names:
            return
        seen, self._seen = self._seen, {}
        last = self._last_obstacles
        if last is None:
            centers = self.world.object_positions(names)
        else:
            centers = list(last)
            for j, name in enumerate(names):
                if name in self.movable or name in self.paths or name in self.drags:
                    position = seen.get(name)
                    centers[j] = (
                        self.world.object_positions((name,))[0] if position is None else position
                    )
        if self.centers_source is not None and self.boundary_names:
            perceived = self.safety.centers
            for j, i in self._obstacle_of_boundary:
                x, y, z = perceived[i].tolist()
                centers[j] = (x, y, z)
        if last is not None and not self._moving and not self._any_moved(names, centers, last):
            return
        velocities = self.world.object_velocities(names)
        accelerations = [ZERO3] * len(names)
        for j, name in enumerate(names):
            moving = self._moving.get(name)
            if moving is not None:
                centers[j], velocities[j], accelerations[j] = moving
        self.safety.set_obstacle_centers(centers, velocities, accelerations)
        self._last_obstacles = centers

    def _grow_margins(self) -> None:
        """Grow every other boundary's margin towards the held object's extent, as far as
        the proxy is outside the boundary without it (its h~ at the margin then >= 0)."""
        safety, extent = self.safety, self._extent
        p = safety.position
        centers, radii, margins = safety.centers, safety.radii, safety.margins
        growing = False
        for i, other in enumerate(self.boundary_names):
            margin = float(margins[i])
            if other == self.held or margin >= extent:
                continue
            room = float(np.linalg.norm(p - centers[i])) - (float(radii[i]) - margin)
            grown = min(extent, room)
            if grown > margin:
                safety.set_boundary_margin(other, grown)
                margin = grown
            growing = growing or margin < extent
        self._growing = growing

    def _reenable(self) -> None:
        safety = self.safety
        p = safety.position
        centers, radii = safety.centers, safety.radii
        for name in tuple(self._returning):
            i = self.boundary_names.index(name)
            if np.linalg.norm(p - centers[i]) >= radii[i]:
                safety.set_boundary_enabled(name, True)
                self._returning.discard(name)


class CameraCenters:
    """Boundary centres from the camera pipeline (`perception.source: camera`), off the tick.

    A frame is taken every `every` ticks (the camera's rate); between frames the last
    estimate is extrapolated with its velocities. Two ways to run the pipeline:

    - `perception` is a `Perception`: each frame is one synchronous `step` (headless runs,
      whose clock is simulated, so the ~57 ms a frame costs does not show in the run);
    - `perception` is a `PerceptionProcess` (`serve`): the snapshot is `submit`ted and the
      newest result picked up with `latest()` whenever it is ready, never waiting; until the
      first result arrives the boundaries stay at the scene's positions.

    Args:
        perception: The pipeline; its `names` must be the safety layer's boundary order.
        world: The simulation's world.
        robot: The robot in `world` (mirrored in the camera's world).
        dt: Control period [s].
        every: Ticks between frames, >= 1.
    """

    def __init__(
        self, perception, world: World, robot: RobotBody, *, dt: float, every: int
    ) -> None:
        from sandbox.perception import read_poses

        self._read_poses = read_poses
        self.perception, self.world, self.robot = perception, world, robot
        self.dt, self.every = dt, max(int(every), 1)
        self.synchronous = hasattr(perception, "step")
        self.last = None  # the newest `Perceived`
        self.frames = 0

    def __call__(self, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        t = (k + 1) * self.dt  # called after tick k's physics step
        if k % self.every == 0:
            poses = self._read_poses(self.world, self.robot, t=t)
            if self.synchronous:
                self.last = self.perception.step(poses)
                self.frames += 1
            else:
                self.perception.submit(poses)
        if not self.synchronous and k % max(self.every // 4, 1) == 0:
            newest = self.perception.latest()
            if newest is not None and (self.last is None or newest.t > self.last.t):
                self.last = newest
                self.frames += 1
        if self.last is None:
            return None
        return self.last.centers_at(t), self.last.velocities

    def close(self) -> None:
        self.perception.close()
