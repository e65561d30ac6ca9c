"""The package's optional C extensions, and the switch that turns them all off.

Each extension transcribes a pure-Python module on the same floats (`sandbox.safety._kernel`
the safety layer's tick, `sandbox.follower._kernel` the follower's kinematics, dynamics and
joint PD); it is optional in `setup.py`, so an install without a compiler runs the Python
code instead.
Setting the environment variable `SANDBOX_PURE_PYTHON=1` (any value but empty or `0`) makes
every module of the package use the Python code even where the extensions are built: to
debug the readable reference, or to check that a change works without them. It is read once,
when a module that has an extension is first imported.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

#: The environment variable that disables every C extension of the package.
PURE_PYTHON_ENV = "SANDBOX_PURE_PYTHON"


def pure_python() -> bool:
    """Whether `SANDBOX_PURE_PYTHON` asks for the pure-Python code (set, not empty, not 0)."""
    return os.environ.get(PURE_PYTHON_ENV, "") not in ("", "0")


def optional_extension(name: str) -> ModuleType | None:
    """The extension module `name`, or None when it is not built or `pure_python()`.

    Args:
        name: Dotted module name, e.g. `sandbox.safety._kernel`.

    Returns:
        The module, or None.

    Raises:
        ImportError: The module exists but does not load (a broken build); rebuild it, or
            set SANDBOX_PURE_PYTHON=1 to run without it.
    """
    if pure_python():
        return None
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as e:
        if e.name == name:  # not built
            return None
        raise
