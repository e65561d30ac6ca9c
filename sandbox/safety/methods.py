"""The safety methods a scene can name (`safety.method`): the kernels' own and the plugins'.

The built-in methods are those the kernels implement (`kernel.KERNEL_METHODS`): `ia-acbf`,
`cbf`, `apf` and `none`. A plugin (entry-point group `sandbox.methods`) adds a Python method:
its factory `make(options) -> method` is called with the scene's `safety.options`, and the
method's `filter(x: FilterInput) -> (3,)` gives the proxy's input every tick. It runs in the
kernel's `external` mode, through the same `SafetyLayer`: the kernel computes the nominal
input and the intention events, the method the safe input; boundaries never adapt under it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from sandbox.errors import ConfigError
from sandbox.registry import PluginInfo


class FilterInput(NamedTuple):
    """What a Python method sees of one tick (the boundaries that are on).

    Attributes:
        t: Time of the tick [s].
        dt: Tick [s].
        mass: The proxy's mass m_p [kg].
        position: (3,) proxy position at the start of the tick [m].
        velocity: (3,) proxy velocity at the start of the tick [m/s].
        reference: (3,) operator reference p_r [m].
        nominal: (3,) nominal input u_no, eq. (10) [N].
        centers: (n, 3) boundary centres [m].
        velocities: (n, 3) boundary centre velocities [m/s].
        radii: (n,) boundary radii r0 + margin [m].
        names: The n boundaries' names.
    """

    t: float
    dt: float
    mass: float
    position: np.ndarray
    velocity: np.ndarray
    reference: np.ndarray
    nominal: np.ndarray
    centers: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    names: tuple[str, ...]


class FilterMethod(Protocol):
    """A Python safety method: the proxy's input u_p [N] for this tick."""

    def filter(self, x: FilterInput) -> Any:
        """(3,) u_p [N]."""
        ...


@dataclass(frozen=True)
class Method:
    """One safety method.

    Attributes:
        name: Its `safety.method` name.
        doc: One line: what it does.
        adapts: Its boundaries adapt to the operator's intention (IA-ACBF).
        make: A plugin's factory, make(options) -> FilterMethod; None: the kernel's own.
        plugin: The plugin that provides it; None: built in.
    """

    name: str
    doc: str
    adapts: bool = False
    make: Callable[[Mapping[str, Any]], FilterMethod] | None = None
    plugin: PluginInfo | None = None

    @property
    def label(self) -> str:
        """How messages name it: `method 'NAME'`, with the plugin's package and version."""
        where = f" (plugin {self.plugin.package} {self.plugin.version})" if self.plugin else ""
        return f"method {self.name!r}{where}"

    @property
    def in_kernel(self) -> bool:
        """Whether the kernels compute it (else it is a Python method)."""
        return self.make is None

    def build(self, options: Mapping[str, Any]) -> FilterMethod:
        """The plugin's method for `options` (`safety.options`).

        Raises:
            ConfigError: The plugin's factory refused the options (its ConfigError or
                ValueError), or it returned no `filter`.
        """
        assert self.make is not None, f"{self.name} is the kernel's"
        try:
            method = self.make(dict(options))
        except (ConfigError, ValueError) as e:
            raise ConfigError(str(e)) from e
        if not callable(getattr(method, "filter", None)):
            raise ConfigError(
                f"method {self.name!r}: make() returned {method!r}, which has no filter()"
            )
        return method


#: The kernels' methods.
BUILTIN: tuple[Method, ...] = (
    Method("ia-acbf", "adaptive spherical boundaries (the paper's IA-ACBF)", adapts=True),
    Method("cbf", "fixed spherical boundaries (classical CBF)"),
    Method("apf", "artificial potential field added to the nominal input"),
    Method("none", "no filter: the nominal input"),
)


def plugin_method(name: str, factory: Any, info: PluginInfo) -> Method:
    """The method of a plugin's factory, make(options) -> method."""
    doc = (getattr(factory, "__doc__", None) or "").strip().splitlines()
    return Method(
        name, doc[0] if doc else f"{info.package} {info.version}", make=factory, plugin=info
    )
