"""A run's start and end, apart from the bus: which processes start here, the run folder, the goal
sequence, the outcome and its summary.

The run folder holds scenario.json (the resolved scenario), every process's .mcap, .rrd and .log,
summary.json and trajectories/*.tum. Until a run ends cleanly its summary says it was interrupted.
With a prior map (--map) every process gets its absolute path (mapper.prior_map), and the summary
its path and sha256.
"""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path

import numpy as np

from zenav.common.errors import ZenavError
from zenav.common.grid import GridSpec
from zenav.common.mapfile import digest, load_map, resample
from zenav.common.protocol import messages
from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import PROCESSES, TOPICS
from zenav.common.scenario.config import to_dict, with_overrides

# what an earlier run leaves in a run folder, and would be read back into this run's summary
PREVIOUS_RUN = ("*.mcap", "*.rrd", "*.partial", "*.stats.json", "*.log", "summary.json",
                "trajectories/*.tum")


def split_processes(names: str) -> tuple[list[str], list[str]]:
    """--processes a,b: (the processes started here, those that join from elsewhere)."""
    local = [n.strip() for n in names.split(",") if n.strip()]
    unknown = sorted(set(local) - set(PROCESSES))
    if unknown:
        raise ZenavError(f"--processes: unknown {', '.join(unknown)}; expected some of "
                         f"{', '.join(PROCESSES)}")
    return local, [n for n in PROCESSES if n not in local]


def run_id(scenario, drive_with: str, now: datetime) -> str:
    """<start time `now`>-<scenario>-s<seed>-<estimate driven by>: the default run folder's name."""
    return f"{now.strftime('%Y%m%d-%H%M%S')}-{scenario.name}-s{scenario.seed}-{drive_with}"


def prepare_folder(out: Path, scenario) -> None:
    """The run folder, emptied of an earlier run's outputs, with the resolved scenario in it."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "trajectories").mkdir(exist_ok=True)
    for pattern in PREVIOUS_RUN:
        for path in out.glob(pattern):
            path.unlink()
    (out / "scenario.json").write_text(json.dumps(to_dict(scenario), indent=2))


def prior_map(args, scenario):
    """(scenario, {"path", "sha256"} or None): --map FILE (or mapper.prior_map) made an absolute
    path in the scenario and in args.set, so every process started loads the same file. ConfigError
    when the map is missing, malformed or holds nothing of the scenario's world."""
    path = args.map if args.map is not None else scenario.mapper.prior_map
    if not path:
        return scenario, None
    path = Path(path).resolve()
    m = load_map(path)
    resample(m, GridSpec.covering(scenario.world.size_m, scenario.mapper.resolution_m))
    args.set = [*args.set, f"mapper.prior_map={json.dumps(str(path))}"]
    scenario = with_overrides(scenario, {"mapper.prior_map": str(path)}, "--map")
    return scenario, {"path": str(path), "sha256": digest(m)}


def mark_running(out: Path, scenario) -> None:
    """A summary that says the run was interrupted, until the run ends: a SIGKILL leaves it behind."""
    (out / "summary.json").write_text(json.dumps({"outcome": "running", "interrupted": True,
                                                  "reached_goal": False, "scenario": scenario.name}))


def connect_endpoint(listen: str) -> str:
    """The endpoint the local processes connect to, for the one the supervisor listens on."""
    return listen.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


def goal_payload(scenario, index: int) -> bytes:
    """goal_pose for the scenario's goal `index`: the first starts the run, the planner and
    controller follow the others in order by themselves."""
    return encode(messages.pose_stamped(0, *scenario.goal_poses[index]), TOPICS["goal_pose"].msgtype)


def goal_markers(scenario) -> list[list[float]]:
    """[m] the goals as points a little above the floor, for the viewer."""
    return [[g[0], g[1], 0.05] for g in scenario.goal_poses]


def exit_code(summary: dict) -> int:
    """0 only when the goal was reached without collision."""
    return 0 if summary["reached_goal"] and summary["collisions"] == 0 else 1


