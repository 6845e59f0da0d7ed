"""common/footprint.py: the rotated rectangle's clearance on the grid, against the exact distance to
every lethal cell's square (common/evaluation/navigation.py, itself checked against a sampled
boundary); clearance to a few new cells exactly as a fresh distance field gives it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zenav.common.evaluation.navigation import footprint_clearance_to_boxes
from zenav.common.footprint import clearances_to_cells, cover_overhang_m, rectangle_corners
from zenav.common.grid import LETHAL

from tests.unit.planner_maps import RES, ROBOT, empty_grid, fill, footprint


def exact_clearance(pose, cost, grid) -> float:
    """Brute force: distance from the rotated rectangle to every lethal cell's square."""
    rows, cols = np.nonzero(cost == LETHAL)
    lo = np.column_stack((cols, rows)) * grid.resolution_m + grid.origin_xy
    squares = [np.array([[x, y], [x + RES, y], [x + RES, y + RES], [x, y + RES]]) for x, y in lo]
    return float(footprint_clearance_to_boxes(np.array([pose]), ROBOT.length_m, ROBOT.width_m, squares)[0])


def test_rotating_the_footprint_changes_whether_a_cell_is_hit():
    cost, grid = empty_grid()
    fill(cost, grid, 4.36, 4.39, 3.0, 3.04)  # one cell, its near edge 0.35 m ahead of (4, 3.025)
    fp = footprint(cost, grid)
    assert fp.clearance(4.0, 3.025, 0.0) < 0  # along the 0.73 m length: inside
    assert fp.clearance(4.0, 3.025, math.pi / 2) > 0  # across the 0.50 m width: clear
    assert exact_clearance((4.0, 3.025, 0.0), cost, grid) == 0.0
    assert exact_clearance((4.0, 3.025, math.pi / 2), cost, grid) == pytest.approx(0.35 - 0.2495)


def test_grid_clearance_is_never_optimistic_and_at_most_a_cover_and_a_cell_pessimistic():
    cost, grid = empty_grid((4.0, 4.0))
    cost[:] = 0  # no walls: one block only keeps the brute force small
    fill(cost, grid, 1.8, 2.2, 1.0, 1.3)
    fp = footprint(cost, grid)
    rng = np.random.default_rng(3)
    excess = cover_overhang_m(ROBOT.length_m, ROBOT.width_m)  # the discs' reach beyond the ends
    assert 0.1 < excess < 0.2
    for _ in range(60):
        pose = (rng.uniform(1.0, 3.0), rng.uniform(1.6, 3.0), rng.uniform(-math.pi, math.pi))
        grid_c, exact = fp.clearance(*pose), exact_clearance(pose, cost, grid)
        assert grid_c <= exact + 1e-9
        assert grid_c >= exact - excess - RES * math.sqrt(2) - 1e-9
    poses = np.array([(2.0, 2.0, 0.3), (1.5, 2.5, -1.0)])
    assert np.allclose(fp.clearances(poses), [fp.clearance(*p) for p in poses])


def test_box_distance_matches_a_sampled_boundary():
    box = rectangle_corners((3.0, 1.0, 0.4), 1.0, 0.6)
    pose = (1.6, 1.9, 1.1)
    d = footprint_clearance_to_boxes(np.array([pose]), ROBOT.length_m, ROBOT.width_m, [box])[0]
    robot = rectangle_corners(pose, ROBOT.length_m, ROBOT.width_m)

    def boundary(c):
        t = np.linspace(0, 1, 400)[:, None]
        return np.vstack([a + t * (b - a) for a, b in zip(c, np.roll(c, -1, axis=0))])

    a, b = boundary(robot), boundary(box)
    sampled = np.min(np.linalg.norm(a[:, None] - b[None], axis=2))
    assert d == pytest.approx(sampled, abs=5e-3)
    assert footprint_clearance_to_boxes(np.array([(3.0, 1.0, 0.0)]), 0.7, 0.5, [box])[0] == 0.0


def test_clearance_to_new_cells_updates_a_plan_exactly_as_a_fresh_field_would():
    rng = np.random.default_rng(3)
    cost, grid = empty_grid()
    poses = np.column_stack((rng.uniform(0.5, 7.5, 300), rng.uniform(0.5, 5.5, 300), rng.uniform(-3, 3, 300)))
    poses[:5, :2] = (-1.0, 3.0)  # the cover leaves the grid: -1, as on the field
    old = footprint(cost, grid).clearances(poses)
    grown = cost.copy()
    for _ in range(5):
        fill(grown, grid, *sorted(rng.uniform(0.5, 7.5, 2)), *sorted(rng.uniform(0.5, 5.5, 2)))
    rows, cols = np.nonzero((grown == LETHAL) & (cost != LETHAL))
    near = clearances_to_cells(poses, np.column_stack((cols, rows)), grid, ROBOT.length_m, ROBOT.width_m)
    assert np.allclose(np.minimum(old, near), footprint(grown, grid).clearances(poses))
    assert np.all(np.minimum(old, near)[:5] == -1.0)
    assert np.all(clearances_to_cells(poses, np.zeros((0, 2)), grid, ROBOT.length_m, ROBOT.width_m) == np.inf)
