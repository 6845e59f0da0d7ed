"""Localising against a prior map with mapping off: the mapper's core when the scenario names one
(mapper.prior_map, `zenav run --map`).

The static layer is the prior map and never changes: it is the map the mapper publishes, and the
scans are matched against its occupied cells by the core's own matcher (set_match_occupied once). The costmap is the prior's
lethal cells plus a live obstacle layer, the log-odds of the current scans alone (a hit marks a cell,
a beam through it clears it again, as Nav2's obstacle layer does), inflated as when mapping.
"""

from __future__ import annotations

import numpy as np

from zenav.common.grid import OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams
from zenav.processes.mapper.core import MapperCore
from zenav.processes.mapper.costmap import inflate
from zenav.processes.mapper.raytrace import Sweep, apply_log_odds, split_hits, sweep_cells


class PriorMapperCore(MapperCore):
    """MapperCore over a fixed static layer `prior` (int8 (H, W) on `grid`: 100 occupied, 0 free,
    -1 unknown); `log_odds` holds only the live obstacle layer.

    A cell is lethal when the prior, the live layer or the 3D layer says so, and observed when the
    prior knows it or a scan has crossed it.
    """

    def __init__(self, params: MapperParams, grid: GridSpec, inscribed_m: float,
                 band_m: tuple[float, float] | None, prior: np.ndarray):
        super().__init__(params, grid, inscribed_m, band_m)
        if prior.shape != grid.shape:
            raise ValueError(f"prior map {prior.shape} is not on the grid {grid.shape}")
        self.prior_lethal = prior == OCCUPIED
        self.occ = prior.astype(np.int8, copy=True)
        self.observed = prior != UNKNOWN
        self.lethal = self.prior_lethal.copy()
        self.cost = inflate(self.lethal, grid.resolution_m, inscribed_m, params.inflation_radius_m,
                            params.cost_scaling)
        self.cost[~self.observed & (self.cost == 0)] = UNKNOWN
        self.set_match_occupied(self.prior_lethal)
        # what a beam without a return stops at (a dropout does not clear through a wall): the
        # live layer, with the prior's walls held at the top
        self._blocking = np.where(self.prior_lethal, params.l_max, 0.0).astype(np.float32)

    def insert(self, sweep: Sweep) -> None:
        """A fitted sweep into the live obstacle layer and the costmap, only when its pose is
        trusted (as when mapping: an untrusted sweep changes nothing and is counted); the static
        layer (the map) and what the matcher scores against stay as they are."""
        if not sweep.trusted:
            self.counts["untrusted"] += 1
            return
        hits, free = split_hits(*sweep_cells(self.grid, self._blocking, self.threshold, sweep), self._hit2d)
        L = self.log_odds.reshape(-1)
        apply_log_odds(L, hits, free, self.params)
        touched = np.concatenate((free, hits))
        self._blocking.reshape(-1)[touched] = np.where(self.prior_lethal.reshape(-1)[touched],
                                                       self.params.l_max, L[touched])
        self.observed.reshape(-1)[touched] = True
        self.updates += 1
        self.counts["inserted"] += 1
        self._refresh(touched)

    def _refresh(self, flat: np.ndarray) -> None:
        """lethal and the costmap up to date at the cells `flat`; occ (the prior) is not touched."""
        lethal_now = (self.prior_lethal.reshape(-1)[flat] | (self.log_odds.reshape(-1)[flat] > self.threshold)
                      | self.lethal3d.reshape(-1)[flat])
        lethal = self.lethal.reshape(-1)
        flipped = flat[lethal_now != lethal[flat]]
        lethal[flat] = lethal_now
        cost = self.cost.reshape(-1)
        cost[flat[self.observed.reshape(-1)[flat] & (cost[flat] == UNKNOWN)]] = 0
        self.cost_tiles = 0
        if len(flipped):
            self.cost_tiles = self._inflation.recompute(self.cost, self.lethal, self.observed, flipped)

    def live_lethal(self) -> np.ndarray:
        """bool (H, W): the cells the live obstacle layer holds as lethal now."""
        return self.log_odds > self.threshold
