"""mapper: log-odds occupancy from the 2D LiDAR (and the 3D LiDAR when fitted), and the costmap.

Subscribes: clock, scan (10 Hz), the drive mode's estimate (the pose the robot believes it has;
estimate/ekf for both `ekf` and `ekf+map`), and points (10 Hz, base_link) when the scenario fits a
3D LiDAR.
Publishes at every scan tick (10 Hz): map (OccupancyGrid: 100 occupied, 0 free, -1 unknown; a cell
is occupied when the 2D layer or the 3D voxel layer says so) and costmap (same grid: 100 lethal, 99
inscribed, decaying to 0 at the inflation radius). The costmap is computed from the current map,
never from the previous costmap, so it cannot grow on its own; it is updated in the tiles around
cells that changed, so a scan costs what its beams cost, not the map's area.
Each scan is fitted to the map before it is inserted; map_odom (TransformStamped map <- odom) is
the correction that takes the estimate to the fitted pose, which the planner and controller drive
by in a "+map" mode (common/drive_pose.py), so the estimate's drift over a long route does not
steer the robot; in a blind mode they drive by the estimate itself and the map is still fitted.
With a prior map (mapper.prior_map, `zenav run --map`) mapping is off: map is the prior, never
changed; the scans are matched against it and only mark and clear live obstacles in the costmap.
Rerun: the map and the costmap as pictures on the floor of the top-down view (world/map,
world/costmap), at 2 Hz (whole-grid pictures are costly; every map and costmap is in the MCAP).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from zenav.common.errors import ConfigError, MessageRejected
from zenav.common.geometry import lidar_pose
from zenav.common.grid import GridSpec
from zenav.common.mapfile import static_layer
from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.topics import MAP_IMAGE_EVERY_TICKS, drive_estimate
from zenav.common.recording.blueprint import COSTMAP, MAP
from zenav.common.runtime.atomic import replace_whole
from zenav.processes.mapper import checkpoint
from zenav.processes.mapper.core import MapperCore, height_band
from zenav.processes.mapper.prior import PriorMapperCore


def pose_covariance(msg) -> np.ndarray:
    """3x3 (x, y, yaw) covariance of an Odometry message's pose (zeros when it is not finite)."""
    c = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)[np.ix_((0, 1, 5), (0, 1, 5))]
    return c if np.all(np.isfinite(c)) else np.zeros((3, 3))

CHECKPOINT_EVERY_TICKS = 60  # [ticks] how stale a restarted mapper's map and map_odom can be
COSTMAP_Z_M = 0.01  # [m] the costmap's layer just above the map's, so either shows when alone


