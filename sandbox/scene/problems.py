"""Where a value of a scene sits and how a problem with it is worded.

Every problem raises `SceneError(source, key, message)`, printed as
`<source>: <key path>: <message>`, the key path in `objects[2].radius` form. One wording per
kind of problem:

- wrong type or out of range: `must be <what is allowed>, got <found>`, e.g.
  `must be a number > 0 [m], got -0.01` or `must be true or false, got 'yes' (a string)`
  (found values other than numbers and null carry their type);
- not one of a set: `'cube' is not allowed; allowed: box, sphere`;
- unknown key: `unknown key; allowed: <every key of that mapping>`;
- missing key: `required key missing`, or `required key missing for kind 'scripted'`;
- a key of another variant: `not allowed for robot 'point2d'; only for robot 'panda'`;
- `duplicate name 'b1' (also objects[0])`;
- `times must be strictly increasing, got 3.0 after 3.0`;
- a `--set` path that does not exist: `no item 'o9' in objects; allowed: o1, o2 or an index
  0..1`;
- files: `no such file`, `invalid YAML at line 3, column 7: <the parser's problem>`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NoReturn

from sandbox.errors import SceneError


@dataclass(frozen=True)
class At:
    """Where a value sits: the source it came from and its key path (`objects[2].radius`)."""

    source: str
    key: str = ""

    def child(self, name: object) -> At:
        """The value at key `name` of the mapping here."""
        return At(self.source, f"{self.key}.{name}" if self.key else str(name))

    def item(self, index: int) -> At:
        """The item `index` of the list here."""
        return At(self.source, f"{self.key}[{index}]")

    def fail(self, message: str) -> NoReturn:
        """Raise `SceneError` for the value here."""
        raise SceneError(self.source, self.key, message)


def is_within(key: str, prefix: str) -> bool:
    """Whether key path `key` is `prefix` or lies inside it."""
    return key == prefix or key.startswith((prefix + ".", prefix + "["))


def show(value: object) -> str:
    """A value as the user wrote it (YAML spellings of null and booleans), cut to 60 chars."""
    if value is None:
        text = "null"
    elif isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(show(item) for item in value) + "]"
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{show(k)}: {show(v)}" for k, v in value.items()) + "}"
    else:
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_TYPE_NAMES = {
    bool: "a boolean",
    str: "a string",
    list: "a list",
    tuple: "a list",
    dict: "a mapping",
}


def found(value: object) -> str:
    """A found value for `got ...`: numbers and null as they are, anything else with its type."""
    if value is None or is_number(value):
        return show(value)
    return f"{show(value)} ({_TYPE_NAMES.get(type(value), 'a ' + type(value).__name__)})"


def is_number(value: object) -> bool:
    """Whether `value` is an int or a float (a YAML boolean is not a number)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def range_text(
    low: float | None, high: float | None, low_open: bool, high_open: bool, unit: str
) -> str:
    """` > 0 [m]`, ` in [0, 1]`, ` in (0, 180) [deg]` or ``."""
    if low is not None and high is not None:
        text = f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        text = f" {'>' if low_open else '>='} {low:g}"
    elif high is not None:
        text = f" {'<' if high_open else '<='} {high:g}"
    else:
        text = ""
    return text + (f" [{unit}]" if unit else "")
