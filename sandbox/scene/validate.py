"""Validation: a parsed scene mapping -> the frozen `Scene`, or the first problem's message.

The checks are read from the key definitions of `sandbox.scene.model` (`sandbox.scene.keys`);
the wording of every message is in `sandbox.scene.problems`. A mapping is checked in this
order: its type, unknown keys, keys required whatever its kind, its discriminator (`kind`,
`shape`), keys of another kind or robot, keys required for its kind, then every value in key
order, and last the dataclass's own checks (a `ConfigError` of its constructor, re-keyed to
the field it names).

Range errors of the safety parameters come from `SafetyConfig` itself (its `ConfigError`,
re-keyed to `safety.<field>`), so the ranges live in one place.
"""

from __future__ import annotations

import functools
import math
import typing
from collections import ChainMap
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any, Literal

import numpy as np

from sandbox.errors import ConfigError, SceneError
from sandbox.registry import METHODS
from sandbox.safety import config
from sandbox.safety.config import SafetyConfig
from sandbox.scene.keys import (
    Adaptation,
    Choice,
    Color,
    Flag,
    FormatVersion,
    Integer,
    Items,
    Layout,
    Number,
    Options,
    Point,
    Safety,
    Section,
    Text,
    Value,
    Variant,
    Vector,
    default_of,
    init_names,
    layout_of,
    variant_layout,
)
from sandbox.scene.model import Scene, frozen
from sandbox.scene.problems import At, found, is_number, range_text, show

_ABSENT: Any = object()  # a key the scene leaves out: the dataclass default applies

Context = ChainMap[str, Any]  # the values of the enclosing mappings' keys read so far


def scene_from_dict(data: object, source: str) -> Scene:
    """Validate an already parsed scene (the mapping a scene file holds).

    For `point2d` scenes the z of every point (waypoints, object positions, the goal, the
    serial offset) is stored as 0: the robot lives in the x-y plane.

    Args:
        data: The parsed YAML, normally a `dict`.
        source: Where it came from, named in every error (a file path, `--set`, a test name).

    Returns:
        The frozen scene.

    Raises:
        SceneError: The first value that does not validate, with its key path.
    """
    scene = _mapping(At(source), data, layout_of(Scene), ChainMap(), extra={"source": source})
    assert isinstance(scene, Scene)
    return scene


def check_keys(data: object, source: str) -> None:
    """Check that `data` is a mapping of scene keys only (a file before its overrides).

    Raises:
        SceneError: It is not a mapping, or has an unknown key.
    """
    _known(At(source), data, layout_of(Scene).names)


# --- mappings ------------------------------------------------------------------------------


