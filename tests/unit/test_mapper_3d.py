"""processes/mapper/shell.py: the 3D voxel layer (marking, height band, clearing only by 3D evidence), the
map and costmap kept in place, and the per-scan cost measurement."""

import math

import numpy as np
import pytest

from zenav.common.grid import FREE, LETHAL, OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.shell import MapperCore, beam_walk, image_pixels, inflate, mapper_update_cost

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


def test_voxel_of_each_ray_cell_follows_the_ray_height():
    """The walk's segment parameter gives the ray's height in each cell crossed."""
    origin, end = np.array([0.5, 0.5]), np.array([10.5, 0.5])
    beam, cols, rows, last, t = beam_walk(origin, end[None])
    assert cols.tolist() == list(range(11)) and last[-1] and not last[:-1].any()
    z = 0.45 + t * (0.0 - 0.45)  # a ray falling from 0.45 m to the floor
    assert np.all(np.diff(z) < 0)
    assert t[0] == pytest.approx(0.025) and t[-1] == pytest.approx(0.975)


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


def test_an_update_recomputes_cost_only_in_tiles_near_changed_cells():
    core = core3d(30.0)  # 600 x 600 cells: 19 x 19 tiles
    core.update((15.01, 15.01, 0.0), np.array([0.0]), np.array([1.0]), 20.0)
    assert core.cost_tiles <= 4  # one new lethal cell: its tile and the neighbours within reach
    core.update((15.01, 15.01, 0.0), np.array([0.0]), np.array([1.0]), 20.0)
    assert core.cost_tiles == 0  # nothing flipped
    assert np.array_equal(core.costmap(), core.costmap_from_scratch())


def test_image_pixels_put_a_world_point_on_its_cell_in_the_north_up_picture():
    g = GridSpec(0.05, (-0.5, -0.5), 300, 200)
    px = image_pixels(g, np.array([[-0.5, -0.5], [1.02, 2.02]]))
    assert px[0].tolist() == [0.0, 200.0]  # south-west corner: left, bottom
    col, row = g.to_cell(np.array([[1.02, 2.02]]))[0]
    assert int(px[1, 0]) == col and int(px[1, 1]) == g.height - 1 - row


def test_update_cost_measurement_runs_on_two_map_sizes():
    # no timing is asserted (shared machine); this checks the benchmark hook works and is positive
    assert mapper_update_cost(20.0, beams=45, scans=3) > 0
    assert mapper_update_cost(60.0, beams=45, scans=3) > 0


def test_costmap_after_1000_updates_of_a_moving_robot_is_one_inflation_of_the_final_map():
    rng = np.random.default_rng(21)
    p = MapperParams(match_window_m=0.0)  # exact poses: nothing to correct, and 5x faster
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


def test_the_height_band_runs_from_the_floor_clearance_to_the_robot_top_when_a_3d_lidar_is_fitted():
    from zenav.common.scenario.params import load
    from zenav.processes.mapper.shell import height_band

    assert height_band(load("default")) is None
    sc = load("forks_3d")
    lo, hi = height_band(sc)
    assert lo == sc.mapper.floor_clearance_m
    assert hi == pytest.approx(sc.robot.height_m + sc.mapper.top_margin_m)


def test_3d_returns_beyond_the_points_range_are_not_used():
    core = core3d()
    far = core.params.points_max_range_m + 0.5
    for _ in range(3):
        core.update_points(POSE, fork_points(1.0 + far, 1.3 + far, z=0.2), MOUNT)
    assert not core.lethal3d.any() and not core.observed.any()
