"""processes/mapper/raytrace.py: the exact grid walk against brute-force sampling, and the log-odds
update of a scan (through MapperCore.update)."""

import math

import numpy as np
import pytest

from zenav.common.grid import UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.core import MapperCore
from zenav.processes.mapper.raytrace import beam_cells, beam_walk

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


def test_voxel_of_each_ray_cell_follows_the_ray_height():
    """The walk's segment parameter gives the ray's height in each cell crossed."""
    origin, end = np.array([0.5, 0.5]), np.array([10.5, 0.5])
    beam, cols, rows, last, t = beam_walk(origin, end[None])
    assert cols.tolist() == list(range(11)) and last[-1] and not last[:-1].any()
    z = 0.45 + t * (0.0 - 0.45)  # a ray falling from 0.45 m to the floor
    assert np.all(np.diff(z) < 0)
    assert t[0] == pytest.approx(0.025) and t[-1] == pytest.approx(0.975)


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

