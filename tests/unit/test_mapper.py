"""processes/mapper/shell.py: the exact grid walk against brute-force sampling, log-odds, inflation."""

import math

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from zenav.common.grid import INSCRIBED, LETHAL, MAX_DECAY, UNKNOWN, GridSpec, costmap_threshold
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.shell import MapperCore, beam_cells, inflate, lidar_pose

SAMPLE_STEP = 1e-4  # [cells] brute-force sampling step along each segment


def sampled_cells(origin, end) -> set[tuple[int, int]]:
    """Brute force: the cells of points every SAMPLE_STEP cells along the segment, ends included."""
    length = float(np.linalg.norm(end - origin))
    n = max(1, int(math.ceil(length / SAMPLE_STEP)))
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    cells = np.floor(origin + t * (end - origin)).astype(np.int64)
    change = np.ones(len(cells), bool)
    change[1:] = np.any(cells[1:] != cells[:-1], axis=1)
    return {(int(c), int(r)) for c, r in cells[change]}


def length_inside_cell(origin, end, cell) -> float:
    """Length [cells] of the segment inside the closed unit square `cell` (Liang-Barsky clipping)."""
    d = end - origin
    t0, t1 = 0.0, 1.0
    for axis in (0, 1):
        lo, hi = cell[axis], cell[axis] + 1
        if d[axis] == 0:
            if not lo <= origin[axis] <= hi:
                return 0.0
            continue
        a, b = (lo - origin[axis]) / d[axis], (hi - origin[axis]) / d[axis]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    return max(0.0, t1 - t0) * float(np.linalg.norm(d))


def walk(origin, ends):
    beam, cols, rows, last = beam_cells(np.asarray(origin, float), np.asarray(ends, float))
    return beam, np.column_stack((cols, rows)), last


def check_against_brute_force(origin, end, corner_tolerance: float):
    beam, cells, last = walk(origin, end[None])
    got = [(int(c), int(r)) for c, r in cells]
    expected = sampled_cells(origin, end)
    assert expected <= set(got), f"{origin}->{end}: walk misses {expected - set(got)}"
    for extra in set(got) - expected:  # only cells the sampling stepped over at a corner
        assert length_inside_cell(origin, end, extra) <= corner_tolerance, (origin, end, extra)
    assert len(got) == len(set(got))  # no cell twice
    assert got[0] == tuple(np.floor(origin).astype(int))
    assert got[-1] == tuple(np.floor(end).astype(int))
    assert last.tolist() == [False] * (len(got) - 1) + [True]
    return got


def test_beam_cells_matches_brute_force_sampling_on_500_random_segments():
    rng = np.random.default_rng(5)
    origins = rng.uniform(-8, 8, (500, 2))
    ends = origins + rng.uniform(-3, 3, (500, 2))
    for origin, end in zip(origins, ends):
        got = check_against_brute_force(origin, end, corner_tolerance=2 * SAMPLE_STEP)
        steps = np.abs(np.diff(np.array(got), axis=0))
        # no exact grid vertex is hit by random floats: each step crosses exactly one grid line
        assert np.all(steps.sum(axis=1) == 1)


def test_beam_cells_walks_many_beams_at_once_like_one_at_a_time():
    rng = np.random.default_rng(6)
    origin = np.array([10.3, 20.7])
    ends = origin + rng.uniform(-15, 15, (200, 2))
    beam, cells, last = walk(origin, ends)
    assert np.array_equal(np.unique(beam), np.arange(200))
    assert np.all(np.diff(beam) >= 0)
    for i in range(200):
        _, alone, alone_last = walk(origin, ends[i:i + 1])
        assert np.array_equal(cells[beam == i], alone)
        assert np.array_equal(last[beam == i], alone_last)


@pytest.mark.parametrize("origin, end", [
    ((0.5, 3.5), (9.5, 3.5)),  # along a row
    ((9.5, 3.5), (0.5, 3.5)),
    ((2.25, 0.75), (2.25, 8.25)),  # along a column
    ((2.25, 8.25), (2.25, -4.25)),
    ((0.5, 3.0), (9.5, 3.0)),  # exactly on a grid line
    ((-3.7, -2.2), (4.1, -2.2)),  # negative coordinates
])
def test_beam_cells_on_axis_aligned_segments(origin, end):
    origin, end = np.array(origin), np.array(end)
    got = check_against_brute_force(origin, end, corner_tolerance=0.0)
    assert len(got) == int(abs(np.floor(end) - np.floor(origin)).sum()) + 1


