"""Scan-to-map matching: the small move of a scan's pose that best fits its returns to the map.

A coarse-to-fine search over x, y and yaw around the pose by the estimate, each candidate scored on
the map's occupied evidence at the returns' end points, less a Gaussian prior on the move. The cost
is candidates x returns, never the map's area.
"""

from __future__ import annotations

import numpy as np

from zenav.common.grid import GridSpec
from zenav.common.scenario.params import MapperParams


def match_values(evidence: np.ndarray, grid: GridSpec, base, th, offs_x, offs_y, angles,
                 ranges) -> np.ndarray:
    """(len(offs_x), len(offs_y), returns) occupied evidence in [0, 1] at each return's end seen
    from base moved by (ox, oy, th): log-odds saturated at the occupied threshold, bilinear."""
    g = grid
    a = base[2] + th + angles
    px = (base[0] + ranges * np.cos(a) - g.origin_xy[0]) / g.resolution_m - 0.5
    py = (base[1] + ranges * np.sin(a) - g.origin_xy[1]) / g.resolution_m - 0.5
    cx, cy = np.broadcast_arrays(px[None, None, :] + offs_x[:, None, None] / g.resolution_m,
                                 py[None, None, :] + offs_y[None, :, None] / g.resolution_m)
    c0, r0 = np.floor(cx).astype(np.int64), np.floor(cy).astype(np.int64)
    fx, fy = cx - c0, cy - r0
    c0, r0 = np.clip(c0, 0, g.width - 2), np.clip(r0, 0, g.height - 2)
    E = evidence
    return (E[r0, c0] * (1 - fx) * (1 - fy) + E[r0, c0 + 1] * fx * (1 - fy)
            + E[r0 + 1, c0] * (1 - fx) * fy + E[r0 + 1, c0 + 1] * fx * fy)


def _stages(p: MapperParams):
    """(step_xy [m], step_th [rad], n_xy, n_th) of each search stage, coarse to fine: the windows
    in 3 steps each way, then a third of a step around the best."""
    return [(p.match_window_m / 3, p.match_window_rad / 2, 3, 2),
            (p.match_window_m / 9, p.match_window_rad / 6, 2, 1)]


def _best_candidate(values: np.ndarray, ox: np.ndarray, oy: np.ndarray, th, w: float, p: MapperParams):
    """((ox, oy, th), score) of the best move in a grid of x and y offsets at heading offset th:
    the evidence summed over the returns, less the prior of weight w."""
    score = values.sum(axis=2) - w * ((ox[:, None] ** 2 + oy[None, :] ** 2) / p.match_window_m ** 2
                                      + (th / p.match_window_rad) ** 2)
    i, j = np.unravel_index(int(np.argmax(score)), score.shape)
    return (float(ox[i]), float(oy[j]), float(th)), float(score[i, j])


def best_offset(evidence: np.ndarray, grid: GridSpec, p: MapperParams, base, angles: np.ndarray,
                ranges: np.ndarray):
    """(ox [m], oy [m], oth [rad]), the move of `base` (the LiDAR's pose in the map by the
    estimate) within +-match_window_m in x and y and +-match_window_rad in yaw that best fits the
    returns (angles [rad], ranges [m]) to the map; None when matching is off or the scan has too
    few returns on known obstacles to say.

    `evidence` (H, W) is the map's log-odds saturated at the occupied threshold, in [0, 1], so the
    newest cells, ahead, count as much as old ones and do not pull the fit back towards where the
    robot came from; it is read bilinearly over cell centres. A candidate's score is the evidence
    at its returns less a Gaussian prior on the move (match_prior_weight of a full score per return
    at a move of one window): along a uniform aisle, where the scan says nothing about the position
    along it, the prior holds the pose. At most match_max_returns returns are used.
    """
    if p.match_window_m <= 0 or len(ranges) < p.match_min_returns:
        return None
    pick = np.linspace(0, len(ranges) - 1, min(len(ranges), p.match_max_returns)).astype(np.int64)
    angles, ranges = angles[pick], ranges[pick]
    step_xy, step_th, n_xy, n_th = _stages(p)[0]
    offs = np.arange(-n_xy, n_xy + 1) * step_xy
    coarse = [(th, match_values(evidence, grid, base, th, offs, offs, angles, ranges))
              for th in np.arange(-n_th, n_th + 1) * step_th]
    # Only returns that land at least half on an occupied cell from the current position (at any
    # of the coarse headings) are scored. Those that reach past the end of what is mapped so far
    # would score more the further back the pose is moved: scored, they pull the fit back along
    # uniform aisles.
    c = n_xy
    on_map = np.any([v[c, c] >= 0.5 for _, v in coarse], axis=0)
    n = int(on_map.sum())
    if n < max(p.match_min_returns, p.match_min_support * len(ranges)):
        return None
    w = p.match_prior_weight * n  # the prior's weight: per scored return
    best, best_score = (0.0, 0.0, 0.0), -np.inf
    for th, v in coarse:
        candidate, score = _best_candidate(v[:, :, on_map], offs, offs, th, w, p)
        if score > best_score:
            best, best_score = candidate, score
    return _refine(evidence, grid, p, base, angles[on_map], ranges[on_map], w, best, best_score)


def _refine(evidence: np.ndarray, grid: GridSpec, p: MapperParams, base, angles: np.ndarray,
            ranges: np.ndarray, w: float, best, best_score: float):
    """The fine stage of best_offset: the best move around the coarse stage's best, or that one."""
    step_xy, step_th, n_xy, n_th = _stages(p)[1]
    centre = best
    offs_x = centre[0] + np.arange(-n_xy, n_xy + 1) * step_xy
    offs_y = centre[1] + np.arange(-n_xy, n_xy + 1) * step_xy
    for th in centre[2] + np.arange(-n_th, n_th + 1) * step_th:
        values = match_values(evidence, grid, base, th, offs_x, offs_y, angles, ranges)
        candidate, score = _best_candidate(values, offs_x, offs_y, th, w, p)
        if score > best_score:
            best, best_score = candidate, score
    return best
