"""The YAML tree loader: every error class names file, line and node path; good trees tick."""

from __future__ import annotations

import py_trees
import pytest
from py_trees.common import Status
from skills_for_tests import registry_with_test_skills

from bt_companion.errors import UserError
from bt_companion.tree import Context, ManualClock, Runtime, TreeLoadError, load_tree


@pytest.fixture
def registry():
    return registry_with_test_skills()


def _load(path, registry):
    return load_tree(path, registry=registry)


def _error(path, registry) -> TreeLoadError:
    with pytest.raises(UserError) as info:
        _load(path, registry)
    return info.value


HEADER = "format: bt_companion/1\nmain: Main"


def test_yaml_syntax_error_names_file_and_line(write_yaml, registry):
    path = write_yaml("bad.yaml", HEADER + "\ntrees:\n  Main:\n    root: {type: Stop\n")
    err = _error(path, registry)
    assert "bad.yaml:" in str(err) and "YAML syntax error" in str(err)
    assert str(err).split(":")[1].split()[0].isdigit()


def test_unknown_type_suggests_the_close_one(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root:
      type: Sequence
      children:
        - {type: Stop}
        - {type: Stpo}
""")
    err = _error(path, registry)
    assert str(err).startswith("t.yaml:9 Main/Sequence[1]/Stpo: unknown node type 'Stpo'")
    assert "did you mean 'Stop'" in str(err)


def test_unknown_parameter_did_you_mean(write_yaml, registry):
    path = write_yaml("companion.yaml", HEADER + """
trees:
  Main:
    root:
      type: Sequence
      children:
        - {type: Produce, out: {value: "{v}"}}
        - type: Scale
          params:
            offset: 1.0
            reasonr: vlm
          in: {value: "{v}"}
""")
    err = _error(path, registry)
    assert str(err) == ("companion.yaml:12 Main/Sequence[1]/Scale: unknown parameter 'reasonr' "
                        "(did you mean 'reasoner'?)")


def test_ill_typed_parameter(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root: {type: Produce, params: {step: "fast"}}
""")
    err = _error(path, registry)
    assert "t.yaml:5 Main/Produce:" in str(err)
    assert "parameter 'step' expects float, got str 'fast'" in str(err)


def test_builtin_parameter_checked(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root: {type: Sequence, memory: maybe, children: [{type: Stop}]}
""")
    err = _error(path, registry)
    assert "Main/Sequence: parameter 'memory' expects bool" in str(err)


def test_missing_required_port(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root:
      type: Scale
""")
    err = _error(path, registry)
    assert str(err).startswith("t.yaml:6 Main/Scale: missing required input port 'value'")


@pytest.mark.parametrize(
    ("port_yaml", "expected"),
    [
        ('in: {value: "{not a key}"}', "bad remap '{not a key}'"),
        ('in: {valeu: "{v}"}', "Scale has no input port 'valeu' (did you mean 'value'?)"),
        ('in: {value: "{v}"}\n      out: {value: "{w}"}', "has no output port 'value'"),
        ('in: {value: "{v}", result: "{r}"}', "'result' is an output port: put it under 'out'"),
        ('in: {value: "{v}"}\n      out: {result: 3.0}', "output port 'result' must name a key"),
        ('in: {value: "{v}", gain: "high"}', "input port 'gain' expects float, got str 'high'"),
    ],
)
def test_bad_remaps(write_yaml, registry, port_yaml, expected):
    path = write_yaml("t.yaml", HEADER + f"""
trees:
  Main:
    root:
      type: Scale
      {port_yaml}
""")
    err = _error(path, registry)
    assert "t.yaml:" in str(err) and "Main/Scale" in str(err)
    assert expected in str(err)


def test_subtree_link_to_unused_key_is_a_bad_remap(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root: {type: SubTree, tree: Inner, in: {vlaue: "{v}"}}
  Inner:
    root: {type: Scale, in: {value: "{value}"}}
""")
    err = _error(path, registry)
    assert str(err) == "t.yaml:5 Main/SubTree: bad remap: tree 'Inner' uses no key 'vlaue' (did you mean 'value'?)"


def test_import_cycle(write_yaml, registry):
    write_yaml("b.yaml", "format: bt_companion/1\nimports: [a.yaml]\ntrees:\n  B:\n    root: {type: Stop}\n")
    path = write_yaml("a.yaml", HEADER + "\nimports: [b.yaml]\ntrees:\n  Main:\n    root: {type: Stop}\n")
    err = _error(path, registry)
    assert str(err) == "b.yaml:2: import cycle: a.yaml -> b.yaml -> a.yaml"


def test_subtree_cycle(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root: {type: SubTree, tree: A}
  A:
    root: {type: Sequence, children: [{type: Stop}, {type: SubTree, tree: B}]}
  B:
    root: {type: SubTree, tree: A}
""")
    err = _error(path, registry)
    assert str(err) == "t.yaml:9 B/SubTree: subtree cycle: Main -> A -> B -> A"


