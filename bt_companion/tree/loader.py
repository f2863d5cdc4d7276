"""Build a py_trees tree from a ``bt_companion/1`` YAML file (docs/ARCHITECTURE.md, Tree YAML format).

The loader checks everything it can before anything global happens: node types against
the built-ins and the skill registry, parameters against each skill's declaration,
ports against its typed ``INPUT_PORTS``/``OUTPUT_PORTS`` (literals converted to the port
type here, not at run time), subtree links, imports and cycles, and that every key's
writers and readers agree on its type. Only when the whole tree is built are ports
wired and literals written to the blackboard, so a failed load leaves nothing behind.

Every error names the file, the line, and the node path in the form
``Companion/Sequence[2]/SelectCell`` (the index is the child taken at each level).
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour

from bt_companion.errors import UserError
from bt_companion.tree.builtins import BUILTINS, RESERVED, SUBTREE, NodeKind
from bt_companion.tree.registry import RegistryError, SkillRegistry
from bt_companion.tree.skill import ParamError, Skill, convert_params, convert_port_literal, did_you_mean
from bt_companion.yamlsrc import YamlList, YamlMap, YamlSourceError, line_of, load_yaml

FORMAT = "bt_companion/1"
LITERAL_NAMESPACE = "/__literals__"
_KEY_RE = re.compile(r"^\{(=|/?[A-Za-z_][A-Za-z0-9_]*(?:/[A-Za-z_][A-Za-z0-9_]*)*)\}$")
_FILE_KEYS = ("format", "main", "imports", "trees", "description")
_TREE_KEYS = ("root", "description")
_COMMON_NODE_KEYS = ("type", "name", "description")
#: How deep SubTree references and imports may chain (each level is a recursion of the loader).
MAX_SUBTREE_DEPTH = 32
MAX_IMPORT_DEPTH = 32
#: Nodes one tree may build (subtrees counted where used): the shipped trees have about 15, and
#: every skill is constructed at load time (milliseconds each), so a tree of thousands would
#: take seconds to refuse or accept.
MAX_NODES = 256


class TreeLoadError(UserError):
    """A tree file is wrong; ``str()`` is ``file:line node/path: message``."""

    def __init__(self, file: Path | str, line: int, node_path: str, message: str) -> None:
        self.file = Path(file)
        self.line = line
        self.node_path = node_path
        message = " ".join(str(message).split())  # one line, whatever a skill's exception said
        self.message = message
        where = f"{self.file.name}:{line}" if line else self.file.name
        super().__init__(f"{where} {node_path}: {message}" if node_path else f"{where}: {message}")


@dataclass(frozen=True)
class TreeDef:
    """One named tree of a file: its raw root node and where it was written."""

    name: str
    file: Path
    line: int
    root: Any


@dataclass(frozen=True)
class PortLink:
    """One wired port, for display and for checking that a key's users agree on a type."""

    node_path: str
    port: str
    direction: str  # "in" | "out"
    key: str
    data_type: Any
    file: Path
    line: int
    literal: bool = False


@dataclass
class LoadedTree:
    """A built tree: the py_trees root plus what the loader learned on the way."""

    name: str
    root: Behaviour
    source: Path
    files: list[Path]
    links: list[PortLink]
    skills: list[Skill]
    literal_client: py_trees.blackboard.Client | None = None

    def keys(self) -> set[str]:
        return {link.key for link in self.links if not link.literal}


@dataclass
class _Scope:
    """Where a node is being built: file, tree, blackboard namespace, subtree key links."""

    tree: TreeDef
    namespace: str
    aliases: dict[str, str]
    subtree_stack: tuple[str, ...]
    used_aliases: set[str] = field(default_factory=set)

    def resolve(self, name: str) -> str:
        """Blackboard key for ``{name}`` in this scope (aliases link to the parent's keys)."""
        if name.startswith("/"):
            return name
        if name in self.aliases:
            self.used_aliases.add(name)
            return self.aliases[name]
        return py_trees.blackboard.Blackboard.absolute_name(self.namespace, name)


@dataclass
class _Pending:
    """A skill built but not yet wired (wiring waits until the whole tree is built)."""

    node: Skill
    remappings: dict[str, str]
    namespace: str


