"""A run's summary: read its MCAP files back, compute the figures, write summary.json and TUM files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from zenav.common.protocol import messages
from zenav.common.protocol.clock import CLOCK_HZ, ns_to_tick
from zenav.common.protocol.codec import decode
from zenav.common.goals import goals_visited
from zenav.common.evaluation.metrics import estimation_errors, path_metrics, write_tum
from zenav.common.recording.sinks import log_series, read_mcap
from zenav.common.protocol.topics import ESTIMATE_MODES


def instance_files(mcap: Path) -> list[Path]:
    """A process's MCAP and those of its restarted instances (`estimator.mcap`, `estimator.1.mcap`,
    ...), in the order they ran."""
    more = sorted(mcap.parent.glob(f"{mcap.stem}.*.mcap"), key=lambda p: int(p.suffixes[-2][1:]))
    return ([mcap] if mcap.exists() else []) + more


def read_states(mcap: Path, topic_name: str, namespace: str) -> tuple[np.ndarray, np.ndarray]:
    """(ticks, (N, 5) states) of an Odometry topic in one process's MCAP."""
    ticks, states = [], []
    for path in instance_files(mcap):
        for _, msgtype, log_ns, raw in read_mcap(path, [f"/{namespace}/{topic_name}"]):
            ticks.append(ns_to_tick(log_ns))
            states.append(messages.odometry_state(decode(raw, msgtype)))
    return np.array(ticks, dtype=np.int64), np.array(states).reshape(-1, 5)


def read_plans(mcap: Path, namespace: str) -> list[tuple[int, np.ndarray]]:
    """(first tick, path) for each distinct non-empty plan, in order."""
    plans: list[tuple[int, np.ndarray]] = []
    last = None
    for path in instance_files(mcap):
        for _, msgtype, log_ns, raw in read_mcap(path, [f"/{namespace}/plan"]):
            plan = messages.path_xyyaw(decode(raw, msgtype))
            if len(plan) and (last is None or plan.shape != last.shape or not np.array_equal(plan, last)):
                plans.append((ns_to_tick(log_ns), plan))
                last = plan
    return plans


def read_events(out: Path, namespace: str) -> list[dict]:
    events = []
    for mcap in sorted(out.glob("*.mcap")):
        for _, msgtype, _, raw in read_mcap(mcap, [f"/{namespace}/events"]):
            events.append(messages.event_fields(decode(raw, msgtype)))
    return sorted(events, key=lambda e: e["t_ns"])


def read_corrections(mcap: Path, namespace: str) -> tuple[np.ndarray, np.ndarray]:
    """(ticks, (N, 3) map <- odom transforms) of the mapper's map_odom."""
    ticks, values = [], []
    for path in instance_files(mcap):
        for _, msgtype, log_ns, raw in read_mcap(path, [f"/{namespace}/map_odom"]):
            ticks.append(ns_to_tick(log_ns))
            values.append(messages.transform_xyyaw(decode(raw, msgtype)))
    return np.array(ticks, dtype=np.int64), np.array(values, dtype=float).reshape(-1, 3)


def drive_pose_errors(out: Path, namespace: str, ticks: np.ndarray, est: np.ndarray, gt: np.ndarray) -> dict | None:
    """Errors of the pose the planner and controller drove by: the drive estimate of each tick
    (ticks, est (N, >= 3)) moved by the newest map_odom stamped at least PIPELINE_LAG ticks before
    (what they held); gt (N, >= 3) at the same ticks."""
    from zenav.common.geometry import compose
    from zenav.common.protocol.topics import PIPELINE_LAG

    if not len(ticks):
        return None
    c_ticks, corr = read_corrections(out / "mapper.mcap", namespace)
    held = np.searchsorted(c_ticks, ticks - PIPELINE_LAG, side="right") - 1
    identity = (0.0, 0.0, 0.0)
    pose = np.array([compose(tuple(corr[i]) if i >= 0 else identity, tuple(e[:3])) for i, e in zip(held, est)])
    return estimation_errors(gt[:, :3], pose)