def _mapping(
    at: At,
    value: object,
    layout: Layout,
    context: Context,
    *,
    after: Callable[[str, Any, At], None] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Any:
    """The dataclass instance a mapping of the scene describes.

    Args:
        at: Where the mapping is.
        value: The parsed mapping.
        layout: Its keys.
        context: The values of the enclosing mappings' keys (`robot`, `safety`).
        after: Called as after(name, value, at) once each value is read.
        extra: Constructor arguments that are not keys (`source`).
    """
    data = _known(at, value, layout.names)
    for rule in layout.rules:
        if rule.required and rule.name not in data:
            at.child(rule.name).fail("required key missing")
    local: dict[str, Any] = {}
    context = context.new_child(local)
    kind = _kind(at, data, layout, context)
    _check_allowed(at, data, layout, context, kind)
    spec = layout.specs[kind]
    accepted = init_names(spec)
    given: dict[str, Any] = {}
    for name, key in layout.keys_for(kind).items():
        if name == layout.by:
            if name in accepted:
                given[name] = kind
            continue
        present = name in data and not (data[name] is None and key.null_is_absent)
        if present:
            result = _value(key.value, at.child(name), data[name], context)
            if after is not None:
                after(name, result, at.child(name))
        elif isinstance(key.value, Variant) and not variant_layout(key.value).own_discriminator:
            result = key.value.specs[context[key.value.by]]()  # the kind's defaults
        elif kind is not None:
            result = key.default_for.get(kind, _ABSENT)
        else:
            result = _ABSENT
        if result is _ABSENT:
            local[name] = default_of(spec, name)
        else:
            local[name] = given[name] = result
    try:
        return spec(**given, **(extra or {}))
    except ConfigError as e:
        raise _config_error(at, e, layout.names) from e


def _kind(at: At, data: dict[str, Any], layout: Layout, context: Context) -> str | None:
    """The mapping's kind (its discriminator's value, or the enclosing `robot`), also put in
    `context`; None for a mapping without kinds."""
    if layout.by is None:
        return None
    if not layout.own_discriminator:
        return context[layout.by]
    if layout.by in data:
        kind = _choice(at.child(layout.by), data[layout.by], allowed=layout.kinds)
    else:
        kind = default_of(layout.rule(layout.by).owner, layout.by)
    context[layout.by] = kind
    return kind


def _check_allowed(
    at: At, data: dict[str, Any], layout: Layout, context: Context, kind: str | None
) -> None:
    """Keys of another kind or robot, or without the key they need, raise; so does a key
    that `kind` requires and `data` leaves out."""
    for rule in layout.rules:
        if rule.name not in data:
            continue
        for name, allowed in rule.only_for.items():
            if context[name] not in allowed:
                owners = " or ".join(repr(owner) for owner in allowed)
                at.child(rule.name).fail(
                    f"not allowed for {name} {context[name]!r}; only for {name} {owners}"
                )
        if rule.key.only_with is not None:
            other, who = rule.key.only_with
            if data.get(other) is None:
                at.child(rule.name).fail(f"not allowed without a {other}; only for {who}")
    for rule in layout.rules:
        if kind in rule.required_for and rule.name not in data:
            at.child(rule.name).fail(f"required key missing for {layout.by} {kind!r}")


def _known(at: At, value: object, allowed: Sequence[str]) -> dict[str, Any]:
    """`value` as a mapping; a key not in `allowed` raises."""
    if not isinstance(value, dict):
        at.fail(f"must be a mapping (keys: {', '.join(allowed)}), got {found(value)}")
    for name in value:
        if name not in allowed:
            at.child(name).fail(f"unknown key; allowed: {', '.join(allowed)}")
    return value


def _config_error(at: At, error: ConfigError, names: Collection[str]) -> SceneError:
    """A `ConfigError` ("<field> must be ...") as a `SceneError` at `at.<field>` when the
    field is one of `names`, else at `at`."""
    text = str(error)
    name, _, rest = text.partition(" ")
    if name in names and rest:
        return SceneError(at.source, at.child(name).key, rest)
    return SceneError(at.source, at.key, text)


# --- values: each check takes (value kind, at, raw value, context) --------------------------


def _value(kind: Value, at: At, value: object, context: Context) -> Any:
    """`value` checked against the value kind `kind`."""
    return _CHECKS[type(kind)](kind, at, value, context)


def _check_number(kind: Number, at: At, value: object, context: Context) -> float | None:
    return _number(
        at,
        value,
        unit=kind.unit,
        low=kind.low,
        high=kind.high,
        low_open=kind.low_open,
        high_open=kind.high_open,
        nullable=kind.nullable,
    )


def _check_integer(kind: Integer, at: At, value: object, context: Context) -> int:
    return _integer(at, value, unit=kind.unit, low=kind.low, low_open=kind.low_open)


def _check_text(kind: Text, at: At, value: object, context: Context) -> str:
    return _string(at, value, allow_empty=kind.allow_empty)


def _check_flag(kind: Flag, at: At, value: object, context: Context) -> bool:
    if isinstance(value, bool):
        return value
    at.fail(f"must be true or false, got {found(value)}")


def _check_choice(kind: Choice, at: At, value: object, context: Context) -> str:
    return _choice(at, value, allowed=kind.allowed)


def _check_version(kind: FormatVersion, at: At, value: object, context: Context) -> int:
    if is_number(value) and isinstance(value, int) and value == kind.version:
        return value
    at.fail(f"must be {kind.version} (the scene format this sandbox reads), got {found(value)}")


def _check_vector(kind: Vector, at: At, value: object, context: Context) -> np.ndarray:
    return _vector3(at, value, unit=kind.unit, low=kind.low, low_open=kind.low_open)


def _check_point(kind: Point, at: At, value: object, context: Context) -> np.ndarray:
    point = _vector3(at, value, unit=kind.unit)
    return frozen([point[0], point[1], 0.0]) if context["robot"] in kind.planar_for else point


def _check_color(
    kind: Color, at: At, value: object, context: Context
) -> tuple[float, float, float]:
    if isinstance(value, str) and value.strip().lower() in css_colors():
        return css_colors()[value.strip().lower()]
    if isinstance(value, list | tuple) and len(value) == 3 and all(map(is_number, value)):
        r, g, b = (_number(at.item(i), v, low=0.0, high=1.0) for i, v in enumerate(value))
        return (r, g, b)  # type: ignore[return-value]
    at.fail(f"must be a CSS colour name or [r, g, b] in 0..1, got {found(value)}")


def _check_section(kind: Section, at: At, value: object, context: Context) -> Any:
    return _mapping(at, value, layout_of(kind.spec), context)


def _check_variant(kind: Variant, at: At, value: object, context: Context) -> Any:
    return _mapping(at, value, variant_layout(kind), context)


def _check_items(kind: Items, at: At, value: object, context: Context) -> tuple[Any, ...]:
    items: list[Any] = []
    first_at: dict[Any, str] = {}  # unique value -> key path of the item that has it

    def after(name: str, result: Any, where: At) -> None:
        if name == kind.times and items and result <= getattr(items[-1], name):
            previous = getattr(items[-1], name)
            where.fail(f"times must be strictly increasing, got {result!r} after {previous!r}")
        if name == kind.unique:
            if result in first_at:
                where.fail(f"duplicate {name} {result!r} (also {first_at[result]})")
            first_at[result] = where.key.rpartition(".")[0]

    layout = layout_of(kind.spec)
    for i, raw in enumerate(_list(at, value, non_empty=kind.non_empty)):
        items.append(_mapping(at.item(i), raw, layout, context, after=after))
    return tuple(items)


def _check_safety(kind: Safety, at: At, value: object, context: Context) -> SafetyConfig:
    data = _known(at, value, config.field_names())
    hints = _safety_types()
    given = {name: _typed(at.child(name), raw, hints[name]) for name, raw in data.items()}
    if "method" in given:  # the built-ins and the installed plugins'
        given["method"] = _choice(at.child("method"), given["method"], allowed=METHODS.names())
    try:
        return SafetyConfig(**given)
    except ConfigError as e:
        raise _config_error(at, e, given) from e


def _check_adaptation(
    kind: Adaptation, at: At, value: object, context: Context
) -> dict[str, float | None]:
    data = _known(at, value, config.ADAPTATION_FIELDS)
    hints = _safety_types()
    given = {name: _typed(at.child(name), raw, hints[name]) for name, raw in data.items()}
    try:
        context["safety"].replace(**given)
    except ConfigError as e:
        raise _config_error(at, e, given) from e
    return given


def _check_options(kind: Options, at: At, value: object, context: Context) -> dict[str, Any]:
    if not isinstance(value, dict):
        at.fail(f"must be a mapping of the plugin's parameters, got {value!r}")
    return dict(value)


_CHECKS: dict[type[Value], Callable[..., Any]] = {
    Number: _check_number,
    Integer: _check_integer,
    Text: _check_text,
    Flag: _check_flag,
    Choice: _check_choice,
    FormatVersion: _check_version,
    Vector: _check_vector,
    Point: _check_point,
    Color: _check_color,
    Section: _check_section,
    Variant: _check_variant,
    Items: _check_items,
    Safety: _check_safety,
    Adaptation: _check_adaptation,
    Options: _check_options,
}


# --- the checks behind them ----------------------------------------------------------------


def _number(
    at: At,
    value: object,
    *,
    unit: str = "",
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    nullable: bool = False,
) -> float | None:
    """A finite number within the range, as a float (None for null when `nullable`)."""
    if nullable and value is None:
        return None
    number = None
    if is_number(value):
        try:
            number = float(value)  # type: ignore[arg-type]
        except OverflowError:  # an integer beyond the float range
            number = math.inf
    if (
        number is not None
        and math.isfinite(number)
        and _within(number, low, high, low_open, high_open)
    ):
        return number
    kind = "a finite number" if number is not None and not math.isfinite(number) else "a number"
    expected = kind + range_text(low, high, low_open, high_open, unit)
    at.fail(f"must be {expected}{' or null' if nullable else ''}, got {found(value)}")


def _within(
    value: float, low: float | None, high: float | None, low_open: bool, high_open: bool
) -> bool:
    if low is not None and (value <= low if low_open else value < low):
        return False
    return high is None or (value < high if high_open else value <= high)


def _integer(
    at: At, value: object, *, unit: str = "", low: float | None = None, low_open: bool = False
) -> int:
    if is_number(value) and isinstance(value, int) and _within(value, low, None, low_open, False):
        return value
    at.fail(f"must be an integer{range_text(low, None, low_open, False, unit)}, got {found(value)}")


def _string(at: At, value: object, *, allow_empty: bool = False) -> str:
    if isinstance(value, str) and (allow_empty or value.strip()):
        return value
    at.fail(f"must be {'a' if allow_empty else 'a non-empty'} string, got {found(value)}")


def _choice(at: At, value: object, *, allowed: Sequence[str]) -> str:
    if isinstance(value, str) and value in allowed:
        return value
    at.fail(f"{show(value)} is not allowed; allowed: {', '.join(allowed)}")


def _list(at: At, value: object, *, non_empty: bool = False) -> list[Any]:
    if isinstance(value, list | tuple) and (value or not non_empty):
        return list(value)
    at.fail(f"must be {'a non-empty' if non_empty else 'a'} list, got {found(value)}")


def _vector3(
    at: At, value: object, *, unit: str = "m", low: float | None = None, low_open: bool = False
) -> np.ndarray:
    """Three finite numbers as a read-only (3,) array."""
    if not isinstance(value, list | tuple) or len(value) != 3:
        expected = "a list of 3 numbers" + range_text(low, None, low_open, False, unit)
        at.fail(f"must be {expected}, got {found(value)}")
    return frozen(
        [_number(at.item(i), v, unit=unit, low=low, low_open=low_open) for i, v in enumerate(value)]
    )


@functools.cache
def css_colors() -> dict[str, tuple[float, float, float]]:
    """The 148 CSS named colours, lower case -> rgb in 0..1."""
    import matplotlib.colors  # lazily: importing matplotlib costs ~0.3 s

    return {
        name: matplotlib.colors.to_rgb(hex_) for name, hex_ in matplotlib.colors.CSS4_COLORS.items()
    }


@functools.cache
def _safety_types() -> dict[str, Any]:
    """The type annotation of every `SafetyConfig` field, by name."""
    return typing.get_type_hints(SafetyConfig)


def _typed(at: At, value: object, hint: Any) -> Any:
    """`value` checked against a `SafetyConfig` field's type annotation."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is Literal:
        return _choice(at, value, allowed=args)
    if hint is bool:
        return _check_flag(Flag(), at, value, ChainMap())
    if hint is int:
        return _integer(at, value)
    if hint is float:
        return _number(at, value)
    if hint is str:
        return _string(at, value)
    if type(None) in args:
        rest = [arg for arg in args if arg is not type(None)]
        if value is None:
            return None
        if rest == [float]:
            return _number(at, value, nullable=True)
        if len(rest) == 1:
            return _typed(at, value, rest[0])
    return value  # a type this loader does not know: SafetyConfig checks it
