"""The world of a scenario without MuJoCo: named obstacle boxes (the sim builds its MJCF model
from them, processes/sim/mjcf.py), their floor footprints, and the ground-truth occupancy grid
that map quality and goal reachability are judged against."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zenav.common.errors import ConfigError


@dataclass(frozen=True)
class Solid:
    """An axis-aligned-in-its-own-frame box: center (x, y, z) [m], half sizes [m], yaw [rad]."""

    name: str
    center: tuple[float, float, float]
    half: tuple[float, float, float]
    yaw: float
    rgba: tuple[float, float, float, float]

    @property
    def z_range(self) -> tuple[float, float]:
        return self.center[2] - self.half[2], self.center[2] + self.half[2]


SHELF_RGBA = (0.2, 0.35, 0.7, 1.0)
PALLET_RGBA = (0.6, 0.45, 0.25, 1.0)
WALL_RGBA = (0.7, 0.7, 0.7, 1.0)
FORKLIFT_RGBA = (0.95, 0.8, 0.1, 1.0)
FORK_RGBA = (0.2, 0.2, 0.2, 1.0)
WALL_THICKNESS_M = 0.2
FORK_LENGTH_M = 1.1
FORK_WIDTH_M = 0.12
FORK_THICKNESS_M = 0.05
FORK_SPREAD_M = 0.6  # [m] between fork centre lines


def solids(scenario) -> list[Solid]:
    """Every static obstacle of the scenario as named boxes (walls, shelves, pallets, forklifts)."""
    w = scenario.world
    sx, sy = w.size_m
    t, h = WALL_THICKNESS_M, w.wall_height_m
    out = [
        Solid("wall_south", (sx / 2, -t / 2, h / 2), (sx / 2 + t, t / 2, h / 2), 0.0, WALL_RGBA),
        Solid("wall_north", (sx / 2, sy + t / 2, h / 2), (sx / 2 + t, t / 2, h / 2), 0.0, WALL_RGBA),
        Solid("wall_west", (-t / 2, sy / 2, h / 2), (t / 2, sy / 2, h / 2), 0.0, WALL_RGBA),
        Solid("wall_east", (sx + t / 2, sy / 2, h / 2), (t / 2, sy / 2, h / 2), 0.0, WALL_RGBA),
    ]
    for kind, boxes, rgba in (("shelf", w.shelves, SHELF_RGBA), ("pallet", w.pallets, PALLET_RGBA),
                              ("box", w.boxes, WALL_RGBA)):
        for i, b in enumerate(boxes):
            out.append(Solid(f"{kind}_{i}", (b.center[0], b.center[1], b.height_m / 2),
                             (b.size[0] / 2, b.size[1] / 2, b.height_m / 2), math.radians(b.yaw_deg), rgba))
    for i, f in enumerate(w.forklifts):
        out.extend(_forklift(f"forklift_{i}", f))
    return out


def _forklift(name: str, f) -> list[Solid]:
    x, y, yaw = f.pose[0], f.pose[1], math.radians(f.pose[2])
    c, s = math.cos(yaw), math.sin(yaw)

    def at(dx: float, dy: float) -> tuple[float, float]:
        return x + c * dx - s * dy, y + s * dx + c * dy

    parts = [
        # body behind the mast: the pose is the mast's foot, forks point along +x
        (f"{name}_body", at(-1.1, 0.0), 0.9, (1.0, 0.55, 0.9), FORKLIFT_RGBA),
        (f"{name}_mast", at(-0.05, 0.0), 1.1, (0.05, 0.45, 1.1), FORK_RGBA),
    ]
    zc = f.fork_height_m + FORK_THICKNESS_M / 2
    for side, dy in (("left", FORK_SPREAD_M / 2), ("right", -FORK_SPREAD_M / 2)):
        parts.append((f"{name}_fork_{side}", at(FORK_LENGTH_M / 2, dy), zc,
                      (FORK_LENGTH_M / 2, FORK_WIDTH_M / 2, FORK_THICKNESS_M / 2), FORK_RGBA))
    return [Solid(n, (cx, cy, cz), half, yaw, rgba) for n, (cx, cy), cz, half, rgba in parts]


def obstacle_footprints(scenario) -> list[tuple[str, np.ndarray]]:
    """(name, 4x2 corner array) of every obstacle's floor footprint, for validation."""
    out = []
    for sol in solids(scenario):
        hx, hy, _ = sol.half
        c, s = math.cos(sol.yaw), math.sin(sol.yaw)
        corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        rot = np.array([[c, -s], [s, c]])
        out.append((sol.name, corners @ rot.T + np.array(sol.center[:2])))
    return out


def point_in_obstacles(footprints, x: float, y: float, margin: float) -> str | None:
    """Name of the first obstacle whose footprint lies within `margin` [m] of (x, y), else None."""
    p = np.array([x, y])
    for name, corners in footprints:
        if _point_polygon_distance(p, corners) < margin:
            return name
    return None


def _point_polygon_distance(p: np.ndarray, corners: np.ndarray) -> float:
    """0 inside the convex polygon, else the distance [m] to its boundary."""
    a, b = corners, np.roll(corners, -1, axis=0)
    edge, rel = b - a, p - a
    cross = edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]
    if np.all(cross >= 0) or np.all(cross <= 0):
        return 0.0
    t = np.clip((rel * edge).sum(1) / (edge * edge).sum(1), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * edge - p, axis=1)))