def from_monitor(summary: dict, monitor, scenario, wall: float) -> dict:
    """--no-record: no MCAPs to read back, so time, events and arrival come from what the supervisor
    heard (`summary` updated in place and returned)."""
    with monitor.lock:
        events, gt = list(monitor.events), monitor.gt
    sim_time = gt[0] / 1e9 if gt else 0.0
    gx, gy, _ = scenario.goal_poses[-1]  # `arrived` is for the last goal
    collisions = [e for e in events if e["kind"] == "collision"]
    arrived = any(e["kind"] == "arrived" for e in events)
    summary.update(recorded=False, sim_time_s=sim_time, realtime_factor=sim_time / wall if wall > 0 else 0.0,
                   events=events, collisions=len(collisions),
                   collided_with=sorted({e.get("body", "?") for e in collisions}),
                   reached_goal=bool(arrived and gt is not None and
                                     np.hypot(gt[1][0] - gx, gt[1][1] - gy) <= scenario.goal_reached_m))
    return summary


def summary_lines(summary: dict, out: Path) -> list[str]:
    """The run's figures as the supervisor prints them: outcome, estimation errors per estimator,
    path quality."""
    lines = [f"run folder: {out}",
             (f"outcome: {summary['outcome']}   reached goal: {summary['reached_goal']}   "
              f"collisions: {summary['collisions']}   sim {summary['sim_time_s']:.1f} s in "
              f"{summary['wall_time_s']:.1f} s wall ({summary['realtime_factor']:.1f}x)")]
    end = summary.get("end_xy_m")
    if end is not None:
        lines.append(f"ended at x {end[0]:.3f} m, y {end[1]:.3f} m (ground truth), "
                     f"{summary['end_to_goal_m']:.3f} m from the goal")
    prior = summary.get("prior_map")
    if prior:
        lines.append(f"prior map: {prior['path']} ({prior['sha256'][:19]}), mapping off")
    if "path" in summary:  # not when the recordings could not be read back
        lines += _estimation_lines(summary)
        lines += _path_lines(summary["path"])
    return lines


def _estimation_lines(summary: dict) -> list[str]:
    lines = [f"{'estimator':>16} {'mean pos':>9} {'rms pos':>9} {'max pos':>9} {'mean hdg':>9} {'rms hdg':>9}"]
    for mode, e in summary["estimation"].items():
        lines.append(f"{mode:>16} {e['mean_pos_err_m']:9.4f} {e['rms_pos_err_m']:9.4f} {e['max_pos_err_m']:9.4f} "
                     f"{e['mean_heading_err_rad']:9.4f} {e['rms_heading_err_rad']:9.4f}")
    loc = summary.get("localization")
    if loc:  # what the planner and controller drove by: the estimate moved by map_odom, or itself (blind)
        label = "in map (drive)" if loc["map_corrected"] else "blind (drive)"
        lines.append(f"{label:>16} {loc['mean_pos_err_m']:9.4f} {loc['rms_pos_err_m']:9.4f} "
                     f"{loc['max_pos_err_m']:9.4f} {loc['mean_heading_err_rad']:9.4f} {loc['rms_heading_err_rad']:9.4f}")
    return lines


def _path_lines(path: dict) -> list[str]:
    """Ground truth against the first plan to each goal (reference) and against the plan in force
    (tracking, which replans keep small), the replans, length and time."""
    def f(v, fmt=".3f"):
        return "n/a" if v is None else format(v, fmt)

    return [(f"path vs first plan: mean {f(path['reference_dev_mean_m'])} m, p95 {f(path['reference_dev_p95_m'])} m, "
             f"max {f(path['reference_dev_max_m'])} m, within 0.1/0.2/0.5 m while moving "
             f"{f(path['reference_within_0_1_pct'], '.0f')}/{f(path['reference_within_0_2_pct'], '.0f')}/"
             f"{f(path['reference_within_0_5_pct'], '.0f')} % ({len(path['legs'])} legs)"),
            (f"path vs plan in force: mean {f(path['tracking_dev_mean_m'])} m, max {f(path['tracking_dev_max_m'])} m; "
             f"replans {path['replans']} ({path['replans_off_plan']} off the plan); "
             f"length {f(path['length_m'], '.2f')} m (planned {f(path['planned_length_m'], '.2f')} m), "
             f"completion {f(path['completion_time_s'], '.2f')} s")]
