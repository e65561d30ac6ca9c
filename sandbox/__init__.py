"""Teleoperation safety sandbox: the IA-ACBF framework on a simulated Franka Panda.

What a plugin needs (`docs/plugins.md`): `LeaderSample`, what a leader's `sample(t)`
returns, and `ConfigError`, what a plugin's factory raises for bad options.
"""

from sandbox.errors import ConfigError
from sandbox.leader.base import LeaderSample

__version__ = "0.1.0"

__all__ = ["ConfigError", "LeaderSample", "__version__"]
