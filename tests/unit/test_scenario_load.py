"""common/scenario/load.py: scenario files by name or path; each kind of mistake is one line naming
the file, the key and what was expected; `zenav run` turns it into exit code 2 before any process
starts. Profiles fill what a file leaves out."""

from __future__ import annotations

import textwrap

import pytest

from zenav.common.errors import ConfigError
from zenav.common.scenario.load import builtin_names, load
from zenav.common.scenario.params import NOISE_PROFILES

from tests.unit.scenario_files import DEFAULT_TEXT, load_error, write_file

BASE = """
name = "t"
start = [1.0, 1.0, 0.0]
{top}
[[goals]]
pose = {goal}

[world]
size_m = [6.0, 4.0]
{world}
"""


def write(tmp_path, top: str = "", goal: str = "[5.0, 3.0, 0.0]", world: str = "") -> str:
    p = tmp_path / "mine.toml"
    p.write_text(textwrap.dedent(BASE.format(top=top, goal=goal, world=world)))
    return str(p)


def error_of(path: str, **kw) -> str:
    with pytest.raises(ConfigError) as info:
        load(path, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("mine.toml: ")
    return msg


def test_a_valid_user_file_loads(tmp_path):
    s = load(write(tmp_path))
    assert s.goal_poses[0][:2] == (5.0, 3.0)


def test_a_wrong_key_names_the_dotted_key_and_the_keys_expected(tmp_path):
    msg = error_of(write(tmp_path, world="wall_hieght_m = 2.0"))
    assert "world.wall_hieght_m: unknown key" in msg and "wall_height_m" in msg


def test_a_type_error_names_the_key_and_the_type_expected(tmp_path):
    msg = error_of(write(tmp_path, top='seed = "one"'))
    assert "seed: expected an integer" in msg
    msg = error_of(write(tmp_path, goal="[5.0, 3.0]"))
    assert "goals[0].pose: expected a list of 3 numbers" in msg


def test_a_goal_inside_an_obstacle_names_the_obstacle(tmp_path):
    shelf = "[[world.shelves]]\ncenter = [4.0, 2.0]\nsize = [1.0, 3.0]\n"
    msg = error_of(write(tmp_path, goal="[4.0, 2.0, 0.0]", world=shelf))
    assert "goals[0].pose: (4.0, 2.0)" in msg and "shelf_0" in msg and "expected a pose in free space" in msg


def test_a_goal_off_the_map_says_where_the_map_is(tmp_path):
    msg = error_of(write(tmp_path, goal="[7.5, 3.0, 0.0]"))
    assert "goals[0].pose: (7.5, 3.0) is off the map; expected within" in msg


def test_an_unreachable_goal_is_refused(tmp_path):
    # a shelf wall from floor edge to floor edge cuts the room in two
    wall = "[[world.shelves]]\ncenter = [3.0, 2.0]\nsize = [0.4, 4.0]\n"
    msg = error_of(write(tmp_path, world=wall))
    assert "goals[0].pose: (5.0, 3.0) cannot be reached from start" in msg


def test_a_gap_narrower_than_the_robot_is_unreachable_and_a_wider_one_is_not(tmp_path):
    def wall_with_gap(gap_m: float) -> str:
        lower = 2.0 - gap_m / 2
        upper = 4.0 - (2.0 + gap_m / 2)
        return (f"[[world.shelves]]\ncenter = [3.0, {lower / 2}]\nsize = [0.4, {lower}]\n"
                f"[[world.shelves]]\ncenter = [3.0, {4.0 - upper / 2}]\nsize = [0.4, {upper}]\n")

    assert "cannot be reached" in error_of(write(tmp_path, world=wall_with_gap(0.40)))  # robot: 0.499 m wide
    assert load(write(tmp_path, world=wall_with_gap(0.70))).goals


def test_the_second_goal_is_checked_from_the_first(tmp_path):
    wall = "[[world.shelves]]\ncenter = [3.0, 2.0]\nsize = [0.4, 4.0]\n"
    write(tmp_path, goal="[2.0, 3.0, 0.0]", world=wall)
    p = tmp_path / "mine.toml"
    p.write_text(p.read_text() + "\n[[goals]]\npose = [5.0, 1.0, 0.0]\n")
    msg = error_of(str(p))
    assert "goals[1].pose: (5.0, 1.0) cannot be reached from goals[0]" in msg


def test_an_unknown_noise_profile_lists_the_profiles(tmp_path):
    msg = error_of(write(tmp_path, top='[noise]\nprofile = "loud"\n'))
    assert "noise.profile: expected one of none, study, realistic, got 'loud'" in msg


def test_a_negative_sigma_is_refused(tmp_path):
    msg = error_of(write(tmp_path, top="[noise]\ngyro_sigma_radps = -0.1\n"))
    assert "noise.gyro_sigma_radps: expected a number >= 0" in msg


@pytest.mark.parametrize("key,value", [("match_gain", 0.0), ("match_yaw_gain", 1.5)])
def test_a_scan_match_gain_outside_0_to_1_is_refused(tmp_path, key, value):
    msg = error_of(write(tmp_path, top=f"[mapper]\n{key} = {value}\n"))
    assert "mapper: expected 0 < gain <= 1" in msg and key in msg


def test_a_profile_fills_what_the_file_leaves_out_and_the_file_wins(tmp_path):
    s = load(write(tmp_path, top='[noise]\nprofile = "study"\nodom_xy_sigma_m = 0.2\n'))
    assert s.noise.odom_xy_sigma_m == 0.2
    assert s.noise.odom_yaw_sigma_rad == NOISE_PROFILES["study"]["odom_yaw_sigma_rad"]
    assert s.noise.odom_from == "ground_truth"
    s = load(write(tmp_path), {"noise.profile": "none", "noise.gyro_sigma_radps": 0.3})
    assert s.noise.profile == "none" and s.noise.gyro_sigma_radps == 0.3 and s.noise.accel_sigma_mps2 == 0.0


def test_sensors_not_given_are_not_fitted(tmp_path):
    s = load(write(tmp_path))
    assert s.sensors.lidar3d is None and s.sensors.camera is None
    s = load(write(tmp_path, top="[sensors.lidar3d]\nrings = 8\n[sensors.camera]\n"))
    assert s.sensors.lidar3d.rings == 8 and s.sensors.camera.width == 320


def test_every_builtin_is_valid_and_described():
    names = builtin_names()
    assert {"default", "study", "forks", "forks_3d", "long", "high_noise"} <= set(names)
    for name in names:
        s = load(name)
        assert s.description, name


def test_the_builtins_have_the_issues_shape():
    from zenav.common.scenario.world import solids

    long = load("long")
    legs = [long.start[:2]] + [g.pose[:2] for g in long.goals]
    assert len(long.goals) >= 3
    assert sum(((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5 for a, b in zip(legs, legs[1:])) >= 100.0
    study = load("study")
    (sx, sy, _), (gx, gy, _) = study.start, study.goals[0].pose
    assert 1.9 <= ((gx - sx) ** 2 + (gy - sy) ** 2) ** 0.5 <= 2.3
    assert study.noise.profile == "study" and load("high_noise").noise.odom_xy_sigma_m > study.noise.odom_xy_sigma_m
    forks = load("forks")
    lidar_z = 0.20
    fork = [s for s in solids(forks) if "fork_" in s.name]
    assert fork and all(lidar_z < s.z_range[0] and s.z_range[0] < forks.robot.height_m for s in fork)
    assert forks.sensors.lidar3d is None and load("forks_3d").sensors.lidar3d is not None


def test_zenav_run_exits_2_with_one_line_before_any_process_starts(tmp_path, capsys):
    from zenav.processes.supervisor.shell import main as run

    out = tmp_path / "run"
    code = run(["--scenario", write(tmp_path, goal="[9.0, 3.0, 0.0]"), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "mine.toml: goals[0].pose" in err
    assert not out.exists()


# ---- the built-in default, edited -----------------------------------------------------------------
def test_load_default_gives_the_validated_default_scenario():
    s = load("default")
    assert s.name == "default"
    assert s.world.size_m == (14.0, 10.0)
    assert len(s.world.shelves) == 2 and len(s.world.pallets) == 3 and len(s.world.forklifts) == 1
    assert s.start_pose[:2] == (1.5, 1.5)
    assert s.goal_poses[0][2] == pytest.approx(3.141592653589793)
    assert s.source.endswith("default.toml")
    assert s.robot.wheel_separation_m == 0.413 and s.robot.wheel_radius_m == 0.14
    assert "default" in builtin_names()


def test_a_copy_of_default_loads_from_a_path(tmp_path):
    s = load(str(write_file(tmp_path, DEFAULT_TEXT, "copy.toml")))
    assert s.world == load("default").world
    assert s.source == str((tmp_path / "copy.toml").resolve())


def test_goal_inside_an_obstacle_names_the_goal_and_the_obstacle(tmp_path):
    text = DEFAULT_TEXT.replace("pose = [2.0, 8.6, 180.0]", "pose = [5.0, 3.5, 0.0]")
    msg = load_error(write_file(tmp_path, text))
    assert msg.startswith("broken.toml: goals[0].pose: (5.0, 3.5) is inside or within")
    assert "shelf_0" in msg


def test_goal_off_the_map_names_the_goal(tmp_path):
    text = DEFAULT_TEXT.replace("pose = [2.0, 8.6, 180.0]", "pose = [20.0, 5.0, 0.0]")
    msg = load_error(write_file(tmp_path, text))
    assert msg.startswith("broken.toml: goals[0].pose: (20.0, 5.0) is off the map")


def test_start_too_close_to_a_wall_is_off_the_map(tmp_path):
    text = DEFAULT_TEXT.replace("start = [1.5, 1.5, 0.0]", "start = [0.1, 1.5, 0.0]")
    assert load_error(write_file(tmp_path, text)).startswith("broken.toml: start: (0.1, 1.5) is off the map")


def test_invalid_toml_names_the_file(tmp_path):
    assert load_error(write_file(tmp_path, "name = \n")).startswith("broken.toml: not valid TOML")


def test_bad_enumerated_value_names_the_key(tmp_path):
    path = write_file(tmp_path, DEFAULT_TEXT + "\n[planner]\nplanner = 'dijkstra'\n")
    assert load_error(path).startswith("broken.toml: planner.planner: expected rrtconnect")


def test_unknown_scenario_name_raises_config_error_listing_builtins():
    with pytest.raises(ConfigError, match=r"unknown scenario 'no_such_place'; built-ins: .*default"):
        load("no_such_place")


def test_missing_scenario_file_raises_config_error(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load(str(tmp_path / "nothing.toml"))


def test_load_applies_overrides_and_validates_them():
    assert load("default", {"mapper.resolution_m": 0.1}).mapper.resolution_m == 0.1
    with pytest.raises(ConfigError, match=r"goals\[0\]\.pose|start"):
        load("default", {"start": [5.0, 3.5, 0.0]})
