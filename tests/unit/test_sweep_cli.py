"""zenav sweep's bad input: one line on stderr, exit 2, no run started; and the Ray executor's
packing of a run folder."""

import pytest
from zenav.common.runtime.spawn import free_port
from zenav.processes.tools.sweep import cli
from zenav.processes.tools.sweep.ray_exec import pack, unpack


@pytest.mark.parametrize("argv, says", [
    (["--seeds", "1-x"], "seeds '1-x'"),
    (["--seeds", "9-3"], "runs backwards"),
    (["--grid", "planner.nope=a,b"], "planner.nope"),
    (["--modes", "ekf,sonar"], "mode 'sonar'"),
    (["--frobnicate"], "unrecognized arguments"),
    (["--tolerance", "speed=1"], "unknown figure"),
    (["--ray", "127.0.0.1:PORT"], "unreachable"),
    (["--ray", "nowhere"], "expected auto or HOST:PORT"),
])
def test_bad_input_is_one_line_and_exit_2(argv, says, tmp_path, capsys):
    argv = [a.replace("PORT", str(free_port())) for a in argv]
    assert cli.main([*argv, "--out", str(tmp_path / "s")]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and captured.err.startswith("zenav sweep: ") and says in captured.err
    assert not (tmp_path / "s").exists()


def test_an_unknown_axis_in_a_sweep_file_is_one_line_and_exit_2(tmp_path, capsys):
    f = tmp_path / "sweep.toml"
    f.write_text('scenarios = ["default"]\nspeeds = [1, 2]\n')
    assert cli.main(["--file", str(f), "--out", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_a_packed_run_folder_comes_back_whole_or_as_its_summaries(tmp_path):
    run = tmp_path / "run"
    (run / "trajectories").mkdir(parents=True)
    for name, text in (("summary.json", "{}"), ("scenario.json", "[]"), ("sim.mcap", "x" * 100),
                       ("trajectories/ekf.tum", "0 0 0")):
        (run / name).write_text(text)
    unpack(pack(run, summaries_only=False), tmp_path / "whole")
    assert sorted(str(p.relative_to(tmp_path / "whole")) for p in (tmp_path / "whole").rglob("*")) == \
        ["scenario.json", "sim.mcap", "summary.json", "trajectories", "trajectories/ekf.tum"]
    assert (tmp_path / "whole" / "sim.mcap").read_text() == "x" * 100
    unpack(pack(run, summaries_only=True), tmp_path / "brief")
    assert sorted(p.name for p in (tmp_path / "brief").iterdir()) == ["scenario.json", "summary.json"]