def ground_truth_grid(scenario, resolution_m: float, z_range_m: tuple[float, float]) -> np.ndarray:
    """bool (H, W) grid over [0, sx] x [0, sy]: True where an obstacle overlaps z_range at that cell.

    A cell counts as occupied when its centre lies inside an obstacle's footprint, the same rule the
    mapper's cells follow. z_range (0.0, robot top) gives everything the robot can hit; (h, h) gives
    what a LiDAR at height h sees.
    """
    sx, sy = scenario.world.size_m
    w, h = int(math.ceil(sx / resolution_m)), int(math.ceil(sy / resolution_m))
    xs = (np.arange(w) + 0.5) * resolution_m
    ys = (np.arange(h) + 0.5) * resolution_m
    gx, gy = np.meshgrid(xs, ys)
    grid = np.zeros((h, w), dtype=bool)
    for sol in solids(scenario):
        lo, hi = sol.z_range
        if hi < z_range_m[0] or lo > z_range_m[1]:
            continue
        c, s = math.cos(sol.yaw), math.sin(sol.yaw)
        dx, dy = gx - sol.center[0], gy - sol.center[1]
        u, v = c * dx + s * dy, -s * dx + c * dy
        grid |= (np.abs(u) <= sol.half[0]) & (np.abs(v) <= sol.half[1])
    return grid


def reachable_free(scenario, resolution_m: float = 0.05) -> np.ndarray:
    """bool (H, W): cells where the robot's centre may be, i.e. farther than its inscribed radius
    from anything it can hit (obstacles up to its top, and the walls outside the floor)."""
    occupied = ground_truth_grid(scenario, resolution_m, (0.0, scenario.robot.height_m))
    padded = np.pad(occupied, 1, constant_values=True)  # the walls around the floor
    # a cell is blocked when an occupied centre lies nearer than this [m] to its own centre; half a
    # cell is the discretisation error of that centre rule, so it is given back
    need = scenario.robot.inscribed_radius_m - resolution_m / 2
    return ~_near(padded, resolution_m, need)[1:-1, 1:-1]


def _near(occupied: np.ndarray, resolution_m: float, reach_m: float) -> np.ndarray:
    """bool (H, W): cells whose centre lies less than reach_m [m] from an occupied cell's centre.

    The occupied grid dilated by every cell offset (dx, dy) with hypot * resolution < reach: the
    same cells as the Euclidean distance transform's `distance * resolution < reach`, in numpy
    alone, so that loading a scenario (every process does) needs no scipy."""
    h, w = occupied.shape
    near = np.zeros_like(occupied)
    k = max(int(reach_m / resolution_m) + 1, 0)
    for dy in range(-k, k + 1):
        for dx in range(-k, k + 1):
            if abs(dx) >= w or abs(dy) >= h or not math.sqrt(dx * dx + dy * dy) * resolution_m < reach_m:
                continue
            # near[r, c] |= occupied[r + dy, c + dx] where both lie on the grid
            near[max(-dy, 0):h - max(dy, 0), max(-dx, 0):w - max(dx, 0)] |= \
                occupied[max(dy, 0):h - max(-dy, 0), max(dx, 0):w - max(-dx, 0)]
    return near


def _regions(free: np.ndarray) -> np.ndarray:
    """int (H, W): 0 off the free cells, else a label that two free cells share exactly when a
    4-connected path of free cells joins them (scipy.ndimage.label's regions, numbered otherwise).

    Horizontal runs of free cells are joined where they touch the run above (union-find over the
    runs), so the Python work grows with the number of runs, not of cells."""
    h, w = free.shape
    starts = free & ~np.pad(free, ((0, 0), (1, 0)))[:, :-1]  # a run starts right of a non-free cell
    run = np.cumsum(starts.ravel()).reshape(h, w) * free  # run ids 1..n; 0 off the free cells
    parent = list(range(int(run.max()) + 1))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    both = free[:-1] & free[1:]
    n = len(parent)
    for pair in np.unique(run[:-1][both] * n + run[1:][both]).tolist():  # the touching run pairs
        ra, rb = root(pair // n), root(pair % n)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    return np.array([root(a) for a in range(len(parent))])[run]


def unreachable_goal(scenario, resolution_m: float = 0.05) -> int | None:
    """Index of the first goal the robot cannot drive to from the pose before it (the start, then
    each goal in turn) over the ground-truth floor, or None when every one is reachable."""
    free = reachable_free(scenario, resolution_m)
    labels = _regions(free)  # 4-connected regions of free floor

    def region(x: float, y: float) -> int:
        col = min(int(x / resolution_m), free.shape[1] - 1)
        row = min(int(y / resolution_m), free.shape[0] - 1)
        return int(labels[row, col])

    here = region(*scenario.start[:2])
    for i, g in enumerate(scenario.goals):
        there = region(*g.pose[:2])
        if here == 0 or there != here:
            return i
        here = there
    return None


def export_grid(scenario, out, resolution_m: float = 0.05, z_range_m: tuple[float, float] | None = None) -> np.ndarray:
    """Write the ground-truth grid to `out`: .npy (bool (H, W), row 0 at y = 0, cell (r, c) centred
    at ((c + 0.5) res, (r + 0.5) res)) or .pgm (map_server style: north up, 0 occupied, 254 free).
    z_range defaults to everything the robot can hit (floor to its top). Returns the grid."""
    from pathlib import Path

    out = Path(out)
    z = z_range_m if z_range_m is not None else (0.0, scenario.robot.height_m)
    grid = ground_truth_grid(scenario, resolution_m, z)
    if out.suffix == ".npy":
        np.save(out, grid)
    elif out.suffix == ".pgm":
        img = np.where(grid[::-1], 0, 254).astype(np.uint8)
        out.write_bytes(f"P5\n{img.shape[1]} {img.shape[0]}\n255\n".encode() + img.tobytes())
    else:
        raise ConfigError(f"{out}: expected a .npy or .pgm file name")
    return grid
