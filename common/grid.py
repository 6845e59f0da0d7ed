"""The grid shared by mapper and planner: world <-> cell, row 0 at origin_y (ROS OccupancyGrid)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# OccupancyGrid cell values
UNKNOWN = -1
FREE = 0
OCCUPIED = 100
# costmap values (Nav2's scale compressed into int8's 0..100)
LETHAL = 100
INSCRIBED = 99
MAX_DECAY = 98


@dataclass(frozen=True)
class GridSpec:
    resolution_m: float
    origin_xy: tuple[float, float]  # [m] world position of cell (0, 0)'s outer corner
    width: int  # cells along x
    height: int  # cells along y

    @classmethod
    def covering(cls, size_xy_m: tuple[float, float], resolution_m: float, margin_m: float = 0.5):
        """A grid over [-margin, sx + margin] x [-margin, sy + margin]."""
        w = int(math.ceil((size_xy_m[0] + 2 * margin_m) / resolution_m))
        h = int(math.ceil((size_xy_m[1] + 2 * margin_m) / resolution_m))
        return cls(resolution_m, (-margin_m, -margin_m), w, h)

    @classmethod
    def of_message(cls, msg) -> GridSpec:
        info = msg.info
        return cls(float(info.resolution), (float(info.origin.position.x), float(info.origin.position.y)),
                   int(info.width), int(info.height))

    @property
    def shape(self) -> tuple[int, int]:
        return self.height, self.width

    def to_cell_float(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) world [m] -> continuous cell coordinates (column, row) in units of cells."""
        return (np.asarray(xy, dtype=float) - self.origin_xy) / self.resolution_m

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) world [m] -> integer (column, row); may be outside the grid."""
        return np.floor(self.to_cell_float(xy)).astype(np.int64)

    def cell_center(self, cols, rows) -> np.ndarray:
        return np.column_stack(((np.asarray(cols) + 0.5) * self.resolution_m + self.origin_xy[0],
                                (np.asarray(rows) + 0.5) * self.resolution_m + self.origin_xy[1]))

    def inside(self, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return (cols >= 0) & (cols < self.width) & (rows >= 0) & (rows < self.height)


def costmap_threshold(distance_m: float, inscribed_m: float, cost_scaling: float) -> int:
    """The costmap value of a cell `distance_m` from the nearest lethal cell (inverse of inflation)."""
    if distance_m <= 0:
        return LETHAL
    if distance_m <= inscribed_m:
        return INSCRIBED
    return int(math.floor(MAX_DECAY * math.exp(-cost_scaling * (distance_m - inscribed_m))))
