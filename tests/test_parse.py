"""Strict answer parsing, prompt loading and profile resolution."""

from __future__ import annotations

import json
import logging

import pytest
from hypothesis import given
from hypothesis import strategies as st
from reasoning_helpers import SimpleGrid

from bt_companion.errors import ConfigError
from bt_companion.reasoning import profiles
from bt_companion.reasoning.parse import (
    REASONS,
    AnswerRejected,
    RejectionCounter,
    extract_json,
    parse_cell,
    parse_group,
)
from bt_companion.reasoning.profiles import LatencyModel, resolve_profile
from bt_companion.reasoning.prompts import load_prompt, parse_prompt


def reason_of(fn, *args) -> str:
    with pytest.raises(AnswerRejected) as info:
        fn(*args)
    assert info.value.reason in REASONS
    return info.value.reason


@pytest.mark.parametrize(
    "text",
    [
        '{"reasoning": "r", "members": [1, 2]}',
        '  \n{"reasoning": "r", "members": [1, 2]}\n',
        '```json\n{"reasoning": "r", "members": [1, 2]}\n```',
        'Sure.\n```\n{"reasoning": "r", "members": [1, 2]}\n```\nHope this helps.',
    ],
)
def test_json_and_fenced_json_accepted(text):
    parsed = parse_group(text, live_ids={1, 2, 3}, t=4.0)
    assert parsed.group.members == frozenset({1, 2}) and parsed.group.t == 4.0
    assert parsed.reasoning == "r"


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        (None, "empty"),
        ("   ", "empty"),
        ('The group is {"members": [1]}', "not_json"),
        ('```json\n{"a": 1}\n```\n```json\n{"b": 2}\n```', "not_json"),
        ("```json\n{members: [1]}\n```", "not_json"),
        ("[1, 2]", "not_object"),
        ('{"reasoning": "r"}', "missing_field"),
        ('{"reasoning": "r", "members": [1], "confidence": 0.9}', "unknown_field"),
        ('{"reasoning": 3, "members": [1]}', "bad_type"),
        ('{"reasoning": "r", "members": "1, 2"}', "bad_type"),
        ('{"reasoning": "r", "members": [1.0]}', "bad_type"),
        ('{"reasoning": "r", "members": [true]}', "bad_type"),
        ('{"reasoning": "r", "members": []}', "empty_group"),
        ('{"reasoning": "r", "members": [1, 1]}', "duplicate_id"),
        ('{"reasoning": "r", "members": [1, 8]}', "unknown_id"),
    ],
)
def test_bad_group_answers_rejected_with_reason(text, reason):
    assert reason_of(parse_group, text, {1, 2, 3}, 0.0) == reason


def test_cells_checked_against_grid_and_safety():
    grid = SimpleGrid(n_cols=9, n_rows=8, unsafe={(4, 4)})
    ok = parse_cell('{"reasoning": "r", "row": 8, "col": 9}', grid)
    assert (ok.cell.row, ok.cell.col) == (8, 9) and ok.cell.position.tolist() == grid.cell(8, 9).position.tolist()
    assert reason_of(parse_cell, '{"reasoning": "r", "row": 4, "col": 4}', grid) == "unsafe_cell"
    for row, col in [(0, 1), (9, 1), (1, 0), (1, 10), (-1, -1)]:
        text = json.dumps({"reasoning": "r", "row": row, "col": col})
        assert reason_of(parse_cell, text, grid) == "out_of_grid"
    assert reason_of(parse_cell, '{"reasoning": "r", "row": "2", "col": 3}', grid) == "bad_type"
    assert reason_of(parse_cell, '{"reasoning": "r", "row": 2.5, "col": 3}', grid) == "bad_type"
    assert reason_of(parse_cell, '{"reasoning": "r", "col": 3}', grid) == "missing_field"


@given(st.text(max_size=60))
def test_arbitrary_text_is_parsed_or_rejected_never_crashes(text):
    try:
        parsed = parse_group(text, {1, 2}, 0.0)
    except AnswerRejected as exc:
        assert exc.reason in REASONS
    else:
        assert parsed.group.members <= {1, 2}


