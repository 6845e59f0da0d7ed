"""zenav sweep's regression gate: the exit code both ways, on hand-made run folders and sweep.json
(every run already complete, so the sweep makes none and goes straight to the gate)."""

import json

import pytest
from zenav.processes.tools.sweep import cli
from zenav.processes.tools.sweep.axes import SweepError
from zenav.processes.tools.sweep.gate import compare, parse_tolerances

CELL = "default | ekf+map"


def summary(dev: float, iou: float) -> dict:
    return {"outcome": "arrived", "interrupted": False, "reached_goal": True, "collisions": 0,
            "path": {"reference_dev_max_m": dev}, "map": {"lidar_plane": {"iou_seen": iou}},
            "localization": {"max_pos_err_m": 0.05}}


def sweep_folder(tmp_path, name: str, devs: list[float], iou: float = 0.9):
    out = tmp_path / name
    for seed, dev in zip((1, 2), devs):
        run = out / "runs" / f"default.ekf+map.s{seed}"
        run.mkdir(parents=True)
        (run / "summary.json").write_text(json.dumps(summary(dev, iou)))
    return out


def test_the_gate_passes_a_sweep_as_good_and_fails_one_worse(tmp_path, capsys):
    old = sweep_folder(tmp_path, "old", [0.10, 0.20])
    assert cli.main(["--seeds", "1-2", "--out", str(old)]) == 0
    base = str(old / "sweep.json")
    same = sweep_folder(tmp_path, "same", [0.20, 0.10])
    assert cli.main(["--seeds", "1-2", "--out", str(same), "--baseline", base]) == 0
    worse = sweep_folder(tmp_path, "worse", [0.10, 0.35], iou=0.8)
    capsys.readouterr()
    assert cli.main(["--seeds", "1-2", "--out", str(worse), "--baseline", base]) == 1
    err = capsys.readouterr().err
    assert f"{CELL}: path_reference_dev_max_m got worse: 0.2 -> 0.35" in err
    assert f"{CELL}: map_iou got worse: 0.9 -> 0.8" in err and "success_rate" not in err
    # within its tolerance a worsening passes; only the figure beyond it is named
    capsys.readouterr()
    assert cli.main(["--seeds", "1-2", "--out", str(worse), "--baseline", base,
                     "--tolerance", "path_reference_dev_max_m=0.2"]) == 1
    err = capsys.readouterr().err
    assert "map_iou" in err and "path_reference_dev_max_m" not in err
    assert cli.main(["--seeds", "1-2", "--out", str(worse), "--baseline", base, "--tolerance",
                     "path_reference_dev_max_m=0.2", "--tolerance", "map_iou=0.15"]) == 0
    result = json.loads((worse / "sweep.json").read_text())
    assert result["skipped_runs"] == 2 and result["failed_runs"] == 0


def test_a_baseline_cell_missing_from_the_sweep_fails_and_success_rate_counts():
    old = {CELL: {"success_rate": 1.0, "collisions": 0, "figures": {}}}
    assert compare(old, {}, {}) == [f"{CELL}: cell missing from this sweep"]
    new = {CELL: {"success_rate": 0.5, "collisions": 1, "figures": {}}}
    assert [line.split(":")[1].split()[0] for line in compare(old, new, {})] == ["success_rate", "collisions"]
    assert compare(old, new, {"success_rate": 0.5, "collisions": 1}) == []


@pytest.mark.parametrize("bad", ["nope=1", "map_iou", "map_iou=x", "map_iou=-1"])
def test_a_bad_tolerance_is_refused(bad):
    with pytest.raises(SweepError, match="--tolerance"):
        parse_tolerances([bad])


@pytest.mark.parametrize("body", ['{"cells": {"c": {"collisions": 0}}}', '{"cells": {"c": 3}}', '[]'])
def test_a_malformed_baseline_is_refused_before_any_run(tmp_path, body):
    from zenav.processes.tools.sweep.gate import read_baseline

    path = tmp_path / "sweep.json"
    path.write_text(body)
    with pytest.raises(SweepError, match="not a sweep.json"):
        read_baseline(path)
