"""The figures a run reports, computed from arrays; and the TUM trajectory files a run leaves.

Estimation: per estimator, position error |p_est - p_gt| and heading error |wrap(yaw_est - yaw_gt)|
at every tick: mean, RMS, max.

Path, per goal leg (a leg: from the first plan made to a goal until the first plan to the next),
two deviations of ground truth, each the distance to the nearest point of a plan polyline:
- reference: from the FIRST plan made to the leg's goal, fixed for the whole leg (the study's
  definition); replans do not move it, so a robot that drifts stays off it;
- tracking: from the plan in force at each sample, which the planner replaces once the robot is
  `replan_off_plan_m` off it, so it stays small however far the robot drifts.
Mean, max (and p95 of the reference) over every sample of the leg; the within-0.1/0.2/0.5 m shares
of the reference only over samples while the robot moves (|v| > MOVING_SPEED_MPS), so the time it
stands still does not count as on the plan. Replans: plans to a goal after its first, with the
planner's reason for each. Besides: travelled length, smoothness (mean |delta heading| per sample).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from zenav.common.geometry import point_to_polyline_distance, quat_from_yaw, wrap_angle, yaws_from_quats

# [m/s] ground-truth speed above which a sample counts as moving: the planner's own threshold for a
# robot standing still (processes/planner/core.py _committed); below it the robot stands or turns
# on the spot
MOVING_SPEED_MPS = 0.05
WITHIN_M = (0.1, 0.2, 0.5)  # [m] the study's within-X bands
# [m] two plans ending closer than this are to the same goal: a plan ends within OMPL's goal
# threshold (0.05, processes/planner/ompl_query.py GOAL_THRESHOLD) of its goal, so two plans to one
# goal end within 0.1 m of each other; goals of a route lie metres apart
SAME_GOAL_M = 0.1
OFF_PLAN_REASON = "off the plan"  # the planner's reason for a replan when the robot left its plan
UNKNOWN_REASON = "unknown"  # a plan whose query the planner's stats do not hold (an instance killed)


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


def plan_legs(plans: list[tuple[int, np.ndarray]]) -> list[list[int]]:
    """The indices into plans of each goal leg, in order: a plan starts a new leg when it ends more
    than SAME_GOAL_M from where the leg's first plan ends (a replan to the same goal does not)."""
    legs: list[list[int]] = []
    end = None
    for i, (_, plan) in enumerate(plans):
        if end is None or np.linalg.norm(plan[-1, :2] - end) > SAME_GOAL_M:
            legs.append([])
            end = plan[-1, :2]
        legs[-1].append(i)
    return legs


def deviation_figures(ref: np.ndarray, track: np.ndarray, moving: np.ndarray) -> dict:
    """The deviation figures of a set of samples: ref, track (N,) [m] from the reference plan and
    the plan in force; moving (N,) bool, the samples the within shares count."""
    has, moved = len(ref) > 0, ref[moving]
    out: dict[str, float | int | None] = {
        "reference_dev_mean_m": float(ref.mean()) if has else None,
        "reference_dev_p95_m": float(np.percentile(ref, 95)) if has else None,
        "reference_dev_max_m": float(ref.max()) if has else None,
        "tracking_dev_mean_m": float(track.mean()) if has else None,
        "tracking_dev_max_m": float(track.max()) if has else None,
    }
    for x in WITHIN_M:
        out[f"reference_within_{str(x).replace('.', '_')}_pct"] = \
            float(100 * (moved <= x).mean()) if len(moved) else None
    out.update(samples=len(ref), moving_samples=len(moved))
    return out


def _replans(ticks: list[int], plan_reasons: dict[int, str]) -> dict:
    """Replan counts of plans made at `ticks` (a leg's plans after its first), by the planner's reason."""
    reasons: dict[str, int] = {}
    for t in ticks:
        r = plan_reasons.get(int(t), UNKNOWN_REASON)
        reasons[r] = reasons.get(r, 0) + 1
    return {"replans": len(ticks), "replans_off_plan": reasons.get(OFF_PLAN_REASON, 0),
            "replan_reasons": reasons}


def _length(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def path_metrics(gt: np.ndarray, gt_ticks: np.ndarray, plans: list[tuple[int, np.ndarray]],
                 completion_time_s: float | None, plan_reasons: dict[int, str] | None = None) -> dict:
    """The summary's `path` block: the figures of every leg together, and `legs`, one per goal.

    gt: (N, >= 4) ground truth x [m], y [m], yaw [rad], forward speed v [m/s] over the drive, at
    gt_ticks (N,); plans: (first tick, (M, >= 2) path) pairs in order, each only when it differs
    from the previous one; plan_reasons: {tick: the planner's reason} of the plans it made.
    """
    plan_reasons = plan_reasons or {}
    xy, moving = gt[:, :2], np.abs(gt[:, 3]) > MOVING_SPEED_MPS
    track = path_deviation(xy, gt_ticks, plans)
    ref = np.full(len(xy), np.nan)
    legs = []
    groups = plan_legs(plans)
    for n, idx in enumerate(groups):
        t0, first = plans[idx[0]]
        t1 = plans[groups[n + 1][0]][0] if n + 1 < len(groups) else np.iinfo(np.int64).max
        sel = (gt_ticks >= t0) & (gt_ticks < t1)
        if sel.any():
            ref[sel] = point_to_polyline_distance(xy[sel], first[:, :2])
        legs.append({"goal_xy": [float(v) for v in first[-1, :2]], "first_plan_tick": int(t0),
                     "planned_length_m": _length(first[:, :2]),
                     **deviation_figures(ref[sel], track[sel], moving[sel]),
                     **_replans([plans[i][0] for i in idx[1:]], plan_reasons)})
    inside = np.isfinite(ref)
    dyaw = np.abs(wrap_angle(np.diff(gt[:, 2])))
    whole = _replans([plans[i][0] for idx in groups for i in idx[1:]], plan_reasons)
    return {
        **deviation_figures(ref[inside], track[inside], moving[inside]),
        **whole,
        "length_m": _length(xy),
        "planned_length_m": sum(leg["planned_length_m"] for leg in legs),  # the route as first planned
        "smoothness_rad": float(dyaw.mean()) if len(dyaw) else 0.0,
        "completion_time_s": completion_time_s,
        "legs": legs,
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
