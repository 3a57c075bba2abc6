"""The typed configuration: profiles, YAML, --set flags, errors that name the key."""

from __future__ import annotations

import pytest

from spl.config import PROFILES, config_from_dict, dump_config, load_config, parse_set_flags
from spl.errors import ConfigError


def test_profiles_resolve_and_derive_defaults():
    quick = load_config("quick")
    assert quick.profile == "quick" and quick.resolved_run_id == "quick"
    assert str(quick.data_root) == "data/twin/quick"
    assert (quick.train_session, quick.test_sessions) == ("2012-05-26", ["2012-08-04"])
    assert load_config("paper").twin != quick.twin
    assert set(PROFILES) == {"quick", "paper", "fullrate", "seasons", "nclt"}


def test_nclt_profile_needs_a_root():
    cfg = load_config("nclt")
    with pytest.raises(ConfigError, match="data.root is required"):
        _ = cfg.data_root
    assert str(load_config("nclt", overrides={"data.root": "/data/nclt"}).data_root) == "/data/nclt"


def test_precedence_profile_then_file_then_overrides(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("profile: paper\nseed: 5\ndecode:\n  scan_stride: 3\n  max_scans: 7\n")
    cfg = load_config(config_file=path, overrides={"decode.max_scans": 9})
    assert cfg.profile == "paper" and cfg.seed == 5
    assert cfg.decode.scan_stride == 3 and cfg.decode.max_scans == 9
    assert load_config("quick", config_file=path).profile == "quick"  # the argument wins


def test_set_flags_parse_yaml_scalars():
    assert parse_set_flags(["seed=3", "data.root=/x", "twin.speed_mps=1.5", "data.sessions=[a, b]"]) == {
        "seed": 3,
        "data.root": "/x",
        "twin.speed_mps": 1.5,
        "data.sessions": ["a", "b"],
    }
    with pytest.raises(ConfigError, match="key=value"):
        parse_set_flags(["seed"])


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"decode.bogus": 1}, "unknown configuration key 'decode.bogus'"),
        ({"nonsense": 1}, "unknown configuration key 'nonsense'"),
        ({"decode.max_scans": "many"}, "decode.max_scans: expected int, got 'many'"),
        ({"seed": True}, "seed: expected int"),
        ({"data.sessions": "2012-05-26"}, "data.sessions: expected a list"),
        ({"data.sessions": ["a"]}, "data.sessions must name at least two different sessions"),
        ({"data.sessions": ["a", "b", "a"]}, "data.sessions must name at least two different sessions"),
        ({"data.train_session": "2012-01-15"}, "data.train_session '2012-01-15' is not one of data.sessions"),
        ({"decode.scan_stride": 0}, "decode.scan_stride must be >= 1"),
        ({"decode.on_bad_scan": "ignore"}, "decode.on_bad_scan must be 'skip' or 'raise'"),
        ({"workers": 0}, "workers must be >= 1"),
        ({"decode": 3}, "decode: expected a mapping"),
    ],
)
def test_bad_values_name_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")):
        load_config("quick", overrides=overrides)


def test_the_training_session_may_be_any_listed_session_and_the_others_are_tests_in_order():
    cfg = load_config(
        "quick",
        overrides={"data.sessions": ["2012-01-15", "2012-05-26", "2012-08-04"], "data.train_session": "2012-05-26"},
    )
    assert cfg.train_session == "2012-05-26" and cfg.test_sessions == ["2012-01-15", "2012-08-04"]
    first = load_config("quick", overrides={"data.sessions": ["2012-01-15", "2012-05-26", "2012-08-04"]})
    assert first.train_session == "2012-01-15" and first.test_sessions == ["2012-05-26", "2012-08-04"]


def test_unknown_profile_and_bad_file(tmp_path):
    with pytest.raises(ConfigError, match="unknown profile 'fast'"):
        load_config("fast")
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(config_file=tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_config(config_file=bad)


def test_ints_widen_to_float_and_dump_round_trips():
    import yaml

    cfg = load_config("quick", overrides={"twin.speed_mps": 1})
    assert isinstance(cfg.twin.speed_mps, float)
    again = config_from_dict(yaml.safe_load(dump_config(cfg)))
    assert again == cfg


def test_session_dates_in_set_flags_and_yaml_stay_strings(tmp_path):
    """The README's real-data command: YAML 1.1 would read 2012-01-15 as a datetime.date."""
    flags = ["data.sessions=[2012-01-15,2012-05-26,2012-08-04,2012-11-16]", "data.train_session=2012-05-26"]
    cfg = load_config("nclt", overrides={**parse_set_flags(flags), "data.root": str(tmp_path)})
    assert cfg.data.sessions == ["2012-01-15", "2012-05-26", "2012-08-04", "2012-11-16"]
    assert cfg.train_session == "2012-05-26"
    file = tmp_path / "sessions.yaml"
    file.write_text("data:\n  sessions: [2012-01-15, 2012-08-04]\n  train_session: 2012-08-04\n")
    cfg = load_config("quick", config_file=file)
    assert (cfg.data.sessions, cfg.train_session) == (["2012-01-15", "2012-08-04"], "2012-08-04")
