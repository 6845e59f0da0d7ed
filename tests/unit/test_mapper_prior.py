"""processes/mapper/prior.py: localising against a prior map with mapping off, in a small room with
a pillar, the scans cast against a ground-truth grid."""

import math

import numpy as np
import pytest

from zenav.common.grid import GridSpec
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.costmap import inflate
from zenav.processes.mapper.prior import PriorMapperCore

ANGLES = np.linspace(-math.radians(135), math.radians(135), 271)
RANGE_MAX = 8.0
P = MapperParams()
GRID = GridSpec(P.resolution_m, (-0.5, -0.5), 140, 100)  # 6 x 4 m and a margin


def room(extra: tuple[float, float, float, float] | None = None) -> np.ndarray:
    """bool (H, W): the walls of a 6 x 4 m room, a pillar, and an `extra` box (x0, y0, x1, y1) [m]."""
    truth = np.zeros(GRID.shape, bool)
    boxes = [(-0.1, -0.1, 6.1, 0.0), (-0.1, 4.0, 6.1, 4.1), (-0.1, -0.1, 0.0, 4.1), (6.0, -0.1, 6.1, 4.1),
             (4.0, 1.0, 4.5, 1.6)] + ([extra] if extra else [])
    cols, rows = np.meshgrid(np.arange(GRID.width), np.arange(GRID.height))
    xy = GRID.cell_center(cols.ravel(), rows.ravel())
    for x0, y0, x1, y1 in boxes:
        inside = (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
        truth |= inside.reshape(GRID.shape)
    return truth


def scan(truth: np.ndarray, pose) -> np.ndarray:
    """Ranges [m] from pose to the first occupied cell along each beam (marched every 5 mm)."""
    t = np.arange(0.05, RANGE_MAX, 0.005)
    a = pose[2] + ANGLES
    xy = np.stack((pose[0] + t[None, :] * np.cos(a)[:, None], pose[1] + t[None, :] * np.sin(a)[:, None]), -1)
    cells = GRID.to_cell(xy.reshape(-1, 2))
    ok = GRID.inside(cells[:, 0], cells[:, 1])
    hit = np.zeros(len(cells), bool)
    hit[ok] = truth[cells[ok, 1], cells[ok, 0]]
    hit = hit.reshape(len(a), len(t))
    return np.where(hit.any(axis=1), t[np.argmax(hit, axis=1)], np.inf)


def prior_core(truth: np.ndarray) -> PriorMapperCore:
    prior = np.where(truth, 100, 0).astype(np.int8)
    return PriorMapperCore(P, GRID, RobotParams().inscribed_radius_m, None, prior)


POSES = [(1.5 + 0.1 * k, 2.0 + 0.02 * k, 0.05 * k) for k in range(15)]


def test_the_published_map_is_the_prior_and_scans_never_change_it():
    truth = room()
    core = prior_core(truth)
    prior, matched_against = core.occupancy().copy(), core.occupied2d.copy()
    moved = room(extra=(2.5, 2.8, 2.8, 3.1))  # a pallet put down since the map was made
    for pose in POSES:
        core.update(pose, ANGLES, scan(moved, pose), RANGE_MAX)
    assert core.updates == len(POSES)
    assert np.array_equal(core.occupancy(), prior)
    assert np.array_equal(core.occupied2d, matched_against) and np.array_equal(matched_against, truth)


def test_the_costmap_is_the_priors_walls_plus_live_obstacles_which_clear_when_seen_free():
    truth = room()
    core = prior_core(truth)
    assert np.array_equal(core.costmap(), inflate(truth, P.resolution_m, RobotParams().inscribed_radius_m,
                                                  P.inflation_radius_m, P.cost_scaling))
    pallet = room(extra=(2.5, 2.8, 2.8, 3.1)) & ~truth
    for pose in POSES[:5]:
        core.update(pose, ANGLES, scan(truth | pallet, pose), RANGE_MAX)
        assert np.array_equal(core.costmap(), core.costmap_from_scratch())
    live = core.live_lethal()
    assert (live & pallet).sum() >= 5  # the faces the scans saw
    assert (core.costmap()[pallet & live] == 100).all()
    for pose in POSES[5:]:  # the pallet is taken away
        core.update(pose, ANGLES, scan(truth, pose), RANGE_MAX)
    assert not (core.live_lethal() & pallet).any()
    assert np.array_equal(core.costmap(), core.costmap_from_scratch())
    assert (core.costmap()[pallet] < 100).all()


def test_an_estimate_off_the_prior_map_is_pulled_onto_it():
    truth = room()
    core = prior_core(truth)
    offset = (0.03, -0.02, 0.008)  # [m, m, rad] the estimate's error, held
    for pose in POSES:
        est = (pose[0] + offset[0], pose[1] + offset[1], pose[2] + offset[2])
        fitted = core.update(est, ANGLES, scan(truth, pose), RANGE_MAX)
    assert math.hypot(fitted[0] - pose[0], fitted[1] - pose[1]) < 0.015
    assert abs(fitted[2] - pose[2]) < 0.005
    assert math.hypot(est[0] - pose[0], est[1] - pose[1]) == pytest.approx(math.hypot(0.03, 0.02))


def test_a_prior_off_the_grid_is_refused():
    with pytest.raises(ValueError, match="not on the grid"):
        PriorMapperCore(P, GRID, 0.3, None, np.zeros((3, 3), np.int8))
