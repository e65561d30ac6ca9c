"""The JSON Schema (draft 2020-12) of scene files, read from the key definitions.

`python -m sandbox schema` prints it; `assets/scene.schema.json` is a copy that every shipped
scene names in its first line, so an editor with a YAML language server completes and checks
a scene as it is typed:

    # yaml-language-server: $schema=../assets/scene.schema.json

Every mapping lists its keys (`additionalProperties: false`: unknown keys are errors); a key
allowed only for some kinds or robots is forbidden for the others by an `if`/`then` on the
discriminator (`leader.kind`, `objects[].shape`, `task.kind`, or the scene's `robot` for the
follower's keys and `leader.gripper`). The `safety:` keys are the fields of `SafetyConfig`,
with its ranges (`FIELD_RANGES`) and its docstring's descriptions. What a schema cannot say
(times increasing from item to item, unique object names, c1 < c2, a camera target apart from
its position) is left to `python -m sandbox check`.

The schema keeps to keywords that draft-07 reads the same way (no `$defs`, `prefixItems` or
`unevaluatedProperties`): YAML language servers still validate with a draft-07 engine.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import re
import typing
from collections.abc import Iterable, Mapping
from typing import Any, Literal, NamedTuple

import numpy as np

from sandbox.registry import METHODS
from sandbox.safety import config
from sandbox.safety.config import FIELD_RANGES, SafetyConfig
from sandbox.scene.keys import (
    Adaptation,
    Choice,
    Color,
    Flag,
    FormatVersion,
    Integer,
    Items,
    Key,
    Layout,
    Number,
    Options,
    Point,
    Rule,
    Safety,
    Section,
    Text,
    Value,
    Variant,
    Vector,
    default_of,
    layout_of,
    variant_layout,
)
from sandbox.scene.model import Scene
from sandbox.scene.validate import css_colors

DIALECT = "https://json-schema.org/draft/2020-12/schema"


class _Restriction(NamedTuple):
    """A key allowed only for some values of a discriminator of an enclosing mapping."""

    by: str  # the discriminator, e.g. robot
    allowed: tuple[str, ...]
    path: tuple[str, ...]  # from the mapping being built to the key; "[]": any list item


def scene_schema() -> dict[str, Any]:
    """The JSON Schema of scene files (draft 2020-12), as a JSON-ready dict."""
    body, pending = _mapping_schema(layout_of(Scene), nullable=False)
    assert not pending, f"restrictions by a discriminator no mapping has: {pending}"
    return {
        "$schema": DIALECT,
        "title": "Scene file of the IA-ACBF teleoperation safety sandbox",
        "description": "A scene: robot, leader, objects, safety layer. `python -m sandbox "
        "check SCENE` also checks what a schema cannot: times increasing, unique object "
        "names, c1 < c2, the Panda's reach.",
        **body,
    }


def schema_text() -> str:
    """`scene_schema()` as the text of `assets/scene.schema.json` (and of `sandbox schema`)."""
    return json.dumps(scene_schema(), indent=2) + "\n"


# --- mappings ------------------------------------------------------------------------------


def _mapping_schema(layout: Layout, *, nullable: bool) -> tuple[dict[str, Any], list[_Restriction]]:
    """The schema of one mapping and the restrictions it leaves to an enclosing mapping."""
    properties: dict[str, Any] = {}
    pending: list[_Restriction] = []
    for rule in layout.rules:
        if rule.name == layout.by:
            enum = {"enum": list(layout.kinds)}
            properties[rule.name] = _described(enum, rule, layout, _kind_docs(layout))
            continue
        value, inner = _value_schema(rule.key)
        properties[rule.name] = _described(value, rule, layout)
        pending += [r._replace(path=(rule.name, *r.path)) for r in inner]
        pending += [
            _Restriction(by, allowed, (rule.name,))
            for by, allowed in rule.only_for.items()
            if not (layout.own_discriminator and by == layout.by)
        ]
    schema: dict[str, Any] = {
        "type": ["object", "null"] if nullable else "object",
        "properties": properties,
        "additionalProperties": False,
    }
    required = [rule.name for rule in layout.rules if rule.required]
    if required:
        schema["required"] = required
    branches = [*_kind_branches(layout), *_only_with_branches(layout)]
    mine = [r for r in pending if r.by in layout.names]
    pending = [r for r in pending if r.by not in layout.names]
    branches += _restriction_branches(layout, mine)
    if branches:
        schema["allOf"] = branches
    return schema, pending


def _kind_branches(layout: Layout) -> Iterable[dict[str, Any]]:
    """One `if` the mapping's own discriminator is K `then` ... per K: the keys of other
    kinds forbidden, those K requires required, K's own definitions and defaults."""
    if not layout.own_discriminator:
        return
    assert layout.by is not None
    default = default_of(layout.rule(layout.by).owner, layout.by)
    for kind in layout.kinds:
        keys = layout.keys_for(kind)
        then: dict[str, Any] = {}
        properties: dict[str, Any] = {}
        for rule in layout.rules:
            allowed = rule.only_for.get(layout.by)
            if allowed is not None and kind not in allowed:
                properties[rule.name] = False
            elif rule.name in keys and keys[rule.name] != rule.key:
                own, _ = _value_schema(keys[rule.name])
                shared, _ = _value_schema(rule.key)
                properties[rule.name] = {k: v for k, v in own.items() if shared.get(k) != v}
            elif kind in rule.key.default_for:
                properties[rule.name] = {"default": rule.key.default_for[kind]}
        if properties:
            then["properties"] = properties
        required = [rule.name for rule in layout.rules if kind in rule.required_for]
        if required:
            then["required"] = required
        if then:
            yield {"if": _is(layout.by, kind, default), "then": then}


