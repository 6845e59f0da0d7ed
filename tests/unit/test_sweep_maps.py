"""zenav sweep --map: every run of a scenario localises against its prior map, checked before any run."""

import numpy as np
import pytest

from zenav.common.grid import GridSpec
from zenav.common.mapfile import save_map
from zenav.common.scenario.load import load
from zenav.processes.tools.sweep.axes import Axes, SweepError, parse_maps
from zenav.processes.tools.sweep.plan import build, command


def default_map(path):
    sc = load("default")
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    save_map(path, np.zeros(grid.shape, np.int8), grid)
    return path


def test_every_run_gets_the_map_of_its_scenario_as_an_absolute_path(tmp_path, monkeypatch):
    default_map(tmp_path / "d.yaml")
    monkeypatch.chdir(tmp_path)
    axes = Axes(scenarios=("default", "study"), seeds=(1, 2), maps=parse_maps(["default=d.yaml"]))
    runs = build(axes)
    assert {r.prior_map for r in runs if r.scenario == "default"} == {str(tmp_path / "d.yaml")}
    assert {r.prior_map for r in runs if r.scenario == "study"} == {None}
    cmd = command(runs[0], tmp_path / "r", ("time_limit_s=2",), "ns")
    sets = [cmd[i + 1] for i, c in enumerate(cmd) if c == "--set"]
    assert sets == ["time_limit_s=2", f'mapper.prior_map="{tmp_path / "d.yaml"}"']
    assert runs[0].describe()["prior_map"] == str(tmp_path / "d.yaml")


def test_a_bare_map_is_for_every_scenario():
    assert parse_maps(["/m/x.yaml"]) == (("", "/m/x.yaml"),)
    assert parse_maps(["long=/m/l.yaml", "default=/m/d.yaml"]) == (("long", "/m/l.yaml"), ("default", "/m/d.yaml"))


@pytest.mark.parametrize("maps, match", [(["default=a.yaml", "default=b.yaml"], "once per scenario"),
                                         (["default="], "expected")])
def test_a_malformed_map_flag_is_refused(maps, match):
    with pytest.raises(SweepError, match=match):
        parse_maps(maps)


def test_a_missing_map_or_one_for_another_scenario_is_refused_before_any_run(tmp_path):
    with pytest.raises(SweepError, match="cannot read the map"):
        build(Axes(maps=(("", str(tmp_path / "none.yaml")),)))
    with pytest.raises(SweepError, match="not a scenario of the sweep"):
        build(Axes(maps=(("long", str(default_map(tmp_path / "d.yaml"))),)))
