"""common/scenario/world.py: the ground-truth grid against the compiled MJCF, forks above and in the LiDAR plane."""

import math

import mujoco
import numpy as np
import pytest

from zenav.common.scenario import load as sc
from zenav.common.scenario.world import ground_truth_grid, solids
from zenav.processes.sim.mjcf import OBSTACLE_GROUP, build_model
from zenav.models import SCENARIOS_DIR

RES = 0.05
LIDAR_Z = 0.2
ROBOT_TOP = 0.28


def compiled_boxes(model):
    """(center (G, 3), rotation (G, 3, 3), half sizes (G, 3)) of the compiled obstacle geoms."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ids = np.flatnonzero((model.geom_group == OBSTACLE_GROUP) & (model.geom_type == mujoco.mjtGeom.mjGEOM_BOX))
    return data.geom_xpos[ids].copy(), data.geom_xmat[ids].reshape(-1, 3, 3), model.geom_size[ids].copy()


def mj_occupied(model, xy: np.ndarray, z_range: tuple[float, float]):
    """(occupied, margin): whether a compiled box covers each point's column over z_range, and how far
    [m] the point is from the nearest box side (to skip cells a float's width from a face)."""
    centers, rots, half = compiled_boxes(model)
    p = np.column_stack((xy, np.zeros(len(xy))))
    local = np.einsum("gji,ngj->ngi", rots, p[:, None, :] - centers[None])  # R^T (p - c)
    inside_xy = np.all(np.abs(local[..., :2]) <= half[None, :, :2], axis=2)
    lo, hi = centers[:, 2] - half[:, 2], centers[:, 2] + half[:, 2]
    overlaps_z = (hi >= z_range[0]) & (lo <= z_range[1])
    occupied = np.any(inside_xy & overlaps_z[None], axis=1)
    margin = np.min(np.abs(np.abs(local[..., :2]) - half[None, :, :2]), axis=(1, 2))
    return occupied, margin


def cell_centers(grid_shape, idx):
    rows, cols = np.unravel_index(idx, grid_shape)
    return np.column_stack(((cols + 0.5) * RES, (rows + 0.5) * RES))


def raised_forklift_scenario(tmp_path, fork_height_m: float):
    text = (SCENARIOS_DIR / "default.toml").read_text()
    assert "fork_height_m = 0.17" in text
    path = tmp_path / "raised.toml"
    path.write_text(text.replace("fork_height_m = 0.17", f"fork_height_m = {fork_height_m}"))
    return sc.load(str(path))


def fork_only_cells(scenario, grid_shape) -> np.ndarray:
    """Flat indices of cells under a fork and under no other obstacle."""
    all_idx = np.arange(grid_shape[0] * grid_shape[1])
    xy = cell_centers(grid_shape, all_idx)
    under = {}
    for sol in solids(scenario):
        c, s = math.cos(sol.yaw), math.sin(sol.yaw)
        dx, dy = xy[:, 0] - sol.center[0], xy[:, 1] - sol.center[1]
        u, v = c * dx + s * dy, -s * dx + c * dy
        under[sol.name] = (np.abs(u) <= sol.half[0]) & (np.abs(v) <= sol.half[1])
    forks = np.any([m for n, m in under.items() if "_fork_" in n], axis=0)
    others = np.any([m for n, m in under.items() if "_fork_" not in n], axis=0)
    return all_idx[forks & ~others]


@pytest.mark.parametrize("z_range", [(LIDAR_Z, LIDAR_Z), (0.0, ROBOT_TOP), (1.5, 1.5)])
def test_ground_truth_grid_agrees_with_the_compiled_model_on_random_cells(z_range):
    scenario = sc.load("default")
    model, _ = build_model(scenario)
    grid = ground_truth_grid(scenario, RES, z_range)
    assert grid.shape == (200, 280)
    rng = np.random.default_rng(11)
    occupied_idx = np.flatnonzero(grid.ravel())
    idx = np.concatenate((rng.choice(grid.size, 3000, replace=False),
                          rng.choice(occupied_idx, 1000, replace=False)))
    truth, margin = mj_occupied(model, cell_centers(grid.shape, idx), z_range)
    clear = margin > 1e-6
    assert clear.mean() > 0.99
    assert np.array_equal(grid.ravel()[idx][clear], truth[clear])
    assert truth.sum() >= 1000  # the occupied sample really was occupied


def test_lowered_forks_are_in_the_lidar_plane_slice():
    scenario = sc.load("default")
    assert scenario.world.forklifts[0].fork_height_m == 0.17
    grid = ground_truth_grid(scenario, RES, (LIDAR_Z, LIDAR_Z))
    forks = fork_only_cells(scenario, grid.shape)
    assert len(forks) > 40
    assert grid.ravel()[forks].all()


def test_raised_forks_are_absent_from_the_lidar_slice_and_present_in_the_robot_height_slice(tmp_path):
    scenario = raised_forklift_scenario(tmp_path, 0.22)
    lidar = ground_truth_grid(scenario, RES, (LIDAR_Z, LIDAR_Z))
    body = ground_truth_grid(scenario, RES, (0.0, ROBOT_TOP))
    forks = fork_only_cells(scenario, lidar.shape)
    assert len(forks) > 40
    assert not lidar.ravel()[forks].any()
    assert body.ravel()[forks].all()
    # the mast and body are seen in both slices
    mast = next(s for s in solids(scenario) if s.name == "forklift_0_mast")
    col, row = (np.array(mast.center[:2]) / RES).astype(int)
    assert lidar[row, col] and body[row, col]


def test_raised_forks_in_the_compiled_model_are_above_the_lidar_plane(tmp_path):
    scenario = raised_forklift_scenario(tmp_path, 0.22)
    model, _ = build_model(scenario)
    grid_shape = ground_truth_grid(scenario, RES, (LIDAR_Z, LIDAR_Z)).shape
    xy = cell_centers(grid_shape, fork_only_cells(scenario, grid_shape))
    at_lidar, _ = mj_occupied(model, xy, (LIDAR_Z, LIDAR_Z))
    at_body, _ = mj_occupied(model, xy, (0.0, ROBOT_TOP))
    assert not at_lidar.any() and at_body.all()
    for side in ("left", "right"):
        g = model.geom(f"forklift_0_fork_{side}")
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        bottom = data.geom_xpos[g.id][2] - model.geom_size[g.id][2]
        assert bottom == pytest.approx(0.22, abs=1e-12)


def test_lidar_rays_in_the_plane_pass_under_raised_forks_and_hit_lowered_ones(tmp_path):
    hits = {}
    for height in (0.17, 0.22):
        scenario = raised_forklift_scenario(tmp_path, height)
        model, _ = build_model(scenario)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        fork = model.geom("forklift_0_fork_left")
        # fire along the fork's length from in front of its tip, at the LiDAR height
        tip = data.geom_xpos[fork.id][:2] + np.array([-0.55 - 0.5, 0.0])  # forklift faces -x
        group = np.zeros(6, np.uint8)
        group[OBSTACLE_GROUP] = 1
        geomid = np.zeros(1, np.int32)
        dist = mujoco.mj_ray(model, data, np.array([*tip, LIDAR_Z]), np.array([1.0, 0.0, 0.0]),
                             group, 1, -1, geomid)
        hits[height] = (model.geom(int(geomid[0])).name, dist)
    assert hits[0.17][0] == "forklift_0_fork_left"
    assert hits[0.17][1] == pytest.approx(0.5, abs=1e-9)
    assert hits[0.22][0] == "forklift_0_mast"
