"""The 3-D scene of the page: the Panda, the objects, the safety spheres, the proxy, the gizmo.

The viewer never runs physics: every pose comes from the loop's snapshots. The Panda is drawn
from pybullet_data's own visual meshes, one frame per link posed from the snapshot, so the
page shows exactly the robot the loop simulates. An orange arrow at the tool shows the haptic
feedback force (what the safety layer takes from the operator, `sandbox.leader.feedback`);
the gizmo is hidden when a device or a recording drives the scene. Every object with a body
has a gizmo of its own too, shown by the panel's "move objects" toggle (`sandbox.run.motion`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh
import viser

from sandbox.follower.kernel import urdf_attribute
from sandbox.registry import LEADERS, ROBOTS
from sandbox.run.session import reference_path
from sandbox.scene import Scene
from sandbox.ui.engine import gizmo_drives
from sandbox.ui.snapshot import Snapshot

#: Boundary colours (r, g, b) on the page, from what the method decided, not from the
#: tick's transient intention (which a shaking hand flips every few ticks): at its initial
#: radius the colour goes from `idle` to `confident` with the confidence c_t, in
#: BOUNDARY_LEVELS steps; with Delta h > 0 it is `shrunk` while c_t > c1 (eq. 20 holds or
#: grows Delta h) and `recovering` once c_t <= c1 (Delta h comes back down).
BOUNDARY_COLORS = {
    "idle": (90, 140, 220),
    "confident": (245, 180, 30),
    "shrunk": (60, 190, 90),
    "recovering": (235, 110, 40),
}
BOUNDARY_LEVELS = 4
BOUNDARY_OPACITY = 0.22
FEEDBACK_COLOR = (245, 130, 20)
#: The collision spheres (the panel's toggle), and the proxy, while no physical barrier acts
#: and while one does.
COLLISION_COLOR = (90, 160, 230)
COLLISION_OPACITY = 0.35
PROXY_COLOR = (230, 30, 200)
ACTING_COLOR = (230, 50, 30)
FEEDBACK_M_PER_N = 0.02  # arrow length per newton of feedback force [m/N]: 5 N is 10 cm
FEEDBACK_MIN_N = 0.05  # smaller forces are not drawn [N]


def _wxyz(xyzw: np.ndarray) -> tuple[float, float, float, float]:
    x, y, z, w = (float(v) for v in xyzw)
    return w, x, y, z


def _rgb(color: tuple[float, float, float]) -> tuple[int, int, int]:
    r, g, b = color
    return int(round(255 * r)), int(round(255 * g)), int(round(255 * b))


def urdf_visuals(urdf: str | Path) -> list[tuple[int, Path, np.ndarray]]:
    """(snapshot link row, mesh file, 4x4 visual origin) of every link of a URDF with a mesh.

    Row 0 is the base (the root link), row i + 1 is PyBullet link i (joint i's child).
    """
    urdf = Path(urdf)
    root = ET.parse(urdf).getroot()
    children = [urdf_attribute(j, "link", "child") for j in root.findall("joint")]
    base = next(
        urdf_attribute(link, "name")
        for link in root.findall("link")
        if urdf_attribute(link, "name") not in children
    )
    order = [base, *children]
    visuals = []
    for link in root.findall("link"):
        visual = link.find("visual")
        mesh = None if visual is None else visual.find("geometry/mesh")
        if visual is None or mesh is None:
            continue
        origin = visual.find("origin")
        xyz = np.zeros(3) if origin is None else np.array(origin.get("xyz", "0 0 0").split(), float)
        rpy = np.zeros(3) if origin is None else np.array(origin.get("rpy", "0 0 0").split(), float)
        roll, pitch, yaw = rpy
        transform = trimesh.transformations.euler_matrix(roll, pitch, yaw, axes="sxyz")
        transform[:3, 3] = xyz
        path = urdf.parent / urdf_attribute(mesh, "filename").removeprefix("package://")
        visuals.append((order.index(urdf_attribute(link, "name")), path, transform))
    return visuals


def gizmo_wxyz(yaw: float) -> tuple[float, float, float, float]:
    """The gizmo's orientation for the gripper's yaw [rad]: a turn about world z."""
    return math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)


class SceneView:
    """Everything drawn in the 3-D view, built from a scene and moved by snapshots.

    Args:
        server: The viser server.
        scene: The scene shown.
        gizmo_start: (3,) where the transform gizmo starts [m].
    """

    def __init__(self, server: viser.ViserServer, scene: Scene, gizmo_start: np.ndarray) -> None:
        self.server, self.scene = server, scene
        api = server.scene
        server.initial_camera.position = (1.05, -0.7, 0.62)
        server.initial_camera.look_at = (0.42, 0.0, 0.18)
        api.add_grid(
            "/ground",
            width=1.6,
            height=1.6,
            cell_size=0.1,
            section_size=0.5,
            position=(0.4, 0.0, 0.0),
        )
        self.links: dict[int, viser.FrameHandle] = {}
        robot = ROBOTS[scene.robot]
        if robot.urdf is not None:  # the robot's visual meshes, one frame per link
            for row, path, transform in urdf_visuals(robot.urdf()):
                if row not in self.links:
                    self.links[row] = api.add_frame(f"/panda/link{row}", show_axes=False)
                # force="mesh" makes it a Trimesh; trimesh annotates load() as any Geometry
                mesh: trimesh.Trimesh = trimesh.load(path, force="mesh")  # type: ignore[assignment]
                mesh.apply_transform(transform)
                api.add_mesh_trimesh(f"/panda/link{row}/{path.stem}", mesh)
        self.objects: dict[str, viser.IcosphereHandle | viser.BoxHandle] = {}
        for o in scene.objects:
            name = f"/objects/{o.name}"
            handle: viser.IcosphereHandle | viser.BoxHandle
            if o.shape == "zone":  # no body: its safety sphere is all there is to draw
                continue
            if o.shape == "sphere":
                assert o.radius is not None  # the scene loader requires it of a sphere
                handle = api.add_icosphere(
                    name, radius=float(o.radius), color=_rgb(o.color), position=tuple(o.position)
                )
            else:
                assert o.size is not None  # the scene loader requires it of a box
                handle = api.add_box(
                    name, color=_rgb(o.color), dimensions=tuple(o.size), position=tuple(o.position)
                )
            self.objects[o.name] = handle
        self.spheres = []
        for o in scene.objects:
            if o.boundary_radius is None:
                continue
            self.spheres.append(
                api.add_icosphere(
                    f"/boundaries/{o.name}",
                    radius=1.0,
                    scale=float(o.boundary_radius),
                    color=BOUNDARY_COLORS["idle"],
                    opacity=BOUNDARY_OPACITY,
                    position=tuple(o.position),
                    cast_shadow=False,
                    receive_shadow=False,
                )
            )
        self._colors = [BOUNDARY_COLORS["idle"]] * len(self.spheres)
        self._levels = [0] * len(self.spheres)  # the confidence ramp's, shown
        self._c1 = [  # each boundary's eq. (20) threshold
            float(o.adaptation.get("c1", scene.safety.c1) or scene.safety.c1)
            for o in scene.objects
            if o.boundary_radius is not None
        ]
        self.proxy = api.add_icosphere("/proxy", radius=0.008, color=PROXY_COLOR)
        self._acting = False
        # The collision spheres where the physical barriers see them: on the proxy, turned
        # by its yaw, the fingers' moving with the opening (`safety.physical`).
        self.collision = api.add_frame("/collision", show_axes=False, visible=False)
        self._fingers: list[tuple[viser.FrameHandle, np.ndarray]] = []
        self._collision_spheres: list[viser.IcosphereHandle] = []
        model = None if robot.collision is None else robot.collision()
        if model is not None:
            groups: dict[tuple[float, float, float], list[np.ndarray]] = {}
            for sphere in model.spheres:
                x, y, z = sphere[4:7].tolist()
                groups.setdefault((x, y, z), []).append(sphere)
            for g, (direction, spheres) in enumerate(groups.items()):
                frame = api.add_frame(f"/collision/part{g}", show_axes=False)
                if any(direction):
                    self._fingers.append((frame, np.array(direction)))
                for i, sphere in enumerate(spheres):
                    self._collision_spheres.append(
                        api.add_icosphere(
                            f"/collision/part{g}/sphere{i}",
                            radius=float(sphere[3]),
                            color=COLLISION_COLOR,
                            opacity=COLLISION_OPACITY,
                            position=tuple(sphere[:3].tolist()),
                            cast_shadow=False,
                            receive_shadow=False,
                        )
                    )
        self._opening_drawn = math.nan
        self.tool = api.add_frame("/tool", axes_length=0.04, axes_radius=0.002)
        self.reference = api.add_icosphere(
            "/reference", radius=0.006, color=(40, 40, 40), opacity=0.6
        )
        scripted = LEADERS[scene.leader.kind].path is not None
        points = reference_path(scene)
        if scripted and len(points) > 1:
            segments = np.stack([points[:-1], points[1:]], axis=1)
            api.add_line_segments(
                "/reference_path", segments, colors=(120, 120, 120), thickness=0.003
            )
        self.gizmo = api.add_transform_controls(  # turned about z only (`gizmo_wxyz`)
            "/gizmo",
            scale=0.15,
            wxyz=gizmo_wxyz(ROBOTS[scene.robot].yaw(scene)),
            position=tuple(gizmo_start),
            depth_test=False,
            visible=gizmo_drives(scene),
        )
        # One gizmo per object with a body, shown by the panel's "move objects" toggle.
        self.object_gizmos = {
            o.name: api.add_transform_controls(
                f"/object_gizmos/{o.name}",
                scale=0.09,
                disable_rotations=True,
                position=tuple(o.position),
                depth_test=False,
                visible=False,
            )
            for o in scene.objects
            if o.shape != "zone" and robot.simulated  # bodies the loop can move
        }
        self._drawn = np.full((len(scene.objects), 7), np.nan)  # the object poses on the page
        self.feedback = api.add_arrows(
            "/feedback",
            np.zeros((1, 2, 3)),
            FEEDBACK_COLOR,
            shaft_radius=0.002,
            head_radius=0.005,
            head_length=0.012,
            visible=False,
        )

    def update(self, snap: Snapshot) -> None:
        """Move everything to the snapshot's state (call at the viewer's rate)."""
        with self.server.atomic():
            for row, frame in self.links.items():
                pose = snap.links[row]
                frame.position, frame.wxyz = tuple(pose[:3]), _wxyz(pose[3:])
            for i, o in enumerate(self.scene.objects):  # pushed, carried, dragged, on a path
                pose = snap.objects[i]
                if o.name in self.objects and not np.array_equal(pose, self._drawn[i]):
                    self.objects[o.name].position = tuple(pose[:3])
                    self.objects[o.name].wxyz = _wxyz(pose[3:])
                    self._drawn[i] = pose
            delta_h, confidence = snap.boundary("delta_h"), snap.boundary("confidence")
            for i, sphere in enumerate(self.spheres):
                sphere.position = tuple(snap.boundaries[i, 0:3])
                sphere.scale = max(float(snap.boundary("radius")[i]), 1e-4)
                color, self._levels[i] = boundary_color(
                    float(confidence[i]), float(delta_h[i]), self._c1[i], self._levels[i]
                )
                if color != self._colors[i]:
                    sphere.color = color
                    self._colors[i] = color
            self.proxy.position = tuple(snap.vectors["p_proxy"])
            acting = bool(snap.status["physical"])
            if acting != self._acting:  # a physical barrier shapes the input: marked red
                self.proxy.color = ACTING_COLOR if acting else PROXY_COLOR
                for sphere in self._collision_spheres:
                    sphere.color = ACTING_COLOR if acting else COLLISION_COLOR
                self._acting = acting
            if self.collision.visible:
                self.collision.position = tuple(snap.vectors["p_proxy"])
                self.collision.wxyz = gizmo_wxyz(snap.status["yaw"])
                opening = snap.status["opening"]
                if opening != self._opening_drawn:
                    for frame, direction in self._fingers:
                        frame.position = tuple((opening * direction).tolist())
                    self._opening_drawn = opening
            self.tool.position = tuple(snap.vectors["p_tool"])
            self.reference.position = tuple(snap.vectors["p_reference"])
            self._draw_feedback(snap.vectors["p_tool"], snap.vectors["f_feedback"])

    @property
    def has_collision(self) -> bool:
        """The robot has collision spheres to show (not a point)."""
        return bool(self._collision_spheres)

    def show_collision(self, shown: bool) -> None:
        """Show or hide the collision spheres (drawn from the next `update`)."""
        self.collision.visible = shown

    def show_object_gizmos(self, shown: bool, snap: Snapshot | None) -> None:
        """Show or hide the objects' gizmos; shown, each is put on its object (`snap`'s pose,
        else where the scene puts it)."""
        with self.server.atomic():
            for i, o in enumerate(self.scene.objects):
                gizmo = self.object_gizmos.get(o.name)
                if gizmo is None:
                    continue
                if shown:
                    gizmo.position = tuple(snap.objects[i, :3] if snap is not None else o.position)
                gizmo.visible = shown

    def _draw_feedback(self, p_tool: np.ndarray, force: np.ndarray) -> None:
        """The feedback force as an arrow from the tool point, FEEDBACK_M_PER_N long per N."""
        shown = bool(np.linalg.norm(force) >= FEEDBACK_MIN_N)
        if shown:
            self.feedback.points = np.array(
                [[p_tool, p_tool + FEEDBACK_M_PER_N * force]], dtype=np.float32
            )
        if shown != self.feedback.visible:
            self.feedback.visible = shown


def boundary_color(
    confidence: float, delta_h: float, c1: float, level: int = 0
) -> tuple[tuple[int, int, int], int]:
    """A boundary's colour on the page (`BOUNDARY_COLORS`) from its confidence c_t [-], its
    Delta h [m] and its threshold c1 [-], and the ramp's level (0 to BOUNDARY_LEVELS) to
    show next time. `level` is the one shown now: it moves only when c_t is more than
    three quarters of a step past it, so a confidence that hovers shows one colour."""
    scaled = min(max(confidence, 0.0), 1.0) * BOUNDARY_LEVELS
    if abs(scaled - level) > 0.75:
        level = round(scaled)
    if delta_h > 1e-6:
        return BOUNDARY_COLORS["shrunk" if confidence > c1 else "recovering"], level
    share = level / BOUNDARY_LEVELS
    idle, confident = BOUNDARY_COLORS["idle"], BOUNDARY_COLORS["confident"]
    r, g, b = (round(a + share * (c - a)) for a, c in zip(idle, confident, strict=True))
    return (r, g, b), level
