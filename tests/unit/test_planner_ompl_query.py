"""processes/planner/ompl_query.py: the clearance objective makes RRT* pay length for room."""

from __future__ import annotations

import numpy as np
from ompl import util as ou

from zenav.common.scenario.params import PlannerParams
from zenav.processes.planner.core import plan_path

from tests.unit.planner_maps import empty_grid, fill, footprint


def test_the_clearance_objective_trades_length_for_room_around_a_corner():
    """RRT* with path length alone hugs the wall's end; with the costmap cost it keeps off it."""
    cost, grid = empty_grid()
    fill(cost, grid, 3.8, 4.2, 0.0, 3.2)  # a wall from the south, open above y = 3.2
    fp = footprint(cost, grid)
    start, goal = (1.5, 1.5, 0.0), (6.5, 1.5, 0.0)
    found = {}
    for weight in (0.0, 4.0):
        ou.RNG.setSeed(11)
        params = PlannerParams(planner="rrtstar", check_budget=30000, clearance_cost_weight=weight)
        path, info = plan_path(fp, start, goal, params)
        assert path is not None, info
        found[weight] = path
    near = {w: float(p[:, 3].min()) for w, p in found.items()}
    length = {w: float(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).sum()) for w, p in found.items()}
    assert near[4.0] > near[0.0] + 0.1, near
    assert length[4.0] > length[0.0], length  # the room is paid for in length
