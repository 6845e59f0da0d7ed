"""The study's grid A* (`planner.planner = "astar"`): a baseline beside the OMPL planners, on the
same footprint distance field; its cell path is then driven and checked like an se2 plan."""

from __future__ import annotations

import heapq
import math

import numpy as np

from zenav.common.footprint import GridFootprint
from zenav.processes.planner.paths import END_RELAX_M

SQRT2 = math.sqrt(2.0)
_MOVES = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
          (1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2)]


def astar(fp: GridFootprint, start, goal, need: float) -> np.ndarray | None:
    """8-connected grid A* (the study's baseline): a cell is free when the circumscribed circle
    keeps `need`; step cost = length x (1 + 2 x shortfall from 2 x need, in units of need), which
    prefers clearance the way a costmap cost does. (M, 2) cell centres [m] or None."""
    grid = fp.grid
    clear = fp.dist - (abs(fp.centres[-1]) + fp.radius)  # the circumscribed circle's clearance
    s = tuple(int(v) for v in grid.to_cell(np.array([start[:2]]))[0])
    g = tuple(int(v) for v in grid.to_cell(np.array([goal[:2]]))[0])
    free = _free_cells(fp, clear, need, s, g)
    if not (grid.inside(np.array([s[0], g[0]]), np.array([s[1], g[1]])).all() and free[s[1], s[0]]
            and free[g[1], g[0]]):
        return None
    penalty = (1.0 + 2.0 * np.clip((2 * need - clear) / max(need, 1e-3), 0.0, 2.0)).tolist()
    parent = _search(free.tolist(), penalty, (grid.height, grid.width), s, g)
    if g not in parent:
        return None
    cells = [g]
    while cells[-1] != s:
        cells.append(parent[cells[-1]])
    cells.reverse()
    c = np.array(cells)
    xy = grid.cell_center(c[:, 0], c[:, 1])
    xy[0], xy[-1] = start[:2], goal[:2]
    return xy


def _free_cells(fp: GridFootprint, clear: np.ndarray, need: float, s: tuple, g: tuple) -> np.ndarray:
    """(H, W) bool: the circle keeps `need`; within END_RELAX_M (a square) of either end, only the
    inscribed disc has to be clear, since the ends may sit closer to obstacles."""
    grid = fp.grid
    free = clear >= need
    near = np.zeros_like(free)
    for c, r in (s, g):
        rr = int(END_RELAX_M / grid.resolution_m)
        r0, r1 = max(0, r - rr), min(grid.height, r + rr + 1)
        c0, c1 = max(0, c - rr), min(grid.width, c + rr + 1)
        near[r0:r1, c0:c1] = True
    free |= near & (fp.dist > fp.radius)
    return free


def _search(free: list[list[bool]], penalty: list[list[float]], shape: tuple[int, int], s: tuple,
            g: tuple) -> dict:
    """A* on the (H, W) = shape grid from cell s to cell g (col, row), Euclidean heuristic in
    cells; the parent of every cell reached (g among them when a path exists)."""
    h, w = shape
    best = {s: 0.0}
    parent = {s: s}
    heap = [(0.0, 0.0, s)]
    while heap:
        _, gcost, cur = heapq.heappop(heap)
        if cur == g:
            break
        if gcost > best[cur]:
            continue
        cx, cy = cur
        for dx, dy, step in _MOVES:
            nx, ny = cx + dx, cy + dy
            if not (0 <= nx < w and 0 <= ny < h) or not free[ny][nx]:
                continue
            ng = gcost + step * penalty[ny][nx]
            if ng < best.get((nx, ny), math.inf):
                best[(nx, ny)] = ng
                parent[(nx, ny)] = cur
                heapq.heappush(heap, (ng + math.hypot(g[0] - nx, g[1] - ny), ng, (nx, ny)))
    return parent