def find_tree_file(source: str | Path) -> Path:
    """A path as given, or a tree name looked up among the installed trees (``trees/NAME.yaml``)."""
    path = Path(source)
    if path.is_file():  # a folder named like a tree (a bench -o DIR, say) must not hide it
        return path
    name = str(source)
    if "/" not in name and "\\" not in name:
        stem = name[:-5] if name.endswith(".yaml") else name
        candidate = resources.files("bt_companion.trees").joinpath(f"{stem}.yaml")
        if candidate.is_file():
            return Path(str(candidate))
        available = sorted(p.name[:-5] for p in resources.files("bt_companion.trees").iterdir()
                           if p.name.endswith(".yaml"))
        raise UserError(f"no tree file '{source}' and no installed tree '{stem}'"
                        f"{did_you_mean(stem, available)}; installed: {', '.join(available) or 'none'}")
    raise UserError(f"no tree file '{source}'")


class TreeLoader:
    """Loads tree files against a skill registry; one instance may load many trees."""

    def __init__(self, registry: SkillRegistry | None = None) -> None:
        self.registry = registry if registry is not None else SkillRegistry.from_entry_points()

    # ---------------------------------------------------------------- files & imports
    def _read_file(self, path: Path, chain: tuple[Path, ...], trees: dict[str, TreeDef],
                   files: list[Path], import_line: int, importer: Path | None) -> YamlMap:
        try:
            resolved = path.resolve()
            is_file = path.is_file()
        except (OSError, ValueError, RuntimeError) as exc:  # a name too long, a symlink loop
            why = getattr(exc, "strerror", None) or exc
            raise TreeLoadError(importer or path, import_line, "",
                                f"cannot open imported file '{path}': {why}") from None
        if len(chain) >= MAX_IMPORT_DEPTH:
            raise TreeLoadError(importer or path, import_line, "",
                                f"imports nested deeper than {MAX_IMPORT_DEPTH} files")
        if resolved in chain:
            cycle = " -> ".join(p.name for p in (*chain, resolved))
            raise TreeLoadError(importer or path, import_line, "", f"import cycle: {cycle}")
        if not is_file:
            raise TreeLoadError(importer or path, import_line, "", f"imported file '{path}' does not exist")
        try:
            doc = load_yaml(path)
        except YamlSourceError as exc:
            raise UserError(str(exc)) from None
        if not isinstance(doc, YamlMap):
            raise TreeLoadError(path, line_of(doc, default=1), "",
                                "a tree file must be a mapping with 'format' and 'trees'")
        for key in doc:
            if key not in _FILE_KEYS:
                raise TreeLoadError(path, line_of(doc, key), "",
                                    f"unknown key '{key}'{did_you_mean(str(key), _FILE_KEYS)}")
        if doc.get("format") != FORMAT:
            raise TreeLoadError(path, line_of(doc, "format", doc.line), "",
                                f"'format' must be '{FORMAT}', got {doc.get('format')!r}")
        if resolved not in [f.resolve() for f in files]:
            files.append(path)
        imports = doc.get("imports", [])
        if not isinstance(imports, list) or not all(isinstance(i, str) for i in imports):
            raise TreeLoadError(path, line_of(doc, "imports"), "", "'imports' must be a list of file names")
        for i, name in enumerate(imports):
            if not name.strip() or "\0" in name:
                raise TreeLoadError(path, line_of(imports, i, line_of(doc, "imports")), "",
                                    f"imports[{i}] must be a file name, got {name!r}")
        for i, name in enumerate(imports):
            self._read_file(path.parent / name, (*chain, resolved), trees, files,
                            line_of(imports, i, line_of(doc, "imports")), path)
        raw_trees = doc.get("trees")
        if not isinstance(raw_trees, YamlMap) or not raw_trees:
            raise TreeLoadError(path, line_of(doc, "trees", doc.line), "", "'trees' must map tree names to trees")
        for name, body in raw_trees.items():
            line = line_of(raw_trees, name)
            if not isinstance(name, str):
                raise TreeLoadError(path, line, "", f"tree name must be a string, got {name!r}")
            if not isinstance(body, YamlMap):
                raise TreeLoadError(path, line, name, "a tree must be a mapping with 'root'")
            for key in body:
                if key not in _TREE_KEYS:
                    raise TreeLoadError(path, line_of(body, key), name,
                                        f"unknown key '{key}'{did_you_mean(str(key), _TREE_KEYS)}")
            if "root" not in body:
                raise TreeLoadError(path, line, name, "tree has no 'root'")
            if name in trees and trees[name].file.resolve() != resolved:
                other = trees[name]
                raise TreeLoadError(path, line, name,
                                    f"tree '{name}' is also defined in {other.file.name}:{other.line}")
            trees[name] = TreeDef(name, path, line, body["root"])
        return doc

    # ---------------------------------------------------------------- entry point
    def load(self, source: str | Path, *, tree: str | None = None, namespace: str = "/") -> LoadedTree:
        """Load the ``main`` tree (or ``tree``) of ``source``; all or nothing."""
        path = find_tree_file(source)
        trees: dict[str, TreeDef] = {}
        files: list[Path] = []
        doc = self._read_file(path, (), trees, files, 0, None)
        main = tree if tree is not None else doc.get("main")
        if main is not None and not isinstance(main, str):
            raise TreeLoadError(path, line_of(doc, "main", doc.line), "",
                                f"'main' must be the name of a tree, got {type(main).__name__} {main!r}")
        if main is None:
            local = [n for n, d in trees.items() if d.file == path]
            if len(local) != 1:
                raise TreeLoadError(path, doc.line, "", "no 'main' given and the file defines several trees")
            main = local[0]
        if main not in trees:
            raise TreeLoadError(path, line_of(doc, "main", doc.line), "",
                                f"main tree '{main}' is not defined{did_you_mean(str(main), list(trees))}")
        self._trees = trees
        self._pending: list[_Pending] = []
        self._links: list[PortLink] = []
        self._literals: dict[str, Any] = {}
        self._namespaces_used: set[str] = set()
        self._literal_ids = itertools.count()
        self._n_nodes = 0
        scope = _Scope(trees[main], namespace, {}, (main,))
        root = self._build(trees[main].root, scope, [], line_of(trees[main].root, default=trees[main].line))
        self._check_key_types()
        literal_client = self._wire()
        skills = [p.node for p in self._pending]
        return LoadedTree(name=main, root=root, source=path, files=files, links=self._links, skills=skills,
                          literal_client=literal_client)

    # ---------------------------------------------------------------- nodes
    def _err(self, scope: _Scope, line: int, path: list[str], message: str) -> TreeLoadError:
        return TreeLoadError(scope.tree.file, line, "/".join([scope.tree.name, *path]), message)

    def _build(self, raw: Any, scope: _Scope, parents: list[str], line: int) -> Behaviour:
        if not isinstance(raw, YamlMap):
            raise self._err(scope, line, parents, f"a node must be a mapping with 'type', got {raw!r}")
        line = raw.line
        self._n_nodes += 1
        if self._n_nodes > MAX_NODES:
            raise self._err(scope, line, parents, f"the tree has more than {MAX_NODES} nodes")
        type_id = raw.get("type")
        if not isinstance(type_id, str):
            raise self._err(scope, line, parents, "node has no 'type'")
        label = raw.get("name", type_id)
        if not isinstance(label, str) or not label:
            raise self._err(scope, line_of(raw, "name"), [*parents, type_id], "'name' must be a non-empty string")
        here = [*parents, label]
        if type_id in BUILTINS:
            return self._build_builtin(raw, BUILTINS[type_id], label, scope, parents, here)
        if type_id == SUBTREE:
            return self._build_subtree(raw, label, scope, here)
        if type_id not in self.registry:
            raise self._err(scope, line_of(raw, "type"), here,
                            f"unknown node type '{type_id}'{self.registry.suggestion(type_id, list(RESERVED))}")
        return self._build_skill(raw, type_id, label, scope, here)

    def _check_keys(self, raw: YamlMap, allowed: tuple[str, ...], scope: _Scope, here: list[str]) -> None:
        for key in raw:
            if key not in allowed:
                raise self._err(scope, line_of(raw, key), here,
                                f"unknown key '{key}' for {raw['type']}{did_you_mean(str(key), allowed)}")

    def _build_builtin(self, raw: YamlMap, kind: NodeKind, label: str, scope: _Scope,
                       parents: list[str], here: list[str]) -> Behaviour:
        structure = {"children": ("children",), "child": ("child",), "guard": ("condition", "child")}[kind.arity]
        self._check_keys(raw, (*_COMMON_NODE_KEYS, *structure, *kind.params), scope, here)
        try:
            params = convert_params(kind.params, {k: raw[k] for k in kind.params if k in raw})
        except ParamError as exc:
            raise self._err(scope, line_of(raw, exc.key, line_of(raw, default=0)),
                            here, str(exc)) from None
        if kind.arity == "children":
            children_raw = raw.get("children")
            if not isinstance(children_raw, YamlList) or not children_raw:
                raise self._err(scope, line_of(raw, "children"), here,
                                f"{kind.type_id} needs a non-empty 'children' list")
            children = [
                self._build(child, scope, [*parents, f"{label}[{i}]"], line_of(children_raw, i))
                for i, child in enumerate(children_raw)
            ]
            return kind.make(name=label, children=children, **params)
        if kind.arity == "child":
            if "child" not in raw:
                raise self._err(scope, raw.line, here, f"decorator {kind.type_id} needs exactly one 'child'")
            child = self._build(raw["child"], scope, [*parents, label], line_of(raw, "child"))
            return kind.make(name=label, child=child, **params)
        for key in ("condition", "child"):
            if key not in raw:
                raise self._err(scope, raw.line, here, f"Guard needs '{key}'")
        condition = self._build(raw["condition"], scope, [*parents, f"{label}[condition]"], line_of(raw, "condition"))
        child = self._build(raw["child"], scope, [*parents, f"{label}[child]"], line_of(raw, "child"))
        return kind.make(name=label, condition=condition, child=child)

    def _parse_ref(self, value: Any, port_name: str) -> str | None:
        """The key name inside ``{...}`` (``{=}`` gives the port name), None for a literal."""
        if isinstance(value, str) and value.startswith("{"):
            match = _KEY_RE.match(value)
            if match is None:
                raise ValueError(f"bad remap {value!r}: a key is written {{name}}, {{/absolute/name}} or {{=}}")
            name = match.group(1)
            return port_name if name == "=" else name
        return None

    def _build_skill(self, raw: YamlMap, type_id: str, label: str, scope: _Scope, here: list[str]) -> Skill:
        self._check_keys(raw, (*_COMMON_NODE_KEYS, "params", "in", "out"), scope, here)
        try:
            cls = self.registry.get(type_id)
        except RegistryError as exc:
            raise self._err(scope, line_of(raw, "type"), here, str(exc)) from None
        params_raw = raw.get("params", YamlMap())
        if not isinstance(params_raw, dict):
            raise self._err(scope, line_of(raw, "params"), here, "'params' must be a mapping")
        try:
            cls.validate_params(dict(params_raw))
        except ParamError as exc:
            line = line_of(params_raw, exc.key) if exc.key in params_raw else line_of(raw, "params", raw.line)
            raise self._err(scope, line, here, str(exc)) from None
        try:
            node = cls(name=label, **dict(params_raw))
        except Exception as exc:  # a skill's constructor refusing its params is a tree error
            raise self._err(scope, line_of(raw, "params", raw.line), here,
                            f"{type_id} refused its parameters: {type(exc).__name__}: {exc}") from None
        remappings: dict[str, str] = {}
        inputs, outputs = cls.input_ports(), cls.output_ports()
        for direction, declared, other in (("in", inputs, outputs), ("out", outputs, inputs)):
            ports_raw = raw.get(direction, YamlMap())
            if not isinstance(ports_raw, dict):
                raise self._err(scope, line_of(raw, direction), here, f"'{direction}' must map port names to keys")
            for port, value in ports_raw.items():
                line = line_of(ports_raw, port)
                if port not in declared:
                    hint = (f" ('{port}' is an {'output' if direction == 'in' else 'input'} port: "
                            f"put it under '{'out' if direction == 'in' else 'in'}')") if port in other else \
                        did_you_mean(str(port), list(declared))
                    raise self._err(scope, line, here,
                                    f"{type_id} has no {direction}put port '{port}'{hint}; "
                                    f"its {direction}puts: {', '.join(declared) or 'none'}")
                info = declared[port]
                try:
                    ref = self._parse_ref(value, port)
                except ValueError as exc:
                    raise self._err(scope, line, here, f"port '{port}': {exc}") from None
                if ref is None:
                    if direction == "out":
                        raise self._err(scope, line, here,
                                        f"output port '{port}' must name a key like '{{{port}}}', "
                                        f"got literal {value!r}")
                    try:
                        converted = convert_port_literal(value, info.data_type)
                    except ValueError as exc:
                        raise self._err(scope, line, here, f"input port '{port}' {exc}") from None
                    key = f"{LITERAL_NAMESPACE}/l{next(self._literal_ids)}"
                    self._literals[key] = converted
                    remappings[port] = key
                    self._links.append(PortLink("/".join([scope.tree.name, *here]), port, direction, key,
                                                info.data_type, scope.tree.file, line, literal=True))
                    continue
                key = scope.resolve(ref)
                remappings[port] = key
                self._links.append(PortLink("/".join([scope.tree.name, *here]), port, direction, key,
                                            info.data_type, scope.tree.file, line))
        for port, info in inputs.items():
            if info.required and not info.has_default and port not in remappings:
                raise self._err(scope, raw.line, here,
                                f"missing required input port '{port}' ({info.description or info.data_type})")
        self._pending.append(_Pending(node, remappings, scope.namespace))
        return node

    def _build_subtree(self, raw: YamlMap, label: str, scope: _Scope, here: list[str]) -> Behaviour:
        self._check_keys(raw, (*_COMMON_NODE_KEYS, "tree", "in", "out"), scope, here)
        name = raw.get("tree")
        if not isinstance(name, str) or name not in self._trees:
            raise self._err(scope, line_of(raw, "tree", raw.line), here,
                            f"SubTree refers to unknown tree {name!r}{did_you_mean(str(name), list(self._trees))}")
        if len(scope.subtree_stack) > MAX_SUBTREE_DEPTH:
            raise self._err(scope, line_of(raw, "tree"), here, f"subtrees nested deeper than {MAX_SUBTREE_DEPTH}")
        if name in scope.subtree_stack:
            cycle = " -> ".join((*scope.subtree_stack, name))
            raise self._err(scope, line_of(raw, "tree"), here, f"subtree cycle: {cycle}")
        aliases: dict[str, str] = {}
        lines: dict[str, int] = {}
        for direction in ("in", "out"):
            links = raw.get(direction, YamlMap())
            if not isinstance(links, dict):
                raise self._err(scope, line_of(raw, direction), here, f"'{direction}' must map subtree keys to keys")
            for inner, value in links.items():
                line = line_of(links, inner)
                try:
                    ref = self._parse_ref(value, str(inner))
                except ValueError as exc:
                    raise self._err(scope, line, here, f"link '{inner}': {exc}") from None
                if ref is None:
                    raise self._err(scope, line, here,
                                    f"SubTree {direction} '{inner}' must link to a key like '{{{inner}}}', "
                                    f"got {value!r}")
                if not isinstance(inner, str) or not _KEY_RE.match("{" + inner + "}") or inner.startswith("/"):
                    raise self._err(scope, line, here, f"bad subtree key name {inner!r}")
                if inner in aliases:
                    raise self._err(scope, line, here, f"subtree key '{inner}' is linked twice")
                aliases[inner] = scope.resolve(ref)
                lines[inner] = line
        base = py_trees.blackboard.Blackboard.absolute_name(scope.namespace, label)
        namespace = base
        for n in itertools.count(2):
            if namespace not in self._namespaces_used:
                break
            namespace = f"{base}_{n}"
        self._namespaces_used.add(namespace)
        tree_def = self._trees[name]
        inner_scope = _Scope(tree_def, namespace, aliases, (*scope.subtree_stack, name))
        root = self._build(tree_def.root, inner_scope, [], line_of(tree_def.root, default=tree_def.line))
        unused = set(aliases) - inner_scope.used_aliases
        if unused:
            bad = sorted(unused)[0]
            inner_keys = {lk.key.rsplit("/", 1)[-1] for lk in self._links if lk.key.startswith(namespace + "/")}
            raise self._err(scope, lines[bad], here,
                            f"bad remap: tree '{name}' uses no key '{bad}'{did_you_mean(bad, inner_keys)}")
        return root

    # ---------------------------------------------------------------- whole-tree checks
    def _check_key_types(self) -> None:
        by_key: dict[str, list[PortLink]] = {}
        for link in self._links:
            if not link.literal:
                by_key.setdefault(link.key, []).append(link)
        for key, links in by_key.items():
            writers = [lk for lk in links if lk.direction == "out"]
            readers = [lk for lk in links if lk.direction == "in"]
            for w in writers:
                for r in readers:
                    if not _type_fits(w.data_type, r.data_type):
                        raise TreeLoadError(
                            r.file, r.line, r.node_path,
                            f"input port '{r.port}' expects {_tname(r.data_type)} but key '{key}' is written as "
                            f"{_tname(w.data_type)} by {w.node_path}.{w.port} ({w.file.name}:{w.line})",
                        )

    def _wire(self) -> py_trees.blackboard.Client | None:
        for pending in self._pending:
            pending.node.setup_ports(port_remappings=pending.remappings, subtree_namespace=pending.namespace)
        if not self._literals:
            return None
        client = py_trees.blackboard.Client(name="bt_companion.literals")
        for key, value in self._literals.items():
            client.register_key(key=key, access=py_trees.common.Access.WRITE)
            client.set(key, value, overwrite=True)
        return client


def _tname(t: Any) -> str:
    return getattr(t, "__name__", None) or str(t)


def _type_fits(written: Any, read: Any) -> bool:
    if read is object or written is object:
        return True
    if isinstance(written, type) and isinstance(read, type):
        return issubclass(written, read)
    return True  # generics and unions are checked at run time by py_trees


def load_tree(source: str | Path, *, registry: SkillRegistry | None = None, tree: str | None = None,
              namespace: str = "/") -> LoadedTree:
    """Load a tree file (or an installed tree by name); raises TreeLoadError on any problem."""
    return TreeLoader(registry).load(source, tree=tree, namespace=namespace)
