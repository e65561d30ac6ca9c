"""How a scene key is defined: once, as a dataclass field declared with `key(...)`.

A key of a scene file is a field of one of the frozen dataclasses of `sandbox.scene.model`:

    radius: float | None = key(
        Number(unit="m", low=0.0, low_open=True), default=None, required=True,
        only_for={"shape": ("sphere",)}, doc="Radius of a sphere",
    )

The field's name is the key and its default the key's default (a field without a default is a
required key). The `Key` in the field's metadata says what the key holds (one of the value
kinds below, with its unit, range or allowed values), where it is allowed, and what it means.
`layout_of` and `variant_layout` resolve the keys of one mapping of the scene into `Rule`s;
the validator (`validate.py`), the allowed keys its messages list and the JSON Schema
(`schema.py`) are all read from those.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, dataclass
from typing import Any

# --- value kinds: what a key holds ---------------------------------------------------------


class Value:
    """What a key holds. The validator checks it, the schema describes it."""


@dataclass(frozen=True)
class Number(Value):
    """A finite number [unit] within a range; with `nullable`, null (None) as well."""

    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    nullable: bool = False


@dataclass(frozen=True)
class Integer(Value):
    """An integer [unit], at least (or, with `low_open`, above) `low`."""

    unit: str = ""
    low: float | None = None
    low_open: bool = False


@dataclass(frozen=True)
class Text(Value):
    """A string; not empty nor blank unless `allow_empty`."""

    allow_empty: bool = False


@dataclass(frozen=True)
class Flag(Value):
    """true or false."""


@dataclass(frozen=True)
class Choice(Value):
    """One of `allowed`."""

    allowed: Sequence[str]


@dataclass(frozen=True)
class Kind(Value):
    """The discriminator of a `Variant` mapping: one of its kinds (the keys of `specs`)."""


@dataclass(frozen=True)
class FormatVersion(Value):
    """The scene format's version: exactly `version`."""

    version: int


@dataclass(frozen=True)
class Vector(Value):
    """Three finite numbers [unit], each within the range, as a read-only (3,) array."""

    unit: str = "m"
    low: float | None = None
    low_open: bool = False


@dataclass(frozen=True)
class Point(Value):
    """A point [m] as a read-only (3,) array; z is stored as 0 when the scene's `robot` is
    one of `planar_for` (robots that live in the x-y plane)."""

    planar_for: Sequence[str] = ()
    unit: str = "m"


@dataclass(frozen=True)
class Color(Value):
    """A CSS colour name (any case) or [r, g, b] in 0..1, stored as an rgb tuple in 0..1."""


@dataclass(frozen=True)
class Section(Value):
    """A mapping whose keys are the fields of the dataclass `spec`."""

    spec: type


@dataclass(frozen=True)
class Items(Value):
    """A list of mappings, each the dataclass `spec`, stored as a tuple.

    Attributes:
        non_empty: At least one item.
        times: The key holding each item's time [s]; it must increase strictly from item to
            item.
        unique: The key whose value no two items share (`name`).
    """

    spec: type
    non_empty: bool = False
    times: str | None = None
    unique: str | None = None


@dataclass(frozen=True, eq=False)
class Variant(Value):
    """A mapping whose dataclass depends on its kind: `specs[kind]`, one class per kind.

    Attributes:
        specs: kind -> dataclass; every class derives from one base holding the keys all
            kinds share.
        by: What names the kind: a key of the mapping itself (`kind`, a `Kind` field of the
            base), or a key of an enclosing mapping (`robot` for the follower).
    """

    specs: Mapping[str, type]
    by: str


@dataclass(frozen=True)
class Options(Value):
    """A mapping of a plugin's own parameters, checked by the plugin (any keys)."""


@dataclass(frozen=True)
class Safety(Value):
    """A mapping of `SafetyConfig` fields, checked by `SafetyConfig` itself."""


@dataclass(frozen=True)
class Adaptation(Value):
    """Per-boundary overrides of the `SafetyConfig` fields in `ADAPTATION_FIELDS`, checked
    merged into the scene's `safety`."""


# --- keys ----------------------------------------------------------------------------------

_KEY = "sandbox.scene.key"  # where a field's metadata holds its Key