def summarize(out: Path, scenario, drive_with: str, outcome: str, wall_time_s: float, rerun,
              namespace: str = "carter") -> dict:
    gt_ticks, gt = read_states(out / "sim.mcap", "ground_truth/odom", namespace)
    events = read_events(out, namespace)
    collisions = [e for e in events if e["kind"] == "collision"]
    arrived = next((e for e in events if e["kind"] == "arrived"), None)
    goal = scenario.goal_poses[-1]
    # The run ends at its first ending event; what the sim stepped after it, until the stop reached
    # it, depends on wall-clock timing, so the figures (and trajectories) stop at that tick.
    ending = [ns_to_tick(e["t_ns"]) for e in events if e["kind"] in ("arrived", "collision", "timeout")]
    end_tick = min(ending) if ending else (int(gt_ticks[-1]) if len(gt_ticks) else 0)
    gt_ticks, gt = gt_ticks[gt_ticks <= end_tick], gt[gt_ticks <= end_tick]
    sim_time = float(gt_ticks[-1] / CLOCK_HZ) if len(gt_ticks) else 0.0
    reached = False
    if arrived is not None and len(gt_ticks):
        i = int(np.searchsorted(gt_ticks, end_tick))
        i = min(i, len(gt) - 1)
        reached = bool(np.hypot(gt[i, 0] - goal[0], gt[i, 1] - goal[1]) <= scenario.goal_reached_m)
    if len(gt_ticks):
        write_tum(out / "trajectories" / "ground_truth.tum", gt_ticks / CLOCK_HZ, gt[:, :3])
    estimation = {}
    localization = None
    by_tick = {int(k): i for i, k in enumerate(gt_ticks)}
    for mode in ESTIMATE_MODES:
        ticks, est = read_states(out / "estimator.mcap", f"estimate/{mode}", namespace)
        if not len(ticks):
            continue
        keep = np.array([int(k) in by_tick for k in ticks])
        ticks, est = ticks[keep], est[keep]
        write_tum(out / "trajectories" / f"{mode}.tum", ticks / CLOCK_HZ, est[:, :3])
        ref = gt[[by_tick[int(k)] for k in ticks]]
        if len(ticks):
            estimation[mode] = estimation_errors(ref[:, :3], est[:, :3])
            err = np.linalg.norm(est[:, :2] - ref[:, :2], axis=1)
            log_series(rerun, f"metrics/position_error/{mode}", ticks, err)
            if mode == drive_with:
                localization = {"drive_with": drive_with, **drive_pose_errors(out, namespace, ticks, est, ref)}
    from zenav.common.evaluation.nees import add_to_summary  # heading errors, the EKF's NEES (issue 4)
    add_to_summary(out, namespace, gt_ticks, gt, estimation, rerun)
    plans = read_plans(out / "planner.mcap", namespace)
    completion = end_tick / CLOCK_HZ if arrived and ns_to_tick(arrived["t_ns"]) == end_tick else None
    path = path_metrics(gt[:, :3], gt_ticks, plans, completion)
    summary = {
        "outcome": outcome,
        "interrupted": outcome in ("interrupted", "error") or "crashed" in outcome,
        "scenario": scenario.name,
        "seed": scenario.seed,
        "drive_with": drive_with,
        "reached_goal": reached,
        "goals_visited": goals_visited(scenario.goal_poses, gt[gt_ticks <= end_tick, :2], scenario.goal_reached_m),
        "collisions": len(collisions),
        "collided_with": sorted({e.get("body", "?") for e in collisions}),
        "sim_time_s": sim_time,
        "wall_time_s": wall_time_s,
        "realtime_factor": sim_time / wall_time_s if wall_time_s > 0 else 0.0,
        "replans": max(0, len(plans) - 1),
        "estimation": estimation,
        "localization": localization,
        "path": path,
        "events": events,
    }
    stats = {}
    for f in sorted(out.glob("*.stats.json")):
        stats[f.name.removesuffix(".stats.json")] = json.loads(f.read_text())
    summary["process_stats"] = stats
    from zenav.common.footprint import navigation_figures  # clearance, planning time, replans (issue 6)
    summary["navigation"] = navigation_figures(scenario, gt[:, :3], stats.get("planner", {}))
    from zenav.common.evaluation.mapquality import map_summary  # the map against ground truth, forks (issue 5)
    summary["map"] = map_summary(out, scenario, namespace)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
