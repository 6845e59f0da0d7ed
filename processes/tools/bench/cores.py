"""Per-operation costs of the pure cores, in CPU time of the calling thread (robust to a loaded
machine): EKF step, controller step, the mapper per scan (on `default`, and against map size and
beam count), inflation, the planner's solve, the codec, and the sim's tick without the bus. The
mapper's growth with map size and beam count (mapper_update_cost, map_publish_cost) times wall."""

from __future__ import annotations

import math
import time

import numpy as np
from zenav.common.protocol import messages
from zenav.common.protocol.clock import DT_S, tick_to_ns
from zenav.common.protocol.codec import decode, encode
from zenav.common.protocol.topics import TOPICS
from zenav.common.scenario.params import Lidar2D, MapperParams, RobotParams
from zenav.processes.tools.bench.stats import cpu_clock, dist, time_calls

MAPPER_METHOD = ("zenav.processes.tools.bench.cores.mapper_update_cost "
                 "(update with in-place map and costmap)")


def ekf_step_us(n: int = 2000) -> dict:
    """p50/p99 [us] of one estimator step (wheel odometry, gyro, last command) on `default`."""
    from zenav.common.scenario.load import load
    from zenav.processes.estimator.core import EstimatorCore

    sc = load("default")
    core = EstimatorCore(sc.ekf, sc.start_pose)
    rng = np.random.default_rng(0)
    odoms = rng.normal(0, 0.01, (n + 3, 5)) + [1.5, 1.5, 0.0, 0.5, 0.1]
    it = iter(range(n + 3))

    def step():
        i = next(it)
        core.step(odoms[i], 0.1, (0.5, 0.1))

    d = dist(1e6 * np.array(time_calls(step, n)))
    return {"p50": d["p50"], "p99": d["p99"]}


def controller_step_us(n: int = 2000) -> dict:
    """p50/p99 [us] of one controller step along a 400-pose sine plan."""
    from zenav.common.scenario.load import load
    from zenav.processes.controller.core import ControllerCore

    sc = load("default")
    core = ControllerCore(sc.controller, sc.robot)
    xs = np.linspace(1.5, 12.0, 400)
    plan = np.column_stack((xs, 1.5 + np.sin(xs / 2), np.zeros_like(xs)))
    goal = (12.0, 1.5 + math.sin(6.0), 0.0)
    poses = [(1.5 + 0.01 * i, 1.5 + math.sin((1.5 + 0.01 * i) / 2), 0.3) for i in range(n + 3)]
    it = iter(poses)
    d = dist(1e6 * np.array(time_calls(lambda: core.step(next(it), plan, goal), n)))
    return {"p50": d["p50"], "p99": d["p99"]}