def grid_image(values: np.ndarray) -> np.ndarray:
    """uint8 (H, W) picture of a map or costmap, north up: unknown grey, free white, cost darker."""
    img = np.where(values < 0, 160, 255 - (values.astype(np.int16) * 255) // 100).astype(np.uint8)
    return img[::-1]


def make_core(sc, grid: GridSpec) -> MapperCore:
    """The mapping core, or with a prior map (mapper.prior_map) the one that localises against it
    with mapping off (prior.py); a missing or malformed map exits 2 with one line."""
    args = (sc.mapper, grid, sc.robot.inscribed_radius_m, height_band(sc))
    if not sc.mapper.prior_map:
        return MapperCore(*args)
    try:
        prior = static_layer(sc.mapper.prior_map, grid)
    except ConfigError as exc:
        print(f"zenav mapper: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    return PriorMapperCore(*args, prior)


class Shell:
    def __init__(self, ctx):
        sc = ctx.scenario
        self.ctx = ctx
        self.grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
        self.core = make_core(sc, self.grid)
        self.estimate = f"estimate/{drive_estimate(ctx.args.drive_with)}"
        self.cpu_s = {"fit": 0.0, "insert": 0.0}  # [s] this thread's CPU time in each half of a scan
        self.fresh = True
        self.checkpoint_tick = 0  # the last tick a checkpoint was written (or the start)

    def on_tick(self, tick: int, inputs: dict):
        sc = self.ctx.scenario
        scan = inputs["scan"]
        try:
            x, y, yaw = messages.odometry_state(inputs[self.estimate])[:3]
        except MessageRejected as exc:
            self.ctx.drops.drop(self.estimate, str(exc))
            return
        if self.fresh and tick > 0:
            self._rejoin(tick)
        self.fresh = False
        ranges = np.asarray(scan.ranges, dtype=float)
        angles = scan.angle_min + scan.angle_increment * np.arange(len(ranges))
        t0 = time.thread_time()
        sweep = self.core.fit(lidar_pose((x, y, yaw), sc.sensors.lidar2d.mount_xyz_m), angles, ranges,
                              float(scan.range_max), pose_covariance(inputs[self.estimate]))
        self.cpu_s["fit"] += time.thread_time() - t0
        ns = tick_to_ns(tick)
        # map_odom first: the controller waits for it 3 ticks on, the insertion below is the
        # longer half of a scan's work
        yield "map_odom", messages.transform_stamped(ns, *self.core.map_from_odom)
        t0 = time.thread_time()
        self.core.insert(sweep)
        self.cpu_s["insert"] += time.thread_time() - t0
        self._stats()
        if inputs.get("points") is not None:
            try:
                self.core.update_points((x, y, yaw), messages.point_cloud_xyz(inputs["points"]),
                                        sc.sensors.lidar3d.mount_xyz_m)
            except MessageRejected as exc:
                self.ctx.drops.drop("points", str(exc))
        if tick - self.checkpoint_tick >= CHECKPOINT_EVERY_TICKS:
            self._save_checkpoint(tick)
        occ, cost = self.core.occupancy(), self.core.costmap()
        origin = self.grid.origin_xy
        yield "costmap", messages.occupancy_grid(ns, self.grid.resolution_m, origin, cost)
        yield "map", messages.occupancy_grid(ns, self.grid.resolution_m, origin, occ)
        if tick % MAP_IMAGE_EVERY_TICKS == 0:
            self._log(occ, cost)

    def _checkpoint_path(self):
        out = self.ctx.args.out
        return None if out is None else out / "mapper.checkpoint.npz"

    def _save_checkpoint(self, tick: int) -> None:
        """Every CHECKPOINT_EVERY_TICKS: the map and map_odom a restarted instance resumes from
        (written whole, then renamed, so a kill mid-write leaves the previous one; compressed: the
        log-odds layers take few values, and with the matcher's own layer an uncompressed one of
        `default` was 664 kB)."""
        path = self._checkpoint_path()
        if path is None:
            return
        self.checkpoint_tick = tick
        arrays = checkpoint.snapshot(self.core)
        try:
            replace_whole(path, lambda f: np.savez_compressed(
                f, recording_id=np.array(self.ctx.args.recording_id or ""), tick=np.array(tick), **arrays))
        except OSError as exc:  # a full or read-only disk: the run goes on, a restart starts afresh
            self.ctx.drops.drop("checkpoint", f"not written: {exc}")

    def _rejoin(self, tick: int) -> None:
        """Restarted mid-run: resume this run's map and map_odom from the last checkpoint, so the
        drive pose stays where the killed instance had it; without one, map afresh."""
        path = self._checkpoint_path()
        try:
            if path is not None and path.exists():
                with np.load(path) as saved:
                    if str(saved["recording_id"]) == (self.ctx.args.recording_id or ""):
                        checkpoint.restore(self.core, saved)
                        self.ctx.log.warning("joined at tick %d: resumed the map and map_odom from the "
                                             "checkpoint of tick %d", tick, int(saved["tick"]))
                        return
        except (OSError, ValueError, KeyError, EOFError) as exc:
            self.ctx.log.warning("joined at tick %d: checkpoint unusable (%r)", tick, exc)
            self.core = make_core(self.ctx.scenario, self.grid)
        self.ctx.log.warning("joined at tick %d: mapping afresh", tick)

    def _stats(self) -> None:
        """The scan matcher's counters and the 2D scan's CPU time (this thread's) per scan, into
        mapper.stats.json."""
        counts = self.core.match_stats()
        n = max(counts["scans"], 1)
        self.ctx.stats["scan_matching"] = {
            **counts, **{f"{k}_cpu_ms_per_scan": 1e3 * v / n for k, v in self.cpu_s.items()}}

    def _log(self, occ, cost) -> None:
        g = self.grid
        self.ctx.rerun.floor_image(MAP, grid_image(occ), g.origin_xy, g.resolution_m)
        self.ctx.rerun.floor_image(COSTMAP, grid_image(cost), g.origin_xy, g.resolution_m, z=COSTMAP_Z_M)


def main(argv=None) -> int:
    from zenav.common.runtime.loop import run_process

    return run_process("mapper", __doc__, Shell, argv)
