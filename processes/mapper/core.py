"""The mapper's core: log-odds occupancy from the 2D LiDAR (scan-to-map matched), a voxel layer from
the 3D LiDAR, and the costmap, kept up to date in place.

numpy and scipy only: the shell (shell.py) feeds it decoded scans and publishes what it holds.
"""

from __future__ import annotations

import math

import numpy as np

from zenav.common.geometry import compose, invert, wrap_angle
from zenav.common.grid import FREE, OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams
from zenav.processes.mapper.costmap import TiledInflation, inflate
from zenav.processes.mapper.raytrace import (Sweep, Walk, apply_log_odds, grazing_margins, insertion_ranges,
                                             log_odds, split_hits, sweep_walk, walk_cells)
from zenav.processes.mapper.scan_match import LikelihoodField, Window, accepted_offset, correlative_match
from zenav.processes.mapper.voxels import band_rays, ray_voxels, voxel_levels


class MapperCore:
    """Log-odds occupancy from the 2D LiDAR, a voxel layer from the 3D LiDAR, and the costmap.

    Two kinds of layer, each with its own log-odds: the 2D layer (H, W) and, when `band_m` is given, a voxel
    layer (Z, H, W) of the heights band_m = (floor clearance, robot top) [m] in `voxel_height_m`
    slices. A cell is lethal when either layer says so, so a cell marked only in 3D (raised forks) is
    cleared only by 3D rays. With a clearing margin (mapper.clear_margin_m > 0) the scan matcher
    keeps a 2D layer of its own, the same scans inserted without the margin: the map's layer does
    not let a beam clear the surface it returned from (with the pose a few mm off, a grazing beam
    crosses that surface's first row of cells), the matcher's does, so a surface that went in a
    little off is cleared again and the fit never settles on it. A cell is unknown in the map while
    no layer of the map's (the 2D map layer, the voxel layer) has touched it.

    The int8 map and costmap are kept up to date in place: an update touches the cells its beams
    traced, and the costmap is recomputed from the current lethal mask (never from itself) in the
    tiles within the inflation radius of a cell whose lethal state changed, so the cost of an
    update depends on the beams, not on the map's area.
    """

    def __init__(self, params: MapperParams, grid: GridSpec, inscribed_m: float,
                 band_m: tuple[float, float] | None = None):
        self.params, self.grid, self.inscribed_m = params, grid, inscribed_m
        self.threshold = log_odds(params.occupied_threshold)
        self.log_odds = np.zeros(grid.shape, dtype=np.float32)
        self.observed = np.zeros(grid.shape, dtype=bool)
        # what the matcher scores against: its 2D layer's occupied cells (the map's own layer when
        # there is no clearing margin) and their likelihood field, kept up to date at the cells
        # each trusted scan touches
        two = params.clear_margin_m > 0
        self.match_log_odds = np.zeros(grid.shape, dtype=np.float32) if two else self.log_odds
        self.match_observed = np.zeros(grid.shape, dtype=bool) if two else self.observed
        self.occupied2d = np.zeros(grid.shape, dtype=bool)
        self.surface = np.zeros(grid.shape, dtype=bool)
        self.field = LikelihoodField(grid, params.match_field_sigma_m, params.match_field_reach_m)
        self.motion = MotionSince()
        self.last_match = None  # the last scan's Match (None: not matched)
        self.counts = {"scans": 0, "matched": 0, "rejected": 0, "unmatched": 0, "inserted": 0, "untrusted": 0}
        self.band_m = band_m
        levels = 0 if band_m is None else voxel_levels(band_m, params.voxel_height_m)
        self.voxels = np.zeros((levels,) + grid.shape, dtype=np.float32)
        self._hit2d = np.zeros(grid.width * grid.height, dtype=bool)  # scratch, all False between updates
        self._hit3d = np.zeros(self.voxels.size, dtype=bool)
        self.lethal3d = np.zeros(grid.shape, dtype=bool)
        self.lethal = np.zeros(grid.shape, dtype=bool)
        self.occ = np.full(grid.shape, UNKNOWN, np.int8)
        self.cost = np.full(grid.shape, UNKNOWN, np.int8)
        self._inflation = TiledInflation(grid, inscribed_m, params.inflation_radius_m, params.cost_scaling)
        self.updates = 0
        # [m, m, rad] SE2 map <- odom: the scan-to-map correction of the estimate (the estimator's
        # frame drifts; the map's does not), what Nav2 calls the map -> odom transform
        self.map_from_odom = (0.0, 0.0, 0.0)
        self.cost_tiles = 0  # tiles recomputed by the last update

    # -- 2D --
    def update(self, world_from_lidar: tuple[float, float, float], angles: np.ndarray,
               ranges: np.ndarray, range_max_m: float,
               cov: np.ndarray | None = None) -> tuple[float, float, float]:
        """Free space along each beam, occupied at each hit; no-return beams clear to range_max.
        world_from_lidar is the LiDAR's pose by the estimate; returns its pose in the map, the one
        the scan was inserted from (scan-to-map matched, see _matched).

        A hit's end point is pushed hit_offset_m further along its beam, so a return from a face
        marks the cell behind the face (the obstacle's), not the free cell in front of it; the
        cells of that last stretch, behind the surface, are not cleared. A short run of beams with no
        return between two beams with returns is taken for dropouts and clears only to the nearer
        of their ranges (raytrace.insertion_ranges).
        """
        sweep = self.fit(world_from_lidar, angles, ranges, range_max_m, cov)
        self.insert(sweep)
        return sweep.pose

    def fit(self, world_from_lidar: tuple[float, float, float], angles: np.ndarray,
            ranges: np.ndarray, range_max_m: float, cov: np.ndarray | None = None) -> Sweep:
        """update's first half: the scan's beams and its pose in the map (scan-to-map matched,
        map_from_odom updated), and whether that pose is trusted. `insert` then writes it into the
        map: a shell can send map_odom in between, before the longer insertion and costmap work.
        cov: the estimate's 3x3 (x, y, yaw) covariance, None or zeros when the estimator has none."""
        p = self.params
        ok, hit, r, surface_t = insertion_ranges(ranges, range_max_m, p.hit_offset_m, self.grid.resolution_m)
        angles = np.asarray(angles)[ok]
        world_from_lidar, trusted = self._matched(world_from_lidar, angles[hit], r[hit], cov)
        keep = grazing_margins(angles, r * surface_t, hit, p.clear_margin_m, p.clear_margin_max_m)
        return Sweep(world_from_lidar, angles, r, hit, surface_t, trusted, keep)

    def insert(self, sweep: Sweep) -> None:
        """update's second half: free space and hits of a fitted sweep into the map and costmap,
        only when its pose is trusted (an untrusted sweep changes nothing and is counted)."""
        if not sweep.trusted:
            self.counts["untrusted"] += 1
            return
        walk = sweep_walk(self.grid, sweep)
        two = self.keeps_match_layer
        # a beam without a return stops at a wall either layer holds. The map layer's cut reads both
        # layers before this sweep; the matcher's reads the map's layer after this sweep went into
        # it (measured so; reading both before would make the two cuts the same)
        touched = self._insert_layer(walk, self.log_odds, self.observed, sweep.keep_m,
                                     self.match_log_odds if two else None)
        matched = touched
        if two:
            matched = self._insert_layer(walk, self.match_log_odds, self.match_observed, None, self.log_odds)
        M = self.match_log_odds.reshape(-1)
        self.occupied2d.reshape(-1)[matched] = M[matched] > self.threshold
        self._update_surface(matched)
        self.updates += 1
        self.counts["inserted"] += 1
        self._refresh(touched)

    @property
    def keeps_match_layer(self) -> bool:
        """The matcher scores against a 2D layer of its own (a clearing margin), not the map's."""
        return self.match_log_odds is not self.log_odds

    def _insert_layer(self, walk: Walk, layer: np.ndarray, observed: np.ndarray, keep_m: np.ndarray | None,
                      also_blocking: np.ndarray | None) -> np.ndarray:
        """A walked sweep's hits and free space into one 2D log-odds layer and its observed mask, in
        place; returns the flat indices touched (may repeat)."""
        hits, free = split_hits(*walk_cells(walk, layer, self.threshold, keep_m, also_blocking), self._hit2d)
        apply_log_odds(layer.reshape(-1), hits, free, self.params)
        touched = np.concatenate((free, hits))
        observed.reshape(-1)[touched] = True
        return touched

    def _update_surface(self, touched: np.ndarray) -> None:
        """The surface cells (occupied, with an observed free 4-neighbour: the cells a beam's return
        lands in) up to date at the touched cells and their neighbours, and the likelihood field
        around those that changed. Matching against the surface, not every occupied cell, keeps a
        wall that grew a cell thick from letting the fit slide across its thickness."""
        w = self.grid.width
        cand = (touched[:, None] + np.array([0, -1, 1, -w, w])[None, :]).ravel()
        cand = cand[(cand >= w) & (cand < self.occupied2d.size - w)]
        occ = self.occupied2d.reshape(-1)
        free = self.match_observed.reshape(-1) & ~occ
        now = occ[cand] & (free[cand - 1] | free[cand + 1] | free[cand - w] | free[cand + w])
        surface = self.surface.reshape(-1)
        changed = cand[now != surface[cand]]
        surface[cand] = now
        self.field.update(self.surface, changed)

    def set_match_occupied(self, occupied: np.ndarray) -> None:
        """Match against the occupied cells `occupied` (H, W) from now on (a prior map)."""
        self.occupied2d = occupied.astype(bool, copy=True)
        self.surface = self.occupied2d.copy()
        self.field.update(self.surface, np.flatnonzero(self.surface))

    def _matched(self, odom_from_lidar, angles: np.ndarray, ranges: np.ndarray, cov):
        """(the scan's pose in the map, trusted): the estimate moved by map_from_odom and refined by
        the correlative search (scan_match.correlative_match) in a window sized by the motion and
        the estimate's covariance since the last accepted match; map_from_odom moves match_gain
        (match_yaw_gain in the heading) of the way to the fit in the directions the match constrains.

        The estimate drifts (odometry and IMU only: a few cm on a short route, a metre over 100 m);
        inserted as is, each scan would smear the walls by that much. A pose is trusted when the
        match is confident and fixes the heading and at least one x-y direction (along a uniform
        aisle, the other is the estimate's, which drifts slowly), or, before match_early_scans
        scans are in the map, when there is too little map to match (the start pose is known).
        """
        p = self.params
        self.counts["scans"] += 1
        base = compose(self.map_from_odom, odom_from_lidar)
        window = self.motion.window(p, odom_from_lidar, cov)
        match = None
        if p.match_window_m > 0:
            match = correlative_match(self.field, self.grid, p, base, angles, ranges, window)
        self.last_match = match
        if match is None:
            self.counts["unmatched"] += 1
            return base, self.counts["inserted"] < p.match_early_scans or p.match_window_m <= 0
        step, constrained = accepted_offset(match, p)
        if not any(constrained):
            self.counts["rejected"] += 1
            return base, False
        self.counts["matched"] += 1
        self.motion.restart(cov)
        k, kth = p.match_gain, p.match_yaw_gain
        fitted = (base[0] + step[0], base[1] + step[1], base[2] + step[2])
        moved = (base[0] + k * step[0], base[1] + k * step[1], base[2] + kth * step[2])
        self.map_from_odom = compose(moved, invert(odom_from_lidar))
        return fitted, constrained[2] and (constrained[0] or constrained[1])

    def match_stats(self) -> dict:
        """Scans seen, matched (a correction taken), rejected (a match not confident or constraining
        nothing), unmatched (too little map near the returns), inserted and left out (untrusted)."""
        return dict(self.counts)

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
        # the scan-to-map correction found by the 2D scan of the same tick
        world_from_base = compose(self.map_from_odom, world_from_base)
        rays = band_rays(points_base, origin_base, self.band_m, p, g.resolution_m)
        if not len(rays[1]):
            return
        hits, free = split_hits(*ray_voxels(g, world_from_base, rays, self.band_m, p.voxel_height_m,
                                            self.voxels.shape[0]), self._hit3d)
        apply_log_odds(self.voxels.reshape(-1), hits, free, p)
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
            self.cost_tiles = self._inflation.recompute(self.cost, self.lethal, self.observed, flipped)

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


