"""The tree status snapshot and the terminal watch: nodes with statuses, the keys the tree uses, odd values."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import py_trees
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from skills_for_tests import FakeRobot, registry_with_test_skills

from bt_companion.model import Group, Track
from bt_companion.tree import Context, ManualClock, Runtime, load_tree
from bt_companion.tree.snapshot import (
    FORMAT,
    MAX_ITEMS,
    MAX_TEXT,
    render_text,
    runtime_snapshot,
    summarise,
    to_json,
    tree_keys,
    tree_snapshot,
)
from bt_companion.tree.watch import CLEAR, SEPARATOR, TerminalWatch

TREE = """\
format: bt_companion/1
main: Main
trees:
  Main:
    root:
      type: Selector
      name: Top
      memory: false
      children:
        - type: Sequence
          name: Work
          memory: false
          children:
            - {type: Produce, out: {value: "{v}"}}
            - {type: Scale, in: {value: "{v}", gain: 2.0}, out: {result: "{r}"}}
            - {type: Lifecycle, name: Busy, params: {mode: running}}
        - {type: Stop, params: {reason: nothing to do}}
"""

FAILING = """\
format: bt_companion/1
main: Main
trees:
  Main:
    root:
      type: Selector
      name: Top
      memory: false
      children:
        - {type: Scale, name: NoInput, in: {value: "{missing}"}, out: {result: "{r}"}}
        - {type: Stop, params: {reason: nothing to do}}
