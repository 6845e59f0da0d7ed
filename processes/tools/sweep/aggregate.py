"""A run's figures from its summary.json, and per cell of the grid the statistics over its runs.

FIGURES is the one table from a figure's name to its place in summary.json
(common/evaluation/summary.py) and which way is better; the report and the gate read only it.
"""

from __future__ import annotations

import numpy as np

# name: (path in summary.json, "lower" or "higher" is better, what it is)
FIGURES = {
    "path_reference_dev_max_m": (("path", "reference_dev_max_m"), "lower",
                                 "max deviation of ground truth from the first plan to each goal [m]"),
    "path_reference_dev_mean_m": (("path", "reference_dev_mean_m"), "lower",
                                  "mean deviation of ground truth from the first plan to each goal [m]"),
    "path_tracking_dev_max_m": (("path", "tracking_dev_max_m"), "lower",
                                "max deviation of ground truth from the plan in force [m]"),
    "localization_max_pos_err_m": (("localization", "max_pos_err_m"), "lower",
                                   "max position error of the pose driven by [m]"),
    "localization_rms_pos_err_m": (("localization", "rms_pos_err_m"), "lower",
                                   "RMS position error of the pose driven by [m]"),
    "ekf_rms_pos_err_m": (("estimation", "ekf", "rms_pos_err_m"), "lower", "RMS position error of the EKF [m]"),
    "ekf_nees_mean": (("estimation", "ekf", "nees_mean"), "lower", "mean NEES of the EKF (x, y, yaw)"),
    "scans_matched_share": (("localization", "scans_matched_share"), "higher",
                            "share of scans whose match corrected the pose"),
    "scans_rejected_share": (("localization", "scans_rejected_share"), "lower",
                             "share of scans whose match was not confident (rejected)"),
    "scans_inserted_share": (("localization", "scans_inserted_share"), "higher",
                             "share of scans inserted into the map (at a trusted pose)"),
    "map_iou": (("map", "lidar_plane", "iou_seen"), "higher",
                "IoU of the mapped occupied cells with the truth, over the cells seen"),
    "map_boundary_coverage": (("map", "lidar_plane", "seen_share"), "higher",
                              "share of the ground truth's obstacle boundary cells mapped occupied"),
    "min_clearance_m": (("navigation", "min_clearance_m"), "higher", "least clearance to any solid [m]"),
    "replans": (("path", "replans"), "lower", "replans"),
    "completion_time_s": (("path", "completion_time_s"), "lower", "time to the last goal [s]"),
    "path_length_m": (("path", "length_m"), "lower", "length of the path driven [m]"),
}
# the figures the gate watches by default, beside the cell's success rate and collisions
GATED = ("path_reference_dev_max_m", "localization_max_pos_err_m", "map_iou")


def _get(summary: dict, path: tuple[str, ...]):
    for key in path:
        if not isinstance(summary, dict):
            return None
        summary = summary.get(key)
    return summary if isinstance(summary, (int, float)) and not isinstance(summary, bool) else None


def figures_of(summary: dict) -> dict:
    """The run's FIGURES (None where the summary has none), whether it succeeded (reached the goal,
    no collision: `zenav run`'s exit 0), its collisions and how it ended."""
    out = {name: _get(summary, path) for name, (path, _, _) in FIGURES.items()}
    out.update(success=bool(summary.get("reached_goal")) and not summary.get("collisions"),
               collisions=int(summary.get("collisions") or 0), outcome=summary.get("outcome"))
    return out


def worst(values: list[tuple[str, float]], better: str) -> tuple[str, float]:
    """(run id, value) of the worst: the largest where lower is better, the smallest otherwise."""
    pick = max if better == "lower" else min
    return pick(values, key=lambda iv: iv[1])


def figure_stats(values: list[tuple[str, float]], better: str) -> dict:
    """mean, median, p95 and the worst (with its run id) over (run id, value) pairs. p95 is taken
    on the bad side: the 95th percentile where lower is better, the 5th where higher is."""
    if not values:
        return {"n": 0, "mean": None, "median": None, "p95": None, "worst": None, "worst_run": None}
    v = np.array([x for _, x in values], dtype=float)
    run, bad = worst(values, better)
    return {"n": len(v), "mean": float(v.mean()), "median": float(np.median(v)),
            "p95": float(np.percentile(v, 95 if better == "lower" else 5)), "worst": float(bad), "worst_run": run}


def cells(records: list[dict]) -> dict:
    """{cell: {runs, finished, success_rate, collisions, failed_runs, figures: {name: stats}}}.
    A run without figures (it crashed, or never wrote a complete summary) counts as not a success."""
    out: dict[str, dict] = {}
    for cell in dict.fromkeys(r["cell"] for r in records):
        rs = [r for r in records if r["cell"] == cell]
        done = [r for r in rs if r.get("figures")]
        out[cell] = {
            "runs": len(rs),
            "finished": len(done),
            "success_rate": sum(r["figures"]["success"] for r in done) / len(rs),
            "collisions": sum(r["figures"]["collisions"] for r in done),
            "failed_runs": [r["run_id"] for r in rs if not r.get("figures")],
            "figures": {name: figure_stats([(r["run_id"], r["figures"][name]) for r in done
                                            if r["figures"].get(name) is not None], better)
                        for name, (_, better, _) in FIGURES.items()},
        }
    return out
