"""common/scenario/config.py + common/scenario/params.py: load, validate, override; one-line errors naming file and key."""

import dataclasses
import json
import re

import pytest

from zenav.common.scenario import params as sc
from zenav.common.scenario.config import from_dict, to_dict, with_overrides
from zenav.common.errors import ConfigError
from zenav.models import SCENARIOS_DIR

DEFAULT_TEXT = (SCENARIOS_DIR / "default.toml").read_text()


def write(tmp_path, text: str, name: str = "broken.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(path) -> str:
    with pytest.raises(ConfigError) as info:
        sc.load(str(path))
    message = str(info.value)
    assert "\n" not in message
    return message


def test_load_default_gives_the_validated_default_scenario():
    s = sc.load("default")
    assert s.name == "default"
    assert s.world.size_m == (14.0, 10.0)
    assert len(s.world.shelves) == 2 and len(s.world.pallets) == 3 and len(s.world.forklifts) == 1
    assert s.start_pose[:2] == (1.5, 1.5)
    assert s.goal_poses[0][2] == pytest.approx(3.141592653589793)
    assert s.source.endswith("default.toml")
    assert s.robot.wheel_separation_m == 0.413 and s.robot.wheel_radius_m == 0.14
    assert "default" in sc.builtin_names()


def test_a_copy_of_default_loads_from_a_path(tmp_path):
    s = sc.load(str(write(tmp_path, DEFAULT_TEXT, "copy.toml")))
    assert s.world == sc.load("default").world
    assert s.source == str((tmp_path / "copy.toml").resolve())


def test_unknown_key_names_the_file_and_the_dotted_key(tmp_path):
    path = write(tmp_path, DEFAULT_TEXT + "\n[controller]\nlookahead_meters = 1.0\n")
    msg = load_error(path)
    assert msg.startswith("broken.toml: controller.lookahead_meters: unknown key")
    assert "lookahead_m" in msg  # lists what is expected


def test_unknown_key_in_an_array_table_names_the_dotted_key(tmp_path):
    text = DEFAULT_TEXT.replace("height_m = 2.2", "height_m = 2.2\ncolour = 'red'", 1)
    assert "broken.toml: world.shelves[0].colour: unknown key" in load_error(write(tmp_path, text))


def test_wrong_type_names_the_file_and_the_dotted_key(tmp_path):
    path = write(tmp_path, DEFAULT_TEXT + "\n[mapper]\nresolution_m = 'fine'\n")
    assert load_error(path) == "broken.toml: mapper.resolution_m: expected a number, got 'fine'"


def test_wrong_list_length_names_the_key(tmp_path):
    text = DEFAULT_TEXT.replace("start = [1.5, 1.5, 0.0]", "start = [1.5, 1.5]")
    assert load_error(write(tmp_path, text)).startswith(
        "broken.toml: start: expected a list of 3 numbers")


def test_boolean_is_not_accepted_as_a_number(tmp_path):
    text = DEFAULT_TEXT.replace("time_limit_s = 150.0", "time_limit_s = true")
    assert "broken.toml: time_limit_s: expected a number" in load_error(write(tmp_path, text))


def test_goal_inside_an_obstacle_names_the_goal_and_the_obstacle(tmp_path):
    text = DEFAULT_TEXT.replace("pose = [2.0, 8.6, 180.0]", "pose = [5.0, 3.5, 0.0]")
    msg = load_error(write(tmp_path, text))
    assert msg.startswith("broken.toml: goals[0].pose: (5.0, 3.5) is inside or within")
    assert "shelf_0" in msg


def test_goal_off_the_map_names_the_goal(tmp_path):
    text = DEFAULT_TEXT.replace("pose = [2.0, 8.6, 180.0]", "pose = [20.0, 5.0, 0.0]")
    msg = load_error(write(tmp_path, text))
    assert msg.startswith("broken.toml: goals[0].pose: (20.0, 5.0) is off the map")


def test_start_too_close_to_a_wall_is_off_the_map(tmp_path):
    text = DEFAULT_TEXT.replace("start = [1.5, 1.5, 0.0]", "start = [0.1, 1.5, 0.0]")
    assert load_error(write(tmp_path, text)).startswith("broken.toml: start: (0.1, 1.5) is off the map")


def test_missing_required_key_names_it(tmp_path):
    text = DEFAULT_TEXT.replace("start = [1.5, 1.5, 0.0]\n", "")
    assert load_error(write(tmp_path, text)) == "broken.toml: start: missing (required)"


def test_missing_required_nested_key_names_the_dotted_key(tmp_path):
    text = DEFAULT_TEXT.replace("size_m = [14.0, 10.0]\n", "")
    assert load_error(write(tmp_path, text)) == "broken.toml: world.size_m: missing (required)"


def test_invalid_toml_names_the_file(tmp_path):
    assert load_error(write(tmp_path, "name = \n")).startswith("broken.toml: not valid TOML")


def test_bad_enumerated_value_names_the_key(tmp_path):
    path = write(tmp_path, DEFAULT_TEXT + "\n[planner]\nplanner = 'dijkstra'\n")
    assert load_error(path).startswith("broken.toml: planner.planner: expected rrtconnect")


def test_unknown_scenario_name_raises_config_error_listing_builtins():
    with pytest.raises(ConfigError, match=r"unknown scenario 'no_such_place'; built-ins: .*default"):
        sc.load("no_such_place")


def test_missing_scenario_file_raises_config_error(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        sc.load(str(tmp_path / "nothing.toml"))


def test_with_overrides_replaces_nested_values_and_converts_types():
    base = sc.load("default")
    s = with_overrides(base, {"controller.cruise_speed_mps": 1, "seed": 42,
                              "start": [2.0, 2.0, 90.0]}, "--set")
    assert s.controller.cruise_speed_mps == 1.0 and isinstance(s.controller.cruise_speed_mps, float)
    assert s.seed == 42 and s.start == (2.0, 2.0, 90.0)
    assert s.controller.lookahead_m == base.controller.lookahead_m
    assert base.controller.cruise_speed_mps == 0.8  # frozen original untouched


def test_load_applies_overrides_and_validates_them():
    assert sc.load("default", {"mapper.resolution_m": 0.1}).mapper.resolution_m == 0.1
    with pytest.raises(ConfigError, match=r"goals\[0\]\.pose|start"):
        sc.load("default", {"start": [5.0, 3.5, 0.0]})


def test_with_overrides_rejects_unknown_keys_naming_them():
    base = sc.load("default")
    with pytest.raises(ConfigError, match=re.escape("--set: controller.bogus_m: unknown key")):
        with_overrides(base, {"controller.bogus_m": 1.0}, "--set")
    with pytest.raises(ConfigError, match=re.escape("--set: nope: unknown key")):
        with_overrides(base, {"nope": 1}, "--set")
    with pytest.raises(ConfigError, match=re.escape("--set: seed.x: seed has no sub-keys")):
        with_overrides(base, {"seed.x": 1}, "--set")


def test_with_overrides_rejects_a_wrong_type():
    with pytest.raises(ConfigError, match=re.escape("--set: ekf.q_xy_m2ps: expected a number")):
        with_overrides(sc.load("default"), {"ekf.q_xy_m2ps": "big"}, "--set")


def test_the_resolved_scenario_json_loads_back_to_the_same_scenario():
    s = sc.load("default")
    data = json.loads(json.dumps(to_dict(s)))  # as the supervisor writes scenario.json
    back = from_dict(sc.Scenario, data, "scenario.json")
    assert back == s
    assert dataclasses.is_dataclass(back)