def _only_with_branches(layout: Layout) -> Iterable[dict[str, Any]]:
    """A key allowed only when another is given and not null (`adaptation`)."""
    for rule in layout.rules:
        if rule.key.only_with is not None:
            other, _ = rule.key.only_with
            given = {"required": [other], "properties": {other: {"not": {"type": "null"}}}}
            yield {"if": {"not": given}, "then": {"properties": {rule.name: False}}}


def _restriction_branches(
    layout: Layout, restrictions: list[_Restriction]
) -> Iterable[dict[str, Any]]:
    """Keys deeper down allowed only for some values of a key of this mapping (`robot`)."""
    for by in dict.fromkeys(r.by for r in restrictions):
        value = layout.rule(by).key.value
        assert isinstance(value, Choice), f"{by}: restrictions need a Choice"
        default = default_of(layout.rule(by).owner, by)
        for kind in value.allowed:
            paths = [r.path for r in restrictions if r.by == by and kind not in r.allowed]
            if paths:
                yield {"if": _is(by, kind, default), "then": _forbidden(paths)}


def _is(by: str, kind: str, default: Any) -> dict[str, Any]:
    """The condition "`by` is `kind`" (also when `by` is absent and `kind` its default)."""
    condition: dict[str, Any] = {"properties": {by: {"const": kind}}}
    if kind != default:
        condition["required"] = [by]
    return condition


def _forbidden(paths: list[tuple[str, ...]]) -> dict[str, Any]:
    """A schema forbidding the key at the end of each path."""
    tree: dict[str, Any] = {}
    for path in paths:
        node = tree
        for depth, segment in enumerate(path):
            if segment == "[]":
                node = node.setdefault("items", {})
            elif depth == len(path) - 1:
                node.setdefault("properties", {})[segment] = False
            else:
                node = node.setdefault("properties", {}).setdefault(segment, {})
    return tree


def _kind_docs(layout: Layout) -> str:
    """` scripted: <its class's first docstring line>; gizmo: ...` for variant classes."""
    if len(set(layout.specs.values())) < 2:
        return ""
    docs = [f"{kind}: {_first_line(spec)}" for kind, spec in layout.specs.items()]
    return " " + "; ".join(docs) + "."


def _first_line(spec: type) -> str:
    return inspect.cleandoc(spec.__doc__ or "").split("\n")[0].rstrip(".")


# --- values --------------------------------------------------------------------------------


def _value_schema(key: Key) -> tuple[dict[str, Any], list[_Restriction]]:
    """The schema of a key's value and the restrictions it leaves to the enclosing mappings."""
    value, nullable = key.value, key.null_is_absent
    if isinstance(value, Section):
        return _mapping_schema(layout_of(value.spec), nullable=nullable)
    if isinstance(value, Variant):
        return _mapping_schema(variant_layout(value), nullable=nullable)
    if isinstance(value, Items):
        item, pending = _mapping_schema(layout_of(value.spec), nullable=False)
        item = {"description": _first_line(value.spec) + ".", **item}
        schema: dict[str, Any] = {"type": ["array", "null"] if nullable else "array", "items": item}
        if value.non_empty:
            schema["minItems"] = 1
        return schema, [r._replace(path=("[]", *r.path)) for r in pending]
    if isinstance(value, Options):
        return {"type": ["object", "null"] if nullable else "object"}, []
    if isinstance(value, Safety):
        schema = _safety_schema(config.field_names(), defaults=True)
        return {**schema, "type": ["object", "null"] if nullable else "object"}, []
    return _scalar_schema(value), []


def _scalar_schema(value: Value) -> dict[str, Any]:
    if isinstance(value, Number):
        return {
            "type": ["number", "null"] if value.nullable else "number",
            **_bounds(value.low, value.high, value.low_open, value.high_open),
        }
    if isinstance(value, Integer):
        return {"type": "integer", **_bounds(value.low, None, value.low_open, False)}
    if isinstance(value, Text):
        return {"type": "string"} if value.allow_empty else {"type": "string", "pattern": r"\S"}
    if isinstance(value, Flag):
        return {"type": "boolean"}
    if isinstance(value, Choice):
        return {"enum": list(value.allowed)}
    if isinstance(value, FormatVersion):
        return {"const": value.version}
    if isinstance(value, Vector):
        return _triple(_bounds(value.low, None, value.low_open, False))
    if isinstance(value, Point):
        return _triple({})
    if isinstance(value, Color):
        names = sorted(css_colors())
        any_case = "|".join("".join(f"[{c.lower()}{c.upper()}]" for c in n) for n in names)
        return {
            "anyOf": [
                {"enum": names},
                {"type": "string", "pattern": rf"^\s*(?:{any_case})\s*$"},
                _triple({"minimum": 0, "maximum": 1}),
            ]
        }
    if isinstance(value, Adaptation):
        return _safety_schema(config.ADAPTATION_FIELDS, defaults=False)
    raise TypeError(f"no schema for the value kind {type(value).__name__}")


