"""The run config loader: plain dicts, and one-line errors that name the file and line."""

from __future__ import annotations

import pytest

from bt_companion.config import load_run_config
from bt_companion.errors import UserError


def test_loads_plain_mapping(write_yaml):
    path = write_yaml("run.yaml", "reasoners:\n  offline: {backend: geometric}\ncontrol: {device: cpu}\n")
    config = load_run_config(path)
    assert config == {"reasoners": {"offline": {"backend": "geometric"}}, "control": {"device": "cpu"}}
    assert type(config["reasoners"]) is dict
    assert load_run_config(None) == {} and load_run_config(write_yaml("empty.yaml", "")) == {}


def test_errors_name_file_and_line(write_yaml):
    with pytest.raises(UserError, match=r"run config: .*bad.yaml:3: YAML syntax error"):
        load_run_config(write_yaml("bad.yaml", "reasoners:\n  vlm: {backend: openai\n"))
    with pytest.raises(UserError, match=r"list.yaml: a run configuration must be a mapping"):
        load_run_config(write_yaml("list.yaml", "- a\n- b\n"))
    with pytest.raises(UserError, match="cannot read file"):
        load_run_config("/nonexistent/run.yaml")


def test_unknown_section_is_refused_with_a_suggestion(write_yaml):
    path = write_yaml("typo.yaml", "reasoner:\n  vlm: {backend: geometric}\n")
    with pytest.raises(UserError, match=r"typo.yaml:1: unknown section 'reasoner' \(did you mean 'reasoners'\?\)"):
        load_run_config(path)
    plugin = load_run_config(write_yaml("ok.yaml", "plugins: {my_pkg: {gain: 2}}\n"))
    assert plugin == {"plugins": {"my_pkg": {"gain": 2}}}


def test_profiles_of_a_loaded_config_are_checked_against_the_backend_declaration(write_yaml):
    from bt_companion.errors import ConfigError
    from bt_companion.reasoning.profiles import resolve_profile

    config = load_run_config(write_yaml("run.yaml", """
        reasoners:
          vlm: {backend: openai, model: m, timeout: 2}
          local: {backend: opnai, model: m}
          gpu: {backend: transformers, model_path: /models/qwen, max_new_tokens: 0}
          offline: {backend: geometric, params: {leave_cost: 1.8}}
    """))
    with pytest.raises(ConfigError, match=r"config reasoners\.vlm: unknown keys \['timeout'\] for backend openai "
                                          r"\(did you mean 'timeout_s'\?\)"):
        resolve_profile(config, "vlm")
    with pytest.raises(ConfigError, match=r"config reasoners\.local: backend must be one of .*'openai'.* "
                                          r"\(did you mean 'openai'\?\)"):
        resolve_profile(config, "local")
    with pytest.raises(ConfigError, match=r"config reasoners\.gpu: max_new_tokens must be an integer >= 1, got 0"):
        resolve_profile(config, "gpu")
    offline = resolve_profile(config, "offline")
    assert offline.inline and offline.options == {"params": {"leave_cost": 1.8}} and offline.deadline_s == 1.0
