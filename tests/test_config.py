"""Config schema: defaults documented in config/companion.yaml, bad input named precisely."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import (
    CompanionConfig,
    ConfigError,
    config_from_dict,
    config_to_dict,
    load_config,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "config" / "companion.yaml"


def test_example_file_is_exactly_the_defaults() -> None:
    # The commented example is the documentation of the defaults: the two must not drift.
    assert load_config(EXAMPLE) == CompanionConfig()
    assert yaml.safe_load(EXAMPLE.read_text()) == config_to_dict(CompanionConfig())


def test_no_file_means_defaults() -> None:
    assert load_config(None) == CompanionConfig()


def test_empty_file_means_defaults(tmp_path: Path) -> None:
    p = tmp_path / "empty.yaml"
    p.write_text("")
    assert load_config(p) == CompanionConfig()


def test_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("safety:\n  radius_m: 200\n  volume: cylinder\nplanner:\n  strategy: seed\n")
    cfg = load_config(p)
    assert cfg.safety.radius_m == 200.0
    assert cfg.safety.volume == "cylinder"
    assert cfg.planner.strategy == "seed"
    assert cfg.vehicle == CompanionConfig().vehicle


@pytest.mark.parametrize(
    ("data", "key", "words"),
    [
        ({"safety": {"radius_m": -5}}, "safety.radius_m", "> 0"),
        ({"safety": {"radius_m": "big"}}, "safety.radius_m", "number"),
        ({"safety": {"volume": "cube"}}, "safety.volume", "sphere"),
        ({"safety": {"radiuss": 3}}, "safety.radiuss", "unknown key"),
        ({"vehicle": {"max_bank_deg": 90}}, "vehicle.max_bank_deg", "(0, 90)"),
        ({"vehicle": {"min_speed_mps": 40}}, "vehicle.min_speed_mps", "max_speed_mps"),
        ({"vehicle": {"min_alt_m": 500}}, "vehicle.min_alt_m", "max_alt_m"),
        ({"planner": {"strategy": "best"}}, "planner.strategy", "optimal"),
        ({"planner": {"lateral_offsets_m": "x"}}, "planner.lateral_offsets_m", "list"),
        ({"planner": {"lateral_offsets_m": [1, "a"]}}, "planner.lateral_offsets_m[1]", "number"),
        ({"planner": {"gap_search_half_width_m": -1}}, "planner.gap_search_half_width_m", ">= 0"),
        ({"tracking": {"drop_after_s": 1}}, "tracking.drop_after_s", "stale_after_s"),
        ({"mission": {"max_retries": 1.5}}, "mission.max_retries", "integer"),
        ({"mission": {"verify_uploads": "yes"}}, "mission.verify_uploads", "true or false"),
        ({"mavlink": {"system_id": 300}}, "mavlink.system_id", "1..255"),
        ({"mavlink": []}, "mavlink", "mapping"),
        ({"nonsense": {}}, "nonsense", "unknown key"),
        ({"safety": {"radius_m": float("inf")}}, "safety.radius_m", "finite"),
    ],
)
def test_bad_values_name_file_and_key(data: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        config_from_dict(data, source="bad.yaml")
    msg = str(info.value)
    assert msg.startswith(f"bad.yaml: {key}: "), msg
    assert words in msg
    assert "\n" not in msg


def test_yaml_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    p = tmp_path / "broken.yaml"
    p.write_text("safety:\n  radius_m: [1, 2\n")
    with pytest.raises(ConfigError) as info:
        load_config(p)
    assert str(p) in str(info.value)
    assert "line" in str(info.value)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "nope.yaml")
    assert "nope.yaml" in str(info.value)


def test_cli_bad_config_one_line_and_nonzero(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("safety:\n  radius_m: -5\n")
    proc = subprocess.run(
        [sys.executable, "-m", "companion", "--config", str(p)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "safety.radius_m" in lines[0] and "bad.yaml" in lines[0]
    assert "Traceback" not in proc.stderr


_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.integers(min_value=10**300, max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)), max_leaves=6)
_sections = st.sampled_from(["mavlink", "safety", "vehicle", "planner", "tracking", "mission", "logging", "junk"])
_keys = st.sampled_from(
    ["radius_m", "volume", "max_bank_deg", "min_speed_mps", "strategy", "cycle_hz", "connect", "system_id", "stale_after_s", "max_retries", "level", "lateral_offsets_m", "own_icao", "bogus"]
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(_sections, st.one_of(_values, st.dictionaries(_keys, _values, max_size=4)), max_size=4))
def test_fuzzed_config_either_loads_or_raises_config_error(data: dict) -> None:
    try:
        cfg = config_from_dict(data, source="fuzz.yaml")
    except ConfigError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.yaml: ")
        assert "\n" not in msg
    else:
        assert isinstance(cfg, CompanionConfig)


def test_service_refuses_an_unwritable_state_file_before_connecting(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("mission:\n  state_file: /proc/no-such-dir/state.json\n")
    proc = subprocess.run([sys.executable, "-m", "companion", "--config", str(p), "--connect", "udpout:127.0.0.1:9"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "mission.state_file" in proc.stderr and "not writable" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_key_with_a_newline_is_named_with_repr_on_one_line() -> None:
    # Found by Hypothesis on a fresh clone: the key "\n" made a two-line message.
    with pytest.raises(ConfigError) as err:
        config_from_dict({"safety": {"\n": 1}}, source="bad.yaml")
    assert str(err.value).startswith("bad.yaml: safety['\\n']: unknown key")
    assert "\n" not in str(err.value)


def test_lateral_offsets_old_key_is_an_alias_of_the_unit_honest_one() -> None:
    old = config_from_dict({"planner": {"lateral_offsets_m": [1.0, 2.0]}})
    new = config_from_dict({"planner": {"lateral_offsets_rs": [1.0, 2.0]}})
    assert old == new and old.planner.lateral_offsets_rs == (1.0, 2.0)
    assert old.planner.lateral_offsets_m == (1.0, 2.0)  # the old attribute name still reads
    assert "lateral_offsets_m" not in config_to_dict(old)["planner"]
    with pytest.raises(ConfigError) as exc:
        config_from_dict({"planner": {"lateral_offsets_m": [1.0], "lateral_offsets_rs": [2.0]}})
    assert "planner.lateral_offsets" in str(exc.value) and "twice" in str(exc.value)


def test_tunables_that_were_literals_are_config_keys_with_units() -> None:
    cfg = CompanionConfig()
    assert cfg.planner.commit_extra_m == 20.0 and cfg.planner.commit_growth_mps == 1.0
    assert cfg.planner.commit_guard_fraction == 0.25 and cfg.planner.max_side_tracks == 8
    assert cfg.tracking.future_tolerance_s == 1.0 and cfg.tracking.jump_reinit_count == 3
    assert cfg.tracking.duplicate_window_s == 0.5 and cfg.tracking.duplicate_distance_m == 1.0
    assert cfg.mission.retry_backoff_s == 1.0 and cfg.mission.retry_backoff_max_s == 8.0
    assert cfg.service.intake_queue_size == 20000 and cfg.service.shutdown_restore_timeout_s == 20.0
    with pytest.raises(ConfigError, match="mission.retry_backoff_max_s"):
        config_from_dict({"mission": {"retry_backoff_s": 5.0, "retry_backoff_max_s": 1.0}})
    with pytest.raises(ConfigError, match="service.intake_queue_size"):
        config_from_dict({"service": {"intake_queue_size": 1}})


def test_planner_reads_its_commit_margin_from_config() -> None:
    from companion.planner.optimal import OptimalPlanner

    p = OptimalPlanner(config_from_dict({"planner": {"commit_extra_m": 5.0, "commit_guard_fraction": 0.5}}))
    assert p.commit_extra_m == 5.0 and p.commit_guard_s == 0.5 * CompanionConfig().safety.lookahead_s


def test_altitude_offsets_old_key_is_an_alias_of_the_unit_honest_one() -> None:
    old = config_from_dict({"planner": {"altitude_offsets_m": [1.0, 3.0]}})
    assert old.planner.altitude_offsets_extent == (1.0, 3.0)
    assert "altitude_offsets_m" not in config_to_dict(old)["planner"]
    with pytest.raises(ConfigError, match="given twice"):
        config_from_dict({"planner": {"altitude_offsets_m": [1.0], "altitude_offsets_extent": [2.0]}})
