"""Line-aware YAML: positions kept, duplicates and aliases refused (a billion-laughs file fails fast)."""

from __future__ import annotations

import pytest

from bt_companion.yamlsrc import YamlSourceError, line_of, parse_yaml


def test_lines_are_kept():
    doc = parse_yaml("a: 1\nb:\n  - x\n  - {c: 2}\n", "f.yaml")
    assert line_of(doc, "b") == 2 and line_of(doc["b"], 1) == 4 and doc["b"][1]["c"] == 2


def test_duplicate_keys_refused():
    with pytest.raises(YamlSourceError, match=r"f.yaml:2: duplicate key 'a'"):
        parse_yaml("a: 1\na: 2\n", "f.yaml")


def test_alias_bomb_refused_quickly():
    lines = ['a: &a ["x","x","x","x","x","x","x","x","x"]']
    for i in range(1, 9):
        prev = chr(ord("a") + i - 1)
        lines.append(f"{chr(ord('a') + i)}: &{chr(ord('a') + i)} [*{prev},*{prev},*{prev},*{prev},*{prev},*{prev}]")
    with pytest.raises(YamlSourceError, match=r"bomb.yaml:1: YAML aliases \(\*name\) are not supported"):
        parse_yaml("\n".join(lines) + "\n", "bomb.yaml")
