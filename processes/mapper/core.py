"""The mapper's core: log-odds occupancy from the 2D LiDAR (scan-to-map matched), a voxel layer from
the 3D LiDAR, and the costmap, kept up to date in place.

numpy and scipy only: the shell (shell.py) feeds it decoded scans and publishes what it holds.
"""

from __future__ import annotations

import numpy as np

from zenav.common.geometry import compose, invert
from zenav.common.grid import FREE, OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams
from zenav.processes.mapper.costmap import TiledInflation, inflate
from zenav.processes.mapper.raytrace import (Sweep, apply_log_odds, insertion_ranges, log_odds, split_hits,
                                             sweep_cells)
from zenav.processes.mapper.scan_match import best_offset
from zenav.processes.mapper.voxels import band_rays, ray_voxels, voxel_levels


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
        ok, hit, r, surface_t = insertion_ranges(ranges, range_max_m, p.hit_offset_m, self.grid.resolution_m)
        angles = np.asarray(angles)[ok]
        world_from_lidar = self._matched(world_from_lidar, angles[hit], r[hit])
        return Sweep(world_from_lidar, angles, r, hit, surface_t)

    def insert(self, sweep: Sweep) -> None:
        """update's second half: free space and hits of a fitted sweep into the map and costmap."""
        hits, free = split_hits(*sweep_cells(self.grid, self.log_odds, self.threshold, sweep), self._hit2d)
        L = self.log_odds.reshape(-1)
        apply_log_odds(L, hits, free, self.params)
        touched = np.concatenate((free, hits))
        self.evidence.reshape(-1)[touched] = np.clip(L[touched] * (1.0 / self.threshold), 0.0, 1.0)
        self.observed.reshape(-1)[touched] = True
        self.updates += 1
        self._refresh(touched)

    def _matched(self, odom_from_lidar, angles: np.ndarray, ranges: np.ndarray):
        """The pose in the map the scan best fits from: the estimate moved by map_from_odom, refined
        by the scan-to-map search (scan_match.best_offset); map_from_odom is updated so that it
        takes the estimate to the refined pose.

        The estimate drifts (odometry and IMU only: a few cm on a short route, a metre over 100 m);
        inserted as is, each scan would smear the walls by that much, and the robot would drive by
        a pose the map does not agree with. The correction moves match_gain of the way to the best
        candidate, and only when enough returns land on known obstacles.
        """
        p = self.params
        base = compose(self.map_from_odom, odom_from_lidar)
        best = best_offset(self.evidence, self.grid, p, base, angles, ranges)
        if best is None:
            return base
        k = p.match_gain
        fitted = (base[0] + k * best[0], base[1] + k * best[1], base[2] + k * best[2])
        self.map_from_odom = compose(fitted, invert(odom_from_lidar))
        return fitted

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


def height_band(scenario) -> tuple[float, float] | None:
    """The 3D layer's height band [m]: from the floor clearance to the robot's top (plus the top
    margin); None without a 3D LiDAR fitted."""
    if scenario.sensors.lidar3d is None:
        return None
    return scenario.mapper.floor_clearance_m, scenario.robot.height_m + scenario.mapper.top_margin_m
