"""The figures a run reports, computed from arrays; and the TUM trajectory files a run leaves.

Estimation: per estimator, position error |p_est - p_gt| and heading error |wrap(yaw_est - yaw_gt)|
at every tick: mean, RMS, max. Path: ground truth against the plan in effect at each sample
(distance to the nearest point of the plan polyline): mean and max deviation, travelled length,
smoothness (mean |delta heading| per sample), share of samples within 0.1/0.2/0.5 m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from zenav.common.geometry import point_to_polyline_distance, quat_from_yaw, wrap_angle, yaws_from_quats


def estimation_errors(gt: np.ndarray, est: np.ndarray) -> dict[str, float]:
    """gt, est: (N, 3) of (x, y, yaw) at the same ticks."""
    pos = np.linalg.norm(est[:, :2] - gt[:, :2], axis=1)
    head = np.abs(wrap_angle(est[:, 2] - gt[:, 2]))
    return {
        "mean_pos_err_m": float(pos.mean()),
        "rms_pos_err_m": float(np.sqrt((pos**2).mean())),
        "max_pos_err_m": float(pos.max()),
        "mean_heading_err_rad": float(head.mean()),
        "rms_heading_err_rad": float(np.sqrt((head**2).mean())),
    }


def path_deviation(gt_xy: np.ndarray, gt_ticks: np.ndarray, plans: list[tuple[int, np.ndarray]]) -> np.ndarray:
    """Distance [m] of each ground-truth sample to the plan in effect at its tick (NaN before any)."""
    dev = np.full(len(gt_xy), np.nan)
    starts = [t for t, _ in plans]
    for i, (t0, plan) in enumerate(plans):
        t1 = starts[i + 1] if i + 1 < len(plans) else np.iinfo(np.int64).max
        sel = (gt_ticks >= t0) & (gt_ticks < t1)
        if sel.any() and len(plan):
            dev[sel] = point_to_polyline_distance(gt_xy[sel], plan[:, :2])
    return dev


def path_metrics(gt: np.ndarray, gt_ticks: np.ndarray, plans: list[tuple[int, np.ndarray]],
                 completion_time_s: float | None) -> dict[str, float | None]:
    """gt: (N, 3) ground truth (x, y, yaw) over the drive; plans: (first tick, (M, 3) path) pairs
    in order, each only when it differs from the previous one."""
    dev = path_deviation(gt[:, :2], gt_ticks, plans)
    dev = dev[np.isfinite(dev)]
    steps = np.linalg.norm(np.diff(gt[:, :2], axis=0), axis=1)
    dyaw = np.abs(wrap_angle(np.diff(gt[:, 2])))
    # the route as first planned: the first plan to each goal in turn (a replan to the same goal
    # is not a new leg), summed
    planned, last_end = 0.0, None
    for _, plan in plans:
        end = tuple(np.round(plan[-1, :2], 3))
        if end != last_end:
            planned += float(np.linalg.norm(np.diff(plan[:, :2], axis=0), axis=1).sum())
            last_end = end
    has = len(dev) > 0
    return {
        "mean_dev_m": float(dev.mean()) if has else None,
        "max_dev_m": float(dev.max()) if has else None,
        "length_m": float(steps.sum()),
        "planned_length_m": planned,
        "smoothness_rad": float(dyaw.mean()) if len(dyaw) else 0.0,
        "within_0_1_pct": float(100 * (dev <= 0.1).mean()) if has else None,
        "within_0_2_pct": float(100 * (dev <= 0.2).mean()) if has else None,
        "within_0_5_pct": float(100 * (dev <= 0.5).mean()) if has else None,
        "completion_time_s": completion_time_s,
    }


def write_tum(path: Path, t_s: np.ndarray, poses: np.ndarray) -> None:
    """TUM trajectory: `t x y z qx qy qz qw` per line, (x, y, yaw) poses on the floor plane."""
    with open(path, "w") as f:
        for t, (x, y, yaw) in zip(t_s, poses):
            qx, qy, qz, qw = quat_from_yaw(float(yaw))
            f.write(f"{t:.6f} {x:.6f} {y:.6f} 0.000000 {qx:.9f} {qy:.9f} {qz:.9f} {qw:.9f}\n")


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t [s] (N,), (N, 3) x, y, yaw) of a TUM trajectory file (write_tum's)."""
    a = np.loadtxt(path, ndmin=2)
    return a[:, 0], np.column_stack((a[:, 1], a[:, 2], yaws_from_quats(a[:, 4:8])))
