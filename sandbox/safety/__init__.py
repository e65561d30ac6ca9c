"""The safety layer: virtual proxy, barrier QP (OSQP) and IA-ACBF. numpy + osqp.

    from sandbox.safety import Boundary, SafetyConfig, SafetyLayer

The per-tick arithmetic runs in a kernel (`kernel.py`): the Python `PyKernel`, or its C
transcription `_kernel.Kernel` when built (same interface, same floats);
`SANDBOX_PURE_PYTHON=1` selects the Python one.
"""

from sandbox.registry import METHODS
from sandbox.safety.barrier import Boundary, barrier_rows
from sandbox.safety.config import SafetyConfig
from sandbox.safety.intention import Events
from sandbox.safety.layer import SafetyLayer, StepResult
from sandbox.safety.methods import FilterInput, FilterMethod

__all__ = [
    "METHODS",
    "Boundary",
    "Events",
    "FilterInput",
    "FilterMethod",
    "SafetyConfig",
    "SafetyLayer",
    "StepResult",
    "barrier_rows",
]
