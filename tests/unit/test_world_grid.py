"""The ground-truth grid against the MJCF it was built beside: rays cast in MuJoCo and walks over the
grid agree on where the first obstacle is; export writes what the grid holds; reachability."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from zenav.common.errors import ConfigError
from zenav.common.scenario.load import load
from zenav.common.scenario.world import export_grid, ground_truth_grid, reachable_free
from zenav.processes.sim.mjcf import OBSTACLE_GROUP, build_model

RES = 0.05


def grid_ray(grid: np.ndarray, x: float, y: float, a: float, max_m: float) -> float:
    """Distance [m] along (cos a, sin a) to the first occupied cell or the floor's edge (the walls)."""
    h, w = grid.shape
    step = RES / 10
    for i in range(int(max_m / step)):
        px, py = x + i * step * math.cos(a), y + i * step * math.sin(a)
        c, r = int(px / RES), int(py / RES)
        if not (0 <= c < w and 0 <= r < h) or px < 0 or py < 0 or grid[r, c]:
            return i * step
    return math.inf


@pytest.mark.parametrize("name,z", [("default", 0.20), ("forks", 0.20), ("forks", 0.27), ("long", 0.20)])
def test_grid_agrees_with_mujoco_ray_casts(name, z):
    s = load(name)
    model, _ = build_model(s)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    grid = ground_truth_grid(s, RES, (z, z))
    groups = np.zeros(6, np.uint8)
    groups[OBSTACLE_GROUP] = 1
    rng = np.random.default_rng(5)
    sx, sy = s.world.size_m
    checked = 0
    geom = np.zeros(1, np.int32)
    while checked < 150:
        x, y = rng.uniform(0.1, sx - 0.1), rng.uniform(0.1, sy - 0.1)
        r, c = int(y / RES), int(x / RES)
        if grid[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].any():  # start clear of any obstacle edge
            continue
        a = rng.uniform(-math.pi, math.pi)
        direction = np.array([math.cos(a), math.sin(a), 0.0])
        normal = np.zeros(3)
        d = mujoco.mj_ray(model, data, np.array([x, y, z]), direction, groups, 1, -1, geom, normal)
        expected = grid_ray(grid, x, y, a, 60.0)
        assert d >= 0
        # a cell is occupied when its centre is inside: the edge is known to within a cell diagonal,
        # stretched along the ray where it meets the surface at a grazing angle. The grid sees
        # nothing before MuJoCo does ...
        incidence = max(abs(float(direction @ normal)), 0.1)
        assert expected >= d - RES * math.sqrt(2) / incidence - 1e-6, (x, y, a, d, expected)
        # ... and what MuJoCo hit is an occupied cell (or the wall) within a cell of the hit point
        hx, hy = x + d * direction[0], y + d * direction[1]
        hr, hc = int(hy / RES), int(hx / RES)
        near = [(rr, cc) for rr in range(hr - 1, hr + 2) for cc in range(hc - 1, hc + 2)]
        assert any(not (0 <= rr < grid.shape[0] and 0 <= cc < grid.shape[1]) or grid[rr, cc]
                   for rr, cc in near), (x, y, a, d, expected)
        checked += 1


def test_raised_forks_are_in_the_grid_up_to_the_robots_top_and_not_at_the_lidar_plane():
    s = load("forks")
    plane = ground_truth_grid(s, RES, (0.20, 0.20))
    full = ground_truth_grid(s, RES, (0.0, s.robot.height_m))
    on_route = full[int(4.0 / RES), :] & ~plane[int(4.0 / RES), :]  # the start -> goal line, y = 4 m
    xs = (np.nonzero(on_route)[0] + 0.5) * RES
    assert len(xs) and np.all((xs > 5.5) & (xs < 6.5))  # the two forks at x = 5.7 and 6.3


def test_export_writes_npy_and_pgm(tmp_path):
    s = load("study")
    grid = export_grid(s, tmp_path / "g.npy")
    assert np.array_equal(np.load(tmp_path / "g.npy"), grid)
    assert grid.shape == (round(5.0 / RES), round(8.0 / RES)) and grid.any()
    export_grid(s, tmp_path / "g.pgm")
    raw = (tmp_path / "g.pgm").read_bytes()
    header = b"P5\n160 100\n255\n"
    assert raw.startswith(header)
    img = np.frombuffer(raw[len(header):], np.uint8).reshape(100, 160)
    assert np.array_equal(img[::-1] == 0, grid)
    with pytest.raises(ConfigError, match="expected a .npy or .pgm"):
        export_grid(s, tmp_path / "g.png")


def test_zenav_scenarios_exports_a_grid(tmp_path, capsys):
    from zenav.processes.cli import scenarios_command

    assert scenarios_command(["--export-grid", "forks", str(tmp_path / "f.npy")]) == 0
    assert "240 x 160 cells" in capsys.readouterr().out
    assert np.load(tmp_path / "f.npy").shape == (160, 240)
    assert scenarios_command(["--export-grid", "nope", str(tmp_path / "f.npy")]) == 2


def test_reachable_floor_keeps_the_inscribed_radius_from_everything():
    s = load("study")
    free = reachable_free(s, RES)
    occupied = ground_truth_grid(s, RES, (0.0, s.robot.height_m))
    r = s.robot.inscribed_radius_m
    rows, cols = np.nonzero(free)
    orow, ocol = np.nonzero(occupied)
    pts = np.column_stack((cols, rows))[::37]
    obs = np.column_stack((ocol, orow))
    nearest = np.min(np.linalg.norm(pts[:, None, :] - obs[None, :, :], axis=2), axis=1) * RES
    assert np.all(nearest >= r - RES / 2)
    # and the walls: nothing free within r of the floor's edge
    assert not free[:, : int(r / RES) - 1].any() and not free[: int(r / RES) - 1, :].any()
    assert free[int(2.5 / RES), int(2.0 / RES)]  # the study's start
