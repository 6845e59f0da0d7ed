"""mapper: log-odds occupancy grid from the 2D LiDAR, and the inflated costmap recomputed from it.

Subscribes: clock, scan (10 Hz), estimate/<drive-with> (the pose the robot believes it has).
Publishes at every scan tick (10 Hz): map (OccupancyGrid: 100 occupied, 0 free, -1 unknown) and
costmap (same grid: 100 lethal, 99 inscribed, decaying to 0 at the inflation radius). The costmap
is computed from the current map every time, never from the previous costmap, so it cannot grow on
its own (the study's failure).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from common.geometry import transform_points
from common.grid import FREE, INSCRIBED, LETHAL, MAX_DECAY, OCCUPIED, UNKNOWN, GridSpec
from common.scenario import MapperParams


# ---- core ---------------------------------------------------------------------------------------
def beam_cells(origin: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every grid cell each segment origin -> ends[i] passes through, in order (exact grid walk).

    origin (2,) and ends (N, 2) are in continuous cell units (col, row). The walk splits each segment
    at its crossings with the integer grid lines and takes the cell of each piece's midpoint, all
    beams at once (no per-cell Python loop). Returns (beam index, col, row) per visited cell and a
    mask that is True for the last cell of each beam (the one holding the end point).
    """
    ends = np.atleast_2d(ends).astype(float)
    n = len(ends)
    d = ends - origin
    start_cell = np.floor(origin)
    end_cell = np.floor(ends)
    counts = np.abs(end_cell - start_cell).astype(np.int64)  # (N, 2) lines crossed along x and y
    ts = []
    for axis in (0, 1):
        m = int(counts[:, axis].max(initial=0))
        if m == 0:
            continue
        k = np.arange(m)[None, :]
        step = np.sign(d[:, axis])[:, None]
        # first line crossed is start+1 going up, start going down
        lines = start_cell[axis] + np.where(step > 0, k + 1, -k)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (lines - origin[axis]) / d[:, axis][:, None]
        t[k >= counts[:, axis][:, None]] = 1.0
        ts.append(np.clip(t, 0.0, 1.0))
    t = np.sort(np.concatenate([np.zeros((n, 1))] + ts + [np.ones((n, 1))], axis=1), axis=1)
    t0, t1 = t[:, :-1], t[:, 1:]
    valid = t1 > t0
    # the last piece ends at t = 1: make sure the end cell is present even for zero-length beams
    last = np.zeros_like(valid)
    last_idx = np.where(valid.any(axis=1), valid.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1), 0)
    last[np.arange(n), last_idx] = True
    valid |= last
    mid = (t0 + t1) / 2
    beam = np.broadcast_to(np.arange(n)[:, None], mid.shape)[valid]
    mid = mid[valid]
    cells = np.floor(origin + mid[:, None] * d[beam])
    cells[last[valid]] = end_cell[beam[last[valid]]]  # exact end cell despite round-off
    return beam, cells[:, 0].astype(np.int64), cells[:, 1].astype(np.int64), last[valid]


def inflate(lethal: np.ndarray, resolution_m: float, inscribed_m: float, inflation_radius_m: float,
            cost_scaling: float) -> np.ndarray:
    """Costmap int8 (H, W) from a lethal mask alone: 100 lethal, 99 within the inscribed radius,
    98 exp(-k (d - r_in)) out to the inflation radius, 0 beyond (Nav2's inflation layer)."""
    if not lethal.any():
        return np.zeros(lethal.shape, np.int8)
    dist = distance_transform_edt(~lethal, sampling=resolution_m)  # [m] to the nearest lethal centre
    cost = MAX_DECAY * np.exp(-cost_scaling * (dist - inscribed_m))
    cost[dist > inflation_radius_m] = 0
    cost[dist <= inscribed_m] = INSCRIBED
    cost[lethal] = LETHAL
    return np.floor(cost).astype(np.int8)


