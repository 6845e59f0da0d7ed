"""Goal reachability in numpy alone gives what scipy's distance transform and labelling give: the
same blocked cells on random grids and on every built-in scenario, and the same free regions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from zenav.common.scenario.load import builtin_names, load
from zenav.common.scenario.world import _near, _regions, ground_truth_grid, reachable_free


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two label images have the same background (0) and split the rest into the same sets."""
    if not np.array_equal(a == 0, b == 0):
        return False
    pairs = set(zip(a[a > 0].tolist(), b[b > 0].tolist()))
    return len(pairs) == len(set(a[a > 0].tolist())) == len(set(b[b > 0].tolist()))


@pytest.mark.parametrize("seed", range(40))
def test_near_and_regions_agree_with_scipy_on_random_grids(seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(1, 50, 2)
    occupied = rng.random((h, w)) < rng.uniform(0.0, 0.6)
    res, reach = float(rng.choice([0.025, 0.05, 0.07, 0.1])), float(rng.uniform(-0.1, 0.5))
    expected = (ndimage.distance_transform_edt(~occupied) * res < reach if occupied.any()
                else np.zeros_like(occupied))
    assert np.array_equal(_near(occupied, res, reach), expected)
    assert same_partition(_regions(~occupied), ndimage.label(~occupied)[0])


def test_the_partition_check_itself_tells_different_regions_apart():
    one = np.array([[1, 1, 0, 1]])
    assert not same_partition(one, np.array([[1, 1, 0, 2]]))
    assert same_partition(one * 5, one * 7)


@pytest.mark.parametrize("name", builtin_names())
def test_reachable_free_matches_the_distance_transform_on_every_builtin(name):
    s = load(name)
    res = 0.05
    padded = np.pad(ground_truth_grid(s, res, (0.0, s.robot.height_m)), 1, constant_values=True)
    expected = (ndimage.distance_transform_edt(~padded) * res >= s.robot.inscribed_radius_m - res / 2)[1:-1, 1:-1]
    free = reachable_free(s, res)
    assert np.array_equal(free, expected)
    assert same_partition(_regions(free), ndimage.label(free)[0])
