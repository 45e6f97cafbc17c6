"""Configuration loading: defaults merge, unknown fields and bad values name the field."""

from dataclasses import dataclass

import pytest

from motionbridge.config import ConfigError, check_range, from_table, load_config


@dataclass(frozen=True)
class _Inner:
    gain: float = 1.0
    mode: str = "a"

    def __post_init__(self):
        check_range("gain", self.gain, 0.0, 10.0)


@dataclass(frozen=True)
class _Outer:
    rate_hz: int
    inner: _Inner = _Inner()
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)


def test_from_table_builds_nested():
    o = from_table(_Outer, {"rate_hz": 5, "inner": {"gain": 2}, "point": [1, 2, 3]}, "sec")
    assert o.inner.gain == 2.0 and o.point == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    "table, needle",
    [
        ({"rate_hz": 5, "bogus": 1}, "sec.bogus: unknown field"),
        ({}, "sec.rate_hz: required"),
        ({"rate_hz": "fast"}, "sec.rate_hz: must be an integer"),
        ({"rate_hz": 1, "inner": {"gain": 11}}, "sec.inner: gain must be in [0.0, 10.0], got 11.0"),
        ({"rate_hz": 1, "point": [1, 2]}, "sec.point: must have 3 entries"),
        ({"rate_hz": 1, "inner": {"gain": float("nan")}}, "sec.inner.gain: must be finite"),
    ],
)
def test_from_table_errors_name_the_field(table, needle):
    with pytest.raises(ConfigError) as err:
        from_table(_Outer, table, "sec")
    assert needle in str(err.value)


def test_load_config_rejects_unknown_section(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text("[nonsense]\nx = 1\n")
    with pytest.raises(ConfigError, match="nonsense: unknown field"):
        load_config(f)


def test_load_config_reports_bad_toml_and_missing_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[platform\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(f)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
