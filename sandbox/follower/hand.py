"""The Panda hand's collision model: spheres in the tool frame, fitted to its collision meshes.

The safety layer's physical barriers keep the robot's hand and fingers, not only its tool
point, off the objects and the table. They see the hand as spheres fixed in the tool frame
(origin at the tool point `panda_grasptarget`, axes the hand's: z along the fingers, world
down when the gripper points down, y the fingers' opening); each finger's spheres move with
the gripper's opening q [m] (0 closed, 0.04 open), along +y for the left finger and -y for
the right one.

The spheres are fitted to pybullet_data's collision meshes of the hand and the finger (the
convex hulls PyBullet collides with) by `fit`: every candidate centre on a grid inside the
hull gets the radius that puts its sphere `bulge` [m] beyond the hull at most (its depth
inside the hull plus `bulge`), and a greedy cover picks candidates until every sample of the
hull's surface lies within `tolerance` of a sphere; every radius then grows by the margin
PyBullet's collision adds to a hull (`BULLET_MARGIN`). So the spheres contain PyBullet's
surface of the hand to `tolerance` and stick out of it by `bulge` at most; the finger pads' inner faces stay
free, so a ball between the open pads is not touched by the model (`tests/test_hand.py`).
`python -m sandbox.follower.hand` fits them again and writes `HAND_SPHERES` (the fit takes a
few seconds, so the package ships its result).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sandbox.safety.physical import CollisionModel
from sandbox.sim.world import ROBOT_COLLISION_MARGIN

HAND_SPHERES = Path(__file__).parent / "panda_hand_spheres.json"

#: Where the meshes sit: the tool point is 0.105 m from the hand's origin along its z, each
#: finger's origin 0.0584 m (`panda.urdf`, joints panda_grasptarget_hand and
#: panda_finger_joint1/2).
TOOL_IN_HAND = np.array([0.0, 0.0, 0.105])
FINGER_IN_HAND = np.array([0.0, 0.0, 0.0584])
MAX_OPENING = 0.04  # [m] per finger

HAND_BULGE = 0.006  # [m] how far the hand's spheres may stick out of its hull
FINGER_BULGE = 0.004  # [m] the fingers'
TOLERANCE = 0.0008  # [m] how far a surface sample may lie outside the spheres
#: [m] PyBullet collides with a convex hull grown by this margin (its closest points lie
#: 1.0 mm beyond the hull's faces, measured): the spheres are grown by it too.
BULLET_MARGIN = ROBOT_COLLISION_MARGIN


@dataclass(frozen=True)
class SphereModel:
    """The hand as spheres in the tool frame.

    Attributes:
        hand: (k, 4) centres [m] and radii [m] of the hand's spheres.
        finger: (f, 4) the left finger's spheres in its own frame at opening 0 (the right
            finger's are these turned half a turn about z).
    """

    hand: np.ndarray
    finger: np.ndarray

    def spheres(self, opening: float) -> np.ndarray:
        """(k + 2f, 4) every sphere in the tool frame at finger opening `opening` [m]."""
        left = self.finger.copy()
        left[:, :3] += FINGER_IN_HAND - TOOL_IN_HAND + np.array([0.0, opening, 0.0])
        right = self.finger.copy()
        right[:, :2] *= -1.0  # half a turn about z
        right[:, :3] += FINGER_IN_HAND - TOOL_IN_HAND - np.array([0.0, opening, 0.0])
        hand = self.hand.copy()
        hand[:, :3] -= TOOL_IN_HAND
        return np.concatenate([hand, left, right])


#: [m] how far from the fingers' plane (the hand's x) a ball's centre may lie and still
#: count as between the pads (`CollisionModel.gap`)
GAP_HALF_WIDTH = 0.02
#: The tool frame in the yaw-0 frame (`downward_orientation` at yaw 0: Rx(pi)).
TOOL_AXES = np.diag([1.0, -1.0, -1.0])


def collision_model(path: Path = HAND_SPHERES) -> CollisionModel:
    """The shipped fit as the physical barriers take it (`safety.physical.CollisionModel`):
    every sphere in the yaw-0 frame (the tool frame pointing down), the fingers' moving
    along their opening, and the gap between the pads."""
    model = load(path)
    hand = model.hand.copy()
    hand[:, :3] -= TOOL_IN_HAND
    left = model.finger.copy()
    left[:, :3] += FINGER_IN_HAND - TOOL_IN_HAND
    right = model.finger.copy()
    right[:, :2] *= -1.0  # half a turn about z
    right[:, :3] += FINGER_IN_HAND - TOOL_IN_HAND
    rows = []
    for spheres, direction in ((hand, 0.0), (left, 1.0), (right, -1.0)):
        centres = spheres[:, :3] @ TOOL_AXES.T
        moves = np.tile(TOOL_AXES @ np.array([0.0, direction, 0.0]), (len(spheres), 1))
        rows.append(np.column_stack([centres, spheres[:, 3], moves]))
    spheres = np.concatenate(rows)
    fingers = spheres[len(hand) :]
    gap = (
        GAP_HALF_WIDTH,
        float(np.min(fingers[:, 2] - fingers[:, 3])),
        float(np.max(fingers[:, 2] + fingers[:, 3])),
    )
    return CollisionModel(spheres, gap, MAX_OPENING)


def load(path: Path = HAND_SPHERES) -> SphereModel:
    """The shipped fit."""
    data = json.loads(path.read_text())
    return SphereModel(hand=np.array(data["hand"], float), finger=np.array(data["finger"], float))


def collision_hull(name: str):  # -> trimesh.Trimesh
    """The convex hull PyBullet collides with for `hand` or `finger`, in its link frame."""
    import pybullet_data
    import trimesh

    path = (
        Path(pybullet_data.getDataPath()) / "franka_panda" / "meshes" / "collision" / f"{name}.obj"
    )
    mesh: trimesh.Trimesh = trimesh.load(path, force="mesh")  # type: ignore[assignment]
    return mesh.convex_hull


def fit(
    hull,
    *,
    bulge: float,
    tolerance: float = TOLERANCE,
    margin: float = BULLET_MARGIN,
    grid: float = 0.004,
    spacing: float = 0.0015,
) -> np.ndarray:
    """Spheres covering a convex hull's surface, none sticking out of it by more than `bulge`.

    Args:
        hull: A convex trimesh.
        bulge: The most a sphere may extend beyond the hull [m].
        tolerance: How far a surface sample may lie outside every sphere [m].
        margin: How much the collision engine grows the hull [m]; the spheres too.
        grid: Spacing of the candidate centres inside the hull [m].
        spacing: Every point of the surface lies within this of a sample [m]; the spheres
            hold the whole surface to `tolerance` plus this.

    Returns:
        (k, 4) centres and radii [m], largest first.
    """
    from scipy.spatial import cKDTree

    samples = _surface(hull, spacing)
    normals, offsets = (
        hull.face_normals,
        -np.einsum("ij,ij->i", hull.face_normals, hull.triangles[:, 0]),
    )
    low, high = hull.bounds
    axes = [np.arange(lo + grid / 2, hi, grid) for lo, hi in zip(low, high, strict=True)]
    candidates = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    depth = -(candidates @ normals.T + offsets).max(axis=1)  # distance to the nearest face
    inside = depth > 0.0
    candidates, depth = candidates[inside], depth[inside]
    radii = depth + bulge + margin
    tree = cKDTree(samples)
    covers = tree.query_ball_point(candidates, radii - margin + tolerance)
    uncovered = np.ones(len(samples), dtype=bool)
    chosen: list[int] = []
    counts = np.array([len(c) for c in covers])
    while uncovered.any():
        best = int(np.argmax(counts))
        if counts[best] == 0:
            raise RuntimeError("the candidates cannot cover the hull: use a finer grid")
        chosen.append(best)
        newly = np.array(covers[best], dtype=int)
        newly = newly[uncovered[newly]]
        uncovered[newly] = False
        for i in np.flatnonzero(counts):  # each candidate's count of what is still uncovered
            if i != best:
                counts[i] = int(np.count_nonzero(uncovered[covers[i]]))
        counts[best] = 0
    spheres = np.column_stack([candidates[chosen], radii[chosen]])
    return spheres[np.argsort(-spheres[:, 3])]


def _surface(hull, spacing: float) -> np.ndarray:
    """Points of the hull's surface such that every point of it lies within `spacing` of
    one: a barycentric grid on every face, as fine as the face's longest edge needs."""
    points = [hull.vertices]
    for a, b, c in hull.triangles:
        longest = max(np.linalg.norm(b - a), np.linalg.norm(c - b), np.linalg.norm(a - c))
        n = max(int(np.ceil(longest / spacing)), 1)
        i, j = np.triu_indices(n + 1)  # i <= j: (i, j - i) with i + (j - i) <= n
        u, v = i / n, (j - i) / n
        points.append(a + np.outer(u, b - a) + np.outer(v, c - a))
    return np.concatenate(points)


def main() -> None:
    """Fit the spheres again and write `HAND_SPHERES`."""
    hand = fit(collision_hull("hand"), bulge=HAND_BULGE)
    finger = fit(collision_hull("finger"), bulge=FINGER_BULGE, grid=0.002)
    data = {
        "about": "the Panda hand's collision spheres (sandbox/follower/hand.py): centres and "
        "radii [m], the hand in its link frame, the left finger in its own at opening 0",
        "hand_bulge_m": HAND_BULGE,
        "finger_bulge_m": FINGER_BULGE,
        "tolerance_m": TOLERANCE,
        "margin_m": BULLET_MARGIN,
        "hand": np.round(hand, 6).tolist(),
        "finger": np.round(finger, 6).tolist(),
    }
    HAND_SPHERES.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {HAND_SPHERES}: {len(hand)} hand spheres, 2 x {len(finger)} finger spheres")


if __name__ == "__main__":
    main()
