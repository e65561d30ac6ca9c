"""Reading scene YAML: numbers as YAML 1.2 reads them, a key given twice refused, and every
syntax error as a `SceneError` naming its line and column."""

from __future__ import annotations

import re
from collections.abc import Hashable
from pathlib import Path
from typing import Any

import yaml

from sandbox.errors import SceneError
from sandbox.scene.problems import At


class SceneLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` with two fixes for hand-written scene files.

    It reads `1e-3` as a number, as YAML 1.2 does (PyYAML's YAML 1.1 reads it as a string and
    wants `1.0e-3`), and it rejects a key given twice in one mapping instead of silently
    keeping the last.
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        first_line: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # `<<: *anchor` may legitimately be overridden
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, Hashable):
                continue  # the base class reports it
            if key in first_line:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"duplicate key {key!r} (first at line {first_line[key]})",
                    key_node.start_mark,
                )
            first_line[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


SceneLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def read_yaml(path: Path, source: str) -> Any:
    """The parsed content of the file at `path`.

    Raises:
        SceneError: The file is missing, unreadable, not UTF-8 or not YAML.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as e:
        raise SceneError(source, "", "no such file") from e
    except IsADirectoryError as e:
        raise SceneError(source, "", "is a directory, not a scene file") from e
    except UnicodeDecodeError as e:
        raise SceneError(source, "", f"not UTF-8 text ({e.reason} at byte {e.start})") from e
    except OSError as e:
        raise SceneError(source, "", f"cannot read the file: {e.strerror or e}") from e
    return parse_yaml(text, At(source), "")


def parse_yaml(text: str, at: At, where: str) -> Any:
    """`text` parsed by `SceneLoader`.

    Args:
        text: YAML.
        at: Named in the error.
        where: Said after "invalid YAML", before the line and column (` in value '...'`).

    Raises:
        SceneError: A syntax error, at `at`.
    """
    try:
        return yaml.load(text, Loader=SceneLoader)  # a SafeLoader subclass
    except yaml.YAMLError as e:
        problem = getattr(e, "problem", None) or str(e)
        mark = getattr(e, "problem_mark", None)
        if mark is not None:
            where += f" at line {mark.line + 1}, column {mark.column + 1}"
        context, context_mark = getattr(e, "context", None), getattr(e, "context_mark", None)
        if context and context_mark is not None:
            problem += f" ({context} at line {context_mark.line + 1})"
        raise SceneError(at.source, at.key, f"invalid YAML{where}: {problem}") from e
