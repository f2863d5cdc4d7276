"""A JSON Schema (draft 2020-12) of the tree format, generated from the live registry.

Editors (VS Code's YAML extension, say) validate and complete tree files with it, and
because it is made from the same declarations the loader checks, it cannot drift.
"""

from __future__ import annotations

from typing import Any

from bt_companion.tree.builtins import BUILTINS, SUBTREE
from bt_companion.tree.loader import FORMAT
from bt_companion.tree.registry import SkillRegistry
from bt_companion.tree.skill import Param

_JSON_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string", list: "array", dict: "object"}
_KEY_PATTERN = r"^\{(=|/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)\}$"


_SCHEMA_KEYS = {"choices": "enum", "minimum": "minimum", "maximum": "maximum", "above": "exclusiveMinimum",
                "default": "default", "description": "description"}


def _param_schema(spec: Param) -> dict[str, Any]:
    """JSON schema of one parameter, mapped from the declaration ``Param.describe`` gives."""
    described = spec.describe()
    out: dict[str, Any] = {"type": _JSON_TYPES.get(spec.type, "string")}
    out.update({_SCHEMA_KEYS[k]: v for k, v in described.items() if k in _SCHEMA_KEYS})
    if spec.nullable:
        out["type"] = [out["type"], "null"]
    return out


def tree_schema(registry: SkillRegistry) -> dict[str, Any]:
    node_ref = {"$ref": "#/$defs/node"}
    variants: list[dict[str, Any]] = []
    common = {"type": {}, "name": {"type": "string"}, "description": {"type": "string"}}
    for type_id, kind in BUILTINS.items():
        props: dict[str, Any] = {**common, "type": {"const": type_id}}
        props.update({k: _param_schema(v) for k, v in kind.params.items()})
        required = ["type", *[k for k, v in kind.params.items() if v.required]]
        if kind.arity == "children":
            props["children"] = {"type": "array", "items": node_ref, "minItems": 1}
            required.append("children")
        elif kind.arity == "child":
            props["child"] = node_ref
            required.append("child")
        else:
            props["condition"] = node_ref
            props["child"] = node_ref
            required += ["condition", "child"]
        variants.append({"type": "object", "description": kind.summary, "properties": props,
                         "required": required, "additionalProperties": False})
    links = {"type": "object", "additionalProperties": {"type": "string", "pattern": _KEY_PATTERN}}
    variants.append({"type": "object", "description": "a tree of this file or an import, with linked keys",
                     "properties": {**common, "type": {"const": SUBTREE}, "tree": {"type": "string"},
                                    "in": links, "out": links},
                     "required": ["type", "tree"], "additionalProperties": False})
    for skill_id in registry.ids():
        cls = registry.get(skill_id)
        params = {k: _param_schema(v) for k, v in cls.PARAMETERS.items()}
        ins = {k: {"description": v.description} for k, v in cls.input_ports().items()}
        outs = {k: {"type": "string", "pattern": _KEY_PATTERN, "description": v.description}
                for k, v in cls.output_ports().items()}
        required_in = [k for k, v in cls.input_ports().items() if v.required and not v.has_default]
        props = {**common, "type": {"const": skill_id},
                 "params": {"type": "object", "properties": params, "additionalProperties": False,
                            "required": [k for k, v in cls.PARAMETERS.items() if v.required]},
                 "in": {"type": "object", "properties": ins, "additionalProperties": False, "required": required_in},
                 "out": {"type": "object", "properties": outs, "additionalProperties": False}}
        variants.append({"type": "object", "description": cls.summary(), "properties": props,
                         "required": ["type"], "additionalProperties": False})
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "bt_companion tree file",
        "type": "object",
        "properties": {
            "format": {"const": FORMAT},
            "main": {"type": "string"},
            "description": {"type": "string"},
            "imports": {"type": "array", "items": {"type": "string"}},
            "trees": {"type": "object", "additionalProperties": {
                "type": "object", "properties": {"root": node_ref, "description": {"type": "string"}},
                "required": ["root"], "additionalProperties": False}},
        },
        "required": ["format", "trees"],
        "additionalProperties": False,
        "$defs": {"node": {"oneOf": variants}},
    }
