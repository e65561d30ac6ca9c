"""`--set KEY=VALUE` overrides of a parsed scene, by dotted path (`docs/scenes.md`)."""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping, Sequence
from typing import Any

from sandbox.scene.problems import At, found
from sandbox.scene.reading import parse_yaml

OVERRIDE_SOURCE = "--set"

_INDEX = re.compile(r"[0-9]+")


def apply_overrides(
    data: Mapping[str, Any], overrides: Sequence[str], source: str = OVERRIDE_SOURCE
) -> dict[str, Any]:
    """Apply `--set KEY=VALUE` overrides to a parsed scene, without validating the result.

    KEY is a dotted path: `safety.proxy_mass`, `duration_s`, `objects.o1.boundary_radius`
    (a list item by its `name`), `objects.0.radius` or `leader.waypoints.1.t` (by index;
    a name wins over an index), `objects.*.boundary_radius` (every item of the list). Missing mapping keys are created, so `safety.proxy_mass=2`
    works on a scene without a `safety` section; list items must exist. VALUE is parsed as
    YAML: `2`, `true`, `red`, `[0.4, 0, 0.2]`, `{mass: 0.5, length: 0.1}`, `null`.

    Args:
        data: The parsed scene; not modified.
        overrides: `KEY=VALUE` strings, applied in order.
        source: Named in the errors.

    Returns:
        A deep copy of `data` with the overrides applied.

    Raises:
        SceneError: An override is not `KEY=VALUE`, its VALUE is not YAML, or its KEY goes
            through a list item or into a value that does not exist.
    """
    return apply_overrides_traced(data, overrides, source)[0]


def apply_overrides_traced(
    data: Mapping[str, Any], overrides: Sequence[str], source: str
) -> tuple[dict[str, Any], list[str]]:
    """Like `apply_overrides`, and the key path (`objects[0].radius` form) each override set."""
    result = copy.deepcopy(dict(data))
    touched = []
    for text in overrides:
        segments, value = _parse_override(text, source)
        at = At(source, ".".join(segments))
        for concrete in _expand(result, segments, at):
            touched.append(_assign(result, concrete, copy.deepcopy(value), at))
    return result, touched


def _expand(data: Mapping[str, Any], segments: list[str], at: At) -> list[list[str]]:
    """The paths a `*` segment stands for: one per item of the list it is in
    (`objects.*.boundary_radius`: every object's)."""
    if "*" not in segments:
        return [segments]
    star = segments.index("*")
    node: Any = data
    for segment in segments[:star]:
        if isinstance(node, dict):
            node = node.get(segment)
        elif isinstance(node, list) and (index := _find_item(node, segment)) is not None:
            node = node[index]
        else:
            node = None
    if not isinstance(node, list) or not node:
        at.fail(
            f"* stands for every item of a list, but {'.'.join(segments[:star])} is "
            f"{'an empty list' if node == [] else found(node)}"
        )
    return [
        concrete
        for i in range(len(node))
        for concrete in _expand(data, [*segments[:star], str(i), *segments[star + 1 :]], at)
    ]


def _parse_override(text: str, source: str) -> tuple[list[str], Any]:
    """`KEY=VALUE` -> (KEY split at the dots, VALUE parsed as YAML)."""
    dotted, equals, raw = text.partition("=")
    segments = [segment.strip() for segment in dotted.split(".")]
    at = At(source, ".".join(segments) if equals else text.strip())
    if not equals or not all(segments):
        at.fail(f"must be KEY=VALUE with a dotted KEY (e.g. safety.proxy_mass=2), got {text!r}")
    return segments, parse_yaml(raw, at, f" in value {raw!r}")


def _assign(data: dict[str, Any], segments: list[str], value: Any, at: At) -> str:
    """Set `value` at `segments` inside `data`; returns its key path in `a[0].b` form."""
    node: Any = data
    path = At(at.source)
    for depth, segment in enumerate(segments):
        last = depth == len(segments) - 1
        key: str | int = segment
        if isinstance(node, dict):
            path = path.child(segment)
            if last:
                node[segment] = value
                return path.key
            if node.get(segment) is None:
                if _INDEX.fullmatch(segments[depth + 1]):
                    at.fail(f"no item {segments[depth + 1]!r} in {path.key}; it has no items")
                node[segment] = {}
        elif isinstance(node, list):
            index = _find_item(node, segment)
            if index is None:
                at.fail(f"no item {segment!r} in {path.key}; {_items_allowed(node)}")
            path = path.item(index)
            if last:
                node[index] = value
                return path.key
            key = index
        else:
            at.fail(
                f"no item {segment!r} in {path.key}; it is {found(node)}, not a mapping or a list"
            )
        node = node[key]
    raise AssertionError("unreachable: segments is never empty")


def value_at(data: Mapping[str, Any], dotted: str, *, source: str = OVERRIDE_SOURCE) -> Any:
    """The value a parsed scene holds at a `--set` path (the paths `apply_overrides` takes).

    Raises:
        SceneError: Nothing is there (the file leaves the key out, or no such item).
    """
    node: Any = data
    path = At(source)
    at = At(source, dotted)
    for segment in dotted.split("."):
        if isinstance(node, dict) and segment in node:
            path, node = path.child(segment), node[segment]
        elif isinstance(node, list) and (index := _find_item(node, segment)) is not None:
            path, node = path.item(index), node[index]
        elif isinstance(node, list):
            at.fail(f"no item {segment!r} in {path.key}; {_items_allowed(node)}")
        else:
            at.fail(f"the scene gives no value here (no {segment!r} in {path.key or 'the scene'})")
    return node


def _find_item(items: list[Any], segment: str) -> int | None:
    """Index of the item named `segment`, else of index `segment`, else None."""
    for index, item in enumerate(items):
        if isinstance(item, dict) and item.get("name") == segment:
            return index
    if _INDEX.fullmatch(segment) and int(segment) < len(items):
        return int(segment)
    return None


def _items_allowed(items: list[Any]) -> str:
    """What may name an item of `items`: `allowed: o1, o2 or an index 0..1`."""
    if not items:
        return "it has no items"
    names = [item["name"] for item in items if isinstance(item, dict) and "name" in item]
    indexes = "an index 0" if len(items) == 1 else f"an index 0..{len(items) - 1}"
    return "allowed: " + (f"{', '.join(map(str, names))} or {indexes}" if names else indexes)