def synthetic_scan(beams: int, fov_deg: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """(angles [rad], ranges [m]) of `beams` beams over fov_deg, 15 % of them without a return."""
    half = math.radians(fov_deg) / 2
    angles = np.linspace(-half, half, beams)
    ranges = rng.uniform(0.5, 10.0, beams)
    ranges[rng.random(beams) < 0.15] = np.inf  # no return
    return angles, ranges


def default_scans(n_scans: int = 10):
    """(world_from_lidar, angles, ranges) of real SimCore scans on `default` (driving a curve)."""
    from zenav.common.scenario.load import load
    from zenav.common.geometry import lidar_pose
    from zenav.processes.sim.core import SimCore

    sc = load("default")
    core = SimCore(sc, np.random.default_rng(sc.seed))
    out = []
    while len(out) < n_scans:
        frame = core.sense(with_scan=TOPICS["scan"].due(core.tick))
        if frame.scan is not None:
            out.append((lidar_pose(tuple(frame.ground_truth[:3]), sc.sensors.lidar2d.mount_xyz_m),
                        core.scan_angles, frame.scan))
        core.step(0.6, 0.15)
    return sc, out


def mapper_default_ms(n_scans: int = 10) -> dict:
    """The mapper's work per scan on `default` with real scans: core (update + occupancy + costmap)
    and the shell's messages (two OccupancyGrid built and encoded)."""
    from zenav.common.grid import GridSpec
    from zenav.processes.mapper.core import MapperCore

    sc, scans = default_scans(n_scans)
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    core = MapperCore(sc.mapper, grid, sc.robot.inscribed_radius_m)
    t_core, t_msg = [], []
    for pose, angles, ranges in scans:
        t0 = cpu_clock()
        core.update(pose, angles, ranges, sc.sensors.lidar2d.range_max_m)
        occ, cost = core.occupancy(), core.costmap()
        t1 = cpu_clock()
        for grid_values in (occ, cost):
            encode(messages.occupancy_grid(0, grid.resolution_m, grid.origin_xy, grid_values),
                   TOPICS["map"].msgtype)
        t_msg.append(cpu_clock() - t1)
        t_core.append(t1 - t0)
    return {"core_p50": 1e3 * float(np.median(t_core)), "core_max": 1e3 * float(np.max(t_core)),
            "messages_p50": 1e3 * float(np.median(t_msg)), "cells": float(grid.width * grid.height)}


def mapper_update_cost(map_size_m: float, beams: int = 271, scans: int = 60, seed: int = 0) -> float:
    """Median wall time [ms] of one 2D scan update (trace, log-odds, map and costmap in place) on a
    map_size_m x map_size_m map at the default resolution: a robot drives a loop among random boxes
    near the map's centre, so the scans are the same whatever the map's size."""
    from zenav.common.grid import GridSpec
    from zenav.processes.mapper.core import MapperCore

    params, lidar = MapperParams(), Lidar2D(beams=beams)
    grid = GridSpec.covering((map_size_m, map_size_m), params.resolution_m)
    core = MapperCore(params, grid, RobotParams().inscribed_radius_m)
    rng = np.random.default_rng(seed)
    cx = cy = map_size_m / 2
    boxes = rng.uniform(-8, 8, (30, 2)) + (cx, cy)
    angles = np.linspace(-math.radians(lidar.fov_deg) / 2, math.radians(lidar.fov_deg) / 2, beams)
    times = []
    for k in range(scans):
        a = 2 * math.pi * k / scans
        pose = (cx + 3 * math.cos(a), cy + 3 * math.sin(a), a + math.pi / 2)
        world_angles = pose[2] + angles
        # ranges to the nearest box (a disc of 0.4 m) along each beam, else no return
        rel = boxes - pose[:2]
        along = rel @ np.vstack((np.cos(world_angles), np.sin(world_angles)))  # (boxes, beams)
        perp2 = (rel ** 2).sum(1)[:, None] - along ** 2
        r = np.where((along > 0) & (perp2 < 0.16), along - np.sqrt(np.maximum(0.16 - perp2, 0)), np.inf)
        ranges = r.min(axis=0) + rng.normal(0, 0.01, beams)
        ranges[ranges > lidar.range_max_m] = np.inf
        t0 = time.perf_counter()
        core.update(pose, angles, ranges, lidar.range_max_m)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def map_publish_cost(map_size_m: float, resolution_m: float = MapperParams.resolution_m) -> float:
    """Wall time [ms] to build and CDR-encode one map message of map_size_m x map_size_m (the part of
    a scan tick that does grow with the map's area)."""
    from zenav.common.grid import GridSpec

    grid = GridSpec.covering((map_size_m, map_size_m), resolution_m)
    occ = np.zeros(grid.shape, np.int8)
    t0 = time.perf_counter()
    encode(messages.occupancy_grid(0, resolution_m, grid.origin_xy, occ), "nav_msgs/msg/OccupancyGrid")
    return (time.perf_counter() - t0) * 1e3


def mapper_growth_ms(map_sizes_m=(40, 80, 120, 200), beam_counts=(135, 271, 541, 1081), scans: int = 20) -> dict:
    """Per-scan cost [ms] by square map size (default beams) and by beam count (smallest map), from
    mapper_update_cost(map_size_m, beams); plus map_publish_cost (one map message built and
    encoded) by size."""
    out: dict[str, float] = {}
    for s in map_sizes_m:
        out[f"per_scan_{s}m"] = float(mapper_update_cost(s, 271, scans=scans))
    for b in beam_counts:
        out[f"per_scan_{b}beams"] = float(mapper_update_cost(map_sizes_m[0], b, scans=scans))
    lo, hi = map_sizes_m[0], map_sizes_m[-1]
    out["growth_area_x%d" % round((hi / lo) ** 2)] = out[f"per_scan_{hi}m"] / out[f"per_scan_{lo}m"]
    out["growth_beams_x%d" % round(beam_counts[-1] / beam_counts[0])] = (
        out[f"per_scan_{beam_counts[-1]}beams"] / out[f"per_scan_{beam_counts[0]}beams"])
    for s in map_sizes_m:
        out[f"map_message_{s}m"] = float(np.median([map_publish_cost(s) for _ in range(3)]))
    return out


def _ground_truth_costmap():
    from zenav.common.grid import GridSpec
    from zenav.common.scenario.load import load
    from zenav.common.scenario.world import ground_truth_grid
    from zenav.processes.mapper.costmap import inflate

    sc = load("default")
    res = sc.mapper.resolution_m
    lethal = ground_truth_grid(sc, res, (0.0, sc.robot.height_m))
    grid = GridSpec(res, (0.0, 0.0), lethal.shape[1], lethal.shape[0])

    def costmap():
        return inflate(lethal, res, sc.robot.inscribed_radius_m, sc.mapper.inflation_radius_m,
                       sc.mapper.cost_scaling)

    return sc, grid, lethal, costmap


def inflation_ms(n: int = 20) -> dict:
    """p50/p99 [ms] of inflating `default`'s ground-truth lethal grid into a costmap."""
    _, _, lethal, costmap = _ground_truth_costmap()
    d = dist(1e3 * np.array(time_calls(costmap, n)))
    return {"p50": d["p50"], "p99": d["p99"], "cells": float(lethal.size)}


def ompl_solve_ms(n: int = 20) -> dict:
    """The planner's solve from start to goal of `default` on the inflated ground-truth costmap,
    n plans on one footprint (its distance field timed once, footprint_ms)."""
    from zenav.processes.planner import core as pl
    from zenav.processes.planner.shell import seed_ompl

    sc, grid, _, costmap = _ground_truth_costmap()
    cost = costmap()
    start, goal = sc.start_pose, sc.goal_poses[0]
    seed_ompl(sc.seed)  # as the planner process does at start-up
    core = pl.PlannerCore(sc.planner, sc.robot)
    t0 = cpu_clock()
    fp = core.footprint(cost, grid)
    footprint_ms = 1e3 * (cpu_clock() - t0)
    times, failed = [], 0
    for _ in range(n):
        t0 = cpu_clock()
        path = pl.plan_path(fp, start, goal, sc.planner)[0]
        times.append(cpu_clock() - t0)
        failed += path is None
    d = dist(1e3 * np.array(times))
    return {"p50": d["p50"], "p99": d["p99"], "max": d["max"], "failed": float(failed),
            "footprint_ms": footprint_ms}


def _tick_messages() -> dict:
    """One message of each topic a tick carries, and of the 10 Hz costmap, on `default`."""
    from zenav.common.grid import GridSpec
    from zenav.common.scenario.load import load

    sc = load("default")
    lidar = sc.sensors.lidar2d
    angles, ranges = synthetic_scan(lidar.beams, lidar.fov_deg, np.random.default_rng(2))
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    ns = tick_to_ns(123)
    return {
        "clock": messages.clock(ns),
        "odom": messages.odometry(ns, 1.0, 2.0, 0.3, 0.5, 0.1, pose_cov=[1e-4] * 6, twist_cov=[1e-3] * 6),
        "imu": messages.imu(ns, [0, 0, 0.1], [0.1, 0, 9.81], 1e-6, 1e-4),
        "scan": messages.laser_scan(ns, angles[0], angles[1] - angles[0], lidar.range_min_m, lidar.range_max_m,
                                    ranges),
        "cmd_vel": messages.twist_stamped(ns, 0.5, 0.1),
        "costmap": messages.occupancy_grid(ns, grid.resolution_m, grid.origin_xy,
                                           np.zeros(grid.shape, np.int8)),
    }


def codec_us(n: int = 500) -> dict:
    """encode / decode of the messages a tick carries, and of the 10 Hz grid."""
    out = {}
    for name, msg in _tick_messages().items():
        msgtype = TOPICS[name].msgtype
        raw = encode(msg, msgtype)
        k = n if name != "costmap" else max(20, n // 10)
        out[f"{name}_bytes"] = float(len(raw))
        out[f"{name}_encode_us"] = 1e6 * float(np.median(time_calls(lambda: encode(msg, msgtype), k))) # noqa: B023
        out[f"{name}_decode_us"] = 1e6 * float(np.median(time_calls(lambda: decode(raw, msgtype), k))) # noqa: B023
    return out


WARM_UP_TICKS = 60  # one sim second, not timed


def sim_compute_rtf(ticks: int = 600) -> dict:
    """SimCore.sense + step + building and encoding the tick's messages, no bus: sim s per CPU s."""
    from zenav.common.scenario.load import load
    from zenav.processes.sim.core import SimCore

    sc = load("default")
    core = SimCore(sc, np.random.default_rng(sc.seed))
    for _ in range(WARM_UP_TICKS):  # first encodes build the codec's types: a one-off, not per tick
        _encode_frame(core, core.sense(with_scan=TOPICS["scan"].due(core.tick)))
        core.step(0.5, 0.2)
    t_sense = t_step = t_msgs = 0.0
    for _ in range(ticks):
        k = core.tick
        t0 = cpu_clock()
        frame = core.sense(with_scan=TOPICS["scan"].due(k))
        t1 = cpu_clock()
        _encode_frame(core, frame)
        t2 = cpu_clock()
        core.step(0.5, 0.2)
        t3 = cpu_clock()
        t_sense += t1 - t0
        t_msgs += t2 - t1
        t_step += t3 - t2
    wall = t_sense + t_step + t_msgs
    return {"rtf": ticks * DT_S / wall, "sense_us": 1e6 * t_sense / ticks, "step_us": 1e6 * t_step / ticks,
            "messages_us": 1e6 * t_msgs / ticks}


class _Capture:
    """Stands in for the sim's outbox: encodes what publish_frame hands it and sends nothing;
    given an MCAP sink, record() writes the tick's messages there as the outbox's does."""

    def __init__(self, mcap=None):
        self.sent, self.ns, self.mcap = [], 0, mcap

    def new_tick(self):
        self.sent = []

    def publish(self, name, msg, ns, defer=False):
        raw = encode(msg, TOPICS[name].msgtype)
        self.sent.append((name, raw))
        self.ns = ns  # one tick's messages share its stamp
        return raw

    def record(self):
        if self.mcap is not None:
            for name, raw in self.sent:
                self.mcap.write(name, TOPICS[name].msgtype, raw, self.ns)


def _encode_frame(core, frame) -> list[tuple[str, bytes]]:
    """The bytes publish_frame sends for one frame (same builders, no bus)."""
    from zenav.processes.sim.shell import publish_frame

    cap = _Capture()
    publish_frame(cap, core, frame)
    return cap.sent
