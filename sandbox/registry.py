"""The registries of the kinds a scene can name: leader kinds, safety methods, robots.

A `Registry` maps a name to an entry (what the kind's folder says about it: its scene spec,
its builder). The built-in entries are found the way a plugin's are, by name: `builtins`
names the module attributes holding them (`sandbox.leader.kinds:BUILTIN`), loaded when the
registry is first read, so this module imports none of the folders it indexes. A registry with
an entry-point group (`sandbox.leaders`, `sandbox.methods`) then adds the installed plugins:
each entry point is a factory; `plugin(name, factory, info)` of the registry's owner turns it
into an entry.

What cannot be loaded breaks nothing else: a plugin that fails to import, or that claims a
built-in's name (refused, the built-in stays), is kept in `plugins` with its error and left
out of the entries (`python -m sandbox plugins` lists them).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from sandbox.errors import ConfigError

E = TypeVar("E")


@dataclass(frozen=True)
class PluginInfo:
    """An installed plugin's entry point.

    Attributes:
        group: Its entry-point group (`sandbox.leaders`, `sandbox.methods`).
        name: The name it registers.
        package: The distribution that installs it.
        version: That distribution's version.
        target: What the entry point names, `module:attribute`.
        error: Why it is not registered (failed to import, a built-in's name); None: it is.
    """

    group: str
    name: str
    package: str
    version: str
    target: str
    error: str | None = None


class Registry(Mapping[str, E], Generic[E]):
    """Name -> entry of one kind, built-ins first, then the installed plugins.

    Args:
        what: The kind's name in messages (`leader kind`, `method`, `robot`).
        builtins: `module:attribute` of the entries (a sequence) the package defines.
        group: The plugins' entry-point group; None: no plugins of this kind.
        plugin: `module:attribute` of the function that turns a plugin's loaded factory into
            an entry: plugin(name, factory, info).
    """

    def __init__(
        self,
        what: str,
        builtins: tuple[str, ...],
        *,
        group: str | None = None,
        plugin: str | None = None,
    ) -> None:
        self.what = what
        self.group = group
        self._builtin_targets = builtins
        self._plugin = plugin
        self._entries: dict[str, E] | None = None
        self._builtin_names: frozenset[str] = frozenset()
        self._plugins: list[PluginInfo] = []
        self._lock = threading.Lock()

    def _load(self) -> dict[str, E]:
        with self._lock:
            if self._entries is not None:
                return self._entries
            entries: dict[str, E] = {}
            for target in self._builtin_targets:
                for entry in _resolve(target):
                    entries[entry.name] = entry
            self._builtin_names = frozenset(entries)
            if self.group is not None and self._plugin is not None:
                for info, factory in _discover(self.group):
                    if info.name in entries:
                        taken = (
                            "a built-in" if info.name in self._builtin_names else "another plugin"
                        )
                        info = _with_error(info, f"refused: {info.name!r} is {taken}'s name")
                    elif factory is not None:
                        try:
                            entries[info.name] = _resolve(self._plugin)(info.name, factory, info)
                        except Exception as e:  # a plugin's own mistake must not break us
                            info = _with_error(info, f"{type(e).__name__}: {e}")
                    self._plugins.append(info)
            self._entries = entries
            return entries

    def register(self, entry: E) -> None:
        """Add an entry from a running interpreter (a script, a notebook, a benchmark), as an
        installed plugin would be added.

        Raises:
            ConfigError: Its name is taken.
        """
        entries = self._load()
        name = entry.name  # type: ignore[attr-defined]
        if name in entries:
            raise ConfigError(f"{self.what} {name!r} is taken; taken: {', '.join(entries)}")
        with self._lock:
            entries[name] = entry

    def reload(self) -> None:
        """Find the installed plugins again on the next read (after installing one in a
        running interpreter). Layers and scenes already built keep what they have."""
        with self._lock:
            self._entries = None
            self._plugins = []

    def __getitem__(self, name: str) -> E:
        return self._load()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._load())

    def __len__(self) -> int:
        return len(self._load())

    def names(self) -> tuple[str, ...]:
        """Every registered name, built-ins first."""
        return tuple(self._load())

    def get_entry(self, name: str) -> E:
        """The entry of `name`.

        Raises:
            ConfigError: No such name (the message lists the registered ones).
        """
        entries = self._load()
        if name not in entries:
            raise ConfigError(f"{self.what} must be one of {', '.join(entries)}, got {name!r}")
        return entries[name]

    def is_builtin(self, name: str) -> bool:
        """Whether `name` is one of the package's own."""
        self._load()
        return name in self._builtin_names

    @property
    def plugins(self) -> tuple[PluginInfo, ...]:
        """Every installed plugin of this kind, registered or not (then with its error)."""
        self._load()
        return tuple(self._plugins)


def _resolve(target: str) -> Any:
    module, _, attribute = target.partition(":")
    return getattr(importlib.import_module(module), attribute)


def _with_error(info: PluginInfo, error: str) -> PluginInfo:
    return PluginInfo(info.group, info.name, info.package, info.version, info.target, error)


def _discover(group: str) -> list[tuple[PluginInfo, Any]]:
    """The entry points of `group`, each loaded: (info, factory), factory None on failure."""
    found = []
    for point in sorted(importlib.metadata.entry_points(group=group), key=lambda p: p.name):
        dist = point.dist
        info = PluginInfo(
            group=group,
            name=point.name,
            package=dist.name if dist is not None else "?",
            version=dist.version if dist is not None else "?",
            target=point.value,
        )
        try:
            factory = point.load()
        except Exception as e:  # ImportError, SyntaxError, AttributeError: name it, go on
            found.append((_with_error(info, f"failed to load: {type(e).__name__}: {e}"), None))
            continue
        if not callable(factory):
            found.append((_with_error(info, f"{point.value} is not callable"), None))
            continue
        found.append((info, factory))
    return found


#: Leader kinds (`sandbox.leader.kinds.LeaderKind`): `leader.kind`.
LEADERS: Registry[Any] = Registry(
    "leader kind",
    ("sandbox.leader.kinds:BUILTIN", "sandbox.run.recording.replay:KINDS"),
    group="sandbox.leaders",
    plugin="sandbox.leader.kinds:plugin_kind",
)
#: Safety methods (`sandbox.safety.methods.Method`): `safety.method`.
METHODS: Registry[Any] = Registry(
    "method",
    ("sandbox.safety.methods:BUILTIN",),
    group="sandbox.methods",
    plugin="sandbox.safety.methods:plugin_method",
)
#: Robots (`sandbox.follower.robots.Robot`): `robot`; no plugins.
ROBOTS: Registry[Any] = Registry("robot", ("sandbox.follower.robots:BUILTIN",))
