"""An example plugin for the teleoperation safety sandbox (docs/plugins.md of the sandbox).

It adds, through the entry points in its `pyproject.toml`:

- the leader kind `circle` (`sandbox_plugin_example.leaders.make_circle`): a reference
  that goes from the run's start point to a horizontal circle and around it;
- the safety method `velocity-damper` (`sandbox_plugin_example.methods.make_velocity_damper`):
  a closed-form, per-boundary safety filter by velocity damping, a baseline to compare the
  barrier-QP methods (`cbf`, `ia-acbf`) against.

Units are SI throughout: metres, seconds, kilograms, newtons. Vectors are numpy arrays of
shape (3,) in the world frame; per-boundary quantities have one row per boundary.
"""

from __future__ import annotations

from sandbox_plugin_example.leaders import CircleLeader, make_circle
from sandbox_plugin_example.methods import VelocityDamper, make_velocity_damper

__version__ = "0.1.0"

__all__ = ["CircleLeader", "VelocityDamper", "__version__", "make_circle", "make_velocity_damper"]
