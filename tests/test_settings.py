"""Declared settings: one declaration gives the config's checks, the skill's Params and the schema."""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import pytest

from bt_companion.settings import check_settings, declared_settings, setting
from bt_companion.tree.skill import Param, ParamError, config_from, convert_params, params_from


@dataclass(frozen=True)
class Knobs:
    gain: float = setting(2.0, "how hard to push", above=0.0, maximum=10.0)
    count: int = setting(3, "how many", minimum=1)
    mode: str = setting("a", "which way", choices=("a", "b"))
    limit: float | None = setting(None, "optional cap", minimum=0.0)
    sigma: tuple[float, float] = setting((1.0, 2.0), "per-axis spread", above=0.0)
    plain: int = 7  # not declared: not a tree parameter

    def __post_init__(self) -> None:
        check_settings(self)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"gain": 0.0}, "Knobs.gain must be > 0, got 0.0"),
    ({"gain": 11.0}, "Knobs.gain must be <= 10, got 11.0"),
    ({"gain": float("nan")}, "Knobs.gain must be finite"),
    ({"count": 0}, "Knobs.count must be >= 1, got 0"),
    ({"mode": "c"}, "Knobs.mode must be one of ['a', 'b'], got 'c'"),
    ({"limit": -1.0}, "Knobs.limit must be >= 0"),
    ({"sigma": (1.0, -2.0)}, "Knobs.sigma each value must be > 0"),
])
def test_config_checks_come_from_the_declaration(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Knobs(**kwargs)


def test_valid_values_and_none_for_an_optional_pass() -> None:
    assert Knobs(gain=10.0, count=1, mode="b", limit=None).gain == 10.0
    assert set(declared_settings(Knobs)) == {"gain", "count", "mode", "limit", "sigma"}


def test_params_from_keeps_name_default_range_and_description_once() -> None:
    params = params_from(Knobs, exclude=("sigma",), names={"count": "n_items"}, prefix="k_")
    assert set(params) == {"k_gain", "n_items", "k_mode", "k_limit"}
    assert params["k_gain"] == Param(float, default=2.0, description="how hard to push", maximum=10.0, above=0.0)
    assert params["k_limit"].nullable and params["k_mode"].choices == ("a", "b")
    with pytest.raises(ParamError, match=r"parameter 'k_gain' must be > 0, got 0"):
        convert_params(params, {"k_gain": 0})
    with pytest.raises(ParamError, match=r"unknown parameter 'k_gian' \(did you mean 'k_gain'\?\)") as info:
        convert_params(params, {"k_gian": 1.0})
    assert info.value.key == "k_gian"
    with pytest.raises(TypeError, match="cannot be a tree parameter"):
        params_from(Knobs, only=("sigma",))
    with pytest.raises(TypeError, match="declares no settings"):
        params_from(Knobs, only=("plain",))


def test_config_from_builds_the_config_back_and_reports_cross_checks_as_param_errors() -> None:
    values = convert_params(params_from(Knobs, exclude=("sigma",), names={"count": "n_items"}), {"n_items": 5})
    knobs = config_from(Knobs, SimpleNamespace(**values), names={"count": "n_items"}, plain=9)
    assert (knobs.count, knobs.gain, knobs.plain) == (5, 2.0, 9)
    with pytest.raises(ParamError, match=r"Knobs\.gain must be > 0"):
        config_from(Knobs, SimpleNamespace(gain=-1.0))


def test_schema_and_listing_show_the_open_bound() -> None:
    from bt_companion.tree.schema import _param_schema

    spec = params_from(Knobs, only=("gain",))["gain"]
    assert spec.describe()["above"] == 0.0
    schema = _param_schema(spec)
    assert schema["exclusiveMinimum"] == 0.0 and schema["maximum"] == 10.0 and schema["type"] == "number"


def test_an_integer_setting_refuses_a_float_at_construction():
    from bt_companion.perception.detect import DetectorConfig

    with pytest.raises(ValueError, match=r"memory_scans must be a whole number, got 5\.0"):
        DetectorConfig(memory_scans=5.0)  # type: ignore[arg-type]
    assert DetectorConfig(memory_scans=5).memory_scans == 5
