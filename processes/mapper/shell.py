"""mapper: log-odds occupancy from the 2D LiDAR (and the 3D LiDAR when fitted), and the costmap.

Subscribes: clock, scan (10 Hz), estimate/<drive-with> (the pose the robot believes it has), and
points (10 Hz, base_link) when the scenario fits a 3D LiDAR.
Publishes at every scan tick (10 Hz): map (OccupancyGrid: 100 occupied, 0 free, -1 unknown; a cell
is occupied when the 2D layer or the 3D voxel layer says so) and costmap (same grid: 100 lethal, 99
inscribed, decaying to 0 at the inflation radius). The costmap is computed from the current map,
never from the previous costmap, so it cannot grow on its own (the study's failure); it is updated
in the tiles around cells that changed, so a scan costs what its beams cost, not the map's area.
Each scan is fitted to the map before it is inserted; map_odom (TransformStamped map <- odom) is
the correction that takes the estimate to the fitted pose, which the planner and controller drive
by (common/drive_pose.py), so the estimate's drift over a long route does not steer the robot.
Rerun: map/occupancy and map/costmap images with the scan's hits over them, at 2 Hz (whole-grid images
cost ~1.5 ms each; every map and costmap is in the MCAP).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from zenav.common.geometry import compose, invert, transform_points
from zenav.common.grid import FREE, INSCRIBED, LETHAL, MAX_DECAY, OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams
from zenav.common.protocol.topics import MAP_IMAGE_EVERY_TICKS


# ---- core ---------------------------------------------------------------------------------------
def beam_walk(origin: np.ndarray, ends: np.ndarray):
    """Every grid cell each segment origin -> ends[i] passes through, in order (exact grid walk).

    origin (2,) or (N, 2) and ends (N, 2) are in continuous cell units (col, row). The walk splits each segment
    at its crossings with the integer grid lines and takes the cell of each piece's midpoint, all
    beams at once (no per-cell Python loop). Returns, per visited cell: beam index, col, row, a mask
    that is True for the last cell of each beam (the one holding the end point), and the segment
    parameter t in [0, 1] of the piece's midpoint (so a 3D ray's height in that cell can be read).
    """
    ends = np.atleast_2d(ends).astype(float)
    n = len(ends)
    origin = np.broadcast_to(np.asarray(origin, dtype=float), ends.shape)  # one origin, or one per beam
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
        lines = start_cell[:, axis][:, None] + np.where(step > 0, k + 1, -k)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (lines - origin[:, axis][:, None]) / d[:, axis][:, None]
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
    cells = np.floor(origin[beam] + mid[:, None] * d[beam])
    is_last = last[valid]
    cells[is_last] = end_cell[beam[is_last]]  # exact end cell despite round-off
    return beam, cells[:, 0].astype(np.int64), cells[:, 1].astype(np.int64), is_last, mid


def walk_by_length(starts: np.ndarray, ends: np.ndarray, groups: int = 4):
    """beam_walk of many segments of mixed lengths, in `groups` batches of similar length (the walk
    pads every segment of a batch to the longest), beams not in order. Same returns."""
    n = len(ends)
    if n < 64:
        return beam_walk(starts, ends)
    cells = np.abs(np.floor(ends) - np.floor(starts)).sum(axis=1)
    order = np.argsort(cells, kind="stable")
    parts = [beam_walk(starts[idx], ends[idx]) for idx in np.array_split(order, groups)]
    idxs = np.array_split(order, groups)
    beam = np.concatenate([idx[b] for idx, (b, *_) in zip(idxs, parts)])
    return (beam, *(np.concatenate([part[k] for part in parts]) for k in range(1, 5)))


def beam_cells(origin: np.ndarray, ends: np.ndarray):
    """beam_walk without the segment parameter: (beam index, col, row, last-cell mask)."""
    return beam_walk(origin, ends)[:4]


def cost_of_distance(dist: np.ndarray, lethal: np.ndarray, inscribed_m: float, inflation_radius_m: float,
                     cost_scaling: float) -> np.ndarray:
    """int8 cost of cells `dist` [m] from the nearest lethal cell centre (Nav2's inflation layer):
    100 lethal, 99 within the inscribed radius, 98 exp(-k (d - r_in)) out to the radius, 0 beyond."""
    cost = MAX_DECAY * np.exp(-cost_scaling * (dist - inscribed_m))
    cost[dist > inflation_radius_m] = 0
    cost[dist <= inscribed_m] = INSCRIBED
    cost[lethal] = LETHAL
    return np.floor(cost).astype(np.int8)


def inflate(lethal: np.ndarray, resolution_m: float, inscribed_m: float, inflation_radius_m: float,
            cost_scaling: float) -> np.ndarray:
    """Costmap int8 (H, W) from a lethal mask alone, over the whole grid (the reference the mapper's
    windowed update must equal)."""
    if not lethal.any():
        return np.zeros(lethal.shape, np.int8)
    dist = distance_transform_edt(~lethal, sampling=resolution_m)  # [m] to the nearest lethal centre
    return cost_of_distance(dist, lethal, inscribed_m, inflation_radius_m, cost_scaling)


def log_odds(p: float) -> float:
    return math.log(p / (1 - p))


@dataclass
class Sweep:
    """A 2D scan ready to insert: its fitted pose in the map and, per usable beam, angle [rad],
    range to insert to [m], whether it returned, and where along it the surface is (t in [0, 1])."""

    pose: tuple[float, float, float]
    angles: np.ndarray
    ranges: np.ndarray
    hit: np.ndarray
    surface_t: np.ndarray


class MapperCore:
    """Log-odds occupancy from the 2D LiDAR, a voxel layer from the 3D LiDAR, and the costmap.

    Two layers, each with its own log-odds: the 2D layer (H, W) and, when `band_m` is given, a voxel
    layer (Z, H, W) of the heights band_m = (floor clearance, robot top) [m] in `voxel_height_m`
    slices. A cell is lethal when either layer says so, so a cell marked only in 3D (raised forks) is
    cleared only by 3D rays. The int8 map and costmap are kept up to date in place: an update touches
    the cells its beams traced, and the costmap is recomputed from the current lethal mask (never
    from itself) in the tiles within the inflation radius of a cell whose lethal state changed, so
    the cost of an update depends on the beams, not on the map's area.
    """

    TILE = 32  # [cells] costmap recompute unit

    def __init__(self, params: MapperParams, grid: GridSpec, inscribed_m: float,
                 band_m: tuple[float, float] | None = None):
        self.params, self.grid, self.inscribed_m = params, grid, inscribed_m
        self.threshold = log_odds(params.occupied_threshold)
        self.log_odds = np.zeros(grid.shape, dtype=np.float32)
        # the matcher's occupied evidence: log-odds saturated at the occupied threshold, in [0, 1],
        # kept up to date at the cells each scan touches
        self.evidence = np.zeros(grid.shape, dtype=np.float32)
        self.observed = np.zeros(grid.shape, dtype=bool)
        self.band_m = band_m
        levels = 0 if band_m is None else max(1, math.ceil((band_m[1] - band_m[0]) / params.voxel_height_m))
        self.voxels = np.zeros((levels,) + grid.shape, dtype=np.float32)
        self._hit2d = np.zeros(grid.width * grid.height, dtype=bool)  # scratch, all False between updates
        self._hit3d = np.zeros(self.voxels.size, dtype=bool)
        self.lethal3d = np.zeros(grid.shape, dtype=bool)
        self.lethal = np.zeros(grid.shape, dtype=bool)
        self.occ = np.full(grid.shape, UNKNOWN, np.int8)
        self.cost = np.full(grid.shape, UNKNOWN, np.int8)
        r = params.inflation_radius_m / grid.resolution_m
        self._reach = int(math.ceil(r)) + 1  # [cells] a lethal cell's cost reaches this far
        self._tile = max(self.TILE, self._reach)
        self.updates = 0
        # [m, m, rad] SE2 map <- odom: the scan-to-map correction of the estimate (the estimator's
        # frame drifts; the map's does not), what Nav2 calls the map -> odom transform
        self.map_from_odom = (0.0, 0.0, 0.0)
        self.cost_tiles = 0  # tiles recomputed by the last update

    # -- 2D --
    def update(self, world_from_lidar: tuple[float, float, float], angles: np.ndarray,
               ranges: np.ndarray, range_max_m: float) -> tuple[float, float, float]:
        """Free space along each beam, occupied at each hit; no-return beams clear to range_max.
        world_from_lidar is the LiDAR's pose by the estimate; returns its pose in the map, the one
        the scan was inserted from (scan-to-map matched, see _matched).

        A hit's end point is pushed hit_offset_m further along its beam, so a return from a face
        marks the cell behind the face (the obstacle's), not the free cell in front of it; the
        cells of that last stretch, behind the surface, are not cleared. A beam with no return
        between two beams with returns is taken for a dropout and clears only to the nearer of
        their ranges.
        """
        sweep = self.fit(world_from_lidar, angles, ranges, range_max_m)
        self.insert(sweep)
        return sweep.pose

    def fit(self, world_from_lidar: tuple[float, float, float], angles: np.ndarray,
            ranges: np.ndarray, range_max_m: float) -> Sweep:
        """update's first half: the scan's beams and its pose in the map (scan-to-map matched,
        map_from_odom updated). `insert` then writes it into the map: a shell can send map_odom
        in between, before the longer insertion and costmap work."""
        p = self.params
        ranges = np.asarray(ranges, dtype=float)
        ok = ~np.isnan(ranges)
        hit = ok & np.isfinite(ranges) & (ranges < range_max_m)
        clear_to = np.full(len(ranges), range_max_m)
        if len(ranges) > 2:
            # REP 117 reports a dropout and open space alike (+inf); an isolated one is a dropout
            near = np.minimum(np.where(hit, ranges, np.inf)[:-2], np.where(hit, ranges, np.inf)[2:])
            lone = ~hit[1:-1] & hit[:-2] & hit[2:]
            clear_to[1:-1] = np.where(lone, np.maximum(near - self.grid.resolution_m, 0.0), range_max_m)
        r = np.where(hit, ranges + p.hit_offset_m, clear_to)[ok]
        world_from_lidar = self._matched(world_from_lidar, np.asarray(angles)[ok][hit[ok]], r[hit[ok]])
        surface_t = np.where(hit, ranges, clear_to)[ok] / np.maximum(r, 1e-9)
        return Sweep(world_from_lidar, np.asarray(angles)[ok], r, hit[ok], surface_t)

    def insert(self, sweep: Sweep) -> None:
        """update's second half: free space and hits of a fitted sweep into the map and costmap."""
        p = self.params
        world_from_lidar, a, r, hit, surface_t = sweep.pose, sweep.angles, sweep.ranges, sweep.hit, sweep.surface_t
        ends_base = np.column_stack((r * np.cos(a), r * np.sin(a)))
        ends = self.grid.to_cell_float(transform_points(world_from_lidar, ends_base))
        origin = self.grid.to_cell_float(np.array(world_from_lidar[:2]))
        beam, cols, rows, last, t = beam_walk(origin, ends)
        inside = self.grid.inside(cols, rows)
        flat = rows * self.grid.width + cols
        returned = hit[beam]
        # A beam with no return that crosses a cell the map holds as occupied was most likely a
        # dropout too: it clears only up to that cell, so dropouts do not eat holes through known
        # walls. Beams with a return clear all the way to it.
        blocked = ~returned & inside & (self.log_odds.reshape(-1)[np.where(inside, flat, 0)] > self.threshold)
        if blocked.any():
            seen_block = np.cumsum(blocked)
            first = np.flatnonzero(np.r_[True, beam[1:] != beam[:-1]])  # each beam's first cell
            before = (seen_block - blocked)[first]
            inside &= seen_block - np.repeat(before, np.diff(np.r_[first, len(beam)])) == 0
        inside &= last | (t < surface_t[beam])
        is_hit = last & returned
        hits, free = self._split(flat[is_hit & inside], flat[~is_hit & inside], self._hit2d)
        L = self.log_odds.reshape(-1)
        L[free] = np.maximum(L[free] + p.l_miss, p.l_min)
        L[hits] = np.minimum(L[hits] + p.l_hit, p.l_max)
        touched = np.concatenate((free, hits))
        self.evidence.reshape(-1)[touched] = np.clip(L[touched] * (1.0 / self.threshold), 0.0, 1.0)
        self.observed.reshape(-1)[touched] = True
        self.updates += 1
        self._refresh(touched)

    @staticmethod
    def _split(hits: np.ndarray, passed: np.ndarray, scratch: np.ndarray):
        """(hits, free): the cells crossed but not hit this sweep. Indices may repeat: a fancy-indexed
        update with repeats writes the same value once, so no sort-unique over the beams is needed;
        the flat scratch mask is set and reset at the hit cells only (no whole-map pass)."""
        scratch[hits] = True
        free = passed[~scratch[passed]]
        scratch[hits] = False
        return hits, free

    def _matched(self, odom_from_lidar, angles: np.ndarray, ranges: np.ndarray):
        """The pose in the map the scan best fits from: the estimate moved by map_from_odom, refined by
        a search over +-match_window_m in x and y and +-match_window_rad in yaw; map_from_odom is
        updated so that it takes the estimate to the refined pose.

        The estimate drifts (odometry and IMU only: a few cm on a short route, a metre over 100 m);
        inserted as is, each scan would smear the walls by that much, and the robot would drive by
        a pose the map does not agree with. A candidate's score is the number of returns that land
        on occupied cells (log-odds saturated at the occupied threshold, so the newest cells,
        ahead, count as much as old ones and do not pull the fit back towards where the robot came
        from; bilinear over cell centres), less a Gaussian prior on the move (match_prior_weight
        of a full score per return at a move of one window): along a uniform aisle, where the scan
        says nothing about the position along it, the prior holds the pose. Only returns that
        land on an occupied cell from the current position are scored. At most match_max_returns
        returns are used, so the search costs candidates x returns, never the map's area. The
        correction moves match_gain of the way to the best candidate, and only when enough returns
        land on known obstacles.
        """
        p = self.params
        base = compose(self.map_from_odom, odom_from_lidar)
        if p.match_window_m <= 0 or len(ranges) < p.match_min_returns:
            return base
        pick = np.linspace(0, len(ranges) - 1, min(len(ranges), p.match_max_returns)).astype(np.int64)
        angles, ranges = angles[pick], ranges[pick]
        # coarse to fine: the windows in 3 steps each way, then a third of a step around the best
        stages = [(p.match_window_m / 3, p.match_window_rad / 2, 3, 2),
                  (p.match_window_m / 9, p.match_window_rad / 6, 2, 1)]
        step_xy, step_th, n_xy, n_th = stages[0]
        offs = np.arange(-n_xy, n_xy + 1) * step_xy
        coarse = [(th, self._match_values(base, th, offs, offs, angles, ranges))
                  for th in np.arange(-n_th, n_th + 1) * step_th]
        # Only returns that land at least half on an occupied cell from the current position (at any
        # of the coarse headings) are scored. Those that reach past the end of what is mapped so
        # far would score more the further back the pose is moved: scored, they pulled the fit back
        # along uniform aisles (offline on `long`: 5 cm behind all the way; selected, 0.3 cm).
        c = n_xy
        on_map = np.any([v[c, c] >= 0.5 for _, v in coarse], axis=0)
        n = int(on_map.sum())
        if n < max(p.match_min_returns, p.match_min_support * len(ranges)):
            return base
        w = p.match_prior_weight * n  # the prior's weight: per scored return

        best, best_score = (0.0, 0.0, 0.0), -np.inf

        def consider(values, ox, oy, th) -> None:
            nonlocal best, best_score
            score = values.sum(axis=2) - w * ((ox[:, None] ** 2 + oy[None, :] ** 2) / p.match_window_m ** 2
                                              + (th / p.match_window_rad) ** 2)
            i, j = np.unravel_index(int(np.argmax(score)), score.shape)
            if score[i, j] > best_score:
                best, best_score = (float(ox[i]), float(oy[j]), float(th)), float(score[i, j])

        for th, v in coarse:
            consider(v[:, :, on_map], offs, offs, th)
        angles, ranges = angles[on_map], ranges[on_map]
        step_xy, step_th, n_xy, n_th = stages[1]
        centre = best
        offs_x = centre[0] + np.arange(-n_xy, n_xy + 1) * step_xy
        offs_y = centre[1] + np.arange(-n_xy, n_xy + 1) * step_xy
        for th in centre[2] + np.arange(-n_th, n_th + 1) * step_th:
            consider(self._match_values(base, th, offs_x, offs_y, angles, ranges), offs_x, offs_y, th)
        k = p.match_gain
        fitted = (base[0] + k * best[0], base[1] + k * best[1], base[2] + k * best[2])
        self.map_from_odom = compose(fitted, invert(odom_from_lidar))
        return fitted

    def _match_values(self, base, th, offs_x, offs_y, angles, ranges) -> np.ndarray:
        """(len(offs_x), len(offs_y), returns) occupied evidence in [0, 1] at each return's end seen
        from base moved by (ox, oy, th): log-odds saturated at the occupied threshold, bilinear."""
        g = self.grid
        a = base[2] + th + angles
        px = (base[0] + ranges * np.cos(a) - g.origin_xy[0]) / g.resolution_m - 0.5
        py = (base[1] + ranges * np.sin(a) - g.origin_xy[1]) / g.resolution_m - 0.5
        cx, cy = np.broadcast_arrays(px[None, None, :] + offs_x[:, None, None] / g.resolution_m,
                                     py[None, None, :] + offs_y[None, :, None] / g.resolution_m)
        c0, r0 = np.floor(cx).astype(np.int64), np.floor(cy).astype(np.int64)
        fx, fy = cx - c0, cy - r0
        c0, r0 = np.clip(c0, 0, g.width - 2), np.clip(r0, 0, g.height - 2)
        E = self.evidence
        return (E[r0, c0] * (1 - fx) * (1 - fy) + E[r0, c0 + 1] * fx * (1 - fy)
                + E[r0 + 1, c0] * (1 - fx) * fy + E[r0 + 1, c0 + 1] * fx * fy)

    # -- 3D --
    def update_points(self, world_from_base: tuple[float, float, float], points_base: np.ndarray,
                      origin_base: tuple[float, float, float]) -> None:
        """One 3D LiDAR sweep: (N, 3) returns [m] in base_link (z above the floor), taken from
        origin_base (the sensor's position in base_link).

        Returns inside the height band mark their voxel; every return's ray clears the voxels it
        crosses inside the band before its end. Returns on the floor or above the robot mark nothing.
        """
        if self.band_m is None:
            raise ValueError("this mapper has no 3D layer (band_m is None)")
        p, g = self.params, self.grid
        pts = np.asarray(points_base, dtype=float).reshape(-1, 3)
        o = np.asarray(origin_base, dtype=float)
        ray = pts - o
        length = np.linalg.norm(ray, axis=1)
        keep = length > 1e-6
        pts = pts[keep] + ray[keep] * (p.hit_offset_m / length[keep])[:, None]
        z0, z_lo, z_hi = o[2], self.band_m[0], self.band_m[1]
        levels = self.voxels.shape[0]
        # the scan-to-map correction found by the 2D scan of the same tick
        world_from_base = compose(self.map_from_odom, world_from_base)
        # Only the stretch of each ray inside the band matters: trace from where it enters the band
        # to where it leaves it (or ends), so a ray from a mast-mounted sensor costs the few cells
        # near its end, not its whole length. Rays that stay above the band are dropped.
        ze = pts[:, 2]
        horizontal = np.hypot(pts[:, 0] - o[0], pts[:, 1] - o[1])
        dz = np.where(ze == z0, 1e-12, z0 - ze)
        t_in = np.where(z0 > z_hi, (z0 - z_hi) / dz, 0.0)
        t_out = np.where(ze < z_lo, (z0 - z_lo) / dz, 1.0)
        use = (t_in < t_out) & (t_in <= 1.0) & (horizontal <= p.points_max_range_m)
        if z0 > z_hi:
            use &= ze < z_hi
        pts, t_in, t_out = pts[use], np.clip(t_in[use], 0.0, 1.0), np.clip(t_out[use], 0.0, 1.0)
        # one ray per end voxel: rays from one origin to one voxel cross the same cells
        key = np.floor(pts / (g.resolution_m, g.resolution_m, p.voxel_height_m)).astype(np.int64)
        _, first = np.unique(key, axis=0, return_index=True)
        pts, t_in, t_out = pts[first], t_in[first], t_out[first]
        if not len(pts):
            return
        seg0 = o + t_in[:, None] * (pts - o)
        seg1 = o + t_out[:, None] * (pts - o)
        starts_w = transform_points(world_from_base, seg0[:, :2])
        ends_w = transform_points(world_from_base, seg1[:, :2])
        beam, cols, rows, last, t = walk_by_length(g.to_cell_float(starts_w), g.to_cell_float(ends_w))
        last &= t_out[beam] >= 1.0  # the end cell is the return's only when the ray gets there
        tt = t_in[beam] + t * (t_out[beam] - t_in[beam])
        z = np.where(last, pts[beam, 2], z0 + tt * (pts[beam, 2] - z0))
        in_band = (z >= z_lo) & (z <= z_hi) & g.inside(cols, rows)
        level = np.minimum(((z - z_lo) / p.voxel_height_m).astype(np.int64), levels - 1)
        flat = (level * g.height + rows) * g.width + cols
        hits, free = self._split(flat[in_band & last], flat[in_band & ~last], self._hit3d)
        V = self.voxels.reshape(-1)
        V[free] = np.maximum(V[free] + p.l_miss, p.l_min)
        V[hits] = np.minimum(V[hits] + p.l_hit, p.l_max)
        columns = np.concatenate((free, hits)) % (g.height * g.width)
        r, c = np.divmod(columns, g.width)
        self.lethal3d.reshape(-1)[columns] = (self.voxels[:, r, c] > self.threshold).any(axis=0)
        self.observed.reshape(-1)[columns] = True
        self._refresh(columns)

    # -- map and costmap, in place --
    def _refresh(self, flat: np.ndarray) -> None:
        """Bring occ, lethal and cost up to date at the cells `flat` (may repeat) and the costmap
        around them."""
        lethal_now = (self.log_odds.reshape(-1)[flat] > self.threshold) | self.lethal3d.reshape(-1)[flat]
        observed = self.observed.reshape(-1)[flat]
        occ = self.occ.reshape(-1)
        occ[flat] = np.where(lethal_now, OCCUPIED, np.where(observed, FREE, UNKNOWN))
        lethal = self.lethal.reshape(-1)
        flipped = flat[lethal_now != lethal[flat]]
        lethal[flat] = lethal_now
        # cells seen for the first time: their cost was only "unknown" because it was 0
        cost = self.cost.reshape(-1)
        seen = flat[observed & (cost[flat] == UNKNOWN)]
        cost[seen] = FREE
        self.cost_tiles = 0
        if len(flipped):
            self._recompute_cost(flipped)

    def _recompute_cost(self, flipped: np.ndarray) -> None:
        """Recompute the costmap in every tile within reach of a cell whose lethal state flipped:
        the distance transform runs over the tile plus a halo of one reach, which holds every lethal
        cell whose cost can reach into the tile, so the result equals a whole-map inflation there."""
        g, T, reach, p = self.grid, self._tile, self._reach, self.params
        rows, cols = np.divmod(flipped, g.width)
        tiles = set()
        for dr in (-reach, 0, reach):
            for dc in (-reach, 0, reach):
                rr, cc = np.clip(rows + dr, 0, g.height - 1), np.clip(cols + dc, 0, g.width - 1)
                tiles.update(zip((rr // T).tolist(), (cc // T).tolist()))
        trs, tcs = [t[0] for t in tiles], [t[1] for t in tiles]
        box = (max(trs) - min(trs) + 1) * (max(tcs) - min(tcs) + 1)
        # one transform over the tiles' bounding box when they fill at least half of it (a scan's
        # flips are usually a cluster): the halo is then paid once, not per tile
        blocks = ([(min(trs) * T, min(tcs) * T, min((max(trs) + 1) * T, g.height), min((max(tcs) + 1) * T, g.width))]
                  if box <= 2 * len(tiles) else
                  [(tr * T, tc * T, min(tr * T + T, g.height), min(tc * T + T, g.width)) for tr, tc in tiles])
        for r0, c0, r1, c1 in blocks:
            sr0, sc0 = max(r0 - reach, 0), max(c0 - reach, 0)
            sr1, sc1 = min(r1 + reach, g.height), min(c1 + reach, g.width)
            src = self.lethal[sr0:sr1, sc0:sc1]
            inner = (slice(r0 - sr0, r1 - sr0), slice(c0 - sc0, c1 - sc0))
            if src.any():
                dist = distance_transform_edt(~src, sampling=g.resolution_m)[inner]
                cost = cost_of_distance(dist, src[inner], self.inscribed_m, p.inflation_radius_m,
                                        p.cost_scaling)
            else:
                cost = np.zeros((r1 - r0, c1 - c0), np.int8)
            cost[~self.observed[r0:r1, c0:c1] & (cost == 0)] = UNKNOWN
            self.cost[r0:r1, c0:c1] = cost
        self.cost_tiles = len(tiles)

    def occupancy(self) -> np.ndarray:
        """int8 (H, W): 100 occupied, 0 free, -1 never observed (kept up to date; do not modify)."""
        return self.occ

    def costmap(self) -> np.ndarray:
        """int8 (H, W) costmap of the current map (kept up to date; do not modify)."""
        return self.cost

    def costmap_from_scratch(self) -> np.ndarray:
        """The costmap as one whole-map inflation of the current lethal mask (the reference)."""
        p = self.params
        cost = inflate(self.lethal, self.grid.resolution_m, self.inscribed_m, p.inflation_radius_m,
                       p.cost_scaling)
        cost[~self.observed & (cost == 0)] = UNKNOWN
        return cost


def height_band(scenario) -> tuple[float, float] | None:
    """The 3D layer's height band [m]: from the floor clearance to the robot's top (plus the top
    margin); None without a 3D LiDAR fitted."""
    if scenario.sensors.lidar3d is None:
        return None
    return scenario.mapper.floor_clearance_m, scenario.robot.height_m + scenario.mapper.top_margin_m


def lidar_pose(base: tuple[float, float, float], mount_xyz: tuple[float, float, float]):
    """world_from_lidar = world_from_base composed with base_from_lidar (a forward-mounted LiDAR)."""
    x, y, yaw = base
    mx, my, _ = mount_xyz
    return (x + mx * math.cos(yaw) - my * math.sin(yaw), y + mx * math.sin(yaw) + my * math.cos(yaw), yaw)


def grid_image(values: np.ndarray) -> np.ndarray:
    """uint8 (H, W) picture of a map or costmap, north up: unknown grey, free white, cost darker."""
    img = np.where(values < 0, 160, 255 - (values.astype(np.int16) * 255) // 100).astype(np.uint8)
    return img[::-1]


def image_pixels(grid: GridSpec, xy: np.ndarray) -> np.ndarray:
    """(N, 2) world [m] -> (N, 2) pixel coordinates (x right, y down) of grid_image's picture."""
    c = grid.to_cell_float(xy)
    return np.column_stack((c[:, 0], grid.height - c[:, 1]))


def mapper_update_cost(map_size_m: float, beams: int = 271, scans: int = 60, seed: int = 0) -> float:
    """Median wall time [ms] of one 2D scan update (trace, log-odds, map and costmap in place) on a
    map_size_m x map_size_m map at the default resolution: a robot drives a loop among random boxes
    near the map's centre, so the scans are the same whatever the map's size. For `zenav bench`."""
    import time

    from zenav.common.scenario.params import Lidar2D, RobotParams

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
    a scan tick that does grow with the map's area). For `zenav bench`."""
    import time

    from zenav.common.protocol import messages
    from zenav.common.protocol.codec import encode

    grid = GridSpec.covering((map_size_m, map_size_m), resolution_m)
    occ = np.zeros(grid.shape, np.int8)
    t0 = time.perf_counter()
    encode(messages.occupancy_grid(0, resolution_m, grid.origin_xy, occ), "nav_msgs/msg/OccupancyGrid")
    return (time.perf_counter() - t0) * 1e3


# ---- shell --------------------------------------------------------------------------------------
class Shell:
    def __init__(self, ctx):
        sc = ctx.scenario
        self.ctx = ctx
        self.grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
        self.core = MapperCore(sc.mapper, self.grid, sc.robot.inscribed_radius_m, height_band(sc))
        self.estimate = f"estimate/{ctx.args.drive_with}"

    def on_tick(self, tick: int, inputs: dict):
        from zenav.common.protocol import messages
        from zenav.common.protocol.clock import tick_to_ns
        from zenav.common.errors import MessageRejected

        sc = self.ctx.scenario
        scan = inputs["scan"]
        try:
            x, y, yaw = messages.odometry_state(inputs[self.estimate])[:3]
        except MessageRejected as exc:
            self.ctx.drops.drop(self.estimate, str(exc))
            return
        ranges = np.asarray(scan.ranges, dtype=float)
        angles = scan.angle_min + scan.angle_increment * np.arange(len(ranges))
        sweep = self.core.fit(lidar_pose((x, y, yaw), sc.sensors.lidar2d.mount_xyz_m), angles, ranges,
                              float(scan.range_max))
        ns = tick_to_ns(tick)
        # map_odom first: the controller waits for it 3 ticks on, the insertion below is the
        # longer half of a scan's work
        yield "map_odom", messages.transform_stamped(ns, *self.core.map_from_odom)
        self.core.insert(sweep)
        world_from_lidar = sweep.pose
        if inputs.get("points") is not None:
            try:
                self.core.update_points((x, y, yaw), messages.point_cloud_xyz(inputs["points"]),
                                        sc.sensors.lidar3d.mount_xyz_m)
            except MessageRejected as exc:
                self.ctx.drops.drop("points", str(exc))
        occ, cost = self.core.occupancy(), self.core.costmap()
        origin = self.grid.origin_xy
        yield "costmap", messages.occupancy_grid(ns, self.grid.resolution_m, origin, cost)
        yield "map", messages.occupancy_grid(ns, self.grid.resolution_m, origin, occ)
        if tick % MAP_IMAGE_EVERY_TICKS == 0:
            self._log(occ, cost, world_from_lidar, angles, ranges, float(scan.range_max))

    def _log(self, occ, cost, world_from_lidar, angles, ranges, range_max) -> None:
        self.ctx.rerun.image("map/occupancy", grid_image(occ))
        self.ctx.rerun.image("map/costmap", grid_image(cost))
        hit = np.isfinite(ranges) & (ranges < range_max)
        ends = transform_points(world_from_lidar, np.column_stack((ranges[hit] * np.cos(angles[hit]),
                                                                   ranges[hit] * np.sin(angles[hit]))))
        px = image_pixels(self.grid, ends)
        self.ctx.rerun.points2d("map/occupancy/scan", px, radii=1.0, colors=(255, 40, 40))
        self.ctx.rerun.points2d("map/costmap/scan", px, radii=1.0, colors=(255, 40, 40))


def main(argv=None) -> int:
    from zenav.common.runtime.node import run_process

    return run_process("mapper", __doc__, Shell, argv)

