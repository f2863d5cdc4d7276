"""Fuzz every user-facing parser: trees, scenarios, run configs, eval-groups files, VLM answers.

The property, for every target and every input: the parser returns a result, or raises the
project's one-line error (``errors.UserError`` and its subclasses for files; ``AnswerRejected``
for VLM answers) whose message names the place (the file, or the answer's rejection
reason); never any other exception, never longer than ``--budget-s`` (2 s) per input.
Inputs are the shipped files and valid examples, mutated: bytes (flips, NULs, 0xff,
truncation, other encodings), lines (deleted, doubled, swapped, re-indented), YAML/JSON
nodes (replaced by junk values, keys of other types, deleted, doubled), tags (``!!int abc``,
``!!bool maybe``, ``!!python/...``), numbers (400 and 5000 digits, 1e308, NaN, inf,
negative, 2^31), nesting depth (up to 50 000 brackets) and size (past the 100 kB YAML budget).

Each target runs in a child process that the parent watches: an input that takes longer
than the budget is a hang (the child is killed and restarted after it), so a parser stuck
in C code is caught too. Every crash and hang is written to ``--out`` as a reproducer.

    .venv/bin/python benchmarks/fuzz_parsers.py [--inputs 10000] [--targets tree,scenario,...]
                                                [--seed 0] [--budget-s 2] [--out /tmp/fuzz_parsers]

Prints per target: inputs, accepted, rejected cleanly, crashes, hangs and the slowest input.
``tests/test_fuzz_parsers.py`` runs the same targets and mutators for a few hundred inputs
under Hypothesis (``tests/conftest.py`` profiles).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import multiprocessing as mp
import os
import random
import re
import shutil
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
_ETH_CANDIDATES = [Path(p) for p in (os.environ.get("BT_COMPANION_ETH_DIR"),) if p] + [
    ROOT.parent / "shared" / "datasets" / "eth_ewap",
    Path("/work/shared/datasets/eth_ewap"),
]
ETH_DIR = next((c for c in _ETH_CANDIDATES if (c / "seq_eth" / "obsmat.txt").exists()), None)
#: Lines of each ETH obsmat file a seed keeps: whole sequences take 0.5 s to score, too long
#: to fuzz thousands of times; 300 rows still make a few dozen windows and real groups.
ETH_SEED_ROWS = 300

Sample = dict[str, bytes]  # file name -> content (a VLM answer is the file "answer.txt")


# ============================================================================ mutation

INTERESTING_NUMBERS = [
    "0", "-0", "-1", "-7", "1", "3.5", "1000", "1e308", "-1e308", "1e309", "-1e309", "1e-320", ".nan", ".NaN",
    ".inf", "-.inf", "nan", "inf", "NaN", "Infinity", "-Infinity", "2147483647", "2147483648", "4294967296",
    "-2147483649", "9" * 400, "-" + "9" * 400, "1" + "0" * 5000, "0." + "0" * 400 + "1", "1e400", "0x7fffffff",
    "0o777", "0b101", "1_000", "+12", "12:30", "1.", ".5", "1e", "--1", "1e-400", "18446744073709551617",
]
INTERESTING_SCALARS = [
    "!!int abc", "!!int 1.5", "!!bool maybe", "!!float x", "!!float", "!!null x", "!!binary ***", "!!binary aGk=",
    "!!timestamp 2020-13-45", "!!timestamp 2020-01-01", "!!python/object:os.system x", "!!python/name:os.system",
    "!custom v", "!!str", "!!str 5", "!!map x", "!!seq x", "!!set {a, b}", "!!omap [a]", "!!pairs [[a, b]]",
    "[A]", "[[A]]", "{a: 1}", "[]", "{}", "null", "~", "''", '""', '"\\0"', '"a\\x00b"', '"\\ud800"', "true",
    "yes", "no", "on", "*a", "&a x", "? [a]", "|", ">", "'", '"', "- x", ": x", "@x", "`x", "\t", "\ufeff",
    "2020-01-01", "12:30:00", "x" * 5000, "é☃\u202e", "\x00", "\x7f", "\x1b[31m", "a\\nb", "{{x}}", "{=}", "{/x/y}",
    "{ x", "- - - x", "!!merge <<", "<<: {a: 1}", "%TAG ! x", "[a, *b]",
]
INTERESTING_KEYS = ["5", "-1", "1.5", "[a]", "{a: 1}", "null", "~", "true", "''", "? [a, b]", "!!int 3", "x" * 300,
                    "\x00", "type", "name", "params", "children", "root", "id", "group", "start", "backend", "seed"]
_NUMBER_RE = re.compile(rb"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])")
_VALUE_RE = re.compile(rb"(:[ \t]+)([^\n#{}\[\],]+)")
_KEY_RE = re.compile(rb"^([ \t]*-?[ \t]*)([A-Za-z_][A-Za-z0-9_]*)(:)", re.MULTILINE)


def junk_value(rng: random.Random, depth: int = 0) -> Any:
    """A random Python value for a YAML/JSON node: the types and sizes a parser must survive."""
    kind = rng.randrange(12 if depth < 3 else 8)
    if kind == 0:
        return rng.choice([0, -1, 1, 2**31, 2**63, -(2**63), 10**400, -(10**400), 7])
    if kind == 1:
        return rng.choice([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 0.5, 1e16])
    if kind == 2:
        return rng.choice(["", "x", "\x00", "a\x00b", "é☃", "\ufeff", "{x}", "{=}", "x" * 2000, "1.5", "true",
                           "\n", "\ud7ff", "Companion", "Sequence", "companion", "geometric", "openai"])
    if kind == 3:
        return rng.choice([True, False])
    if kind == 4:
        return None
    if kind in (5, 6, 7):
        return rng.choice([1, "a", 2.5, None, True, [1, 2], [1.0, 2.0, 3.0]])
    if kind in (8, 9):
        return [junk_value(rng, depth + 1) for _ in range(rng.randrange(4))]
    return {rng.choice(["a", "type", "x", "to", "box", "id", "backend", 5, 1.5, True, None]): junk_value(rng, depth + 1)
            for _ in range(rng.randrange(4))}


def _replace_span(data: bytes, spans: list[tuple[int, int]], rng: random.Random, new: bytes) -> bytes | None:
    if not spans:
        return None
    a, b = rng.choice(spans)
    return data[:a] + new + data[b:]


def m_number(data: bytes, rng: random.Random) -> bytes | None:
    spans = [m.span() for m in _NUMBER_RE.finditer(data)]
    return _replace_span(data, spans, rng, rng.choice(INTERESTING_NUMBERS).encode())


def m_value(data: bytes, rng: random.Random) -> bytes | None:
    spans = [m.span(2) for m in _VALUE_RE.finditer(data)]
    new = rng.choice(INTERESTING_SCALARS + INTERESTING_NUMBERS)
    return _replace_span(data, spans, rng, new.encode("utf-8", "surrogatepass"))


def m_key(data: bytes, rng: random.Random) -> bytes | None:
    spans = [m.span(2) for m in _KEY_RE.finditer(data)]
    return _replace_span(data, spans, rng, rng.choice(INTERESTING_KEYS).encode())


def m_lines(data: bytes, rng: random.Random) -> bytes | None:
    lines = data.split(b"\n")
    if len(lines) < 2:
        return None
    i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
    op = rng.randrange(6)
    if op == 0:
        del lines[i]
    elif op == 1:
        lines.insert(i, lines[j])
    elif op == 2:
        lines[i], lines[j] = lines[j], lines[i]
    elif op == 3:
        lines[i] = b"  " + lines[i]
    elif op == 4:
        lines[i] = lines[i][rng.randrange(1, 4):]
    else:
        del lines[i:]
    return b"\n".join(lines)


def m_bytes(data: bytes, rng: random.Random) -> bytes | None:
    if not data:
        return bytes([rng.randrange(256)])
    buf = bytearray(data)
    i = rng.randrange(len(buf))
    op = rng.randrange(7)
    if op == 0:
        buf[i] ^= 1 << rng.randrange(8)
    elif op == 1:
        buf.insert(i, rng.randrange(256))
    elif op == 2:
        buf[i:i] = rng.choice([b"\x00", b"\xff", b"\xfe\xff", b"\xc3", b"\xed\xa0\x80", b"\r", b"\t", b"\x85", b"\x0c"])
    elif op == 3:
        del buf[i:i + rng.randrange(1, 64)]
    elif op == 4:
        j = rng.randrange(len(buf))
        buf[i:i] = buf[j:j + rng.randrange(1, 64)]
    elif op == 5:
        buf[i] = rng.choice(b"{}[],:-&*!|>'\"%@`#?")
    else:
        del buf[i:]
    return bytes(buf)


def m_encoding(data: bytes, rng: random.Random) -> bytes | None:
    text = data.decode("utf-8", "replace")
    op = rng.randrange(4)
    if op == 0:
        return text.encode("utf-16")
    if op == 1:
        return b"\xef\xbb\xbf" + data
    if op == 2:
        return text.encode("latin-1", "replace") + "é".encode("latin-1")
    return data.replace(b"\n", b"\r\n")


def m_nesting(data: bytes, rng: random.Random) -> bytes | None:
    depth = rng.choice([10, 60, 200, 1000, 3000, 50000])
    nest = b"[" * depth + b"1" + b"]" * depth if rng.random() < 0.5 else b"{a: " * depth + b"1" + b"}" * depth
    spans = [m.span(2) for m in _VALUE_RE.finditer(data)] or [(len(data), len(data))]
    return _replace_span(data, spans, rng, nest)


def m_size(data: bytes, rng: random.Random) -> bytes | None:
    lines = data.split(b"\n")
    line = rng.choice(lines) + b"\n"
    target = rng.choice([60_000, 150_000]) if rng.random() < 0.7 else 3_000_000
    if target > 2_000_000:  # past the YAML budget: the parser must refuse it before reading it all
        return data + b"#" * target
    return data + line * max(1, target // max(1, len(line)))


def _mutate_document(data: bytes, rng: random.Random, load: Callable[[str], Any],
                     dump: Callable[[Any, random.Random], str]) -> bytes | None:
    """Parse, replace, delete or double one node, write back; None where the input does not parse or dump."""
    if len(data) > 100_000:  # PyYAML takes seconds on a megabyte: leave big inputs to the text mutators
        return None
    try:
        doc = load(data.decode("utf-8"))
    except Exception:
        return None
    doc = _mutate_tree(doc, rng)
    try:
        return dump(doc, rng).encode("utf-8", "surrogatepass")
    except Exception:
        return None


def m_yaml_node(data: bytes, rng: random.Random) -> bytes | None:
    """Replace, delete or double one node of the parsed YAML document, and write it back."""
    return _mutate_document(data, rng, yaml.safe_load, lambda doc, r: yaml.safe_dump(
        doc, allow_unicode=True, default_flow_style=r.choice([None, False, True]), sort_keys=False,
        width=r.choice([80, 10**6])))


def m_json_node(data: bytes, rng: random.Random) -> bytes | None:
    """The same for a JSON document."""
    return _mutate_document(data, rng, json.loads,
                            lambda doc, r: json.dumps(doc, allow_nan=True, ensure_ascii=r.random() < 0.5))


def m_json_text(data: bytes, rng: random.Random) -> bytes | None:
    """JSON-specific text edits: duplicate keys, fences, prose, deep arrays, huge numbers."""
    text = data.decode("utf-8", "replace")
    op = rng.randrange(7)
    if op == 0:
        key = rng.choice(['"members"', '"row"', '"col"', '"reasoning"'])
        val = rng.choice(["[1]", "[99]", "2", "1", '"x"', "[]"])
        return text.replace("{", "{" + f"{key}: {val}, ", 1).encode()
    if op == 1:
        return (f"```json\n{text}\n```" + rng.choice(["", "\n```json\n{}\n```", " ok"])).encode()
    if op == 2:
        return (rng.choice(["Sure: ", "```", "{", "[", "//", "\ufeff"]) + text).encode("utf-8", "surrogatepass")
    if op == 3:
        depth = rng.choice([100, 1000, 5000, 100000])
        return text.replace("[", "[" * depth, 1).replace("]", "]" * depth, 1).encode()
    if op == 4:
        return text.replace("1", rng.choice(["1" + "0" * 5000, "1e999", "NaN", "-Infinity", "1.0", "true"]), 1).encode()
    if op == 5:
        return (text * rng.choice([2, 100, 2000]))[:100_000].encode()  # past MAX_ANSWER_CHARS, not gigabytes
    return text.replace('"', rng.choice(["'", '\\"', '"\\u0000', '"\\ud800']), 1).encode("utf-8", "surrogatepass")


def _mutate_tree(doc: Any, rng: random.Random) -> Any:
    """One edit at a random place of a parsed YAML/JSON document."""
    nodes: list[tuple[Any, Any]] = []  # (container, key)

    def walk(x: Any) -> None:
        if isinstance(x, dict):
            for k in list(x):
                nodes.append((x, k))
                walk(x[k])
        elif isinstance(x, list):
            for i in range(len(x)):
                nodes.append((x, i))
                walk(x[i])

    walk(doc)
    if not nodes:
        return junk_value(rng)
    container, key = rng.choice(nodes)
    if isinstance(container[key], int) and abs(container[key]) > 2**63:
        container[key] = 0
    op = rng.randrange(6)
    if op <= 1:
        container[key] = junk_value(rng)
    elif op == 2:
        del container[key]
    elif op == 3 and isinstance(container, dict):
        container[rng.choice([5, 1.5, True, None, "zz_unknown", str(key) + "x"])] = container.pop(key)
    elif op == 3:
        container.insert(key, container[key])
    elif op == 4:
        value = container[key]
        container[key] = rng.choice([[value], {"a": value}, str(value), -1 if isinstance(value, int) else value])
    else:
        value = container[key]
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            container[key] = rng.choice([value * 1000, -value, value + 1e-9, 10**400, math.nan, 2**31, 0])
        else:
            container[key] = junk_value(rng)
    return doc


TEXT_MUTATORS: list[tuple[Callable[[bytes, random.Random], bytes | None], int]] = [
    (m_number, 6), (m_value, 6), (m_key, 3), (m_lines, 4), (m_bytes, 4), (m_encoding, 1), (m_nesting, 1),
    (m_size, 1), (m_yaml_node, 8),
]
JSON_MUTATORS: list[tuple[Callable[[bytes, random.Random], bytes | None], int]] = [
    (m_number, 4), (m_bytes, 4), (m_json_node, 8), (m_json_text, 6), (m_encoding, 1), (m_nesting, 1), (m_value, 2),
]
TABLE_MUTATORS: list[tuple[Callable[[bytes, random.Random], bytes | None], int]] = [
    (m_number, 10), (m_lines, 5), (m_bytes, 5), (m_encoding, 1), (m_size, 1),
]


def mutate(sample: Sample, rng: random.Random, mutators: list[tuple[Callable[..., bytes | None], int]],
           max_edits: int = 3) -> Sample:
    """1..max_edits edits of one (or each) file of ``sample``."""
    out = dict(sample)
    funcs, weights = zip(*mutators, strict=True)
    for _ in range(rng.randint(1, max_edits)):
        name = rng.choice(sorted(out))
        for _attempt in range(5):
            try:
                new = rng.choices(funcs, weights)[0](out[name], rng)
            except (ValueError, TypeError, OverflowError, RecursionError, MemoryError):
                new = None  # a mutator's own arithmetic on a junk value: try another edit
            if new is not None:
                out[name] = new
                break
    return out


# ============================================================================ targets


class Crash(Exception):
    """The property broke: an exception of another type, or an error that names no place."""


@dataclass
class Target:
    """One parser under test: its valid seeds, how to run it, what a clean refusal looks like."""

    name: str
    seeds: list[Sample]
    mutators: list[tuple[Callable[..., bytes | None], int]]
    run: Callable[[Path], Any]  # reads the sample's files from the folder; returns or raises
    allowed: tuple[type[BaseException], ...]
    place: Callable[[BaseException], bool]  # does the message name the place?
    cli: Callable[[Path], tuple[int, str, str]] | None = None  # (exit status, stdout, stderr)
    cli_accepts: Callable[[int, str], bool] = field(default=lambda rc, err: rc == 0)


def _read(path: Path) -> bytes:
    return path.read_bytes()


def _cli(argv: list[str]) -> tuple[int, str, str]:
    from bt_companion.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _tree_target() -> Target:
    import py_trees

    from bt_companion.errors import UserError
    from bt_companion.tree.loader import load_tree
    from bt_companion.tree.registry import SkillRegistry

    registry = SkillRegistry.from_entry_points()
    seeds: list[Sample] = [{"main.yaml": _read(p)} for p in sorted((ROOT / "trees").glob("*.yaml"))]
    seeds.append({
        "main.yaml": b"format: bt_companion/1\nmain: Top\nimports: [sub.yaml]\ntrees:\n  Top:\n    root:\n"
                     b"      type: Timeout\n      params: {duration: 2.5}\n      child:\n"
                     b"        type: Parallel\n        policy: SuccessOnOne\n        children:\n"
                     b"          - {type: SubTree, tree: Sub, in: {robot: \"{robot}\"}}\n"
                     b"          - {type: Retry, num_failures: 3, child: {type: Inverter, child: {type: SubTree, "
                     b"tree: Sub}}}\n",
        "sub.yaml": b"format: bt_companion/1\ntrees:\n  Sub:\n    root:\n      type: Sequence\n      memory: true\n"
                    b"      children:\n        - {type: ReadSensors, out: {frame: \"{frame}\", robot: \"{robot}\"}}\n"
                    b"        - {type: Stop}\n",
    })
    # Timeout takes 'duration' as a key of its own (built-ins take their params as node keys).
    seeds[-1]["main.yaml"] = seeds[-1]["main.yaml"].replace(b"params: {duration: 2.5}", b"duration: 2.5")

    def run(folder: Path) -> Any:
        py_trees.blackboard.Blackboard.clear()
        try:
            return load_tree(folder / "main.yaml", registry=registry)
        finally:
            py_trees.blackboard.Blackboard.clear()

    return Target(
        "tree", seeds, TEXT_MUTATORS, run, (UserError,),
        place=lambda exc: bool(re.search(r"(main|sub)\.yaml(:\d+)?[: ]|\.yaml:\d+", str(exc))),
        cli=lambda folder: _cli(["tree", "validate", str(folder / "main.yaml")]),
    )


def _scenario_target() -> Target:
    from bt_companion.errors import UserError
    from bt_companion.sim.scenario import load_scenario

    seeds: list[Sample] = [{"scenario.yaml": _read(p)} for p in sorted((ROOT / "sim" / "scenarios").glob("*.yaml"))]
    return Target(
        "scenario", seeds, TEXT_MUTATORS, lambda folder: load_scenario(str(folder / "scenario.yaml")), (UserError,),
        place=lambda exc: "scenario.yaml" in str(exc),
        # Only loading: the tree does not exist, so an accepted scenario ends at the tree's error.
        cli=lambda folder: _cli(["sim", "--scenario", str(folder / "scenario.yaml"),
                                 "--tree", str(folder / "no_such_tree.yaml")]),
        cli_accepts=lambda rc, err: rc == 2 and "no_such_tree.yaml" in err,
    )


RUN_CONFIG = b"""\
reasoners:
  vlm:
    backend: openai
    base_url: "http://127.0.0.1:9/v1"
    model: Qwen/Qwen2.5-VL-7B-Instruct
    timeout_s: 2.5
    max_retries: 1
    temperature: 0.2
    max_tokens: 512
    response_format: json_object
    deadline_s: 4.0
    max_age_s: 3.0
    period_s: 1.0
    seed: 7
    latency: {dist: lognormal, mean_s: 1.12, std_s: 0.3, min_s: 0.2}
  gem:
    backend: gemini
    model: gemini-2.5-flash-lite
    api_key_env: BT_COMPANION_FUZZ_KEY
    timeout_s: 2.0
    latency: {paper: gemini-2.5-flash-lite}
  offline: {backend: geometric, latency: 0.5, seed: 3}
  slow: {backend: geometric, latency: {dist: uniform, low_s: 0.8, high_s: 1.6}}
  fixed: {backend: geometric, latency: {fixed_s: 1.0}, period_s: 2}
