"""Leader layer: where the operator's reference comes from.

`base.Leader` is the interface every source implements; the sources are `scripted`,
`serial` and `haption` (devices on an I/O thread, `device`), `replay` (a recording) and the
browser's gizmo (`sandbox.ui.engine.GizmoLeader`). `runner.build_leader` builds a scene's.
The device modules are imported where they are used, so pyserial and ctypes load only then.
"""

from sandbox.leader.base import Leader, LeaderSample, close_leader, leader_faults
from sandbox.leader.scripted import ScriptedLeader

__all__ = ["Leader", "LeaderSample", "ScriptedLeader", "close_leader", "leader_faults"]
