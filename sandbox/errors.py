"""User-facing errors.

Every error a user can cause (a bad scene file, a bad `--set`, a bad device path) is a
`SandboxError`; the command line prints its message on stderr and exits with status 2.
Anything else escaping is a bug (exit status 1).
"""

from __future__ import annotations


class SandboxError(Exception):
    """Base of every error the user can act on.

    Attributes:
        exit_status: The command line's exit status: 2 (invalid input) unless a subclass
            says otherwise.
    """

    exit_status = 2


class SceneError(SandboxError):
    """A scene file or override that does not validate.

    Args:
        source: The file (or `--set`) the value came from.
        key: Key path of the offending value, e.g. `objects[2].radius`.
        message: What was found and what is allowed.
    """

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {message}")


class ConfigError(SandboxError):
    """A configuration value or constructor argument out of its allowed range, or a name
    that is none of the allowed ones (the message lists them)."""
