"""zenav sweep's axes: seed ranges, grids, the TOML sweep file, the random start/goal pairs."""

import pytest
from zenav.common.scenario.load import load
from zenav.processes.tools.sweep.axes import (
    SweepError,
    draw_pairs,
    parse_grid,
    parse_range,
    read_sweep_file,
)


def test_a_range_and_a_list_give_the_seeds_in_order_without_repeats():
    assert parse_range("1-5") == (1, 2, 3, 4, 5)
    assert parse_range("3") == (3,)
    assert parse_range("1,4,7-9,4") == (1, 4, 7, 8, 9)


@pytest.mark.parametrize("bad", ["1-", "a-3", "5-2", "1..4", "", "1,,2"])
def test_a_malformed_range_is_refused(bad):
    with pytest.raises(SweepError, match="seeds"):
        parse_range(bad)


def test_a_grid_axis_is_a_key_and_its_values():
    assert parse_grid("planner.planner=rrtconnect,rrtstar") == ("planner.planner", ("rrtconnect", "rrtstar"))
    for bad in ("planner.planner", "=a,b", "k="):
        with pytest.raises(SweepError, match="--grid"):
            parse_grid(bad)


def test_a_sweep_file_gives_every_axis(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('scenarios = ["default", "long"]\nseeds = "1-3"\nmodes = ["ekf", "ekf+map"]\npairs = 2\n'
                 'set = ["time_limit_s=5"]\n[grid]\n"planner.planner" = ["rrtconnect", "rrtstar"]\n'
                 '"controller.cruise_speed_mps" = [0.5, 0.8]\n')
    axes = read_sweep_file(f)
    assert axes["scenarios"] == ("default", "long") and axes["seeds"] == (1, 2, 3)
    assert axes["modes"] == ("ekf", "ekf+map") and axes["pairs"] == 2 and axes["set"] == ("time_limit_s=5",)
    assert dict(axes["grid"]) == {"planner.planner": ("rrtconnect", "rrtstar"),
                                  "controller.cruise_speed_mps": ("0.5", "0.8")}


def test_a_sweep_file_with_an_unknown_axis_is_refused(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('seed = "1-3"\n')
    with pytest.raises(SweepError, match="unknown axis 'seed'"):
        read_sweep_file(f)


def test_pairs_are_seeded_clear_and_apart():
    sc = load("default")
    pairs = draw_pairs(sc, 4, 6, 0.3)
    assert pairs == draw_pairs(sc, 4, 6, 0.3) and pairs != draw_pairs(sc, 4, 7, 0.3)
    # pair 1 of seed 6: the pair tests/integration/test_navigation.py drives (drawn by the tool
    # that --pairs replaced, with the same generator)
    assert pairs[1] == ((6.43, 5.33, 169.4), (4.2, 8.36, -49.7))
    from zenav.common.scenario.world import obstacle_footprints, point_in_obstacles

    feet, keep = obstacle_footprints(sc), sc.robot.circumscribed_radius_m + 0.3
    for a, b in pairs:
        assert ((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5 >= 3.0
        for x, y, _ in (a, b):
            assert point_in_obstacles(feet, x, y, keep) is None