class MotionSince:
    """The estimate's motion since the last accepted match: distance, turn and covariance growth,
    which size the next search window."""

    def __init__(self):
        self.last = None  # the estimate's pose at the last scan
        self.dist_m = self.turn_rad = 0.0
        self.cov0 = np.zeros((3, 3))
        self.started = False

    def restart(self, cov) -> None:
        """An accepted match: motion counts from here, and the covariance grows from `cov`."""
        self.dist_m = self.turn_rad = 0.0
        self.cov0 = _cov3(cov)
        self.started = True

    def window(self, p: MapperParams, pose, cov) -> Window:
        """The search window for a scan at `pose` (the estimate's), with covariance `cov`."""
        if self.last is not None:
            self.dist_m += math.hypot(pose[0] - self.last[0], pose[1] - self.last[1])
            self.turn_rad += abs(wrap_angle(pose[2] - self.last[2]))
        self.last = pose
        c = _cov3(cov)
        if not self.started:
            self.cov0 = c
            self.started = True
        grown = np.maximum(c - self.cov0, 0.0)
        sxy = math.sqrt(max(grown[0, 0], grown[1, 1]))
        sth = math.sqrt(grown[2, 2])
        xy = p.match_window_m + p.match_drift_m_per_m * self.dist_m + p.match_cov_sigmas * sxy
        yaw = (p.match_window_rad + p.match_drift_rad_per_m * self.dist_m
               + p.match_drift_rad_per_rad * self.turn_rad + p.match_cov_sigmas * sth)
        return Window(min(xy, p.match_max_window_m), min(yaw, p.match_max_window_rad))


def _cov3(cov) -> np.ndarray:
    c = np.zeros((3, 3)) if cov is None else np.asarray(cov, dtype=float).reshape(3, 3)
    return c if np.all(np.isfinite(c)) else np.zeros((3, 3))


def height_band(scenario) -> tuple[float, float] | None:
    """The 3D layer's height band [m]: from the floor clearance to the robot's top (plus the top
    margin); None without a 3D LiDAR fitted."""
    if scenario.sensors.lidar3d is None:
        return None
    return scenario.mapper.floor_clearance_m, scenario.robot.height_m + scenario.mapper.top_margin_m
