"""The simulated RGB-D camera: a pinhole model, PyBullet's renderer, and a mirror world.

`PinholeCamera` is the camera of a scene's `perception.camera` (`CameraSpec`): its look-at
pose (up = world +z), its intrinsics, and the OpenGL matrices PyBullet renders with, built
from the same numbers so that back-projection is exact. `render` takes one RGB-D `Frame` of
a PyBullet client with `getCameraImage` and the CPU `ER_TINY_RENDERER` (a DIRECT client has no
GPU) and turns the depth buffer into metric depth.

`CameraRig` renders in its own PyBullet client: a mirror world holding the scene's objects
(built by `World`, so their shapes and colours are the simulation's) and the Panda from
pybullet_data. Before a capture the simulation's state is copied into it: a `PoseSnapshot`
(`read_poses`: the objects' base poses and the robot's joint angles). PyBullet keeps the GIL
while it renders, so a rendering thread would stall a loop in the same process: a loop paced
to the wall clock renders in another process (`pipeline.PerceptionProcess`); a headless run
may render in its own. The costs: `docs/perception.md`.

Conventions: pixel (u, v) is column u and row v of the image, row 0 at the top (where in the
pixel the renderer samples: see `PinholeCamera.look_at`); the camera frame is OpenCV's
(x right, y down, z forward along the view axis); `depth` is the z-depth along that axis (not
the distance along the ray), `inf` where the ray meets nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sandbox.errors import ConfigError
from sandbox.follower.base import RobotBody
from sandbox.scene import CameraSpec, ObjectSpec
from sandbox.sim.bullet import pybullet
from sandbox.sim.world import World

#: Near and far clipping planes [m]. The near plane is closer than anything a table camera
#: sees; 5 m reaches well past the workspace. Depth resolution is not the limit: PyBullet's
#: depth buffer is float32, worth ~1e-6 m at 1 m with these planes.
NEAR = 0.05
FAR = 5.0

_UP = np.array([0.0, 0.0, 1.0])
_UP_VERTICAL_VIEW = np.array([1.0, 0.0, 0.0])  # for a camera looking straight down or up


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A pinhole camera: pose, intrinsics and the matrices PyBullet renders with.

    Build it with `from_spec` or `look_at`. Attributes:
        width, height: Image size [px].
        fx, fy: Focal lengths [px] (square pixels: equal).
        cx, cy: Principal point [px], in pixel indices: pixel (u, v) is the ray through
            ((u - cx) / fx, (v - cy) / fy, 1) in the camera frame.
        near, far: Clipping planes [m].
        T_world_camera: (4, 4) pose of the OpenCV camera frame in the world.
        view_matrix, projection_matrix: The 16 column-major floats `getCameraImage` takes.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    near: float
    far: float
    T_world_camera: np.ndarray
    view_matrix: tuple[float, ...]
    projection_matrix: tuple[float, ...]

    @classmethod
    def from_spec(cls, spec: CameraSpec, *, near: float = NEAR, far: float = FAR) -> PinholeCamera:
        """The camera a scene's `perception.camera` describes.

        Args:
            spec: Position, target [m], image size [px] and vertical field of view [deg].
            near: Near clipping plane [m], > 0.
            far: Far clipping plane [m], > near.
        """
        return cls.look_at(
            spec.position,
            spec.target,
            width=spec.width,
            height=spec.height,
            fov_deg=spec.fov_deg,
            near=near,
            far=far,
        )

    @classmethod
    def look_at(
        cls,
        position: np.ndarray | Sequence[float],
        target: np.ndarray | Sequence[float],
        *,
        width: int,
        height: int,
        fov_deg: float,
        near: float = NEAR,
        far: float = FAR,
    ) -> PinholeCamera:
        """A camera at `position` looking at `target`, image up towards world +z.

        A camera looking straight down (or up) has its image up towards world +x instead.

        Args:
            position: (3,) optical centre [m].
            target: (3,) a point on the view axis [m], other than `position`.
            width, height: Image size [px], > 0.
            fov_deg: Vertical field of view [deg], in (0, 180).
            near: Near clipping plane [m], > 0.
            far: Far clipping plane [m], > near.

        Raises:
            ConfigError: On an argument out of its range.
        """
        eye = np.asarray(position, dtype=float)
        forward = np.asarray(target, dtype=float) - eye
        if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
            raise ConfigError(f"width and height must be integers > 0 px, got {width}, {height}")
        if not 0.0 < fov_deg < 180.0:
            raise ConfigError(f"fov_deg must be in (0, 180) deg, got {fov_deg}")
        if not 0.0 < near < far:
            raise ConfigError(f"near and far must satisfy 0 < near < far [m], got {near}, {far}")
        distance = float(np.linalg.norm(forward))
        if not distance > 0.0:
            raise ConfigError(f"target must differ from the camera position, got {eye.tolist()}")
        z_axis = forward / distance  # view axis
        x_axis = np.cross(z_axis, _UP)  # image right
        if np.linalg.norm(x_axis) < 1e-9:
            x_axis = np.cross(z_axis, _UP_VERTICAL_VIEW)
        x_axis /= np.linalg.norm(x_axis)
        y_axis = np.cross(z_axis, x_axis)  # image down
        T_world_camera = np.eye(4)
        T_world_camera[:3, :3] = np.column_stack([x_axis, y_axis, z_axis])
        T_world_camera[:3, 3] = eye
        # OpenGL eye frame: x right, y up, z backwards = OpenCV's frame with y and z flipped.
        T_gl_camera = np.diag([1.0, -1.0, -1.0, 1.0])
        view = T_gl_camera @ np.linalg.inv(T_world_camera)  # world -> OpenGL eye
        fy = 0.5 * height / math.tan(math.radians(fov_deg) / 2.0)
        fx = fy
        projection = np.zeros((4, 4))
        projection[0, 0] = 2.0 * fx / width
        projection[1, 1] = 2.0 * fy / height
        projection[2, 2] = -(far + near) / (far - near)
        projection[2, 3] = -2.0 * far * near / (far - near)
        projection[3, 2] = -1.0
        return cls(
            width=width,
            height=height,
            fx=fx,
            fy=fy,
            # ER_TINY_RENDERER samples each pixel at its corner, rows counted from the bottom,
            # then flips the image: pixel (u, v) sees the image point (u, v + 1), so the
            # principal point is (w / 2, h / 2 - 1) in pixel indices, not the pixel-centre
            # (w / 2 - 0.5, h / 2 - 0.5) (measured: back-projected planes off by 2-4 mm else).
            cx=0.5 * width,
            cy=0.5 * height - 1.0,
            near=float(near),
            far=float(far),
            T_world_camera=_frozen(T_world_camera),
            view_matrix=tuple(view.T.ravel().tolist()),  # column-major
            projection_matrix=tuple(projection.T.ravel().tolist()),
        )

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix [px]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def position(self) -> np.ndarray:
        """(3,) optical centre in the world [m]."""
        return self.T_world_camera[:3, 3].copy()

    def linearize_depth(self, buffer: np.ndarray) -> np.ndarray:
        """Metric z-depth from PyBullet's depth buffer.

        The buffer holds the window depth z_b = (1 + z_ndc) / 2 in [0, 1] of the perspective
        projection; its inverse is z = far near / (far - (far - near) z_b). A pixel whose ray
        meets nothing (z_b = 1, the far plane) gets `inf`.

        Args:
            buffer: (h, w) depth buffer in [0, 1].

        Returns:
            (h, w) float32 z-depth [m].
        """
        z_b = np.asarray(buffer, dtype=np.float64)
        depth = self.far * self.near / (self.far - (self.far - self.near) * z_b)
        depth[z_b >= 1.0] = np.inf
        return depth.astype(np.float32)

    def rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unit view rays through pixels, in the world.

        Args:
            u, v: Pixel column and row [px], same shape (...).

        Returns:
            (..., 3) unit directions in the world frame.
        """
        xyz = self._camera_rays(u, v)
        directions = xyz @ self.T_world_camera[:3, :3].T
        return directions / np.linalg.norm(directions, axis=-1, keepdims=True)

    def backproject(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """World points seen at pixels with their z-depth.

        Args:
            u, v: Pixel column and row [px], same shape (...).
            depth: z-depth of each pixel [m], same shape.

        Returns:
            (..., 3) world points [m].
        """
        p_camera = self._camera_rays(u, v) * np.asarray(depth, dtype=float)[..., None]
        return p_camera @ self.T_world_camera[:3, :3].T + self.T_world_camera[:3, 3]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels and z-depths of world points.

        Args:
            points: (..., 3) world points [m].

        Returns:
            `(uv, depth)`: (..., 2) pixel column and row [px] and (...,) z-depth [m].
        """
        rotation, origin = self.T_world_camera[:3, :3], self.T_world_camera[:3, 3]
        p_camera = (np.asarray(points, dtype=float) - origin) @ rotation  # (..., 3)
        z = p_camera[..., 2]
        uv = np.stack(
            [self.fx * p_camera[..., 0] / z + self.cx, self.fy * p_camera[..., 1] / z + self.cy],
            axis=-1,
        )
        return uv, z

    def _camera_rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(..., 3) rays with unit z in the camera frame."""
        u, v = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(v, dtype=float))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], -1)


