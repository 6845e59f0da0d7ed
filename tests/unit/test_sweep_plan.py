"""zenav sweep's run matrix: one run per scenario x grid x mode x pair x seed, ids, cells, commands."""

import json

import pytest
from zenav.processes.tools.sweep.axes import Axes, SweepError
from zenav.processes.tools.sweep.plan import build, command, read_complete


def test_the_matrix_has_every_combination_once_with_its_cell():
    axes = Axes(scenarios=("default",), seeds=(1, 2, 3), modes=("ekf", "ekf+map"),
                grid=(("planner.planner", ("rrtconnect", "rrtstar")),))
    runs = build(axes)
    assert len(runs) == 3 * 2 * 2 and len({r.run_id for r in runs}) == 12
    assert {r.cell for r in runs} == {f"default | {m} | planner.planner={p}" for m in ("ekf", "ekf+map")
                                      for p in ("rrtconnect", "rrtstar")}
    assert "default.ekf+map.planner.planner=rrtstar.s3" in {r.run_id for r in runs}
    assert len({r.namespace("7") for r in runs}) == 12


def test_a_pair_run_sets_its_start_and_single_goal():
    runs = build(Axes(seeds=(1,), pairs=2))
    assert [r.run_id for r in runs] == ["default.ekf+map.p00.s1", "default.ekf+map.p01.s1"]
    cmd = command(runs[1], "/tmp/x", ("time_limit_s=2",), "ns")
    assert cmd[cmd.index("--seed") + 1] == "1" and cmd[cmd.index("--namespace") + 1] == "ns"
    sets = [cmd[i + 1] for i, c in enumerate(cmd) if c == "--set"]
    assert sets == ["time_limit_s=2", "start=[6.43, 5.33, 169.4]", "goals=[{pose=[4.2, 8.36, -49.7]}]"]


@pytest.mark.parametrize("axes, match", [(Axes(modes=("ekf", "lidar")), "mode 'lidar'"),
                                         (Axes(grid=(("planner.nope", ("1",)),)), "planner.nope"),
                                         (Axes(scenarios=("no_such_scenario",)), "no_such_scenario")])
def test_an_unknown_axis_value_is_refused_before_any_run(axes, match):
    with pytest.raises(SweepError, match=match):
        build(axes)


def test_only_a_summary_of_a_run_that_ended_counts_as_complete(tmp_path):
    assert read_complete(tmp_path) is None
    for summary, complete in (({"outcome": "running", "interrupted": True}, False),
                              ({"outcome": "interrupted", "interrupted": True}, False),
                              ({"outcome": "timeout", "interrupted": False}, True)):
        (tmp_path / "summary.json").write_text(json.dumps(summary))
        assert (read_complete(tmp_path) is not None) == complete
    (tmp_path / "summary.json").write_text("{trunc")
    assert read_complete(tmp_path) is None
