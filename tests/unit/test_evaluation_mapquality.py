"""common/evaluation/mapquality.py: the map-against-ground-truth figures and the forks test, on hand-made grids."""

import numpy as np
import pytest

from zenav.common.grid import FREE, OCCUPIED, UNKNOWN, GridSpec
from zenav.common.evaluation.mapquality import forks_figures, gt_window, occupancy_figures, solid_cells
from zenav.common.scenario.load import load
from zenav.common.scenario.world import ground_truth_grid, solids


def test_iou_counts_only_the_cells_the_lidar_saw():
    truth = np.zeros((10, 10), bool)
    truth[4:6, 2:8] = True  # a 2 x 6 block: 12 cells, 12 on its boundary
    occ = np.full((10, 10), UNKNOWN, np.int8)
    occ[0:4, :] = FREE
    occ[4, 2:8] = OCCUPIED  # the face the LiDAR saw; row 5 behind it stays unknown
    f = occupancy_figures(occ, truth)
    assert f["iou_seen"] == 1.0
    assert f["truth_cells_seen"] == 6 and f["missed_cells"] == 0 and f["false_occupied_cells"] == 0
    assert f["seen_share"] == pytest.approx(6 / 12)
    occ[3, 2] = OCCUPIED  # one false cell in front of the face
    occ[4, 7] = FREE  # one face cell seen as free
    f = occupancy_figures(occ, truth)
    assert f["false_occupied_cells"] == 1 and f["missed_cells"] == 1
    assert f["iou_seen"] == pytest.approx(5 / 7)


def test_the_mapper_grid_lines_up_with_the_ground_truth_grid_cell_for_cell():
    sc = load("default")
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    rows, cols = gt_window(grid, sc)
    truth = ground_truth_grid(sc, grid.resolution_m, (0.0, 0.3))
    assert (rows.stop - rows.start, cols.stop - cols.start) == truth.shape
    # the centre of ground-truth cell (r, c) is the centre of map cell (r + r0, c + c0)
    xy = grid.cell_center([cols.start + 7], [rows.start + 3])[0]
    assert xy == pytest.approx(((7 + 0.5) * grid.resolution_m, (3 + 0.5) * grid.resolution_m))
    with pytest.raises(ValueError, match="not on the ground-truth grid"):
        gt_window(GridSpec(0.05, (-0.51, -0.5), 400, 400), sc)


def test_solid_cells_agree_with_the_ground_truth_grid():
    sc = load("forks")
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    forks = [s for s in solids(sc) if "_fork_" in s.name]
    cols, rows = solid_cells(forks, grid)
    assert len(cols) > 20
    r, c = gt_window(grid, sc)
    lo, hi = forks[0].z_range
    truth = ground_truth_grid(sc, grid.resolution_m, (lo, hi))
    mask = np.zeros(grid.shape, bool)
    mask[rows, cols] = True
    assert np.all(truth[mask[r, c]])  # every fork cell is an obstacle cell at the forks' height


def test_forks_figures_need_every_cell_marked_before_the_robot_is_near():
    cells_xy = np.array([[5.0, 0.0], [5.0, 1.0]])
    gt_ticks = np.arange(0, 100)
    gt_xy = np.column_stack((np.linspace(0.0, 4.5, 100), np.zeros(100)))  # drives to (4.5, 0)
    first_near = int(np.argmax(np.hypot(gt_xy[:, 0] - 5.0, gt_xy[:, 1]) <= 1.0))
    map_ticks = np.array([10, first_near - 1, first_near + 5])
    early = np.array([[OCCUPIED, FREE], [OCCUPIED, OCCUPIED], [OCCUPIED, OCCUPIED]])
    f = forks_figures(map_ticks, early, gt_ticks, gt_xy, cells_xy)
    assert f["all_marked_before_near"] and f["fork_cells_marked_before_near"] == 2
    late = np.array([[OCCUPIED, FREE], [OCCUPIED, FREE], [OCCUPIED, OCCUPIED]])
    f = forks_figures(map_ticks, late, gt_ticks, gt_xy, cells_xy)
    # (5, 1) is 1.1 m from the closest approach: never near, marked at all, so in time
    assert f["all_marked_before_near"] and f["closest_approach_m"] == pytest.approx(0.5)
    never = np.array([[FREE, FREE], [FREE, OCCUPIED], [FREE, OCCUPIED]])
    f = forks_figures(map_ticks, never, gt_ticks, gt_xy, cells_xy)
    assert not f["all_marked_before_near"] and f["fork_cells_marked"] == 1
