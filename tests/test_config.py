"""Configuration: defaults, TOML round trip and validation at the edge."""

from __future__ import annotations

from pathlib import Path

import pytest

from afpsim.config import Config, config_from_dict, config_to_toml, load_config
from afpsim.errors import ConfigError


def test_default_round_trips_through_toml(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(config_to_toml(Config()))
    assert load_config(path) == Config()


def test_partial_file_overrides_only_its_keys() -> None:
    cfg = config_from_dict({"mandrel": {"scale": 2}, "course": {"alpha_deg": -30}})
    assert cfg.mandrel.scale == 2.0 and isinstance(cfg.mandrel.scale, float)
    assert cfg.course.alpha_deg == -30.0
    assert cfg.process == Config().process


def test_unknown_key_names_the_key_and_the_valid_keys() -> None:
    with pytest.raises(ConfigError) as exc:
        config_from_dict({"mandrel": {"scael": 3.0}})
    msg = str(exc.value)
    assert "mandrel.scael" in msg and "scale" in msg and "chordal_error_m" in msg
    with pytest.raises(ConfigError, match="unknown key 'foo'.*valid keys: mandrel, machine"):
        config_from_dict({"foo": {}})


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        ({"mandrel": {"scale": 0.0}}, r"mandrel\.scale = 0\.0 is out of range; allowed: 0 < value <= 100"),
        ({"mandrel": {"scale": -1}}, r"mandrel\.scale = -1\.0 is out of range"),
        ({"process": {"tow_count": 0}}, r"process\.tow_count = 0 is out of range; allowed: 1 <= value <= 64"),
        ({"course": {"alpha_deg": 95.0}}, r"course\.alpha_deg = 95\.0 is out of range; allowed: -90 <= value <= 90"),
        ({"course": {"kind": "spiral"}}, r"course\.kind = 'spiral' is not allowed; allowed: one of 'constant_angle'"),
        ({"process": {"tow_count": 8.5}}, r"process\.tow_count = 8\.5 must be an integer"),
        ({"machine": {"continuous_mandrel": 1}}, r"must be true or false"),
        ({"mandrel": 3}, r"'mandrel' must be a table"),
        ({"plan": {"memory_budget_gb": 10**400}}, r"plan\.memory_budget_gb = '<an integer of 401 digits>' is out"),
        ({"plan": {"psi_samples": -(10**400)}}, r"plan\.psi_samples = '<an integer of 401 digits>' is out"),
    ],
)
def test_bad_values_name_the_key_and_the_allowed_range(data: dict, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        config_from_dict(data)


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[mandrel\nscale = 3")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_a_400_digit_integer_in_a_file_names_its_key(tmp_path: Path) -> None:
    path = tmp_path / "big.toml"
    path.write_text("[plan]\nmemory_budget_gb = 1" + "0" * 400 + "\n")
    with pytest.raises(ConfigError, match=r"plan\.memory_budget_gb is an integer of 401 digits; allowed: -9223"):
        load_config(path)
