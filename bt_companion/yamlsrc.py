"""YAML that remembers where each value came from, so errors can name file and line.

PyYAML's ``safe_load`` forgets positions; its composer keeps them. We compose the node
graph and build plain dicts and lists whose subclasses carry the 1-based line of the
mapping/sequence and of each key and item. Consumers (tree loader, scenario loader)
use ``line_of`` to point an error at the offending value.

Every file is untrusted input, so what the loader does with it is bounded: at most
``MAX_YAML_BYTES`` (100 kB; the shipped trees and scenarios are at most 3 kB), at most
``MAX_DEPTH`` nested collections (PyYAML's composer recurses, so 3000 brackets would be a
RecursionError), no aliases of collections (a "billion laughs" file), and a scalar whose
tag cannot be constructed (``!!int abc``, ``!!bool maybe``, a 5000-digit integer over
Python's int-string limit) or an integer of 2**63 or more is an error naming its line.
Every error is one line.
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


#: The largest YAML file read (bytes): tree, scenario and config files are a few kB (the largest
#: shipped one is 3 kB), and PyYAML composes about 100 kB a second at worst: the budget keeps
#: any file under a second.
MAX_YAML_BYTES = 100_000
#: Integers a YAML file may hold: |n| < 2**63 (``float()`` of a 400-digit one raises, ``str()`` of a
#: 5000-digit hex one too).
MAX_INT = 2**63
#: The deepest nesting of mappings and sequences (the shipped trees reach about 15).
MAX_DEPTH = 100


class _Refused(yaml.composer.ComposerError):
    """Valid YAML that this loader refuses (an alias of a collection, deep nesting)."""


class _BoundedLoader(yaml.SafeLoader):
    """A safe loader whose composer refuses deep nesting and aliases of collections.

    Checked while composing, before any recursion can run out of stack or an alias can
    multiply a document: both fail with a marked error that names the line.
    """

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: yaml.Node | int | None) -> yaml.Node:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            target = self.anchors.get(event.anchor)
            if isinstance(target, (yaml.MappingNode, yaml.SequenceNode)):
                raise _Refused(None, None, "YAML aliases (*name) are not supported", target.start_mark)
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _Refused(None, None, f"mappings and lists nested deeper than {MAX_DEPTH} levels",
                               self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def compose_yaml(text: str, path: str | Path = "<string>") -> yaml.Node | None:
    """The node graph of YAML ``text`` (None for an empty document); YamlSourceError, one line, naming the line.

    For consumers that validate nodes themselves (the scenario loader); :func:`parse_yaml`
    builds plain values on top of it.
    """
    if len(text) > MAX_YAML_BYTES:
        raise YamlSourceError(f"{path}: {len(text)} characters is over the {MAX_YAML_BYTES} limit of a YAML file")
    loader: _BoundedLoader | None = None
    try:
        loader = _BoundedLoader(text)  # its reader checks every character here
        return loader.get_single_node()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 0
        problem = _one_line(exc.problem or exc.context or "invalid YAML")
        kind = "" if isinstance(exc, _Refused) else "YAML syntax error: "
        raise YamlSourceError(f"{path}:{line}: {kind}{problem}") from None
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow (a control character, NUL)
        line = text.count("\n", 0, max(0, exc.position)) + 1
        what = f"#x{exc.character:04x}" if isinstance(exc.character, int) else repr(exc.character)
        raise YamlSourceError(f"{path}:{line}: YAML error: character {what} is not allowed ({exc.reason})") from None
    except yaml.YAMLError as exc:
        raise YamlSourceError(f"{path}: YAML error: {_one_line(str(exc))}") from None
    except RecursionError:  # MAX_DEPTH keeps the composer well inside the stack; this is a last guard
        raise YamlSourceError(f"{path}: YAML error: nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def construct_scalar(node: yaml.Node, path: str | Path = "<string>") -> Any:
    """The value of a scalar node by its (resolved or explicit) tag; YamlSourceError naming the line.

    ``!!int abc``, ``!!bool maybe``, ``!!binary ***``, a tag PyYAML's safe constructor
    does not know and an integer over Python's int-string digit limit are all errors here,
    where the value is read, instead of a ValueError/KeyError from deep in PyYAML.
    """
    try:
        # A constructor per call is cheap, and keeps this thread-safe.
        value = yaml.constructor.SafeConstructor().construct_object(node, deep=True)
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= MAX_INT:
            # No field takes such a number, float() and str() of it raise: refuse it where it is read.
            problem = f"integer {_one_line(node.value)[:24]}... is out of range (|n| < 2**63)"
        else:
            return value
    except yaml.constructor.ConstructorError as exc:
        problem = _one_line(exc.problem or "cannot construct the value")
    except (ValueError, LookupError, TypeError, ArithmeticError, AttributeError) as exc:  # PyYAML trusts its input
        problem = f"cannot read {_one_line(str(node.value))[:60]!r} as {node.tag} ({type(exc).__name__})"
    raise YamlSourceError(f"{path}:{node.start_mark.line + 1}: YAML error: {problem}")


def _build(node: yaml.Node, path: Path, seen: set[int] | None = None) -> Any:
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
            key = _build(key_node, path, seen)
            if not isinstance(key, (str, int, float, bool)) or key is None:
                raise YamlSourceError(f"{path}:{key_node.start_mark.line + 1}: mapping keys must be scalars")
            if key in out:
                raise YamlSourceError(f"{path}:{key_node.start_mark.line + 1}: duplicate key '{key}'")
            out[key] = _build(value_node, path, seen)
            out.key_lines[key] = key_node.start_mark.line + 1
        return out
    if isinstance(node, yaml.SequenceNode):
        seq = YamlList()
        seq.line = node.start_mark.line + 1
        seq.item_lines = []
        for item in node.value:
            seq.append(_build(item, path, seen))
            seq.item_lines.append(item.start_mark.line + 1)
        return seq
    # Scalars: let the safe constructor resolve the tag (int, float, bool, null, str).
    return construct_scalar(node, path)


def load_yaml(path: str | Path) -> Any:
    """Parse ``path`` into YamlMap/YamlList/scalars; a syntax error names file and line."""
    return parse_yaml(read_yaml_text(path), Path(path))


def read_yaml_text(path: str | Path) -> str:
    """A YAML file's text, read bounded (``MAX_YAML_BYTES``); a read or decoding error names file and line."""
    path = Path(path)
    try:
        with path.open("rb") as fh:  # bounded read: a device or a huge file must not be read whole
            data = fh.read(MAX_YAML_BYTES + 1)
        if len(data) > MAX_YAML_BYTES:
            raise YamlSourceError(f"{path}: over the {MAX_YAML_BYTES} byte limit of a YAML file")
        text = data.decode("utf-8")
    except OSError as exc:
        raise YamlSourceError(f"{path}: cannot read file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        line = exc.object.count(b"\n", 0, exc.start) + 1
        raise YamlSourceError(f"{path}:{line}: not UTF-8 text ({exc.reason})") from None
    return text


def parse_yaml(text: str, path: str | Path = "<string>") -> Any:
    """Parse YAML text (``path`` only names it in errors)."""
    path = Path(path)
    node = compose_yaml(text, path)
    if node is None:
        return None
    return _build(node, path)


def line_of(container: Any, key: Any = None, default: int = 0) -> int:
    """The line of ``container[key]`` (or of the container when key is None)."""
    if key is not None:
        if isinstance(container, YamlMap):
            return container.key_lines.get(key, container.line)
        if isinstance(container, YamlList) and isinstance(key, int) and 0 <= key < len(container.item_lines):
            return container.item_lines[key]
    return getattr(container, "line", default) or default
