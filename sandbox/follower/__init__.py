"""Followers: the robots that track the safety layer's proxy (the Panda: `docs/follower.md`).

`panda` (PyBullet) and `point2d` (Simulation 1) are imported from their modules, so that
a point2d run never loads the simulator.
"""
