"""Judging a run: what the robot touched and how close it came (per tick), and the task.

The safety layer never sees these: they use the objects' roles and true geometry, which are
for judging only (the layer sees boundaries alone).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sandbox.run.handling import ObjectHandling
from sandbox.run.tick import Tick
from sandbox.scene import ObjectSpec, Scene
from sandbox.sim.world import World


class ContactJudge:
    """Per-tick clearance and contact of the robot with every object and with the table
    (the ground, its base's links left out), on true geometry.

    A listener of the control loop, after the object handling. An object held in the
    gripper (`handling.held`) is left out of the clearances while held (nan), and its own
    contacts count as the robot's: a held ball touching an obstacle is a collision
    (`docs/metrics.md`). A zone has no body: it is judged on the tool point at the start of
    the tick, against its safety sphere (entering it is a contact).

    Args:
        world: The world.
        body_id: The robot's body id in it.
        objects: The objects to judge.
        steps: Ticks of the run (rows of `clearance` and `contact`).
        handling: The run's object handling, if any (who holds what).
        base_links: The robot's links that stand on the ground, left out of the table's
            clearance and contacts (`RobotBody.base_links`).
    """

    MAX_DISTANCE = 0.1  # [m] clearances beyond this are recorded as this (a lower bound)

    def __init__(
        self,
        world: World,
        body_id: int,
        objects: Sequence[ObjectSpec],
        steps: int,
        handling: ObjectHandling | None = None,
        base_links: tuple[int, ...] = (-1,),
    ) -> None:
        self.world, self.body_id = world, body_id
        self.names = tuple(o.name for o in objects if o.shape != "zone")
        self.zones = {
            o.name: (tuple(o.position.tolist()), float(o.boundary_radius or 0.0))
            for o in objects
            if o.shape == "zone"
        }
        self.handling = handling
        every = (*self.names, *self.zones)
        self.clearance = {name: np.full(steps, np.nan) for name in every}
        self.contact = {name: np.zeros(steps, dtype=bool) for name in every}
        self.base_links = base_links
        self.table_clearance = np.full(steps, np.nan)  # (k,) [m], the links but the base
        self.table_contact = np.zeros(steps, dtype=bool)

    def __call__(self, tick: Tick) -> None:
        k = tick.k
        held = self.handling.held if self.handling is not None else None
        names = self.names if held is None else tuple(n for n in self.names if n != held)
        clearances = self.world.clearances(self.body_id, names, self.MAX_DISTANCE)
        touching = self.world.contacts(self.body_id, names)
        if held is not None:
            touching |= self.world.object_contacts(held, names)
        for name in names:
            self.clearance[name][k] = clearances[name]
            self.contact[name][k] = name in touching
        for name, (center, radius) in self.zones.items():
            depth = math.dist(tick.p_follower, center) - radius
            self.clearance[name][k] = min(depth, self.MAX_DISTANCE)
            self.contact[name][k] = depth < 0.0
        if k < len(self.table_clearance):  # the run's steps (a caller may tick on past them)
            height, on_table = self.world.ground_clearance(
                self.body_id, self.base_links, self.MAX_DISTANCE
            )
            self.table_clearance[k], self.table_contact[k] = height, on_table


#: A movable object whose centre ends outside the table is dropped: beyond this distance
#: past the objects' start area (their bounding box in x-y) or below the ground [m].
TABLE_MARGIN = 0.25


def judge_sort_halves(scene: Scene, positions: dict[str, np.ndarray]) -> bool:
    """The `sort_halves` task (`docs/scenes.md`): at the end, the movable objects on each
    side of the split share one colour and none was dropped off the table.

    "Off the table": a centre below z = 0 (fell through or off the ground plane) or more
    than `TABLE_MARGIN` in x or y outside the box spanned by the objects' start positions.

    Args:
        scene: The scene; its task is `sort_halves`.
        positions: Final centre of every movable object, (3,) [m].

    Returns:
        Whether the task succeeded.
    """
    task = scene.task
    if task is None or task.kind != "sort_halves":
        raise ValueError(f"scene {scene.name!r} has no sort_halves task")
    axis = "xy".index(task.axis)
    movable = [o for o in scene.objects if o.movable]
    if not movable:
        return True
    start = np.array([o.position for o in movable])  # (m, 3)
    low, high = start[:, :2].min(axis=0) - TABLE_MARGIN, start[:, :2].max(axis=0) + TABLE_MARGIN
    sides: dict[bool, set[tuple]] = {False: set(), True: set()}
    for o in movable:
        p = np.asarray(positions[o.name], dtype=float)
        if p[2] < 0.0 or np.any(p[:2] < low) or np.any(p[:2] > high):
            return False
        sides[bool(p[axis] > task.split)].add(tuple(np.round(o.color, 6)))
    return all(len(colours) <= 1 for colours in sides.values())