def _triple(number: dict[str, Any]) -> dict[str, Any]:
    """[x, y, z]: three numbers, each as `number` says."""
    return {"type": "array", "items": {"type": "number", **number}, "minItems": 3, "maxItems": 3}


def _bounds(
    low: float | None, high: float | None, low_open: bool, high_open: bool
) -> dict[str, float]:
    bounds: dict[str, float] = {}
    if low is not None:
        bounds["exclusiveMinimum" if low_open else "minimum"] = low
    if high is not None:
        bounds["exclusiveMaximum" if high_open else "maximum"] = high
    return bounds


def _described(
    schema: dict[str, Any], rule: Rule, layout: Layout, more: str = ""
) -> dict[str, Any]:
    """`schema` with a description (the key's doc, unit, where it is allowed and required,
    and `more`) and the key's default."""
    head, semicolon, tail = rule.key.doc.partition("; ")  # the unit goes after the first clause
    text = head + (f" [{rule.key.unit}]" if rule.key.unit else "") + semicolon + tail + "."
    if rule.only_for:
        where = (f"{by} {' or '.join(allowed)}" for by, allowed in rule.only_for.items())
        text += f" Only for {', '.join(where)}."
    if rule.required_for:
        text += f" Required for {layout.by} {' or '.join(rule.required_for)}."
    described = {"description": text + more, **schema}
    default = _default(rule)
    if default is not dataclasses.MISSING:
        described["default"] = default
    return described


def _default(rule: Rule) -> Any:
    """The key's default as JSON, or `MISSING` when it has none worth showing."""
    value = default_of(rule.owner, rule.name)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple) and value and all(isinstance(v, float) for v in value):
        return list(value)
    if value is None:
        nullable = isinstance(rule.key.value, Number) and rule.key.value.nullable
        return None if nullable else dataclasses.MISSING
    if isinstance(value, bool | int | float | str):
        return value
    return dataclasses.MISSING


# --- the safety section: SafetyConfig's own fields ------------------------------------------


def _safety_schema(names: Iterable[str], *, defaults: bool) -> dict[str, Any]:
    """The `SafetyConfig` fields `names`: type from the annotation, range from
    `FIELD_RANGES`, description from the docstring, and (with `defaults`) the default."""
    hints = typing.get_type_hints(SafetyConfig)
    docs = _attribute_docs(SafetyConfig)
    fields = {f.name: f for f in dataclasses.fields(SafetyConfig)}
    properties = {}
    for name in names:
        schema = _annotation_schema(hints[name])
        if name == "method":  # the built-in methods and the installed plugins'
            schema = {"enum": list(METHODS.names())}
        if name in FIELD_RANGES:
            low, high, low_open = FIELD_RANGES[name]
            schema.update(_bounds(low, high, low_open, False))
        if docs.get(name):
            schema = {"description": docs[name], **schema}
        if defaults:
            field = fields[name]
            factory = field.default_factory
            has_factory = factory is not dataclasses.MISSING
            schema["default"] = factory() if has_factory else field.default  # type: ignore[operator]
        properties[name] = schema
    return {"type": "object", "properties": properties, "additionalProperties": False}


def _annotation_schema(hint: Any) -> dict[str, Any]:
    """The schema of a value of type `hint` (a `SafetyConfig` annotation)."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is Literal:
        return {"enum": list(args)}
    if typing.get_origin(hint) is Mapping:
        return {"type": "object"}
    simple = {bool: "boolean", int: "integer", float: "number", str: "string"}
    if hint in simple:
        return {"type": simple[hint]}
    if type(None) in args:
        (rest,) = (arg for arg in args if arg is not type(None))
        inner = _annotation_schema(rest)
        return {**inner, "type": [inner["type"], "null"]}
    raise TypeError(f"no schema for the SafetyConfig annotation {hint!r}")


def _attribute_docs(cls: type) -> dict[str, str]:
    """The `Attributes:` section of a Google-style class docstring: name -> one-line text."""
    docs: dict[str, str] = {}
    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    if "Attributes:" not in lines:
        return docs
    name = None
    for line in lines[lines.index("Attributes:") + 1 :]:
        entry = re.match(r"^    (\w+): (.*)$", line)
        if entry:
            name = entry.group(1)
            docs[name] = entry.group(2).strip()
        elif line.startswith("        ") and name is not None:
            docs[name] += " " + line.strip()
        elif line.strip():
            break
    return docs
