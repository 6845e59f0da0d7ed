"""A run's summary: read its recordings back once, compute the figures (summary.json's dict), write TUM files.

The run is read through zenav.common.evaluation.series (every process instance, restarted ones
included; the maps streamed one at a time); everything after that is arrays into the figure functions of metrics, nees, mapquality
and navigation. The series of per-tick errors also go to the run's Rerun recording.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from zenav.common.evaluation import series
from zenav.common.evaluation.mapquality import map_figures
from zenav.common.evaluation.metrics import estimation_errors, path_metrics, write_tum
from zenav.common.evaluation.navigation import navigation_figures
from zenav.common.evaluation.nees import nees_series, nees_summary
from zenav.common.geometry import compose, wrap_angle
from zenav.common.goals import goals_visited
from zenav.common.protocol.clock import CLOCK_HZ, ns_to_tick
from zenav.common.protocol.topics import (DEFAULT_NAMESPACE, ESTIMATE_MODES, PIPELINE_LAG, drive_estimate,
                                          map_corrected)
from zenav.common.recording.versions import library_versions

ENDING_EVENTS = ("arrived", "collision", "timeout")


def summarize(out: Path, scenario, drive_with: str, outcome: str, wall_time_s: float, rerun,
              namespace: str = DEFAULT_NAMESPACE) -> dict:
    """Score the run recorded in `out`: the summary (returned, for the supervisor to complete and
    write as out/summary.json), and out/trajectories/*.tum written.

    rerun: the run's RerunSink (or NullRerun) for the error series.
    """
    rec = series.read_for_summary(out, namespace)
    gt_ticks_all, gt_all = series.states(rec, "sim", "ground_truth/odom")
    events = series.events(rec)
    end_tick = _end_tick(events, gt_ticks_all)
    within = gt_ticks_all <= end_tick
    gt_ticks, gt = gt_ticks_all[within], gt_all[within]
    if len(gt_ticks):
        write_tum(out / "trajectories" / "ground_truth.tum", gt_ticks / CLOCK_HZ, gt[:, :3])
    estimation, localization = _estimation(rec, out, gt_ticks, gt, drive_with, rerun)
    plans = series.plans(rec)
    arrived = next((e for e in events if e["kind"] == "arrived"), None)
    completion = end_tick / CLOCK_HZ if arrived and ns_to_tick(arrived["t_ns"]) == end_tick else None
    summary = {
        "outcome": outcome,
        "interrupted": outcome in ("interrupted", "error") or "crashed" in outcome,
        "scenario": scenario.name,
        "seed": scenario.seed,
        "drive_with": drive_with,
        **_arrival(scenario, events, gt_ticks, gt, end_tick, wall_time_s),
        "estimation": estimation,
        "localization": localization,
    }
    stats = _process_stats(out)
    if localization is not None:
        localization.update(scan_shares(stats))
    summary["path"] = path_metrics(gt, gt_ticks, plans, completion, plan_reasons(stats))
    summary["events"] = events
    summary["process_stats"] = stats
    summary["navigation"] = navigation_figures(scenario, gt[:, :3], stats.get("planner", {}))
    # the map is scored against the whole ground truth, also what the sim stepped after the end
    summary["map"] = map_figures(scenario, series.maps(out, namespace), gt_ticks_all, gt_all[:, :2])
    summary["versions"] = library_versions()
    return summary


def _end_tick(events: list[dict], gt_ticks: np.ndarray) -> int:
    """The tick of the run's first ending event (the last ground-truth tick when none).

    What the sim stepped after it, until the stop reached it, depends on wall-clock timing, so the
    figures (and trajectories) stop at that tick.
    """
    ending = [ns_to_tick(e["t_ns"]) for e in events if e["kind"] in ENDING_EVENTS]
    return min(ending) if ending else (int(gt_ticks[-1]) if len(gt_ticks) else 0)


def _arrival(scenario, events: list[dict], gt_ticks: np.ndarray, gt: np.ndarray, end_tick: int,
             wall_time_s: float) -> dict:
    """Whether and how the drive ended: goal reached, goals visited, collisions, time."""
    collisions = [e for e in events if e["kind"] == "collision"]
    arrived = next((e for e in events if e["kind"] == "arrived"), None)
    goal = scenario.goal_poses[-1]
    reached = False
    if arrived is not None and len(gt_ticks):
        i = min(int(np.searchsorted(gt_ticks, end_tick)), len(gt) - 1)
        reached = bool(np.hypot(gt[i, 0] - goal[0], gt[i, 1] - goal[1]) <= scenario.goal_reached_m)
    sim_time = float(gt_ticks[-1] / CLOCK_HZ) if len(gt_ticks) else 0.0
    end = [float(gt[-1, 0]), float(gt[-1, 1])] if len(gt) else None  # ground truth at the end tick
    return {
        "reached_goal": reached,
        "end_xy_m": end,
        "end_to_goal_m": None if end is None else float(np.hypot(end[0] - goal[0], end[1] - goal[1])),
        "goals_visited": goals_visited(scenario.goal_poses, gt[gt_ticks <= end_tick, :2], scenario.goal_reached_m),
        "collisions": len(collisions),
        "collided_with": sorted({e.get("body", "?") for e in collisions}),
        "sim_time_s": sim_time,
        "wall_time_s": wall_time_s,
        "realtime_factor": sim_time / wall_time_s if wall_time_s > 0 else 0.0,
    }


def _estimation(rec, out: Path, gt_ticks: np.ndarray, gt: np.ndarray, drive_with: str,
                rerun) -> tuple[dict, dict | None]:
    """(estimation figures per estimator mode, the drive pose's errors) over the ground-truth ticks;
    writes each mode's TUM file and logs the position, heading and NEES series."""
    by_tick = {int(k): i for i, k in enumerate(gt_ticks)}
    estimation, localization, matched = {}, None, {}
    for mode in ESTIMATE_MODES:
        est = series.estimates(rec, mode)
        if not len(est.ticks):
            continue
        est = est.select(np.array([int(k) in by_tick for k in est.ticks]))
        write_tum(out / "trajectories" / f"{mode}.tum", est.ticks / CLOCK_HZ, est.states[:, :3])
        ref = gt[[by_tick[int(k)] for k in est.ticks]]
        if not len(est.ticks):
            continue
        matched[mode] = est, ref
        estimation[mode] = estimation_errors(ref[:, :3], est.states[:, :3])
        rerun.series(f"metrics/position_error/{mode}", est.ticks,
                     np.linalg.norm(est.states[:, :2] - ref[:, :2], axis=1))
        if mode == drive_estimate(drive_with):
            # the pose the planner and controller drove by: blind, the estimate itself
            corrected = map_corrected(drive_with)
            errors = (drive_pose_errors(est.ticks, est.states, ref, *series.corrections(rec)) if corrected
                      else estimation[mode])
            localization = {"drive_with": drive_with, "map_corrected": corrected, **errors}
            drive = drive_poses(est.ticks, est.states, *series.corrections(rec)) if corrected else est.states
            _log_drive_errors(rerun, est.ticks, drive, ref)
    for mode, (est, ref) in matched.items():
        pose, gt_pose = est.states[:, :3], ref[:, :3]
        rerun.series(f"metrics/heading_error/{mode}", est.ticks, np.abs(wrap_angle(pose[:, 2] - gt_pose[:, 2])))
        if mode == "ekf":
            estimation["ekf"].update(nees_summary(gt_pose, pose, est.covs))
            rerun.series("metrics/nees/ekf", est.ticks, nees_series(gt_pose, pose, est.covs))
    return estimation, localization


def _log_drive_errors(rerun, ticks: np.ndarray, drive: np.ndarray, ref: np.ndarray) -> None:
    """The drive pose's position and heading errors, beside the estimators' in the same plots."""
    if len(ticks):
        rerun.series("metrics/position_error/drive", ticks, np.linalg.norm(drive[:, :2] - ref[:, :2], axis=1))
        rerun.series("metrics/heading_error/drive", ticks, np.abs(wrap_angle(drive[:, 2] - ref[:, 2])))


def drive_pose_errors(ticks: np.ndarray, est: np.ndarray, gt: np.ndarray, c_ticks: np.ndarray,
                      corr: np.ndarray) -> dict | None:
    """Errors of the pose the planner and controller drove by.

    That pose is the drive estimate of each tick (ticks (N,), est (N, >= 3)) moved by the newest
    map <- odom correction (c_ticks (M,), corr (M, 3)) stamped at least PIPELINE_LAG ticks before
    (what they held); gt (N, >= 3) at the same ticks. None when there are no ticks.
    """
    if not len(ticks):
        return None
    return estimation_errors(gt[:, :3], drive_poses(ticks, est, c_ticks, corr))


def drive_poses(ticks: np.ndarray, est: np.ndarray, c_ticks: np.ndarray, corr: np.ndarray) -> np.ndarray:
    """(N, 3) the pose the planner and controller drove by at each tick (see drive_pose_errors)."""
    held = np.searchsorted(c_ticks, ticks - PIPELINE_LAG, side="right") - 1
    identity = (0.0, 0.0, 0.0)
    return np.array([compose(tuple(corr[i]) if i >= 0 else identity, tuple(e[:3])) for i, e in zip(held, est)])


def scan_shares(stats: dict) -> dict:
    """The mapper's scan matching over the run: scans seen, and the shares matched (a correction
    taken), rejected (a match not confident), unmatched (too little map near the returns) and
    inserted into the map (a trusted pose), summed over its instances; {} without its stats."""
    counts: dict[str, int] = {}
    for name, s in stats.items():
        if name == "mapper" or name.startswith("mapper."):
            for k, v in s.get("scan_matching", {}).items():
                if k in ("scans", "matched", "rejected", "unmatched", "inserted"):
                    counts[k] = counts.get(k, 0) + int(v)
    n = counts.get("scans", 0)
    if not n:
        return {}
    return {"scans": n, **{f"scans_{k}_share": counts.get(k, 0) / n
                           for k in ("matched", "rejected", "unmatched", "inserted")}}


def plan_reasons(stats: dict) -> dict[int, str]:
    """{tick: reason} of every plan the planner made, from the queries in the stats of each of its
    instances (planner, planner.1, ...; one killed before writing its stats leaves none)."""
    out = {}
    for name, s in stats.items():
        if name == "planner" or name.startswith("planner."):
            out.update({int(q["tick"]): q["reason"] for q in s.get("queries", []) if q["status"] == "replanned"})
    return out


def _process_stats(out: Path) -> dict:
    """{process: its <process>.stats.json}, those the run folder holds."""
    return {f.name.removesuffix(".stats.json"): json.loads(f.read_text())
            for f in sorted(out.glob("*.stats.json"))}