@dataclass(frozen=True)
class Key:
    """The definition of one scene key (the metadata of its dataclass field).

    Attributes:
        value: What it holds.
        doc: What it means, one line; the unit is appended from `value`.
        required: It must be given (where it is allowed).
        only_for: Where it is allowed: a discriminator (`kind`, `shape`, or `robot` of the
            scene) -> the values it is allowed for. Absent: everywhere.
        only_with: (another key of the same mapping, what has it): allowed only when that
            key is given and not null, e.g. `("boundary_radius", "objects with a safety
            boundary")`.
        default_for: The default for some values of the mapping's discriminator, where it
            differs from the field's (spheres are movable by default, boxes are not).
        discriminator: Its value selects the other keys allowed beside it.
    """

    value: Value
    doc: str
    required: bool = False
    only_for: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    only_with: tuple[str, str] | None = None
    default_for: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    discriminator: bool = False

    @property
    def null_is_absent(self) -> bool:
        """`key: null` is the same as leaving the key out: optional mappings and lists."""
        return not self.required and isinstance(
            self.value, Section | Items | Variant | Safety | Options
        )

    @property
    def unit(self) -> str:
        """The unit of its value [unit], or ``."""
        return str(getattr(self.value, "unit", ""))


def key(
    value: Value,
    *,
    doc: str,
    default: Any = MISSING,
    default_factory: Callable[[], Any] | Any = MISSING,
    required: bool | None = None,
    only_for: Mapping[str, tuple[str, ...]] | None = None,
    only_with: tuple[str, str] | None = None,
    default_for: Mapping[str, Any] | None = None,
    discriminator: bool = False,
) -> Any:
    """A dataclass field that is a scene key (`Key` for the arguments).

    Args:
        value: What it holds.
        doc: What it means.
        default: Its default, as for `dataclasses.field`.
        default_factory: Its default, made by calling this.
        required: Whether it must be given; default: when it has no default.
        only_for: See `Key`.
        only_with: See `Key`.
        default_for: See `Key`.
        discriminator: See `Key`.

    Returns:
        The `dataclasses.field`.
    """
    if required is None:
        required = default is MISSING and default_factory is MISSING
    definition = Key(
        value=value,
        doc=doc,
        required=required,
        only_for=dict(only_for or {}),
        only_with=only_with,
        default_for=dict(default_for or {}),
        discriminator=discriminator,
    )
    return dataclasses.field(
        default=default, default_factory=default_factory, metadata={_KEY: definition}
    )


def keys_of(spec: type) -> dict[str, Key]:
    """The keys of dataclass `spec`, in field order.

    A field that a subclass declares again without `key(...)` (a kind's fixed `kind`) keeps
    the definition of the base class.
    """
    keys: dict[str, Key] = {}
    for field in dataclasses.fields(spec):
        for cls in spec.__mro__:
            own = vars(cls).get("__dataclass_fields__", {}).get(field.name)
            if own is not None and _KEY in own.metadata:
                keys[field.name] = own.metadata[_KEY]
                break
    return keys


def default_of(spec: type, name: str) -> Any:
    """The default of field `name` of dataclass `spec`, or `MISSING`."""
    field = next(f for f in dataclasses.fields(spec) if f.name == name)
    if field.default_factory is not MISSING:
        return field.default_factory()
    return field.default


def init_names(spec: type) -> frozenset[str]:
    """The fields the constructor of dataclass `spec` takes."""
    return frozenset(f.name for f in dataclasses.fields(spec) if f.init)


# --- the keys of one mapping ---------------------------------------------------------------


