"""The robot's floor footprint (a rectangle rotated with yaw) against grids and scans.

Shared by the planner (state validity, clearance along the plan) and the controller (collision
guard on the scan); the exact clearance to solid boxes that the summary reports is in
zenav.common.evaluation.navigation. Frames: base_link at the rectangle's centre, x forward; poses
are (x [m], y [m], yaw [rad]) in the world frame.

Grid checks cover the rectangle with `N_CIRCLES` equal discs along its length and look each disc's
centre up in a distance field (metres from the nearest lethal cell): one array lookup per disc, so
OMPL's validity checker stays cheap. The cover is conservative: the discs stick out about 0.03 m
beyond the long sides and up to 0.16 m beyond the short ends (`cover_overhang_m`), and the field
takes a cell diagonal off, so a grid clearance is a lower bound of the true one.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from zenav.common.grid import LETHAL, GridSpec

N_CIRCLES = 3


def disc_cover(length_m: float, width_m: float, n: int = N_CIRCLES) -> tuple[np.ndarray, float]:
    """(n,) disc centres along base_link x [m] and their common radius [m] covering the rectangle."""
    seg = length_m / n
    centres = -length_m / 2 + seg * (np.arange(n) + 0.5)
    return centres, math.hypot(seg / 2, width_m / 2)


def cover_overhang_m(length_m: float, width_m: float, n: int = N_CIRCLES) -> float:
    """[m] how far the disc cover reaches beyond the rectangle at most (at the short ends)."""
    centres, r = disc_cover(length_m, width_m, n)
    return float(centres[-1] + r - length_m / 2)


def distance_field(cost: np.ndarray, resolution_m: float) -> np.ndarray:
    """(H, W) float [m]: a lower bound of the distance from any point of each cell to the nearest
    lethal cell's nearest point.

    The exact transform measures centre to centre; a whole cell diagonal is taken off, half for the
    obstacle being anywhere in its lethal cell, half for the query point being anywhere in its own.
    """
    # imported here, not at the top: the controller and the summary use this module's rectangle
    # helpers alone and need not load scipy for them
    from scipy.ndimage import distance_transform_edt

    lethal = cost == LETHAL
    if not lethal.any():
        return np.full(cost.shape, 1e3)
    d = distance_transform_edt(~lethal, sampling=resolution_m) - resolution_m * math.sqrt(2.0)
    return np.maximum(d, 0.0)


def clearances_to_cells(poses: np.ndarray, cells: np.ndarray, grid: GridSpec, length_m: float,
                        width_m: float) -> np.ndarray:
    """(N,) footprint clearance [m] of (N, 3) poses to the lethal cells `cells` (M, 2) (column,
    row) alone: what GridFootprint.clearances gives on the distance field of just those cells, at
    the cost of N x discs x M distances instead of a whole-map transform (inf when M is 0; -1 for a
    pose whose cover leaves the grid). A new lethal cell only lowers clearances, so min() of the
    old clearances and this is the clearance on the grown map."""
    poses = np.atleast_2d(poses)
    centres, radius = disc_cover(length_m, width_m)
    out = np.full(len(poses), np.inf)
    if not len(cells):
        return out
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    cells = np.asarray(cells, dtype=float)
    for u in centres:
        q = grid.to_cell(np.column_stack((poses[:, 0] + c * u, poses[:, 1] + s * u)))
        gap = np.hypot(q[:, 0, None] - cells[None, :, 0], q[:, 1, None] - cells[None, :, 1]).min(axis=1)
        d = np.maximum(gap * grid.resolution_m - grid.resolution_m * math.sqrt(2.0), 0.0)
        d[~grid.inside(q[:, 0], q[:, 1])] = -1.0 + radius
        out = np.minimum(out, d)
    return out - radius


class GridFootprint:
    """Footprint clearance over one distance field; `clearance(x, y, yaw)` is the hot call."""

    def __init__(self, dist: np.ndarray, grid: GridSpec, length_m: float, width_m: float):
        self.dist, self.grid = dist, grid
        self.centres, self.radius = disc_cover(length_m, width_m)
        self._centres = [float(u) for u in self.centres]
        self._ox, self._oy = grid.origin_xy
        self._inv = 1.0 / grid.resolution_m
        self._w, self._h = grid.width, grid.height

    @functools.cached_property
    def _rows(self) -> list[list[float]]:
        """The field as Python lists, faster per lookup than numpy scalars (docs/benchmarks.md);
        built on the first point query (a planning query), not for the vectorised checks."""
        return self.dist.tolist()

    def clearance(self, x: float, y: float, yaw: float) -> float:
        """[m] from the footprint (disc cover) to the nearest lethal cell; -1 off the grid."""
        c, s = math.cos(yaw), math.sin(yaw)
        x, y = (x - self._ox) * self._inv, (y - self._oy) * self._inv
        c, s = c * self._inv, s * self._inv
        rows, w, h = self._rows, self._w, self._h
        best = 1e9
        for u in self._centres:
            col, row = int(x + c * u), int(y + s * u)
            if not (0 <= col < w and 0 <= row < h):
                return -1.0
            d = rows[row][col]
            if d < best:
                best = d
        return best - self.radius

    def clearances(self, poses: np.ndarray) -> np.ndarray:
        """(N,) clearance [m] of (N, 3) poses (vectorised `clearance`)."""
        poses = np.atleast_2d(poses)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        out = np.full(len(poses), np.inf)
        for u in self.centres:
            cells = self.grid.to_cell(np.column_stack((poses[:, 0] + c * u, poses[:, 1] + s * u)))
            inside = self.grid.inside(cells[:, 0], cells[:, 1])
            d = np.full(len(poses), -1.0 + self.radius)
            d[inside] = self.dist[cells[inside, 1], cells[inside, 0]]
            out = np.minimum(out, d)
        return out - self.radius


def rectangle_corners(pose, length_m: float, width_m: float) -> np.ndarray:
    """(4, 2) world corners of the footprint at pose (x, y, yaw)."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = length_m / 2, width_m / 2
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    return local @ np.array([[c, s], [-s, c]]) + (x, y)


def points_in_rectangle(pts_base: np.ndarray, length_m: float, width_m: float, margin_m: float) -> np.ndarray:
    """(N,) bool: base-frame points (N, 2) inside the footprint grown by margin_m on every side."""
    return ((np.abs(pts_base[:, 0]) <= length_m / 2 + margin_m)
            & (np.abs(pts_base[:, 1]) <= width_m / 2 + margin_m))