control: {device: cpu}
safety: {vx_max: 1.2, person_radius_m: 0.8, command_timeout_s: 0.4, max_data_age_s: 0.5}
plugins: {}
"""


def _run_config_target() -> Target:
    from collections.abc import Mapping

    from bt_companion.clock import ManualClock
    from bt_companion.config import control_device, load_run_config
    from bt_companion.control.gate import safety_config
    from bt_companion.errors import UserError
    from bt_companion.reasoning.profiles import resolve_profile
    from bt_companion.reasoning.service import ReasonerService

    os.environ.setdefault("BT_COMPANION_FUZZ_KEY", "not-a-key")

    def run(folder: Path) -> Any:
        config = load_run_config(folder / "run.yaml")
        reasoners = config.get("reasoners")
        names = list(reasoners) if isinstance(reasoners, Mapping) and reasoners else ["vlm"]
        for name in names:
            profile = resolve_profile(config, name)
            if profile.backend != "transformers":  # building it loads a model: resolving is the parse
                ReasonerService(profile, ManualClock())
        control_device(config)  # the readers of 'control' and 'safety', as the skills and the gate read them
        safety_config(config)
        return config

    return Target(
        "run_config", [{"run.yaml": RUN_CONFIG}], TEXT_MUTATORS, run, (UserError,),
        place=lambda exc: "run.yaml" in str(exc) or "config reasoners" in str(exc) or "run config" in str(exc),
    )


def _synthetic_eth() -> Sample:
    rows = []
    for k in range(30):
        f, t = 10 * k, 0.4 * k
        rows += [(f, 1, 1.2 * t, 0.0, 1.2, 0.0), (f, 2, 1.2 * t, 0.75, 1.2, 0.0),
                 (f, 3, 20.0 - 1.1 * t, 3.0, -1.1, 0.0)]
    obs = "".join(f"{f:.7e} {i:.7e} {x:.7e} 0 {y:.7e} {vx:.7e} 0 {vy:.7e}\n" for f, i, x, y, vx, vy in rows)
    return {"obsmat.txt": obs.encode(), "groups.txt": b" 1 2\n 3\n"}


def eth_seeds() -> list[Sample]:
    """The first ETH_SEED_ROWS rows of seq_eth and seq_hotel with their groups.txt lines
    restricted to the people in those rows (so every seed is valid), and a synthetic sequence."""
    seeds = [_synthetic_eth()]
    if ETH_DIR is None:
        return seeds
    for seq in ("seq_eth", "seq_hotel"):
        rows = (ETH_DIR / seq / "obsmat.txt").read_bytes().splitlines(keepends=True)[:ETH_SEED_ROWS]
        ids = {int(float(r.split()[1])) for r in rows if r.strip()}
        groups = []
        for line in (ETH_DIR / seq / "groups.txt").read_text().splitlines():
            kept = [t for t in line.split() if int(float(t)) in ids]
            if kept:
                groups.append(" ".join(kept))
        seeds.append({"obsmat.txt": b"".join(rows), "groups.txt": ("\n".join(groups) + "\n").encode()})
    return seeds


def _eval_groups_target() -> Target:
    from bt_companion.errors import UserError
    from bt_companion.reasoning.ethucy import read_groups, read_obsmat
    from bt_companion.reasoning.geometric import GeometricReasoner
    from bt_companion.reasoning.groups_eval import evaluate

    def run(folder: Path) -> Any:
        # What `bt-companion eval-groups` does with its default flags.
        obs = read_obsmat(folder / "obsmat.txt")
        groups = read_groups(folder / "groups.txt", known_ids=set(obs.person_ids()))
        reasoner = GeometricReasoner()
        return evaluate(obs, groups, reasoner.partition, 3.2, 1.6, history_s=reasoner.partition_params.window_s)

    return Target(
        "eval_groups", eth_seeds(), TABLE_MUTATORS, run, (UserError,),
        place=lambda exc: "obsmat.txt" in str(exc) or "groups.txt" in str(exc),
        cli=lambda folder: _cli(["eval-groups", "--obsmat", str(folder / "obsmat.txt"),
                                 "--groups", str(folder / "groups.txt"), "--json"]),
    )


VLM_ANSWERS = [
    '{"reasoning": "1 and 2 walk beside the robot", "members": [1, 2]}',
    '  \n{"reasoning": "r", "members": [1, 2, 5]}\n',
    '```json\n{"reasoning": "r", "members": [3]}\n```',
    'Sure.\n```\n{"reasoning": "r", "members": [1, 2]}\n```\nHope this helps.',
    '{"reasoning": "beside the group, clear of the wall", "row": 2, "col": 3}',
    '```json\n{"reasoning": "r", "row": 1, "col": 1}\n```',
]


class _Grid:
    """A 3 x 4 interaction space for parse_cell; cell (2, 2) is unsafe."""

    n_rows, n_cols = 3, 4

    def cell(self, row: int, col: int) -> Any:
        from bt_companion.model import Cell

        return Cell(row=row, col=col, x=float(row), y=float(col))

    def is_safe(self, row: int, col: int) -> bool:
        return (row, col) != (2, 2)


def _vlm_target() -> Target:
    from bt_companion.reasoning.parse import REASONS, AnswerRejected, parse_cell, parse_group

    grid = _Grid()

    def run(folder: Path) -> Any:
        text = (folder / "answer.txt").read_bytes().decode("utf-8", "surrogateescape")
        # Both questions parse every answer: a group answer is a bad cell answer and vice versa.
        out = []
        for fn in (lambda: parse_group(text, live_ids={1, 2, 3, 5}, t=1.0), lambda: parse_cell(text, grid)):
            try:
                out.append(fn())
            except AnswerRejected as exc:
                if exc.reason not in REASONS or "\n" in str(exc):
                    raise Crash(f"bad rejection {exc!r}") from None
        if not out:
            raise AnswerRejected("bad_type", "neither a group nor a cell")
        return out

    return Target(
        "vlm_answer", [{"answer.txt": a.encode()} for a in VLM_ANSWERS], JSON_MUTATORS, run, (AnswerRejected,),
        place=lambda exc: getattr(exc, "reason", None) in REASONS,
    )


def _faults_target() -> Target:
    from bt_companion.errors import UserError
    from bt_companion.sim.faults import load_faults

    seeds: list[Sample] = [{"faults.yaml": _read(p)} for p in sorted((ROOT / "benchmarks" / "faults").glob("*.yaml"))]
    return Target(
        "faults", seeds, TEXT_MUTATORS, lambda folder: load_faults(folder / "faults.yaml"), (UserError,),
        place=lambda exc: "faults.yaml" in str(exc),
        cli=lambda folder: _cli(["faults", "--check", str(folder / "faults.yaml")]),
    )


def _ros_messages_target() -> Target:
    """PointCloud2 and Odometry built from mutated field values (the wire's own types)."""
    from bt_companion.ros.convert import MessageError, odometry_to_state, pointcloud2_to_xyz

    cloud = {"height": 1, "width": 4, "point_step": 16, "row_step": 64, "is_bigendian": False,
             "fields": [["x", 0, 7, 1], ["y", 4, 7, 1], ["z", 8, 7, 1], ["intensity", 12, 7, 1]],
             "data_floats": [1.0, 0.5, 0.2, 9.0, 2.0, -0.5, 0.1, 9.0, 3.0, 0.0, 0.3, 9.0, 4.0, 1.0, 0.0, 9.0]}
    organised = {**cloud, "height": 2, "width": 2, "row_step": 40,  # rows padded by 8 bytes
                 "data_floats": [1.0, 0.5, 0.2, 9.0, 2.0, -0.5, 0.1, 9.0, 0.0, 0.0,
                                 3.0, 0.0, 0.3, 9.0, 4.0, 1.0, 0.0, 9.0, 0.0, 0.0]}
    odom = {"stamp": [12, 500000000], "position": [1.0, 2.0, 0.0], "orientation": [0.0, 0.0, 0.38268, 0.92388],
            "linear": [0.5, 0.0, 0.0], "angular": [0.0, 0.0, 0.1]}
    seeds: list[Sample] = [{"msg.json": json.dumps({"cloud": c}).encode()} for c in (cloud, organised)]
    seeds.append({"msg.json": json.dumps({"odom": odom}).encode()})

    def run(folder: Path) -> Any:
        from builtin_interfaces.msg import Time
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import PointCloud2, PointField

        try:
            spec = json.loads((folder / "msg.json").read_bytes())
        except (ValueError, UnicodeDecodeError, RecursionError):  # the harness's own input, not a message
            raise MessageError("msg.json: not a message description") from None
        if not isinstance(spec, dict):
            raise MessageError("msg.json: not a message description")
        try:  # building the message is the wire's job: what rclpy refuses never reaches our converter
            if "cloud" in spec:
                c = spec["cloud"]
                msg = PointCloud2()
                msg.height, msg.width = int(c["height"]), int(c["width"])
                msg.point_step, msg.row_step = int(c["point_step"]), int(c["row_step"])
                msg.is_bigendian = bool(c["is_bigendian"])
                msg.fields = [PointField(name=str(n), offset=int(o), datatype=int(d), count=int(k))
                              for n, o, d, k in c["fields"]]
                with np.errstate(all="ignore"):  # huge numbers cast to inf: the converter drops them
                    raw = np.asarray(c["data_floats"], dtype="<f4").tobytes()
                msg.data = raw[: int(c.get("cut", len(raw)))]
            elif "odom" in spec:
                o = spec["odom"]
                msg = Odometry()
                msg.header.stamp = Time(sec=int(o["stamp"][0]), nanosec=int(o["stamp"][1]))
                p, q, lin, ang = o["position"], o["orientation"], o["linear"], o["angular"]
                msg.pose.pose.position.x, msg.pose.pose.position.y = float(p[0]), float(p[1])
                (msg.pose.pose.orientation.x, msg.pose.pose.orientation.y, msg.pose.pose.orientation.z,
                 msg.pose.pose.orientation.w) = (float(v) for v in q[:4])
                msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(lin[0]), float(lin[1])
                msg.twist.twist.angular.z = float(ang[2])
            else:
                raise MessageError("msg.json: neither a cloud nor an odometry")
        except (KeyError, IndexError, TypeError, ValueError, AssertionError, AttributeError, OverflowError):
            raise MessageError("msg.json: a field rclpy itself refuses") from None
        if isinstance(msg, PointCloud2):
            return pointcloud2_to_xyz(msg)
        return odometry_to_state(msg)

    return Target("ros_messages", seeds, JSON_MUTATORS, run, (MessageError,),
                  place=lambda exc: bool(str(exc)) and "\n" not in str(exc))


TARGET_FACTORIES: dict[str, Callable[[], Target]] = {
    "tree": _tree_target,
    "scenario": _scenario_target,
    "run_config": _run_config_target,
    "eval_groups": _eval_groups_target,
    "vlm_answer": _vlm_target,
    "faults": _faults_target,
    "ros_messages": _ros_messages_target,
}


# ============================================================================ checking one input


@dataclass
class Result:
    outcome: str  # accepted | rejected | crash | hang
    seconds: float
    detail: str = ""
    signature: str = ""


def _project_frame(tb: Any) -> str:
    """``file:line`` of the innermost frame in this project (where a fix belongs)."""
    where = "?"
    for frame in traceback.extract_tb(tb):
        fname = frame.filename
        if "/site-packages/" in fname and "bt_companion" not in fname:
            continue
        if str(ROOT) in fname or "bt_companion" in fname:
            rel = fname.split(str(ROOT) + "/")[-1]
            if "benchmarks/fuzz_parsers.py" not in rel:
                where = f"{rel}:{frame.lineno}"
    return where


def write_sample(sample: Sample, folder: Path) -> None:
    for child in folder.iterdir():
        if child.is_dir():
            shutil.rmtree(child)
        else:
            child.unlink()
    for name, data in sample.items():
        (folder / name).write_bytes(data)


def check(target: Target, sample: Sample, folder: Path, with_cli: bool = False) -> Result:
    """Run one input; classify it. Never raises (except KeyboardInterrupt and the test watchdog)."""
    write_sample(sample, folder)
    t0 = time.perf_counter()
    try:
        target.run(folder)
        result = Result("accepted", 0.0)
    except Crash as exc:
        result = Result("crash", 0.0, str(exc), "bad rejection")
    except target.allowed as exc:
        msg = str(exc)
        if "\n" in msg or "\r" in msg or not msg.strip():
            result = Result("crash", 0.0, f"message not one line: {msg[:300]!r}", f"multi-line {type(exc).__name__}")
        elif not target.place(exc):
            result = Result("crash", 0.0, f"message names no place: {msg[:300]!r}", f"no place {type(exc).__name__}")
        else:
            result = Result("rejected", 0.0, msg[:200])
    except (Exception, RecursionError, MemoryError) as exc:  # the property: none of these may escape
        sig = f"{type(exc).__name__} at {_project_frame(exc.__traceback__)}"
        result = Result("crash", 0.0, f"{type(exc).__name__}: {str(exc)[:300]}", sig)
    result.seconds = time.perf_counter() - t0
    if with_cli and target.cli is not None and result.outcome in ("accepted", "rejected"):
        try:
            rc, _, err = target.cli(folder)
        except (Exception, RecursionError, MemoryError, SystemExit) as exc:
            return Result("crash", result.seconds, f"CLI raised {type(exc).__name__}: {str(exc)[:300]}",
                          f"CLI {type(exc).__name__} at {_project_frame(exc.__traceback__)}")
        lines = err.strip("\n").splitlines()
        accepted = target.cli_accepts(rc, err)
        if result.outcome == "accepted" and not accepted:
            return Result("crash", result.seconds, f"CLI refused an accepted input: rc {rc} {err[:300]!r}",
                          "CLI disagrees")
        if result.outcome == "rejected" and (rc != 2 or len(lines) != 1 or not lines[0].startswith("error: ")
                                             or accepted):
            return Result("crash", result.seconds, f"CLI: rc {rc}, stderr {err[:300]!r}", "CLI not one error line")
    return result


def make_input(target: Target, rng: random.Random) -> Sample:
    return mutate(rng.choice(target.seeds), rng, target.mutators)


def input_rng(seed: int, target: str, index: int) -> random.Random:
    """The generator of input ``index``: any input can be rebuilt alone (the worker resumes after a hang)."""
    return random.Random(f"{seed}:{target}:{index}")


# ============================================================================ the long run


def _worker(name: str, seed: int, start: int, stop: int, cli_every: int, conn: Any) -> None:
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 1000))
    target = TARGET_FACTORIES[name]()
    folder = Path(tempfile.mkdtemp(prefix=f"fuzz_{name}_"))
    for s in target.seeds:  # warm up (first imports, first tree load), and check that the seeds are valid
        r = check(target, s, folder)
        if r.outcome != "accepted":
            conn.send(("seed_invalid", r.detail))
    conn.send(("ready",))
    for i in range(start, stop):
        sample = make_input(target, input_rng(seed, name, i))
        conn.send(("start", i))
        r = check(target, sample, folder, with_cli=cli_every > 0 and i % cli_every == 0)
        conn.send(("done", i, r.outcome, r.seconds, r.detail, r.signature))
    shutil.rmtree(folder, ignore_errors=True)
    conn.send(("end",))