@dataclass(frozen=True)
class Rule:
    """How one key of a mapping is governed.

    Attributes:
        name: The key.
        key: Its definition (of a variant: the shared base's, else the first kind's).
        owner: The dataclass `key` comes from (for its default).
        only_for: Discriminator -> the values the key is allowed for; the scene's `robot`
            first, then the mapping's own discriminator.
        required: It must be given, whatever the discriminator.
        required_for: The values of the mapping's discriminator that require it.
    """

    name: str
    key: Key
    owner: type
    only_for: Mapping[str, tuple[str, ...]]
    required: bool
    required_for: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Layout:
    """The keys of one mapping of a scene, resolved from its dataclass or its kinds'.

    Attributes:
        rules: One per key, in the order messages list them.
        by: The discriminator: a key of this mapping (`kind`, `shape`) or of an enclosing
            one (`robot`); None if the mapping has no variants.
        kinds: The discriminator's values.
        specs: Discriminator value -> the dataclass built for it; for a mapping without
            variant classes every value (or None) maps to the one dataclass.
    """

    rules: tuple[Rule, ...]
    by: str | None
    kinds: tuple[str, ...]
    specs: Mapping[str | None, type]

    @functools.cached_property
    def names(self) -> tuple[str, ...]:
        """Every key, in order."""
        return tuple(rule.name for rule in self.rules)

    @property
    def own_discriminator(self) -> bool:
        """Whether the discriminator is a key of this mapping."""
        return self.by is not None and self.by in self.names

    def rule(self, name: str) -> Rule:
        """The rule of key `name`."""
        return next(rule for rule in self.rules if rule.name == name)

    def keys_for(self, kind: str | None) -> dict[str, Key]:
        """The keys of the dataclass built for `kind`, in this layout's order."""
        keys = keys_of(self.specs[kind])
        return {name: keys[name] for name in self.names if name in keys}


@functools.cache
def layout_of(spec: type) -> Layout:
    """The layout of a mapping that is one dataclass (its discriminator, if any, only
    restricts some keys to some of its values)."""
    keys = keys_of(spec)
    by = next((name for name, k in keys.items() if k.discriminator), None)
    kinds: tuple[str, ...] = ()
    if by is not None:
        discriminator = keys[by].value
        assert isinstance(discriminator, Choice), f"{spec.__name__}.{by}: a Choice"
        kinds = tuple(discriminator.allowed)
    rules = []
    for name, k in keys.items():
        own = k.only_for.get(by) if by is not None else None
        rules.append(
            Rule(
                name=name,
                key=k,
                owner=spec,
                only_for=k.only_for,
                required=k.required and own is None,
                required_for=own if k.required and own is not None else (),
            )
        )
    specs: dict[str | None, type] = {kind: spec for kind in kinds} or {None: spec}
    return Layout(rules=tuple(rules), by=by, kinds=kinds, specs=specs)


@functools.cache
def variant_layout(variant: Variant) -> Layout:
    """The layout of a mapping with one dataclass per kind.

    Its keys are listed as: the discriminator, then kind by kind the keys each kind adds (its
    own class first, then the classes between it and the shared base), then the keys of the
    shared base. A key is allowed for the kinds whose class has it and required for those
    whose class requires it.
    """
    specs = dict(variant.specs)
    base = _shared_base(tuple(specs.values()))
    per_kind = {kind: keys_of(spec) for kind, spec in specs.items()}
    shared = keys_of(base)
    order: list[str] = [variant.by] if variant.by in shared else []
    for kind, spec in specs.items():
        for cls in spec.__mro__[: spec.__mro__.index(base)]:  # the kind's class first
            order += [
                name for name in vars(cls).get("__annotations__", {}) if name in per_kind[kind]
            ]
    order += list(shared)
    kinds = tuple(specs)
    rules = []
    for name in dict.fromkeys(order):
        owners = tuple(kind for kind in kinds if name in per_kind[kind])
        first = next(kind for kind in kinds if name in per_kind[kind])
        k = shared.get(name, per_kind[first][name])
        only_for = dict(k.only_for)
        if owners != kinds:
            only_for[variant.by] = owners
        needed = tuple(kind for kind in owners if per_kind[kind][name].required)
        rules.append(
            Rule(
                name=name,
                key=k,
                owner=base if name in shared else specs[first],
                only_for=only_for,
                required=needed == kinds,
                required_for=needed if needed != kinds else (),
            )
        )
    by_kind: dict[str | None, type] = {kind: spec for kind, spec in specs.items()}
    return Layout(rules=tuple(rules), by=variant.by, kinds=kinds, specs=by_kind)


def _shared_base(specs: tuple[type, ...]) -> type:
    """The most derived dataclass every one of `specs` derives from."""
    return next(
        cls
        for cls in specs[0].__mro__
        if dataclasses.is_dataclass(cls) and all(issubclass(spec, cls) for spec in specs)
    )