class MapperCore:
    """Log-odds occupancy over a fixed grid; `update` takes one scan and the pose it was taken from."""

    def __init__(self, params: MapperParams, grid: GridSpec, inscribed_m: float):
        self.params, self.grid, self.inscribed_m = params, grid, inscribed_m
        self.log_odds = np.zeros(grid.shape, dtype=np.float32)
        self.observed = np.zeros(grid.shape, dtype=bool)
        self.updates = 0

    def update(self, world_from_lidar: tuple[float, float, float], angles: np.ndarray,
               ranges: np.ndarray, range_max_m: float) -> None:
        """Free space along each beam, occupied at each hit; no-return beams clear to range_max."""
        p = self.params
        ranges = np.asarray(ranges, dtype=float)
        ok = ~np.isnan(ranges)
        hit = ok & np.isfinite(ranges) & (ranges < range_max_m)
        r = np.where(hit, ranges, range_max_m)[ok]
        a = np.asarray(angles)[ok]
        ends_base = np.column_stack((r * np.cos(a), r * np.sin(a)))
        ends = self.grid.to_cell_float(transform_points(world_from_lidar, ends_base))
        origin = self.grid.to_cell_float(np.array(world_from_lidar[:2]))
        beam, cols, rows, last = beam_cells(origin, ends)
        inside = self.grid.inside(cols, rows)
        is_hit = last & hit[ok][beam]
        flat = rows * self.grid.width + cols
        hits = np.unique(flat[is_hit & inside])
        free = np.setdiff1d(np.unique(flat[~is_hit & inside]), hits, assume_unique=True)
        L = self.log_odds.reshape(-1)
        L[free] = np.maximum(L[free] + p.l_miss, p.l_min)
        L[hits] = np.minimum(L[hits] + p.l_hit, p.l_max)
        obs = self.observed.reshape(-1)
        obs[free] = True
        obs[hits] = True
        self.updates += 1

    def lethal(self) -> np.ndarray:
        threshold = math.log(self.params.occupied_threshold / (1 - self.params.occupied_threshold))
        return self.log_odds > threshold

    def occupancy(self) -> np.ndarray:
        """int8 (H, W): 100 occupied, 0 free, -1 never observed."""
        out = np.full(self.grid.shape, UNKNOWN, np.int8)
        out[self.observed] = FREE
        out[self.lethal()] = OCCUPIED
        return out

    def costmap(self) -> np.ndarray:
        p = self.params
        cost = inflate(self.lethal(), self.grid.resolution_m, self.inscribed_m, p.inflation_radius_m,
                       p.cost_scaling)
        cost[~self.observed & (cost == 0)] = UNKNOWN
        return cost


def lidar_pose(base: tuple[float, float, float], mount_xyz: tuple[float, float, float]):
    """world_from_lidar = world_from_base composed with base_from_lidar (a forward-mounted LiDAR)."""
    x, y, yaw = base
    mx, my, _ = mount_xyz
    return (x + mx * math.cos(yaw) - my * math.sin(yaw), y + mx * math.sin(yaw) + my * math.cos(yaw), yaw)


def grid_image(values: np.ndarray) -> np.ndarray:
    """uint8 (H, W) picture of a map or costmap, north up: unknown grey, free white, cost darker."""
    img = np.where(values < 0, 160, 255 - (values.astype(np.int16) * 255) // 100).astype(np.uint8)
    return img[::-1]


# ---- shell --------------------------------------------------------------------------------------
class Shell:
    def __init__(self, ctx):
        sc = ctx.scenario
        self.ctx = ctx
        self.grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
        self.core = MapperCore(sc.mapper, self.grid, sc.robot.inscribed_radius_m)
        self.estimate = f"estimate/{ctx.args.drive_with}"

    def on_tick(self, tick: int, inputs: dict):
        from common import messages
        from common.clock import tick_to_ns
        from common.errors import MessageRejected

        scan = inputs["scan"]
        try:
            x, y, yaw = messages.odometry_state(inputs[self.estimate])[:3]
        except MessageRejected as exc:
            self.ctx.drops.drop(self.estimate, str(exc))
            return []
        ranges = np.asarray(scan.ranges, dtype=float)
        angles = scan.angle_min + scan.angle_increment * np.arange(len(ranges))
        self.core.update(lidar_pose((x, y, yaw), self.ctx.scenario.sensors.lidar2d.mount_xyz_m),
                         angles, ranges, float(scan.range_max))
        ns = tick_to_ns(tick)
        occ, cost = self.core.occupancy(), self.core.costmap()
        self.ctx.rerun.image("map/occupancy", grid_image(occ))
        self.ctx.rerun.image("map/costmap", grid_image(cost))
        origin = self.grid.origin_xy
        return [("map", messages.occupancy_grid(ns, self.grid.resolution_m, origin, occ)),
                ("costmap", messages.occupancy_grid(ns, self.grid.resolution_m, origin, cost))]


def main(argv=None) -> int:
    from common.node import run_process

    return run_process("mapper", __doc__, Shell, argv)


if __name__ == "__main__":
    raise SystemExit(main())
