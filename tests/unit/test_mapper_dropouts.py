"""processes/mapper/raytrace.py insertion_ranges: beams without a return. A short run of them between
two returns is taken for dropouts and clears only to the nearer return; a longer run is open space
and clears to the range limit. A dropout never cuts through a wall the map does not hold yet."""

import math

import numpy as np
import pytest

from zenav.common.grid import UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.core import MapperCore
from zenav.processes.mapper.raytrace import DROPOUT_RUN, insertion_ranges

RES, RANGE_MAX, OFFSET = 0.05, 20.0, 0.025


def ranges_with_gap(gap: int, before: float = 4.0, after: float = 5.0) -> np.ndarray:
    """Returns at `before` and `after` [m] either side of `gap` beams without one (+inf), in 10 beams."""
    r = np.full(10, 6.0)
    r[2] = before
    r[3:3 + gap] = math.inf
    r[3 + gap] = after
    return r


@pytest.mark.parametrize("before,after", [(4.0, 5.0), (5.0, 4.0)])
@pytest.mark.parametrize("gap", range(1, DROPOUT_RUN + 1))
def test_a_short_run_without_returns_clears_only_to_the_nearer_return_less_a_cell(gap, before, after):
    ok, hit, r, surface_t = insertion_ranges(ranges_with_gap(gap, before, after), RANGE_MAX, OFFSET, RES)
    assert ok.all()
    assert not hit[3:3 + gap].any() and hit[2] and hit[3 + gap]
    assert np.allclose(r[3:3 + gap], 4.0 - RES)
    assert np.allclose(surface_t[3:3 + gap], 1.0)
    assert r[2] == pytest.approx(before + OFFSET) and r[3 + gap] == pytest.approx(after + OFFSET)


def test_a_longer_run_without_returns_is_open_space_and_clears_to_the_range_limit():
    gap = DROPOUT_RUN + 1
    _, _, r, _ = insertion_ranges(ranges_with_gap(gap), RANGE_MAX, OFFSET, RES)
    assert np.all(r[3:3 + gap] == RANGE_MAX)


def test_a_nan_beam_counts_toward_a_run_of_dropouts():
    r = ranges_with_gap(DROPOUT_RUN + 1)
    r[4] = math.nan  # the run of 4 beams without a return holds a NaN one: still 4, open space
    ok, _, rr, _ = insertion_ranges(r, RANGE_MAX, OFFSET, RES)
    assert not ok[4] and np.all(rr[3:3 + DROPOUT_RUN] == RANGE_MAX)


def test_an_empty_scan():
    ok, hit, r, surface_t = insertion_ranges(np.zeros(0), RANGE_MAX, OFFSET, RES)
    assert len(ok) == len(hit) == len(r) == len(surface_t) == 0


def test_no_returns_at_the_ends_of_a_scan_and_nan_beams():
    r = np.array([math.inf, math.inf, 3.0, math.nan, 3.0, math.inf])
    ok, hit, rr, _ = insertion_ranges(r, RANGE_MAX, OFFSET, RES)
    assert ok.tolist() == [True, True, True, False, True, True]
    # unbracketed at either end: open space; the NaN beam is left out, and counts as no return
    assert rr[0] == rr[1] == rr[-1] == RANGE_MAX
    assert hit.tolist() == [False, False, True, True, False]


def test_two_dropouts_in_a_row_do_not_cut_through_a_wall_the_map_has_not_marked():
    params = MapperParams(match_window_m=0.0)  # the pose given is the pose used
    grid = GridSpec(RES, (0.0, 0.0), 200, 200)
    core = MapperCore(params, grid, RobotParams().inscribed_radius_m)
    origin, wall_x = (1.01, 5.01), 4.0  # a wall face at x = 4 m, 5 m deep behind it
    angles = np.linspace(-0.3, 0.3, 61)
    ranges = (wall_x - origin[0]) / np.cos(angles)
    ranges[30:32] = math.inf  # the two beams straight at it drop out
    core.update((*origin, 0.0), angles, ranges, RANGE_MAX)
    row = grid.to_cell(np.array([origin]))[0, 1]
    behind = grid.to_cell(np.array([[wall_x + 1.0, origin[1]]]))[0, 0]
    assert core.occupancy()[row, behind] == UNKNOWN
    assert not np.any(core.log_odds[row, behind:] < 0)
