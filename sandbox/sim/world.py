"""The PyBullet world: ground plane, scene objects, contacts and clearances.

A `World` owns one PyBullet client in DIRECT mode. Every call goes through that client, never
the global default one, so several worlds can live in one process (tests, studies run side by
side). The ground is the collision plane z = 0; objects are placed by their centre in world
coordinates (`docs/scenes.md`, "Conventions"). Movable objects are dynamic bodies with their
mass, the others are static (mass 0); a `zone` is a keep-out sphere with no body (its safety
boundary is all there is of it). The robot is loaded into the same client by its follower.

`clearances` is one `getClosestPoints` call per object, which Bullet culls by the links'
bounding boxes, so its cost grows with how many links are within `max_distance`: keep it
small (a few centimetres to a decimetre) when calling it every tick. `contacts` is one
`getContactPoints` call. Their costs: `docs/performance.md`, "PyBullet's own costs".
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import pybullet_data

from sandbox.errors import ConfigError
from sandbox.scene import ObjectSpec
from sandbox.sim.bullet import BulletClient, connect, pybullet

GRAVITY = -9.81  # [m/s^2] along world z

#: Bullet inflates the convex hulls of URDF mesh links by this collision margin [m]
#: (PyBullet's URDF default; measured: distances come out exactly 1 mm short).
#: `clearances` adds it back, so a robot touches an object at a clearance of about +1 mm.
ROBOT_COLLISION_MARGIN = 1e-3

#: Rolling and spinning friction of spheres, so that a ball that was pushed or released
#: comes to rest instead of rolling for ever on the plane.
SPHERE_ROLLING_FRICTION = 0.002
SPHERE_SPINNING_FRICTION = 0.002

#: Largest force the grasp constraint of `attach` exerts [N]: holds a ball of a few hundred
#: grams against gravity and the arm's accelerations, yet gives way to a crash.
GRASP_MAX_FORCE = 50.0


class World:
    """A PyBullet world holding the ground plane and the scene's objects.

    Args:
        objects: The scene's objects; names must be unique.
        dt_physics: Physics time step, one `step()` [s]; the follower's control period
            divided by its substeps.

    Raises:
        ConfigError: When `dt_physics` is not positive, names repeat, an object lacks the
            size (box) or radius (sphere) of its shape, or a movable one a positive mass.
    """

    def __init__(self, objects: Sequence[ObjectSpec] = (), *, dt_physics: float) -> None:
        if not dt_physics > 0.0:
            raise ConfigError(f"dt_physics must be > 0 s, got {dt_physics}")
        names = [spec.name for spec in objects]
        if len(set(names)) != len(names):
            raise ConfigError(f"object names must be unique, got {names}")
        for spec in objects:
            _check_object(spec)
        self._dt_physics = float(dt_physics)
        self._client = connect()
        self._cid = self._client._client
        self.steps = 0  # physics steps taken (lets readers cache per physics state)
        self._client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self._client.setGravity(0.0, 0.0, GRAVITY)
        self._client.setTimeStep(self._dt_physics)
        self._ground = self._client.loadURDF("plane.urdf", [0.0, 0.0, 0.0])
        self._bodies = {o.name: self._create_body(o) for o in objects if o.shape != "zone"}
        self._names_of = {body: name for name, body in self._bodies.items()}
        # Zones have no body: a keep-out sphere is only a safety boundary, where the scene
        # puts it; their centres are read like the bodies' (`object_positions`).
        self._zones: dict[str, tuple[float, float, float]] = {
            o.name: (float(o.position[0]), float(o.position[1]), float(o.position[2]))
            for o in objects
            if o.shape == "zone"
        }

    @property
    def client(self) -> BulletClient:
        """The PyBullet client every call on this world must go through."""
        return self._client

    @property
    def client_id(self) -> int:
        """The PyBullet physics client id, for direct `pybullet.f(..., physicsClientId=)` calls.

        Hot paths use it: `BulletClient`'s attribute lookup costs ~3 us per call.
        """
        return self._cid

    @property
    def dt_physics(self) -> float:
        """Physics time step [s]."""
        return self._dt_physics

    @property
    def ground_id(self) -> int:
        """Body id of the ground plane z = 0."""
        return self._ground

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the objects with a body (not the zones), in scene order."""
        return tuple(self._bodies)

    def body_of(self, name: str) -> int:
        """PyBullet body id of object `name`.

        Raises:
            ConfigError: When there is no such object; the message lists the names.
        """
        self._check_names((name,))
        if name in self._zones:
            raise ConfigError(f"object {name!r} is a zone: a safety boundary without a body")
        return self._bodies[name]

    def step(self) -> None:
        """Advance the physics by one time step `dt_physics`."""
        pybullet.stepSimulation(physicsClientId=self._cid)
        self.steps += 1

    def object_position(self, name: str) -> np.ndarray:
        """Centre of object `name` in world coordinates, (3,) [m]."""
        return np.array(self.object_positions((name,))[0])

    def object_positions(self, names: Sequence[str]) -> list[tuple[float, float, float]]:
        """Centres of objects [m], one direct PyBullet call each (~2.5 us).

        Raises:
            ConfigError: When a name is not an object's; the message lists the names.
        """
        cid, bodies, zones = self._cid, self._bodies, self._zones
        get = pybullet.getBasePositionAndOrientation
        try:
            return [
                zones[n] if n in zones else get(bodies[n], physicsClientId=cid)[0] for n in names
            ]
        except KeyError:
            self._check_names(names)
            raise

    def object_velocities(self, names: Sequence[str]) -> list[tuple[float, float, float]]:
        """Linear velocities of objects [m/s], one direct PyBullet call each (~2.5 us).

        Raises:
            ConfigError: When a name is not an object's; the message lists the names.
        """
        cid, bodies, zones = self._cid, self._bodies, self._zones
        try:
            return [
                (0.0, 0.0, 0.0)
                if n in zones
                else pybullet.getBaseVelocity(bodies[n], physicsClientId=cid)[0]
                for n in names
            ]
        except KeyError:
            self._check_names(names)
            raise

    def link_names(self, robot_body_id: int) -> tuple[str, ...]:
        """Names of a robot's base and links, in PyBullet's order (the base first)."""
        cid = self._cid
        base = pybullet.getBodyInfo(robot_body_id, physicsClientId=cid)[0].decode()
        joints = pybullet.getNumJoints(robot_body_id, physicsClientId=cid)
        return (
            base,
            *(
                pybullet.getJointInfo(robot_body_id, j, physicsClientId=cid)[12].decode()
                for j in range(joints)
            ),
        )

    def poses(
        self, robot_body_id: int, links: int, objects: Sequence[ObjectSpec]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Where a robot's base and links and the scene's objects are: (links, 7) and
        (len(objects), 7), position [m] and quaternion (x, y, z, w); row 0 is the base, row
        i + 1 PyBullet link i; a zone where the scene puts it. About 40 us for the Panda's
        13 rows and a few objects.
        """
        cid = self._cid
        out = np.zeros((links, 7))
        # the base's reported pose is its inertial frame's: back to its URDF frame
        inertial = pybullet.getBasePositionAndOrientation(robot_body_id, physicsClientId=cid)
        local = pybullet.getDynamicsInfo(robot_body_id, -1, physicsClientId=cid)[3:5]
        out[0, :3], out[0, 3:] = pybullet.multiplyTransforms(
            *inertial, *pybullet.invertTransform(*local)
        )
        states = pybullet.getLinkStates(
            robot_body_id, list(range(links - 1)), computeForwardKinematics=1, physicsClientId=cid
        )
        for i, state in enumerate(states):
            out[i + 1, :3], out[i + 1, 3:] = state[4], state[5]
        poses = np.zeros((len(objects), 7))
        poses[:, 6] = 1.0
        get = pybullet.getBasePositionAndOrientation
        for i, o in enumerate(objects):
            if o.shape == "zone":  # no body: where the scene puts it
                poses[i, :3] = o.position
                continue
            position, orientation = get(self._bodies[o.name], physicsClientId=cid)
            poses[i, :3], poses[i, 3:] = position, orientation
        return out, poses

    def move(
        self,
        name: str,
        position: Sequence[float],
        velocity: Sequence[float],
        orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        """Put object `name` at `position` [m] with linear `velocity` [m/s] and no spin (a
        moving obstacle, `sandbox.run.motion`: the next physics step starts from there).

        Args:
            name: An object with a body (not a zone; unchecked, for the tick).
            position: (3,) its centre [m].
            velocity: (3,) its linear velocity [m/s].
            orientation: Quaternion (x, y, z, w).
        """
        body, cid = self._bodies[name], self._cid
        pybullet.resetBasePositionAndOrientation(body, position, orientation, physicsClientId=cid)
        pybullet.resetBaseVelocity(body, velocity, (0.0, 0.0, 0.0), physicsClientId=cid)

    def orientation(self, name: str) -> tuple[float, float, float, float]:
        """Quaternion (x, y, z, w) of object `name`'s body."""
        return pybullet.getBasePositionAndOrientation(
            self.body_of(name), physicsClientId=self._cid
        )[1]

    def attach(self, name: str, robot_body_id: int, link: int) -> int:
        """Hold object `name` rigidly to a robot link where it is now (a fixed constraint).

        Args:
            name: The object.
            robot_body_id: Body id of the robot.
            link: Index of the link that holds it.

        Returns:
            The constraint's id, for `detach`.
        """
        client, body = self._client, self.body_of(name)
        link_state = client.getLinkState(robot_body_id, link, computeForwardKinematics=1)
        p_link, q_link = link_state[0], link_state[1]  # the link's inertial frame, in world
        p_obj, q_obj = client.getBasePositionAndOrientation(body)
        p_inv, q_inv = client.invertTransform(p_link, q_link)
        p_link_obj, q_link_obj = client.multiplyTransforms(p_inv, q_inv, p_obj, q_obj)
        constraint = client.createConstraint(
            robot_body_id,
            link,
            body,
            -1,
            pybullet.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            parentFramePosition=p_link_obj,
            childFramePosition=[0.0, 0.0, 0.0],
            parentFrameOrientation=q_link_obj,
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0],
        )
        client.changeConstraint(constraint, maxForce=GRASP_MAX_FORCE)
        return constraint

    def detach(self, constraint: int) -> None:
        """Remove a constraint made by `attach`: the object is free where it is."""
        self._client.removeConstraint(constraint)

    def link_contacts(self, robot_body_id: int, link: int) -> set[str]:
        """Objects touching one link of the robot after the last step (distance <= 0)."""
        touched = set()
        for point in pybullet.getContactPoints(
            bodyA=robot_body_id, linkIndexA=link, physicsClientId=self._cid
        ):
            name = self._names_of.get(point[2])
            if name is not None and point[8] <= 0.0:
                touched.add(name)
        return touched

    def object_contacts(self, name: str, others: Iterable[str]) -> set[str]:
        """Which of `others` object `name` touches after the last step (distance <= 0)."""
        wanted = set(others)
        touched = set()
        for point in pybullet.getContactPoints(bodyA=self._bodies[name], physicsClientId=self._cid):
            other = self._names_of.get(point[2])
            if other in wanted and point[8] <= 0.0:
                touched.add(other)
        return touched

    def contacts(self, robot_body_id: int, names: Iterable[str] | None = None) -> set[str]:
        """Objects in contact with any link of the robot after the last step.

        A contact is a point of Bullet's contact manifolds with a distance <= 0 (touching or
        interpenetrating); manifold points kept at a small positive distance do not count.

        Args:
            robot_body_id: Body id of the robot.
            names: Objects to check; None: all.

        Returns:
            The names of the objects touched.
        """
        wanted = self._wanted(names)
        touched = set()
        for point in pybullet.getContactPoints(bodyA=robot_body_id, physicsClientId=self._cid):
            name = self._names_of.get(point[2])
            if name in wanted and point[8] <= 0.0:
                touched.add(name)
        return touched

    def clearances(
        self,
        robot_body_id: int,
        names: Iterable[str] | None = None,
        max_distance: float = 0.1,
    ) -> dict[str, float]:
        """Smallest distance between any robot link and each object's true geometry.

        Robot links are their collision hulls (without Bullet's margin,
        `ROBOT_COLLISION_MARGIN`), objects their box or sphere (`getClosestPoints`; exact
        for spheres and box faces, up to 0.7 mm too large near a box corner, which Bullet
        rounds by its 1 mm margin).
        Objects farther than `max_distance` from every link are not measured: they get
        `max_distance` itself, a lower bound of their clearance. Cost: `docs/performance.md`,
        "PyBullet's own costs".

        Args:
            robot_body_id: Body id of the robot.
            names: Objects to measure; None: all.
            max_distance: Search radius [m], > 0.

        Returns:
            Clearance per object [m]; negative = interpenetration depth.
        """
        if not max_distance > 0.0:
            raise ConfigError(f"max_distance must be > 0 m, got {max_distance}")
        result = {}
        for name in self._wanted(names):
            points = pybullet.getClosestPoints(
                bodyA=robot_body_id,
                bodyB=self._bodies[name],
                distance=max_distance,
                physicsClientId=self._cid,
            )
            nearest = min((point[8] for point in points), default=math.inf)
            result[name] = min(nearest + ROBOT_COLLISION_MARGIN, max_distance)
        return result

    def ground_clearance(
        self, robot_body_id: int, skip: Iterable[int], max_distance: float = 0.1
    ) -> tuple[float, bool]:
        """How high above the ground the robot's links are, but the `skip`ped ones (its base):
        the smallest distance of their true geometry to the plane z = 0 [m] (negative: below
        it; `max_distance` when none is nearer), and whether any of them touches it (a
        contact point at distance <= 0, as `contacts`)."""
        skipped = frozenset(skip)
        cid, ground = self._cid, self._ground
        points = pybullet.getClosestPoints(
            bodyA=robot_body_id, bodyB=ground, distance=max_distance, physicsClientId=cid
        )
        nearest = min((p[8] for p in points if p[3] not in skipped), default=math.inf)
        touching = any(
            p[3] not in skipped and p[8] <= 0.0
            for p in pybullet.getContactPoints(
                bodyA=robot_body_id, bodyB=ground, physicsClientId=cid
            )
        )
        return min(nearest + ROBOT_COLLISION_MARGIN, max_distance), touching

    def close(self) -> None:
        """Disconnect the PyBullet client; the world is unusable afterwards."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _create_body(self, spec: ObjectSpec) -> int:
        client = self._client
        rgba = [*spec.color, 1.0]
        if spec.shape == "box":
            assert spec.size is not None  # the scene loader requires it of a box
            half = [0.5 * float(s) for s in spec.size]
            collision = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            visual = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=rgba)
        else:
            assert spec.radius is not None  # the scene loader requires it of a sphere
            radius = float(spec.radius)
            collision = client.createCollisionShape(pybullet.GEOM_SPHERE, radius=radius)
            visual = client.createVisualShape(pybullet.GEOM_SPHERE, radius=radius, rgbaColor=rgba)
        body = client.createMultiBody(
            baseMass=float(spec.mass) if spec.movable else 0.0,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=[float(x) for x in spec.position],
        )
        if spec.shape == "sphere":
            client.changeDynamics(
                body,
                -1,
                rollingFriction=SPHERE_ROLLING_FRICTION,
                spinningFriction=SPHERE_SPINNING_FRICTION,
            )
        return body

    def _wanted(self, names: Iterable[str] | None) -> tuple[str, ...]:
        """The bodies among `names` (None: all); zones have none to touch or measure."""
        if names is None:
            return self.names
        names = tuple(names)
        self._check_names(names)
        return tuple(n for n in names if n in self._bodies)

    def _check_names(self, names: Iterable[str]) -> None:
        for name in names:
            if name not in self._bodies and name not in self._zones:
                known = ", ".join(self._bodies) or "(none)"
                raise ConfigError(f"no object {name!r} in the world; objects: {known}")


def _check_object(spec: ObjectSpec) -> None:
    """Raise ConfigError when `spec` lacks what its shape needs or a movable one its mass."""
    if spec.shape not in ("box", "sphere", "zone"):
        raise ConfigError(
            f"object {spec.name!r}: shape must be box, sphere or zone, got {spec.shape!r}"
        )
    if spec.shape == "box" and spec.size is None:
        raise ConfigError(f"object {spec.name!r}: a box needs `size`")
    if spec.shape == "sphere" and spec.radius is None:
        raise ConfigError(f"object {spec.name!r}: a sphere needs `radius`")
    if spec.movable and not spec.mass > 0.0:
        raise ConfigError(f"object {spec.name!r}: a movable object needs a mass > 0 kg")
