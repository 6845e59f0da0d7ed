"""processes/mapper/costmap.py: inflation against an exact distance transform, and the costmap kept in
place in tiles (through MapperCore) against a whole-map inflation."""

import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from zenav.common.grid import INSCRIBED, LETHAL, MAX_DECAY, OCCUPIED, UNKNOWN, GridSpec, costmap_threshold
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.core import MapperCore
from zenav.processes.mapper.costmap import inflate

NO_MATCHING = MapperParams(match_window_m=0.0)  # the pose given is the pose used
BAND = (0.05, 0.28)  # [m] floor clearance .. robot top


def small_core(params=NO_MATCHING, size_m=10.0, band_m=None):
    n = int(size_m / params.resolution_m)
    grid = GridSpec(params.resolution_m, (0.0, 0.0), n, n)
    return MapperCore(params, grid, RobotParams().inscribed_radius_m, band_m)


def test_inflating_its_own_lethal_cells_gives_the_same_costmap():
    rng = np.random.default_rng(8)
    p, r = MapperParams(), RobotParams()
    lethal = rng.random((120, 160)) < 0.01
    lethal[40:45, 10:150] = True
    cost = inflate(lethal, p.resolution_m, r.inscribed_radius_m, p.inflation_radius_m, p.cost_scaling)
    again = inflate(cost == LETHAL, p.resolution_m, r.inscribed_radius_m, p.inflation_radius_m,
                    p.cost_scaling)
    assert np.array_equal(again, cost)
    assert np.array_equal(cost == LETHAL, lethal)


def reference_costmap(core) -> np.ndarray:
    """One whole-map inflation of the map's lethal cells, unknown where never observed and free."""
    p = core.params
    lethal = core.occupancy() == 100
    cost = inflate(lethal, p.resolution_m, core.inscribed_m, p.inflation_radius_m, p.cost_scaling)
    cost[~core.observed & (cost == 0)] = UNKNOWN
    return cost


def test_costmap_after_1000_identical_updates_is_one_inflation_of_the_final_lethal_mask():
    core = small_core(size_m=4.0)
    angles = np.linspace(-math.pi, math.pi, 60, endpoint=False)
    ranges = np.where(np.abs(angles) < 1.0, 1.2, np.inf)  # a wall arc ahead, open elsewhere
    core.update((2.01, 2.01, 0.0), angles, ranges, 1.8)
    first = core.costmap().copy()
    for _ in range(999):
        core.update((2.01, 2.01, 0.0), angles, ranges, 1.8)
    final = core.costmap()
    assert np.array_equal(final, reference_costmap(core))
    assert np.array_equal(final, first)  # the obstacles did not grow
    assert np.count_nonzero(final == LETHAL) == np.count_nonzero(core.occupancy() == 100) > 10


def box_world_ranges(pose, angles, boxes, half: float, range_max: float) -> np.ndarray:
    """Ranges [m] from pose along each beam to the nearest axis-aligned square box, inf if none."""
    x, y, yaw = pose
    d = np.column_stack((np.cos(yaw + angles), np.sin(yaw + angles)))
    best = np.full(len(angles), np.inf)
    for cx, cy in boxes:
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (np.array([cx - half, cy - half]) - (x, y)) / d
            t2 = (np.array([cx + half, cy + half]) - (x, y)) / d
        t_in = np.nanmax(np.minimum(t1, t2), axis=1)
        t_out = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (t_in <= t_out) & (t_in > 0)
        best = np.where(hit, np.minimum(best, t_in), best)
    best[best > range_max] = np.inf
    return best


def test_incremental_costmap_equals_a_whole_map_inflation_after_every_update():
    rng = np.random.default_rng(12)
    core = small_core(MapperParams(), size_m=12.0)  # scan matching on: the pose used may move
    boxes = rng.uniform(1.0, 11.0, (12, 2))
    angles = np.linspace(-math.radians(135), math.radians(135), 181)
    for k in range(40):
        pose = (*rng.uniform(1.0, 11.0, 2), rng.uniform(-math.pi, math.pi))
        ranges = box_world_ranges(pose, angles, boxes, 0.3, 6.0) + rng.normal(0, 0.01, len(angles))
        if k == 20:  # the boxes move: lethal cells turn free again
            boxes = rng.uniform(1.0, 11.0, (12, 2))
        core.update(pose, angles, ranges, 6.0)
        assert np.array_equal(core.costmap(), reference_costmap(core)), k
        assert np.array_equal(core.costmap(), core.costmap_from_scratch())
    assert np.count_nonzero(core.costmap() == LETHAL) > 50