@dataclass
class Stats:
    inputs: int = 0
    outcomes: Counter = field(default_factory=Counter)
    slowest: tuple[float, int] = (0.0, -1)
    signatures: Counter = field(default_factory=Counter)
    examples: dict[str, int] = field(default_factory=dict)


def run_target(name: str, n: int, seed: int, budget_s: float, out: Path, cli_every: int) -> Stats:
    """Fuzz one target for ``n`` inputs in a watched child process."""
    stats = Stats()
    ctx = mp.get_context("fork")
    start = 0
    while start < n:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker, args=(name, seed, start, n, cli_every, child), daemon=True)
        proc.start()
        current: int | None = None
        started_at = time.monotonic()
        ready = False
        while True:
            if not ready:
                timeout = 300.0
            elif current is not None:
                timeout = budget_s - (time.monotonic() - started_at)
            else:
                timeout = 30.0  # making the next input: instant unless the mutator is stuck
            if not parent.poll(max(0.0, timeout)):
                if current is None and ready:
                    current = start  # stuck between inputs: count it against the next input
                break
            try:
                msg = parent.recv()
            except EOFError:
                break
            if msg[0] == "ready":
                ready, started_at = True, time.monotonic()
            elif msg[0] == "seed_invalid":
                print(f"  warning: a {name} seed is not accepted: {msg[1]}", file=sys.stderr)
            elif msg[0] == "start":
                current, started_at = msg[1], time.monotonic()
            elif msg[0] == "done":
                _, i, outcome, secs, detail, sig = msg
                stats.inputs += 1
                stats.outcomes[outcome] += 1
                stats.slowest = max(stats.slowest, (secs, i))
                if outcome == "crash":
                    _record(out, name, seed, i, sig, detail, stats)
                current = None
                start = i + 1
                if stats.inputs % 1000 == 0:
                    o = stats.outcomes
                    print(f"  {name}: {stats.inputs} inputs, {o['accepted']} accepted, {o['rejected']} rejected, "
                          f"{o['crash']} crashes, {o['hang']} hangs, slowest {stats.slowest[0] * 1000:.0f} ms",
                          file=sys.stderr, flush=True)
            elif msg[0] == "end":
                start = n
                break
        if current is None and start < n and ready and not proc.is_alive():
            current = start  # died between inputs (making one): count it against that input
        if current is not None:  # killed mid-input: a hang (or the child died on it)
            alive = proc.is_alive()
            proc.kill()
            proc.join()
            stats.inputs += 1
            stats.outcomes["hang" if alive else "crash"] += 1
            stats.slowest = max(stats.slowest, (time.monotonic() - started_at, current))
            _record(out, name, seed, current, "hang" if alive else f"worker died (exit {proc.exitcode})",
                    f"> {budget_s:g} s" if alive else "", stats)
            start = current + 1
        else:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
            if not ready:
                raise RuntimeError(f"the {name} worker did not start")
    return stats