@given(st.integers(-5, 15), st.integers(-5, 15))
def test_any_accepted_cell_is_in_grid_and_safe(row, col):
    grid = SimpleGrid(n_cols=9, n_rows=8, unsafe={(2, 2), (5, 5)})
    try:
        cell = parse_cell(json.dumps({"reasoning": "", "row": row, "col": col}), grid).cell
    except AnswerRejected:
        assert not (1 <= row <= 8 and 1 <= col <= 9) or (row, col) in {(2, 2), (5, 5)}
    else:
        assert 1 <= cell.row <= 8 and 1 <= cell.col <= 9 and grid.is_safe(cell.row, cell.col)


def test_rejection_counter():
    c = RejectionCounter()
    c.reject("not_json")
    c.reject("not_json")
    c.reject("unknown_id")
    c.accept()
    assert c.counts == {"not_json": 2, "unknown_id": 1} and c.rejected == 3 and c.accepted == 1
    assert extract_json('{"a": 1}') == {"a": 1}


# -- prompts ------------------------------------------------------------------------------
def test_installed_prompts_load_and_render():
    group = load_prompt("identify_group")
    texts = group.render(n_people=3, ids="1, 2, 5", previous="1, 2", t="3.0", trail_s="4", together_m="2.5",
                         speed_diff_mps="0.6", max_chars="20000")
    assert texts.version == group.version_tag == f"identify_group@{group.version}"
    assert "$" not in texts.user and "1, 2, 5" in texts.user and "Previous group: 1, 2." in texts.user
    assert "Step 1." in texts.user and "Example." in texts.user
    cell = load_prompt("select_cell").render(
        N=9, M=8, members="1, 2", previous="row 2, column 4", t="1.0", trail_s="4", cell_m="0.5",
        person_clearance_m="1", person_clearance_cells="2", obstacle_clearance_m="0.6",
        obstacle_clearance_cells="1.2", max_chars="20000",
    )
    assert "9 columns by 8 rows" in cell.user and '"row": <1..8>' in cell.user
    with pytest.raises(ValueError, match="missing"):
        group.render(n_people=3, ids="1", t="0")


def _prompt(**over):
    data = {
        "format": "bt_companion.prompt/1", "question": "select_cell", "version": 1,
        "system": "s", "picture": "p $N", "steps": ["a $M"], "task": "t",
        "example": {"picture": "x", "previous": "none", "answer": {"reasoning": "r", "row": 1, "col": 1}},
    }
    data.update(over)
    return data


def test_prompt_files_are_checked():
    assert parse_prompt(_prompt(), "x.yaml").version_tag == "select_cell@1"
    bad = [
        (_prompt(version="1"), "version"),
        (_prompt(steps=["uses $ids"]), "unknown placeholders"),
        (_prompt(picture="costs $5"), "invalid"),
        (_prompt(extra=1), "unknown keys"),
        (_prompt(example={"picture": "x", "previous": "", "answer": {"row": 1, "col": 1, "reasoning": "r"}}),
         "reasoning first"),
        (_prompt(format="other/1"), "format"),
    ]
    for data, match in bad:
        with pytest.raises(ConfigError, match=match):
            parse_prompt(data, "x.yaml")


# -- profiles -----------------------------------------------------------------------------
def test_no_config_vlm_resolves_to_offline_once(caplog, monkeypatch):
    monkeypatch.setattr(profiles, "_logged_defaults", set())
    with caplog.at_level(logging.INFO):
        a = resolve_profile({}, "vlm")
        b = resolve_profile(None, "vlm")
    assert a.backend == b.backend == "geometric" and a.inline
    assert a.resolved_from == "offline (no reasoners config)"
    assert caplog.text.count("resolves to 'offline'") == 1
    assert resolve_profile({}, "offline").backend == "geometric"
    with pytest.raises(ConfigError, match="no 'reasoners'"):
        resolve_profile({}, "local")


