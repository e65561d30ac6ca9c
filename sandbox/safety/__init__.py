"""The safety layer: virtual proxy, barrier QP (OSQP) and IA-ACBF. Pure numpy + osqp.

from sandbox.safety import Boundary, SafetyConfig, SafetyLayer
"""

from sandbox.safety.barrier import Boundary, barrier_rows
from sandbox.safety.config import SafetyConfig
from sandbox.safety.intention import Events
from sandbox.safety.layer import SafetyLayer, StepResult

__all__ = ["Boundary", "Events", "SafetyConfig", "SafetyLayer", "StepResult", "barrier_rows"]
