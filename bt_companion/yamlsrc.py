"""YAML that remembers where each value came from, so errors can name file and line.

PyYAML's ``safe_load`` forgets positions; its composer keeps them. We compose the node
graph and build plain dicts and lists whose subclasses carry the 1-based line of the
mapping/sequence and of each key and item. Consumers (tree loader, scenario loader)
use ``line_of`` to point an error at the offending value.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from bt_companion.errors import UserError


class YamlMap(dict):
    """A dict with ``line`` (of the mapping) and ``key_lines`` (line of each key)."""

    line: int = 0
    key_lines: dict[str | int | float | bool, int]  # mapping keys are scalars


class YamlList(list):
    """A list with ``line`` (of the sequence) and ``item_lines`` (line of each item)."""

    line: int = 0
    item_lines: list[int]


class YamlSourceError(UserError):
    """The file is not valid YAML, or could not be read."""


def _build(node: yaml.Node, path: Path, scalars: yaml.SafeLoader, seen: set[int] | None = None) -> Any:
    # A node met twice is a YAML alias. Tree, scenario and config files have no use for them,
    # and expanding them is how a "billion laughs" file makes a loader hang; refuse them.
    seen = set() if seen is None else seen
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        if id(node) in seen:
            raise YamlSourceError(f"{path}:{node.start_mark.line + 1}: YAML aliases (*name) are not supported")
        seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        out = YamlMap()
        out.line = node.start_mark.line + 1
        out.key_lines = {}
        for key_node, value_node in node.value:
            key = _build(key_node, path, scalars, seen)
            if not isinstance(key, (str, int, float, bool)) or key is None:
                raise YamlSourceError(f"{path}:{key_node.start_mark.line + 1}: mapping keys must be scalars")
            if key in out:
                raise YamlSourceError(f"{path}:{key_node.start_mark.line + 1}: duplicate key '{key}'")
            out[key] = _build(value_node, path, scalars, seen)
            out.key_lines[key] = key_node.start_mark.line + 1
        return out
    if isinstance(node, yaml.SequenceNode):
        seq = YamlList()
        seq.line = node.start_mark.line + 1
        seq.item_lines = []
        for item in node.value:
            seq.append(_build(item, path, scalars, seen))
            seq.item_lines.append(item.start_mark.line + 1)
        return seq
    # Scalars: let the safe constructor resolve the tag (int, float, bool, null, str).
    return scalars.construct_object(node, deep=True)


def load_yaml(path: str | Path) -> Any:
    """Parse ``path`` into YamlMap/YamlList/scalars; a syntax error names file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise YamlSourceError(f"{path}: cannot read file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise YamlSourceError(f"{path}: not UTF-8 text ({exc.reason})") from None
    return parse_yaml(text, path)


def parse_yaml(text: str, path: str | Path = "<string>") -> Any:
    """Parse YAML text (``path`` only names it in errors)."""
    path = Path(path)
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 0
        problem = exc.problem or exc.context or "invalid YAML"
        raise YamlSourceError(f"{path}:{line}: YAML syntax error: {problem}") from None
    except yaml.YAMLError as exc:
        raise YamlSourceError(f"{path}: YAML error: {exc}") from None
    if node is None:
        return None
    try:
        return _build(node, path, yaml.SafeLoader(""))
    except yaml.constructor.ConstructorError as exc:
        mark = exc.problem_mark
        line = mark.line + 1 if mark is not None else 0
        raise YamlSourceError(f"{path}:{line}: YAML error: {exc.problem}") from None


def line_of(container: Any, key: Any = None, default: int = 0) -> int:
    """The line of ``container[key]`` (or of the container when key is None)."""
    if key is not None:
        if isinstance(container, YamlMap):
            return container.key_lines.get(key, container.line)
        if isinstance(container, YamlList) and isinstance(key, int) and 0 <= key < len(container.item_lines):
            return container.item_lines[key]
    return getattr(container, "line", default) or default
