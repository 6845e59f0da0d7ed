"""common/scenario/config.py: typed dataclasses from TOML tables, every key checked (through the
scenario files load.py reads); dotted overrides; a resolved scenario's JSON reads back equal.
Each mistake is one line naming the file and the dotted key."""

import dataclasses
import json
import re

import pytest

from zenav.common.errors import ConfigError
from zenav.common.scenario.config import from_dict, to_dict, with_overrides
from zenav.common.scenario.load import load
from zenav.common.scenario.params import Scenario

from tests.unit.scenario_files import DEFAULT_TEXT, load_error, write_file


def test_unknown_key_names_the_file_and_the_dotted_key(tmp_path):
    path = write_file(tmp_path, DEFAULT_TEXT + "\n[controller]\nlookahead_meters = 1.0\n")
    msg = load_error(path)
    assert msg.startswith("broken.toml: controller.lookahead_meters: unknown key")
    assert "lookahead_m" in msg  # lists what is expected


def test_unknown_key_in_an_array_table_names_the_dotted_key(tmp_path):
    text = DEFAULT_TEXT.replace("height_m = 2.2", "height_m = 2.2\ncolour = 'red'", 1)
    assert "broken.toml: world.shelves[0].colour: unknown key" in load_error(write_file(tmp_path, text))


def test_wrong_type_names_the_file_and_the_dotted_key(tmp_path):
    path = write_file(tmp_path, DEFAULT_TEXT + "\n[mapper]\nresolution_m = 'fine'\n")
    assert load_error(path) == "broken.toml: mapper.resolution_m: expected a number, got 'fine'"


def test_wrong_list_length_names_the_key(tmp_path):
    text = DEFAULT_TEXT.replace("start = [1.5, 1.5, 0.0]", "start = [1.5, 1.5]")
    assert load_error(write_file(tmp_path, text)).startswith(
        "broken.toml: start: expected a list of 3 numbers")


def test_boolean_is_not_accepted_as_a_number(tmp_path):
    text = DEFAULT_TEXT.replace("time_limit_s = 150.0", "time_limit_s = true")
    assert "broken.toml: time_limit_s: expected a number" in load_error(write_file(tmp_path, text))


def test_missing_required_key_names_it(tmp_path):
    text = DEFAULT_TEXT.replace("start = [1.5, 1.5, 0.0]\n", "")
    assert load_error(write_file(tmp_path, text)) == "broken.toml: start: missing (required)"


def test_missing_required_nested_key_names_the_dotted_key(tmp_path):
    text = DEFAULT_TEXT.replace("size_m = [14.0, 10.0]\n", "")
    assert load_error(write_file(tmp_path, text)) == "broken.toml: world.size_m: missing (required)"


def test_with_overrides_replaces_nested_values_and_converts_types():
    base = load("default")
    s = with_overrides(base, {"controller.cruise_speed_mps": 1, "seed": 42,
                              "start": [2.0, 2.0, 90.0]}, "--set")
    assert s.controller.cruise_speed_mps == 1.0 and isinstance(s.controller.cruise_speed_mps, float)
    assert s.seed == 42 and s.start == (2.0, 2.0, 90.0)
    assert s.controller.lookahead_m == base.controller.lookahead_m
    assert base.controller.cruise_speed_mps == 0.8  # frozen original untouched


def test_with_overrides_rejects_unknown_keys_naming_them():
    base = load("default")
    with pytest.raises(ConfigError, match=re.escape("--set: controller.bogus_m: unknown key")):
        with_overrides(base, {"controller.bogus_m": 1.0}, "--set")
    with pytest.raises(ConfigError, match=re.escape("--set: nope: unknown key")):
        with_overrides(base, {"nope": 1}, "--set")
    with pytest.raises(ConfigError, match=re.escape("--set: seed.x: seed has no sub-keys")):
        with_overrides(base, {"seed.x": 1}, "--set")


def test_with_overrides_rejects_a_wrong_type():
    with pytest.raises(ConfigError, match=re.escape("--set: ekf.q_xy_m2ps: expected a number")):
        with_overrides(load("default"), {"ekf.q_xy_m2ps": "big"}, "--set")


def test_the_resolved_scenario_json_loads_back_to_the_same_scenario():
    s = load("default")
    data = json.loads(json.dumps(to_dict(s)))  # as the supervisor writes scenario.json
    back = from_dict(Scenario, data, "scenario.json")
    assert back == s
    assert dataclasses.is_dataclass(back)
