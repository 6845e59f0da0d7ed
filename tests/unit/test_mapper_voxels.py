"""processes/mapper/voxels.py (through MapperCore.update_points): the 3D voxel layer: marking, the height
band, clearing only by 3D evidence, and both layers in one map and costmap."""

import math

import numpy as np
import pytest

from zenav.common.grid import FREE, LETHAL, OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.core import MapperCore

BAND = (0.05, 0.28)  # [m] floor clearance .. robot top
MOUNT = (0.0, 0.0, 0.45)  # [m] base_from_lidar3d


def core3d(size_m=10.0, params=None):
    p = params or MapperParams()
    n = int(size_m / p.resolution_m)
    return MapperCore(p, GridSpec(p.resolution_m, (0.0, 0.0), n, n), RobotParams().inscribed_radius_m, BAND)


def cell(core, x, y):
    c, r = core.grid.to_cell(np.array([[x, y]]))[0]
    return r, c


def fork_points(x0=3.0, x1=4.0, y=5.0, z=0.24, step=0.01):
    """Returns on a raised fork's top face, in base_link of a robot at (1, 5, 0)."""
    xs = np.arange(x0, x1, step)
    return np.column_stack((xs - 1.0, np.full_like(xs, y - 5.0), np.full_like(xs, z)))


POSE = (1.0, 5.0, 0.0)


def test_points_inside_the_band_mark_their_cells_and_the_map():
    core = core3d()
    for _ in range(3):
        core.update_points(POSE, fork_points(), MOUNT)
    for x in np.arange(3.025, 4.0, 0.05):
        r, c = cell(core, x, 5.0)
        assert core.lethal3d[r, c] and core.occupancy()[r, c] == OCCUPIED
        assert core.costmap()[r, c] == LETHAL
    assert not core.log_odds.any()  # the 2D layer knows nothing of them
    # just short of the fork the rays are inside the band: seen and free; near the robot they are
    # above it (the sensor is at 0.45 m): unknown
    r, c = cell(core, 2.9, 5.0)
    assert core.occupancy()[r, c] == FREE
    r, c = cell(core, 1.6, 5.0)
    assert core.occupancy()[r, c] == UNKNOWN


@pytest.mark.parametrize("z", [0.0, 0.02, 0.049, 0.29, 0.6, 1.5])
def test_points_on_the_floor_or_above_the_robot_mark_nothing(z):
    core = core3d()
    for _ in range(5):
        core.update_points(POSE, fork_points(z=z), MOUNT)
    assert not core.lethal3d.any()
    assert not (core.occupancy() == OCCUPIED).any()
    assert not (core.voxels > 0).any()


def test_a_cell_marked_only_in_3d_is_not_cleared_by_2d_beams_but_is_by_3d_rays():
    core = core3d()
    for _ in range(3):
        core.update_points(POSE, fork_points(3.0, 3.2), MOUNT)
    r, c = cell(core, 3.1, 5.0)
    assert core.occupancy()[r, c] == OCCUPIED
    # the 2D LiDAR (0.20 m) looks straight under the raised fork to a wall at 8 m, many times
    angles = np.linspace(-0.05, 0.05, 11)
    for _ in range(30):
        core.update((1.3, 5.0, 0.0), angles, np.full(11, 6.7), 20.0)
    assert core.log_odds[r, c] == np.float32(core.params.l_min)  # 2D says free, firmly
    assert core.occupancy()[r, c] == OCCUPIED and core.costmap()[r, c] == LETHAL
    # the fork is lowered away: 3D rays now pass through its voxels (at 0.23-0.25 m) to a crate
    # behind it, low down (0.15 m at x = 4)
    wall = np.column_stack((np.full(20, 3.0), np.linspace(-0.02, 0.02, 20), np.full(20, 0.15)))
    for _ in range(30):
        core.update_points(POSE, wall, MOUNT)
    assert core.occupancy()[r, c] == FREE
    assert core.costmap()[r, c] != LETHAL
    assert np.array_equal(core.costmap(), core.costmap_from_scratch())


def test_3d_rays_passing_above_the_band_do_not_clear_it():
    core = core3d()
    for _ in range(3):
        core.update_points(POSE, fork_points(3.0, 3.2), MOUNT)
    r, c = cell(core, 3.1, 5.0)
    # a return from a shelf 2 m up: its ray rises from 0.45 m, so it crosses the fork's column
    # above the robot's top and must leave the fork's voxels alone
    shelf = np.array([[5.0, 0.0, 2.0]])
    for _ in range(30):
        core.update_points(POSE, shelf, MOUNT)
    assert core.occupancy()[r, c] == OCCUPIED


def test_2d_and_3d_layers_combine_lethal_if_either_says_so():
    core = core3d()
    core.update((1.3, 5.0, 0.0), np.array([0.5]), np.array([2.0]), 20.0)  # a 2D hit
    for _ in range(3):
        core.update_points(POSE, fork_points(4.0, 4.3), MOUNT)  # a 3D-only obstacle elsewhere
    hit2d = core.log_odds > core.threshold
    assert hit2d.sum() == 1 and core.lethal3d.sum() >= 6
    assert np.array_equal(core.lethal, hit2d | core.lethal3d)
    assert np.array_equal(core.occupancy() == OCCUPIED, core.lethal)


def test_costmap_with_both_layers_equals_a_whole_map_inflation_after_every_update():
    rng = np.random.default_rng(3)
    core = core3d(12.0)
    angles = np.linspace(-2.3, 2.3, 91)
    for k in range(25):
        pose = (*rng.uniform(2, 10, 2), rng.uniform(-math.pi, math.pi))
        ranges = rng.uniform(0.5, 6.0, 91)
        ranges[rng.random(91) < 0.8] = np.inf
        core.update(pose, angles, ranges, 8.0)
        pts = np.column_stack((rng.uniform(-4, 4, (60, 2)), rng.uniform(0.0, 0.6, 60)))
        core.update_points(pose, pts, MOUNT)
        assert np.array_equal(core.costmap(), core.costmap_from_scratch()), k
    assert (core.costmap() == LETHAL).sum() > 100 and (core.costmap() == FREE).sum() > 10


def test_a_core_without_a_band_refuses_points():
    p = MapperParams()
    core = MapperCore(p, GridSpec(p.resolution_m, (0.0, 0.0), 20, 20), 0.25)
    with pytest.raises(ValueError, match="no 3D layer"):
        core.update_points(POSE, np.zeros((1, 3)), MOUNT)


def test_3d_returns_beyond_the_points_range_are_not_used():
    core = core3d()
    far = core.params.points_max_range_m + 0.5
    for _ in range(3):
        core.update_points(POSE, fork_points(1.0 + far, 1.3 + far, z=0.2), MOUNT)
    assert not core.lethal3d.any() and not core.observed.any()