@dataclass(frozen=True, eq=False)
class Frame:
    """One RGB-D image.

    Attributes:
        rgb: (h, w, 3) uint8 colour image, row 0 at the top.
        depth: (h, w) float32 z-depth [m], `inf` where nothing was hit.
        camera: The camera that took it.
        t: Time of the world state it shows [s] (the `PoseSnapshot`'s time for a rig).
        segmentation: (h, w) int32 PyBullet body id per pixel (-1: none), when asked for;
            ground truth for tests and debugging, never an input of the detector.
    """

    rgb: np.ndarray
    depth: np.ndarray
    camera: PinholeCamera
    t: float = 0.0
    segmentation: np.ndarray | None = None


def render(
    client_id: int, camera: PinholeCamera, *, t: float = 0.0, segmentation: bool = False
) -> Frame:
    """One RGB-D frame of a PyBullet client with the CPU renderer.

    Args:
        client_id: PyBullet physics client id.
        camera: The camera.
        t: Time stamp stored in the frame [s].
        segmentation: Also return the body id of every pixel.

    Returns:
        The frame. Cost: tens of milliseconds at 320 x 240 (see the module docstring).
    """
    flags = 0 if segmentation else pybullet.ER_NO_SEGMENTATION_MASK
    width, height, rgba, buffer, seg = pybullet.getCameraImage(
        camera.width,
        camera.height,
        camera.view_matrix,
        camera.projection_matrix,
        renderer=pybullet.ER_TINY_RENDERER,
        flags=flags,
        physicsClientId=client_id,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()
    depth = camera.linearize_depth(np.asarray(buffer).reshape(height, width))
    mask = np.asarray(seg, dtype=np.int32).reshape(height, width) if segmentation else None
    return Frame(rgb=rgb, depth=depth, camera=camera, t=float(t), segmentation=mask)


@dataclass(frozen=True, eq=False)
class PoseSnapshot:
    """The simulation state a camera needs: where every object and robot joint is.

    Attributes:
        t: Simulation time [s].
        object_poses: (n, 7) base position [m] and quaternion (x, y, z, w) of each object,
            in the rig's object order.
        joint_positions: The robot's joint positions ([rad], [m] for prismatic fingers) in
            its `RobotBody.joints` order; None without a robot.
    """

    t: float
    object_poses: np.ndarray
    joint_positions: np.ndarray | None = None

    def to_vector(self) -> np.ndarray:
        """Flat float64 vector `[t, n, poses..., m, joints...]` (m joints, 0: no robot), for
        shared memory."""
        joints = self.joint_positions
        return np.concatenate(
            [
                [self.t, len(self.object_poses)],
                np.asarray(self.object_poses, dtype=float).ravel(),
                [0.0] if joints is None else [len(joints), *joints],
            ]
        )

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> PoseSnapshot:
        """The inverse of `to_vector`."""
        n = int(vector[1])
        end = 2 + 7 * n
        m = int(vector[end])
        joints = vector[end + 1 : end + 1 + m] if m else None
        return cls(
            t=float(vector[0]),
            object_poses=np.array(vector[2:end]).reshape(n, 7),
            joint_positions=None if joints is None else np.array(joints),
        )


def snapshot_size(n_objects: int, robot: RobotBody | None) -> int:
    """Length of `PoseSnapshot.to_vector()` for `n_objects` objects and the robot."""
    return 2 + 7 * n_objects + 1 + (len(robot.joints) if robot is not None else 0)


def read_poses(
    world: World, robot: RobotBody | None = None, *, t: float = 0.0, names: Sequence[str] = ()
) -> PoseSnapshot:
    """Copy the camera-relevant state out of the simulation (~30 us here).

    Args:
        world: The simulation's world.
        robot: The robot in it (`Follower.body`); None: no robot.
        t: Simulation time of the state [s].
        names: The objects to copy, in the rig's order; empty: all, in the world's order.

    Returns:
        The snapshot.
    """
    cid = world.client_id
    poses = []
    for name in names or world.names:
        position, orientation = pybullet.getBasePositionAndOrientation(
            world.body_of(name), physicsClientId=cid
        )
        poses.append((*position, *orientation))
    joints = None
    if robot is not None:
        states = pybullet.getJointStates(robot.body_id, robot.joints, physicsClientId=cid)
        joints = np.array([state[0] for state in states])
    return PoseSnapshot(
        t=float(t), object_poses=np.array(poses).reshape(-1, 7), joint_positions=joints
    )


class CameraRig:
    """A camera over a mirror world, posed from the simulation's state before each capture.

    The mirror holds the scene's objects (built by `World`, so their shapes and colours match
    the simulation) and, given a `robot`, the same robot model at the origin, as the follower
    loads it. It never steps physics; `set_poses` places its bodies. A payload the follower
    hangs from the hand (Experiment 1) is not mirrored.

    Args:
        objects: The scene's objects.
        spec: The scene's camera.
        robot: The robot to mirror (`Follower.body`: its URDF and joints); it occludes the
            balls and costs ~27 ms more per capture. None: no robot.
        near, far: Clipping planes [m], see `NEAR`, `FAR`.
    """

    def __init__(
        self,
        objects: Sequence[ObjectSpec],
        spec: CameraSpec,
        *,
        robot: RobotBody | None,
        near: float = NEAR,
        far: float = FAR,
    ) -> None:
        self._camera = PinholeCamera.from_spec(spec, near=near, far=far)
        self._world = World(objects, dt_physics=1.0)  # never stepped
        self._cid = self._world.client_id
        self._objects = tuple(o for o in objects if o.shape != "zone")  # a zone shows nothing
        self._bodies = [self._world.body_of(spec.name) for spec in self._objects]
        self._robot: int | None = None
        self._joints = robot.joints if robot is not None else ()
        if robot is not None:
            self._robot = pybullet.loadURDF(
                robot.urdf, [0.0, 0.0, 0.0], useFixedBase=True, physicsClientId=self._cid
            )

    @property
    def camera(self) -> PinholeCamera:
        """The camera."""
        return self._camera

    @property
    def world(self) -> World:
        """The mirror world (for tests: place bodies in it directly)."""
        return self._world

    @property
    def names(self) -> tuple[str, ...]:
        """Object names, in the order of `PoseSnapshot.object_poses`."""
        return tuple(spec.name for spec in self._objects)

    @property
    def robot_body_id(self) -> int | None:
        """Body id of the mirrored robot, None without it."""
        return self._robot

    def set_poses(self, poses: PoseSnapshot) -> None:
        """Place the mirror's objects and robot as in the snapshot (10-40 us here).

        Raises:
            ConfigError: When the snapshot's object count differs from the rig's.
        """
        if len(poses.object_poses) != len(self._bodies):
            raise ConfigError(
                f"the snapshot holds {len(poses.object_poses)} objects, the rig"
                f" {len(self._bodies)}: take it with read_poses(..., names=rig.names)"
            )
        cid = self._cid
        for body, pose in zip(self._bodies, poses.object_poses.tolist(), strict=True):
            pybullet.resetBasePositionAndOrientation(body, pose[:3], pose[3:], physicsClientId=cid)
        if self._robot is not None and poses.joint_positions is not None:
            for joint, angle in zip(self._joints, poses.joint_positions.tolist(), strict=True):
                pybullet.resetJointState(self._robot, joint, angle, physicsClientId=cid)

    def capture(self, t: float = 0.0, *, segmentation: bool = False) -> Frame:
        """Render the mirror as it stands (tens of ms: keep it off the control tick).

        Args:
            t: Time stamp of the frame [s], normally the snapshot's.
            segmentation: Also return the body id of every pixel (ground truth).
        """
        return render(self._cid, self._camera, t=t, segmentation=segmentation)

    def capture_poses(self, poses: PoseSnapshot, *, segmentation: bool = False) -> Frame:
        """`set_poses(poses)` then `capture(poses.t)`."""
        self.set_poses(poses)
        return self.capture(poses.t, segmentation=segmentation)

    def close(self) -> None:
        """Disconnect the mirror's client."""
        self._world.close()

    def __enter__(self) -> CameraRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
