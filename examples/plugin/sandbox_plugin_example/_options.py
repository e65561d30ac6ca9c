"""Reading a plugin's options (`leader.options`, `safety.options`) with clear messages.

Every function raises `sandbox.ConfigError` for a bad value. The sandbox reports it as
invalid input: exit status 2 and one line `FILE: leader.options: MESSAGE` (or
`safety.options`), so a message names the option, says what is allowed and what was found.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from sandbox import ConfigError


def reject_unknown(options: Mapping[str, Any], allowed: tuple[str, ...]) -> None:
    """Refuse any option that is not one of `allowed` (a typo must not pass silently).

    Args:
        options: The scene's options.
        allowed: The option names this plugin reads.

    Raises:
        ConfigError: An option is not in `allowed`.
    """
    for key in options:
        if key not in allowed:
            raise ConfigError(f"unknown option {key!r}; allowed: {', '.join(allowed)}")


def positive(options: Mapping[str, Any], key: str, unit: str, default: float | None) -> float:
    """A finite number > 0.

    Args:
        options: The scene's options.
        key: The option's name.
        unit: How the message names its unit: "of metres", "of seconds", "per second".
        default: Its value when absent; None: it is required.

    Returns:
        The value as a float.

    Raises:
        ConfigError: Absent without a default, not a number, not finite or not > 0.
    """
    if key not in options:
        if default is None:
            raise ConfigError(f"{key} is required: a positive number {unit}")
        return default
    value = options[key]
    if not _is_number(value) or not value > 0:
        raise ConfigError(f"{key} must be a positive number {unit}, got {value!r}")
    return float(value)


def non_negative(options: Mapping[str, Any], key: str, unit: str, default: float) -> float:
    """A finite number >= 0 (`default` when absent); `unit` names it, e.g. "seconds".

    Raises:
        ConfigError: Not a number, not finite or negative.
    """
    if key not in options:
        return default
    value = options[key]
    if not _is_number(value) or value < 0:
        raise ConfigError(f"{key} must be a number of {unit} >= 0, got {value!r}")
    return float(value)


def point(options: Mapping[str, Any], key: str) -> np.ndarray:
    """A required point [x, y, z] [m].

    Returns:
        (3,) float array [m].

    Raises:
        ConfigError: Absent, or not a list of 3 finite numbers.
    """
    if key not in options:
        raise ConfigError(f"{key} is required: a point [x, y, z] in metres")
    value = options[key]
    if not isinstance(value, list | tuple) or len(value) != 3 or not all(map(_is_number, value)):
        raise ConfigError(f"{key} must be a point [x, y, z] in metres, got {value!r}")
    return np.array(value, dtype=float)


def _is_number(value: Any) -> bool:
    """A finite int or float; bool is not a number here (YAML `yes` is not a length)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