def _record(out: Path, name: str, seed: int, i: int, sig: str, detail: str, stats: Stats) -> None:
    stats.signatures[sig] += 1
    if sig in stats.examples:
        return
    stats.examples[sig] = i
    folder = out / name / f"input_{i}"
    folder.mkdir(parents=True, exist_ok=True)
    target = TARGET_FACTORIES[name]()
    for fname, data in make_input(target, input_rng(seed, name, i)).items():
        (folder / fname).write_bytes(data)
    (folder / "WHY.txt").write_text(f"{sig}\n{detail}\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inputs", type=int, default=10_000, help="inputs per target (10000)")
    parser.add_argument("--targets", default=",".join(TARGET_FACTORIES), help="comma-separated targets")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--budget-s", type=float, default=2.0, help="seconds per input before it is a hang (2)")
    parser.add_argument("--cli-every", type=int, default=20, help="also run the CLI on every Nth input (20)")
    parser.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "fuzz_parsers"),
                        help="where reproducers of crashes and hangs are written")
    args = parser.parse_args(argv)
    out = Path(args.out)
    names = [t for t in args.targets.split(",") if t]
    unknown = [t for t in names if t not in TARGET_FACTORIES]
    if unknown:
        parser.error(f"unknown targets {unknown}; known: {', '.join(TARGET_FACTORIES)}")
    header = f"{'target':12}{'inputs':>8}{'accepted':>10}{'rejected':>10}{'crashes':>9}{'hangs':>7}  slowest"
    print(header)
    failed = False
    for name in names:
        t0 = time.perf_counter()
        st = run_target(name, args.inputs, args.seed, args.budget_s, out, args.cli_every)
        o = st.outcomes
        print(f"{name:12}{st.inputs:8d}{o['accepted']:10d}{o['rejected']:10d}{o['crash']:9d}{o['hang']:7d}  "
              f"{st.slowest[0] * 1000:.0f} ms (input {st.slowest[1]})   [{time.perf_counter() - t0:.0f} s]",
              flush=True)
        for sig, count in st.signatures.most_common():
            failed = True
            print(f"    {count:5d} x {sig}  (e.g. {out / name / f'input_{st.examples[sig]}'})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