def test_port_type_mismatch_between_writer_and_reader(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root:
      type: Sequence
      children:
        - {type: WriteText, out: {text: "{v}"}}
        - {type: Scale, in: {value: "{v}"}}
""")
    err = _error(path, registry)
    assert ("t.yaml:9 Main/Sequence[1]/Scale: input port 'value' expects float but key '/v' is written as str"
            in str(err))


def test_unknown_file_key_and_format(write_yaml, registry):
    err = _error(write_yaml("t.yaml", "format: bt_companion/2\ntrees: {Main: {root: {type: Stop}}}\n"), registry)
    assert str(err) == "t.yaml:1: 'format' must be 'bt_companion/1', got 'bt_companion/2'"
    err = _error(write_yaml("u.yaml", HEADER + "\ntress: {}\n"), registry)
    assert str(err) == "u.yaml:3: unknown key 'tress' (did you mean 'trees'?)"


def test_failed_load_leaves_no_blackboard_state(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root:
      type: Sequence
      children:
        - {type: Scale, in: {value: 2.0, gain: 3}}
        - {type: Nope}
""")
    with pytest.raises(TreeLoadError):
        _load(path, registry)
    assert py_trees.blackboard.Blackboard.storage == {}
    assert not [c for c in py_trees.blackboard.Blackboard.clients.values() if "Scale" in c.name]


def test_tree_with_subtree_and_import_loads_and_ticks(write_yaml, registry):
    write_yaml("common.yaml", """
format: bt_companion/1
trees:
  Double:
    root: {type: Scale, in: {value: "{x}", gain: 2}, out: {result: "{y}"}}
""")
    path = write_yaml("main.yaml", HEADER + """
imports: [common.yaml]
trees:
  Main:
    root:
      type: Sequence
      memory: false
      children:
        - {type: Produce, params: {step: 1.5}, out: {value: "{v}"}}
        - {type: SubTree, tree: Double, in: {x: "{v}"}, out: {y: "{doubled}"}}
        - {type: Scale, in: {value: "{doubled}", gain: 10}, out: {result: "{=}"}}
""")
    tree = _load(path, registry)
    assert [f.name for f in tree.files] == ["main.yaml", "common.yaml"]
    clock = ManualClock()
    runtime = Runtime(tree=tree, context=Context(io=None, clock=clock), rate_hz=10)
    runtime.setup()
    assert runtime.tick_once() == Status.SUCCESS
    assert Runtime.blackboard_get("/v") == 1.5
    assert Runtime.blackboard_get("/doubled") == 3.0
    assert Runtime.blackboard_get("/result") == 30.0
    # the subtree's own keys live in its namespace, not the parent's
    assert "/x" not in py_trees.blackboard.Blackboard.storage
    assert runtime.tick_once() == Status.SUCCESS
    assert Runtime.blackboard_get("/result") == 60.0
    runtime.shutdown()


def test_same_tree_twice_gets_two_namespaces(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """
trees:
  Main:
    root:
      type: Sequence
      children:
        - {type: Produce, out: {value: "{v}"}}
        - {type: SubTree, tree: Inner, in: {value: "{v}"}}
        - {type: SubTree, tree: Inner, in: {value: "{v}"}}
  Inner:
    root: {type: Scale, in: {value: "{value}"}, out: {result: "{local}"}}
""")
    tree = _load(path, registry)
    runtime = Runtime(tree=tree, context=Context(io=None, clock=ManualClock()))
    runtime.tick_once()
    assert Runtime.blackboard_get("/SubTree/local") == 1.0
    assert Runtime.blackboard_get("/SubTree_2/local") == 1.0
    runtime.shutdown()


def test_installed_tree_by_name_is_found():
    assert load_tree("follow_nearest").name == "FollowNearest"
    assert load_tree("companion").name == "Companion"
    with pytest.raises(UserError, match="no installed tree 'companoin' \\(did you mean 'companion'\\?\\)"):
        load_tree("companoin")


def test_a_folder_named_like_a_tree_does_not_hide_the_installed_tree(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "companion").mkdir()  # e.g. `bench -o companion` run from here
    assert load_tree("companion").name == "Companion"
