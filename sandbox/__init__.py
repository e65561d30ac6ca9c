"""Teleoperation safety sandbox: the IA-ACBF framework on a simulated Franka Panda."""

__version__ = "0.1.0"