"""


def _runtime(write_yaml, text: str = TREE) -> tuple[Runtime, ManualClock]:
    clock = ManualClock(100.0)
    tree = load_tree(write_yaml("t.yaml", text), registry=registry_with_test_skills())
    return Runtime(tree=tree, context=Context(io=FakeRobot(clock), clock=clock), rate_hz=10), clock


def _nodes(snapshot_node: dict) -> dict[str, dict]:
    out = {snapshot_node["name"]: snapshot_node}
    for child in snapshot_node.get("children", []):
        out.update(_nodes(child))
    return out


def test_snapshot_has_every_node_with_its_status_and_the_tree_keys(write_yaml):
    runtime, clock = _runtime(write_yaml)
    runtime.setup()
    for _ in range(3):
        runtime.tick_once()
        clock.advance(0.1)
    snap = runtime_snapshot(runtime)
    assert snap["format"] == FORMAT and snap["tree"] == "Main" and snap["tick"] == 3
    assert snap["t"] == pytest.approx(100.3)
    assert snap["status"] == "RUNNING"
    nodes = _nodes(snap["root"])
    assert set(nodes) == {"Top", "Work", "Produce", "Scale", "Busy", "Stop"}
    assert {name: n["status"] for name, n in nodes.items()} == {
        "Top": "RUNNING", "Work": "RUNNING", "Produce": "SUCCESS", "Scale": "SUCCESS", "Busy": "RUNNING",
        "Stop": "INVALID"}
    assert nodes["Top"]["kind"] == "selector" and nodes["Top"]["memory"] is False
    assert nodes["Work"]["type"] == "Sequence" and [c["name"] for c in nodes["Work"]["children"]] == [
        "Produce", "Scale", "Busy"]
    assert nodes["Produce"]["type"] == "Produce" and nodes["Produce"]["kind"] == "behaviour"
    # the wired keys, with their values; the literal gain is not a key
    assert snap["blackboard"] == {"/v": 3.0, "/r": 6.0}
    assert json.loads(to_json(snap)) == snap
    runtime.shutdown()


def test_a_failing_branch_shows_its_status_and_the_fallbacks_feedback(write_yaml):
    runtime, _ = _runtime(write_yaml, FAILING)
    runtime.tick_once()
    nodes = _nodes(runtime_snapshot(runtime)["root"])
    assert nodes["NoInput"]["status"] == "FAILURE"
    assert nodes["Stop"]["status"] == "SUCCESS" and nodes["Stop"]["feedback"] == "stopped: nothing to do"
    assert runtime_snapshot(runtime)["blackboard"] == {"/missing": None, "/r": None}
    runtime.shutdown()


def test_text_shows_the_tree_with_status_marks_and_feedback(write_yaml):
    runtime, _ = _runtime(write_yaml)
    runtime.tick_once()
    text = render_text(runtime_snapshot(runtime))
    lines = text.splitlines()
    assert lines[0] == "Main  t=100.00 s  tick 1: RUNNING"
    assert lines[1:7] == [
        "[o] Top [*]",
        "    [-] Work [*]",
        "        --> Produce [✓]",
        "        --> Scale [✓]",
        "        --> Busy [*]",
        "    --> Stop [-]",
    ]
    assert lines[7] == "blackboard:" and "  /r: 2.0" in lines and "  /v: 1.0" in lines
    runtime.shutdown()
    # a snapshot read back from JSON draws the same; ascii marks for terminals without unicode
    runtime2, _ = _runtime(write_yaml, FAILING)
    runtime2.tick_once()
    snap = runtime_snapshot(runtime2)
    assert render_text(json.loads(to_json(snap))) == render_text(snap)
    ascii_text = render_text(snap, unicode=False, blackboard=False)
    assert "    --> NoInput [x]" in ascii_text.splitlines()
    assert "    --> Stop [o] -- stopped: nothing to do" in ascii_text.splitlines()
    assert "blackboard:" not in ascii_text
    runtime2.shutdown()


class _BadRepr:
    def __repr__(self) -> str:
        raise RuntimeError("no repr for you")


class _BadMapping(dict):
    def items(self):  # type: ignore[override]
        raise RuntimeError("items exploded")


@dataclasses.dataclass
class _Wide:
    a: float = float("nan")
    b: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1000, 3)))
    c: bytes = b"\x00" * 10_000
    d: str = "x" * 10_000


def _tracks(n: int) -> tuple[Track, ...]:
    return tuple(Track(id=i, t=1.0, x=0.123456 * i, y=-1.0, history=np.zeros((50, 3))) for i in range(n))


def test_odd_blackboard_values_never_raise_and_stay_small(write_yaml):
    loop: list = []
    loop.append(loop)
    odd = {
        "/nan": float("nan"), "/inf": float("-inf"), "/huge": 10**400, "/bytes": b"\xff" * 5,
        "/loop": loop, "/bad_repr": _BadRepr(), "/bad_map": _BadMapping(a=1), "/wide": _Wide(),
        "/many": list(range(10_000)), "/map": {i: str(i) for i in range(500)}, "/set": {1, "a", 2.5},
        "/tracks": _tracks(100), "/array": np.arange(4.0), "/np_scalar": np.float32(1.5), "/gen": (i for i in ()),
        "/type": int, "/group": Group(members=frozenset({3, 1, 2}), t=2.0), "/status": py_trees.common.Status.FAILURE,
    }
    snap = tree_snapshot(py_trees.behaviours.Success("s"), keys=sorted(odd), read=odd.__getitem__)
    text = to_json(snap)  # strict JSON: no NaN, nothing unserialisable
    board = json.loads(text)["blackboard"]
    assert len(text) < 12_000
    assert board["/nan"] == "nan" and board["/inf"] == "-inf"
    assert board["/huge"].startswith("<int of")
    assert board["/bad_repr"].startswith("<_BadRepr")
    assert board["/bad_map"].startswith("<_BadMapping: cannot summarise")
    assert board["/wide"]["b"] == {"array": [1000, 3], "dtype": "float64"} and board["/wide"]["c"] == "<10000 bytes>"
    assert len(board["/wide"]["d"]) == MAX_TEXT
    assert len(board["/many"]) == MAX_ITEMS + 1 and board["/many"][-1] == f"+{10_000 - MAX_ITEMS} more"
    assert board["/tracks"]["tracks"] == 100 and board["/tracks"]["ids"][:3] == [0, 1, 2]
    assert board["/tracks"]["xy"][2] == [0.247, -1.0]
    assert board["/array"] == {"array": [4], "values": [0.0, 1.0, 2.0, 3.0]}
    assert board["/np_scalar"] == 1.5
    assert board["/group"] == {"type": "Group", "members": [1, 2, 3], "t": 2.0}
    assert board["/status"] == "FAILURE"
    # a reader that raises is reported for its key, the others still read
    def read(key: str):
        if key == "/boom":
            raise KeyError(key)
        return 1

    assert tree_snapshot(py_trees.behaviours.Success("s"), keys=["/boom", "/ok"], read=read)["blackboard"] == {
        "/boom": "<unreadable: KeyError>", "/ok": 1}
    assert render_text(snap)  # and the text renderer takes it too


_LEAVES = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=300),
    st.binary(max_size=50), hnp.arrays(np.float64, hnp.array_shapes(max_dims=3, max_side=8)),
)
_VALUES = st.recursive(_LEAVES, lambda inner: st.one_of(
    st.lists(inner, max_size=30), st.tuples(inner, inner), st.dictionaries(st.text(max_size=60), inner, max_size=30),
    st.frozensets(st.integers(), max_size=30)), max_leaves=60)


@given(_VALUES)
def test_any_value_summarises_to_strict_json(value):
    out = summarise(value)
    json.dumps(out, allow_nan=False)


def test_keys_of_a_tree_built_in_code_are_its_clients_keys():
    root = py_trees.composites.Sequence("S", memory=False, children=[])
    node = py_trees.behaviours.Success("w")
    client = node.attach_blackboard_client(name="w")
    client.register_key("/a/b", access=py_trees.common.Access.WRITE)
    client.register_key("c", access=py_trees.common.Access.READ, remap_to="/elsewhere")
    root.add_child(node)
    assert tree_keys(root) == ["/a/b", "/elsewhere"]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


class _Closed(io.StringIO):
    def write(self, s: str) -> int:
        raise BrokenPipeError("reader went away")


def test_watch_draws_once_a_period_of_the_run_clock(write_yaml):
    runtime, _ = _runtime(write_yaml)
    out = io.StringIO()
    watch = TerminalWatch(out, period_s=1.0)
    runtime.post_tick.append(watch)
    runtime.run(duration_s=3.0)  # ticks at 100.0 .. 102.9 on the manual clock: draws at 100, 101, 102
    assert watch.drawn == 3
    text = out.getvalue()
    assert CLEAR not in text  # not a terminal: drawings one after another
    assert text.count(SEPARATOR) == 3 and text.count("[o] Top [*]") == 3
    assert "Main  t=100.00 s  tick 1: RUNNING" in text and "Main  t=102.00 s  tick 21: RUNNING" in text


def test_watch_clears_the_screen_on_a_terminal_and_gives_up_on_a_dead_stream(write_yaml, caplog):
    runtime, _ = _runtime(write_yaml)
    tty = _Tty()
    tty_watch = TerminalWatch(tty, period_s=0.0)
    dead_watch = TerminalWatch(_Closed(), period_s=0.0)
    runtime.post_tick.extend([tty_watch, dead_watch])
    stats = runtime.run(max_ticks=4)
    assert stats.ticks == 4  # the dead stream did not stop the run
    assert tty_watch.drawn == 4 and tty.getvalue().count(CLEAR) == 4 and SEPARATOR not in tty.getvalue()
    assert dead_watch.drawn == 0
    assert sum("tree watch stopped" in r.getMessage() for r in caplog.records) == 1  # said once
    with pytest.raises(ValueError, match="period_s"):
        TerminalWatch(io.StringIO(), period_s=float("nan"))


def test_sim_watch_draws_the_tree_on_stderr_and_keeps_stdout_for_the_metrics(capsys):
    from bt_companion.cli import main

    assert main(["sim", "--scenario", "s1_baseline", "--tree", "companion", "--duration-s", "2.05", "--watch",
                 "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["duration_s"] > 0  # stdout is the one JSON object
    drawings = [block for block in err.split("\n") if block.startswith("Companion  t=")]
    assert len(drawings) == 3  # t = 0, 1, 2 s of sim time
    assert "--> TrackWithMPPICBF" in err and "/group:" in err