def test_inscribed_cells_are_99_and_cost_decays_monotonically_with_distance():
    p, r = MapperParams(), RobotParams()
    lethal = np.zeros((81, 81), bool)
    lethal[40, 40] = True
    cost = inflate(lethal, p.resolution_m, r.inscribed_radius_m, p.inflation_radius_m, p.cost_scaling)
    rows, cols = np.indices(lethal.shape)
    dist = np.hypot(rows - 40, cols - 40) * p.resolution_m
    assert cost[40, 40] == LETHAL
    inscribed = (dist > 0) & (dist <= r.inscribed_radius_m)
    assert inscribed.sum() > 50 and np.all(cost[inscribed] == INSCRIBED)
    beyond = dist > p.inflation_radius_m
    assert np.all(cost[beyond] == 0)
    decay = (dist > r.inscribed_radius_m) & ~beyond
    assert np.all((cost[decay] > 0) & (cost[decay] <= MAX_DECAY))
    order = np.argsort(dist.ravel(), kind="stable")
    assert np.all(np.diff(cost.ravel()[order].astype(int)) <= 0)
    for d, c in zip(dist[decay], cost[decay]):
        assert c == costmap_threshold(d, r.inscribed_radius_m, p.cost_scaling)


def test_inflation_distance_agrees_with_an_exact_distance_transform():
    p, r = MapperParams(), RobotParams()
    rng = np.random.default_rng(9)
    lethal = rng.random((60, 60)) < 0.005
    cost = inflate(lethal, p.resolution_m, r.inscribed_radius_m, p.inflation_radius_m, p.cost_scaling)
    lc = np.argwhere(lethal)
    cells = np.indices(lethal.shape).reshape(2, -1).T
    d = np.min(np.linalg.norm(cells[:, None, :] - lc[None], axis=2), axis=1).reshape(lethal.shape)
    d *= p.resolution_m
    assert np.allclose(distance_transform_edt(~lethal, sampling=p.resolution_m), d)
    assert np.all(cost[(d > 0) & (d <= r.inscribed_radius_m)] == INSCRIBED)
    assert np.all(cost[d > p.inflation_radius_m] == 0)


def test_empty_map_inflates_to_zero_cost():
    assert not inflate(np.zeros((5, 5), bool), 0.05, 0.25, 0.9, 5.0).any()


def test_an_update_recomputes_cost_only_in_tiles_near_changed_cells():
    core = small_core(MapperParams(), 30.0, BAND)  # 600 x 600 cells: 19 x 19 tiles
    core.update((15.01, 15.01, 0.0), np.array([0.0]), np.array([1.0]), 20.0)
    assert core.cost_tiles <= 4  # one new lethal cell: its tile and the neighbours within reach
    core.update((15.01, 15.01, 0.0), np.array([0.0]), np.array([1.0]), 20.0)
    assert core.cost_tiles == 0  # nothing flipped
    assert np.array_equal(core.costmap(), core.costmap_from_scratch())


def test_costmap_after_1000_updates_of_a_moving_robot_is_one_inflation_of_the_final_map():
    rng = np.random.default_rng(21)
    p = MapperParams(match_window_m=0.0)  # exact poses: nothing to correct, no search to pay for
    core = MapperCore(p, GridSpec(p.resolution_m, (0.0, 0.0), 160, 160), RobotParams().inscribed_radius_m)
    boxes = rng.uniform(1.0, 7.0, (8, 2))
    angles = np.linspace(-2.3, 2.3, 31)
    for k in range(1000):
        a = 2 * math.pi * k / 250
        pose = (4.0 + 2.5 * math.cos(a), 4.0 + 2.5 * math.sin(a), a + math.pi / 2)
        rel = boxes - pose[:2]
        world = pose[2] + angles
        along = rel @ np.vstack((np.cos(world), np.sin(world)))
        perp2 = (rel ** 2).sum(1)[:, None] - along ** 2
        r = np.where((along > 0) & (perp2 < 0.09), along - np.sqrt(np.maximum(0.09 - perp2, 0)), np.inf)
        core.update(pose, angles, r.min(axis=0) + rng.normal(0, 0.01, len(angles)), 4.0)
    assert core.updates == 1000
    occ = core.occupancy()
    expected = inflate(occ == OCCUPIED, p.resolution_m, core.inscribed_m, p.inflation_radius_m, p.cost_scaling)
    expected[(occ == UNKNOWN) & (expected == 0)] = UNKNOWN
    assert np.array_equal(core.costmap(), expected)
    assert (occ == OCCUPIED).sum() > 50