def test_profiles_from_config():
    config = {"reasoners": {
        "vlm": {"backend": "openai", "base_url": "https://example.invalid/v1", "model": "gemini-2.5-flash-lite",
                "api_key_env": "GEMINI_API_KEY", "timeout_s": 2.5},
        "local": {"backend": "openai", "base_url": "http://127.0.0.1:8000/v1", "model": "Qwen/Qwen2.5-VL-7B-Instruct"},
        "offline": {"backend": "geometric"},
        "simvlm": {"backend": "geometric", "latency": {"paper": "gemini-2.5-flash"}, "max_age_s": 8},
    }}
    vlm = resolve_profile(config, "vlm")
    assert vlm.backend == "openai" and vlm.options["model"] == "gemini-2.5-flash-lite"
    assert vlm.deadline_s == pytest.approx(2.5 * 2 + 0.5) and not vlm.inline
    assert resolve_profile(config, "local").options["base_url"].startswith("http://127.0.0.1")
    sim = resolve_profile(config, "simvlm")
    assert sim.latency.dist == "lognormal" and sim.latency.mean == pytest.approx(2.97)
    assert sim.deadline_s > 2.97 * 2 and sim.max_age_s == 8.0
    with pytest.raises(ConfigError, match=r"not defined .*defined: \['local', 'offline', 'simvlm', 'vlm'\]"):
        resolve_profile(config, "cloud")


@pytest.mark.parametrize(
    ("profile", "match"),
    [
        ({"backend": "claude"}, "backend must be one of"),
        ({"backend": "openai"}, "needs 'model'"),
        ({"backend": "openai", "model": "m", "timeout": 2}, "unknown keys"),
        ({"backend": "openai", "model": "m", "max_retries": 3}, "max_retries"),
        ({"backend": "openai", "model": "m", "timeout_s": -1}, "timeout_s"),
        ({"backend": "transformers"}, "model_path"),
        ({"backend": "geometric", "latency": "slow"}, "latency"),
        ({"backend": "geometric", "latency": {"dist": "gamma", "mean_s": 1}}, "latency"),
        ({"backend": "geometric", "latency": {"dist": "normal", "mean_s": 1}}, "std_s"),
        ({"backend": "geometric", "latency": {"paper": "gpt-5"}}, "paper model"),
        ({"backend": "geometric", "deadline_s": 0}, "deadline_s"),
    ],
)
def test_bad_profiles_name_the_problem(profile, match):
    with pytest.raises(ConfigError, match=match) as info:
        resolve_profile({"reasoners": {"p": profile}}, "p")
    assert "reasoners.p" in str(info.value) or "backend" in str(info.value)


def test_latency_models():
    import numpy as np

    rng = np.random.default_rng(1)
    assert LatencyModel.from_config(0.7, "t").sample(rng) == 0.7
    assert LatencyModel.from_config({"fixed_s": 2}, "t").sample(rng) == 2.0
    u = LatencyModel.from_config({"dist": "uniform", "low_s": 1, "high_s": 2}, "t")
    assert all(1 <= u.sample(rng) <= 2 for _ in range(100))
    n = LatencyModel.from_config({"dist": "normal", "mean_s": 0.1, "std_s": 1, "min_s": 0.05}, "t")
    assert min(n.sample(rng) for _ in range(200)) == 0.05


@pytest.mark.parametrize(
    ("text", "reason"),
    [("[" * 100_000, "too_long"), ("[" * 15_000, "not_json"), ('{"members": [' + "9" * 5000 + "]}", "not_json"),
     ("```json\n" + "[" * 15_000 + "\n```", "not_json")],
)
def test_hostile_answers_are_rejections_not_crashes(text, reason):
    from bt_companion.reasoning.parse import AnswerRejected, extract_json

    with pytest.raises(AnswerRejected) as info:
        extract_json(text)
    assert info.value.reason == reason


def test_duplicate_keys_are_rejected_not_last_wins():
    """Python's json keeps the last of two equal keys; an answer that says two things is refused."""
    assert reason_of(parse_group, '{"reasoning": "r", "members": [1], "members": [2]}', {1, 2}, 0.0) == "duplicate_key"
    assert reason_of(parse_cell, '```json\n{"reasoning": "r", "row": 1, "row": 2, "col": 1}\n```',
                     SimpleGrid(3, 3)) == "duplicate_key"