@pytest.mark.parametrize("origin, end", [
    ((0.5, 0.5), (5.5, 5.5)),  # through the vertices (1, 1), (2, 2), ...
    ((5.5, 5.5), (0.5, 0.5)),
    ((0.5, 5.5), (5.5, 0.5)),
    ((-2.5, 1.5), (1.5, -2.5)),
    ((0.0, 0.0), (4.1, 2.05)),  # slope 1/2 from a vertex through (2, 1)
])
def test_beam_cells_on_diagonals_through_grid_vertices(origin, end):
    origin, end = np.array(origin, float), np.array(end, float)
    # a cell touched only at a vertex is the one ambiguity allowed
    got = check_against_brute_force(origin, end, corner_tolerance=1e-9)
    steps = np.abs(np.diff(np.array(got), axis=0))
    assert np.all(steps.max(axis=1) == 1)  # connected: at most one cell in each axis per step


def test_beam_cells_of_a_zero_length_beam_is_its_cell():
    beam, cells, last = walk((3.3, 4.4), [[3.3, 4.4], [3.9, 4.1]])
    assert beam.tolist() == [0, 1]
    assert cells.tolist() == [[3, 4], [3, 4]]
    assert last.tolist() == [True, True]


NO_MATCHING = MapperParams(match_window_m=0.0)  # the pose given is the pose used


def small_core(params=NO_MATCHING, size_m=10.0):
    grid = GridSpec(params.resolution_m, (0.0, 0.0), int(size_m / params.resolution_m),
                    int(size_m / params.resolution_m))
    return MapperCore(params, grid, RobotParams().inscribed_radius_m)


def ring_scan(n: int, radius: float):
    angles = np.linspace(-math.pi, math.pi, n, endpoint=False)
    return angles, np.full(n, radius)


def test_log_odds_are_clamped_at_l_min_and_l_max_after_many_updates():
    p = NO_MATCHING
    core = small_core(p)
    angles, ranges = ring_scan(360, 3.0)
    for _ in range(50):
        core.update((5.01, 5.02, 0.0), angles, ranges, 20.0)
    L = core.log_odds
    assert L.max() == np.float32(p.l_max)
    assert L.min() == np.float32(p.l_min)
    assert np.all((L >= p.l_min) & (L <= p.l_max))
    r = 3.0 + p.hit_offset_m  # a return marks the cell just behind the face it hit
    hit_cells = core.grid.to_cell(np.column_stack((5.01 + r * np.cos(angles), 5.02 + r * np.sin(angles))))
    assert np.all(L[hit_cells[:, 1], hit_cells[:, 0]] == np.float32(p.l_max))
    col, row = core.grid.to_cell(np.array([[5.01, 5.02]]))[0]
    assert L[row, col] == np.float32(p.l_min)  # the robot's own cell, crossed by every beam
    assert core.updates == 50


def test_one_update_adds_l_hit_at_the_end_and_l_miss_along_the_beam():
    p = NO_MATCHING
    core = small_core(p)
    core.update((1.01, 1.01, 0.0), np.array([0.0]), np.array([2.0]), 20.0)
    row = core.grid.to_cell(np.array([[1.01, 1.01]]))[0, 1]
    line = core.log_odds[row]
    end_col = core.grid.to_cell(np.array([[3.01, 1.01]]))[0, 0]
    start_col = core.grid.to_cell(np.array([[1.01, 1.01]]))[0, 0]
    assert line[end_col] == np.float32(p.l_hit)
    assert np.all(line[start_col:end_col] == np.float32(p.l_miss))
    assert np.all(line[end_col + 1:] == 0) and np.all(line[:start_col] == 0)
    assert core.occupancy()[row, end_col] == 100
    assert core.occupancy()[row, start_col] == 0
    assert core.occupancy()[row + 5, start_col] == UNKNOWN


@pytest.mark.parametrize("no_return", [math.inf, 20.0, 25.0])
def test_max_range_returns_clear_but_do_not_mark(no_return):
    core = small_core(size_m=30.0)
    angles = np.linspace(-0.5, 0.5, 21)
    core.update((2.01, 15.01, 0.0), angles, np.full(21, no_return), 20.0)
    assert not np.any(core.log_odds > 0)
    assert not core.lethal.any()
    assert not np.any(core.occupancy() == 100)
    assert np.count_nonzero(core.log_odds < 0) > 20 * 21 * 0.05 / 0.05
    # cleared out to range_max along the centre beam
    row = core.grid.to_cell(np.array([[2.01, 15.01]]))[0, 1]
    far = core.grid.to_cell(np.array([[21.9, 15.01]]))[0, 0]
    assert core.log_odds[row, far] < 0
    assert core.log_odds[row, far + 4] == 0


def test_nan_ranges_are_ignored():
    core = small_core()
    core.update((5.01, 5.01, 0.0), np.array([0.0, 1.0]), np.array([math.nan, math.nan]), 20.0)
    assert not core.log_odds.any() and not core.observed.any()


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


def test_lidar_pose_composes_the_mount_offset_in_the_base_frame():
    x, y, yaw = lidar_pose((1.0, 2.0, math.pi / 2), (0.3, 0.1, 0.2))
    assert (x, y, yaw) == pytest.approx((0.9, 2.3, math.pi / 2), abs=1e-12)
