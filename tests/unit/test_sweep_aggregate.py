"""zenav sweep's figures of a run and statistics of a cell, on hand-made summaries."""

import numpy as np
from zenav.processes.tools.sweep.aggregate import cells, figures_of


def summary(dev: float, iou: float, reached: bool = True, collisions: int = 0) -> dict:
    return {"outcome": "arrived", "interrupted": False, "reached_goal": reached, "collisions": collisions,
            "path": {"reference_dev_max_m": dev}, "map": {"lidar_plane": {"iou_seen": iou}},
            "localization": {"max_pos_err_m": 0.1}}


def test_a_run_succeeds_only_at_its_goal_without_collision():
    assert figures_of(summary(0.1, 0.9))["success"]
    assert not figures_of(summary(0.1, 0.9, reached=False))["success"]
    f = figures_of(summary(0.1, 0.9, collisions=2))
    assert not f["success"] and f["collisions"] == 2
    assert f["path_reference_dev_max_m"] == 0.1 and f["map_iou"] == 0.9 and f["completion_time_s"] is None


def test_a_cell_has_mean_median_p95_and_the_worst_with_its_run():
    devs, ious = [0.1, 0.4, 0.2, 0.3], [0.9, 0.7, 0.95, 0.8]
    records = [{"run_id": f"r{i}", "cell": "c", "figures": figures_of(summary(d, u, reached=i != 3))}
               for i, (d, u) in enumerate(zip(devs, ious))]
    records.append({"run_id": "crashed", "cell": "c", "figures": None})
    c = cells(records)["c"]
    assert c["runs"] == 5 and c["finished"] == 4 and c["failed_runs"] == ["crashed"]
    assert c["success_rate"] == 3 / 5
    dev = c["figures"]["path_reference_dev_max_m"]
    assert dev["mean"] == np.mean(devs) and dev["median"] == np.median(devs)
    assert dev["p95"] == np.percentile(devs, 95)
    assert (dev["worst"], dev["worst_run"]) == (0.4, "r1")  # lower is better: the largest
    iou = c["figures"]["map_iou"]
    assert (iou["worst"], iou["worst_run"]) == (0.7, "r1")  # higher is better: the smallest
    assert iou["p95"] == np.percentile(ious, 5)  # and its p95 is on that side too
    assert c["figures"]["completion_time_s"]["n"] == 0
