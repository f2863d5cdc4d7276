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


def test_safety_section_is_validated_with_file_and_line(write_yaml):
    from bt_companion.control.gate import safety_config

    config = load_run_config(write_yaml("robot.yaml", "safety:\n  vx_max: 1.2\n  person_radius_m: 0.7\n"))
    assert config == {"safety": {"vx_max": 1.2, "person_radius_m": 0.7}}
    gate = safety_config(config)
    assert (gate.vx_max, gate.person_radius_m, gate.wz_max) == (1.2, 0.7, 1.5)
    with pytest.raises(UserError, match=r"^\S*typo.yaml:3: safety\.vx_mx: unknown key \(did you mean 'vx_max'\?\)"):
        load_run_config(write_yaml("typo.yaml", "control: {device: cpu}\nsafety:\n  vx_mx: 1.0\n"))
    with pytest.raises(UserError, match=r"^\S*neg.yaml:3: safety\.command_timeout_s: must be a number > 0, got -1$"):
        load_run_config(write_yaml("neg.yaml", "safety:\n  vx_max: 1.0\n  command_timeout_s: -1\n"))
    with pytest.raises(UserError, match=r"^\S*type.yaml:2: safety\.vx_max: must be a number > 0, got a str$"):
        load_run_config(write_yaml("type.yaml", "safety:\n  vx_max: fast\n"))
    with pytest.raises(UserError, match=r"^\S*scalar.yaml:1: safety: must be a mapping"):
        load_run_config(write_yaml("scalar.yaml", "safety: 3\n"))
    with pytest.raises(UserError, match=r"^\S*z.yaml:1: safety: point_max_z_m \(0.05\) must be > point_min_z_m"):
        load_run_config(write_yaml("z.yaml", "safety: {point_max_z_m: 0.05}\n"))


def test_control_section_is_validated(write_yaml):
    from bt_companion.config import control_device
    from bt_companion.errors import ConfigError

    with pytest.raises(UserError, match=r"^\S*five.yaml:1: control: must be a mapping .*got int 5$"):
        load_run_config(write_yaml("five.yaml", "control: 5\n"))
    with pytest.raises(UserError, match=r"^\S*devce.yaml:2: control: unknown key 'devce' \(did you mean 'device'\?\)"):
        load_run_config(write_yaml("devce.yaml", "control:\n  devce: cuda\n"))
    with pytest.raises(UserError, match=r"^\S*num.yaml:1: control\.device: must be a str, got int 3$"):
        load_run_config(write_yaml("num.yaml", "control: {device: 3}\n"))
    with pytest.raises(UserError, match=r"reasoners: must be a mapping"):
        load_run_config(write_yaml("r.yaml", "reasoners: [a]\n"))
    assert control_device({}) == "cpu" and control_device({"control": {"device": "cuda"}}) == "cuda"
    with pytest.raises(ConfigError, match=r"^run config: control: must be a mapping"):
        control_device({"control": 5})


def test_a_malformed_control_section_built_in_code_is_a_config_error_at_setup(write_yaml):
    """``control: 5`` used to be an AttributeError traceback in TrackWithMPPICBF.on_setup."""
    from bt_companion.clock import ManualClock
    from bt_companion.errors import ConfigError
    from bt_companion.tree.context import Context
    from bt_companion.tree.loader import load_tree
    from bt_companion.tree.runtime import Runtime

    path = write_yaml("t.yaml", """\
        format: bt_companion/1
        main: T
        trees:
          T:
            root: {type: TrackWithMPPICBF, params: {samples: 16}, in: {goal: "{goal}", robot: "{robot}"}}
    """)
    rt = Runtime(tree=load_tree(path), context=Context(io=object(), clock=ManualClock(),  # type: ignore[arg-type]
                                                        config={"control": 5}))
    with pytest.raises(ConfigError, match="control: must be a mapping"):
        rt.setup()
    rt.shutdown()
