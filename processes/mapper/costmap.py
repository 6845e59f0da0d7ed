"""The costmap: Nav2-style inflation of the lethal cells, over the whole grid or kept up to date in
tiles around the cells whose lethal state changed.

Costs (int8): 100 lethal, 99 within the inscribed radius, decaying as 98 exp(-k (d - r_in)) out to
the inflation radius, 0 beyond; -1 (unknown) where a cell was never observed and has no cost.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from zenav.common.grid import INSCRIBED, LETHAL, MAX_DECAY, UNKNOWN, GridSpec

TILE = 32  # [cells] costmap recompute unit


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


class TiledInflation:
    """Recomputes a costmap in the tiles within reach of cells whose lethal state flipped.

    The distance transform runs over a block of tiles plus a halo of one reach (how far a lethal
    cell's cost spreads), which holds every lethal cell whose cost can reach into the block, so the
    result equals a whole-map inflation there; the cost of an update depends on the flips, not on
    the map's area.
    """

    def __init__(self, grid: GridSpec, inscribed_m: float, inflation_radius_m: float, cost_scaling: float):
        self.grid, self.inscribed_m = grid, inscribed_m
        self.inflation_radius_m, self.cost_scaling = inflation_radius_m, cost_scaling
        r = inflation_radius_m / grid.resolution_m
        self.reach = int(math.ceil(r)) + 1  # [cells] a lethal cell's cost reaches this far
        self.tile = max(TILE, self.reach)

    def recompute(self, cost: np.ndarray, lethal: np.ndarray, observed: np.ndarray,
                  flipped: np.ndarray) -> int:
        """Rewrite `cost` (H, W) in place in every tile within reach of the flat cells `flipped`,
        from the lethal mask and the observed mask (H, W); returns the number of tiles."""
        tiles = self._tiles_near(flipped)
        for r0, c0, r1, c1 in self._blocks(tiles):
            cost[r0:r1, c0:c1] = self._block_cost(lethal, observed, r0, c0, r1, c1)
        return len(tiles)

    def _tiles_near(self, flipped: np.ndarray) -> set[tuple[int, int]]:
        """(tile row, tile col) of every tile within reach of a flat cell in `flipped`."""
        g, T, reach = self.grid, self.tile, self.reach
        rows, cols = np.divmod(flipped, g.width)
        tiles = set()
        for dr in (-reach, 0, reach):
            for dc in (-reach, 0, reach):
                rr, cc = np.clip(rows + dr, 0, g.height - 1), np.clip(cols + dc, 0, g.width - 1)
                tiles.update(zip((rr // T).tolist(), (cc // T).tolist()))
        return tiles

    def _blocks(self, tiles: set[tuple[int, int]]) -> list[tuple[int, int, int, int]]:
        """(r0, c0, r1, c1) cell blocks to recompute: the tiles' bounding box when they fill at least
        half of it (a scan's flips are usually a cluster: the halo is then paid once, not per tile),
        else each tile."""
        g, T = self.grid, self.tile
        trs, tcs = [t[0] for t in tiles], [t[1] for t in tiles]
        box = (max(trs) - min(trs) + 1) * (max(tcs) - min(tcs) + 1)
        if box <= 2 * len(tiles):
            return [(min(trs) * T, min(tcs) * T,
                     min((max(trs) + 1) * T, g.height), min((max(tcs) + 1) * T, g.width))]
        return [(tr * T, tc * T, min(tr * T + T, g.height), min(tc * T + T, g.width)) for tr, tc in tiles]

    def _block_cost(self, lethal: np.ndarray, observed: np.ndarray,
                    r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        """int8 cost of the cells [r0:r1, c0:c1], from the lethal cells of the block and its halo."""
        g, reach = self.grid, self.reach
        sr0, sc0 = max(r0 - reach, 0), max(c0 - reach, 0)
        sr1, sc1 = min(r1 + reach, g.height), min(c1 + reach, g.width)
        src = lethal[sr0:sr1, sc0:sc1]
        inner = (slice(r0 - sr0, r1 - sr0), slice(c0 - sc0, c1 - sc0))
        if src.any():
            dist = distance_transform_edt(~src, sampling=g.resolution_m)[inner]
            cost = cost_of_distance(dist, src[inner], self.inscribed_m, self.inflation_radius_m,
                                    self.cost_scaling)
        else:
            cost = np.zeros((r1 - r0, c1 - c0), np.int8)
        cost[~observed[r0:r1, c0:c1] & (cost == 0)] = UNKNOWN
        return cost
