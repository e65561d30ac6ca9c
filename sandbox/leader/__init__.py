"""Leader layer: where the operator's reference comes from."""

from sandbox.leader.base import Leader, LeaderSample
from sandbox.leader.scripted import ScriptedLeader

__all__ = ["Leader", "LeaderSample", "ScriptedLeader"]
