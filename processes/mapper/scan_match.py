"""Correlative scan-to-map matching, the kind Cartographer's real-time correlative matcher and Karto's
(slam_toolbox's) use: an exhaustive search of a window of poses around the estimate, scored against
a smoothed likelihood field of the map, then refined, with a covariance read off the score surface.

- The likelihood field is exp(-d^2 / 2 sigma^2) of each cell's distance d to the nearest occupied
  cell (0 beyond a reach), kept up to date only around the cells whose occupied state changed.
- The search runs coarse to fine: the field max-pooled over blocks of cells gives an upper bound of
  every pose in a block (branch and bound, one level), so only the blocks that can beat the best
  pose found so far are searched cell by cell; the best cell pose is then refined by a few
  Gauss-Newton steps on the field read bilinearly (sub-cell, sub-step).
- The covariance is the spread of the candidates weighted by exp((score - best) / temperature): a
  featureless aisle scores the same all along it, so the covariance is wide along the aisle and
  narrow across it. The confidence is the best pose's mean likelihood over the scored returns.

Numpy and scipy only; the cost is candidates x returns plus the field's update near the changes,
never the map's area.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt, maximum_filter

from zenav.common.grid import GridSpec
from zenav.common.scenario.params import MapperParams

BLOCK = 3  # [cells] side of a coarse block of the branch-and-bound level


class LikelihoodField:
    """(H, W) float32 likelihood exp(-d^2 / 2 sigma^2) of the distance d [m] from each cell centre
    to the nearest occupied cell centre, 0 where d is beyond reach_m; `dist` holds d capped at reach.

    `update` recomputes the cells within reach of the cells whose occupied state flipped, from the
    occupied cells within reach of those, so it equals a whole-map transform at a scan's cost.
    """

    def __init__(self, grid: GridSpec, sigma_m: float, reach_m: float):
        self.grid, self.sigma_m = grid, sigma_m
        self.reach = max(1, int(math.ceil(reach_m / grid.resolution_m)))  # [cells]
        self.reach_m = self.reach * grid.resolution_m
        self.dist = np.full(grid.shape, self.reach_m, np.float32)
        self.field = np.zeros(grid.shape, np.float32)
        self.cells_updated = 0  # cells recomputed by the last update

    def update(self, occupied: np.ndarray, flipped: np.ndarray) -> None:
        """Bring the field up to date after the flat cells `flipped` changed in `occupied` (H, W)."""
        self.cells_updated = 0
        if not len(flipped):
            return
        g, R = self.grid, self.reach
        rows, cols = np.divmod(np.asarray(flipped), g.width)
        r0, r1 = max(int(rows.min()) - R, 0), min(int(rows.max()) + R + 1, g.height)
        c0, c1 = max(int(cols.min()) - R, 0), min(int(cols.max()) + R + 1, g.width)
        sr0, sc0 = max(r0 - R, 0), max(c0 - R, 0)
        sr1, sc1 = min(r1 + R, g.height), min(c1 + R, g.width)
        src = occupied[sr0:sr1, sc0:sc1]
        inner = (slice(r0 - sr0, r1 - sr0), slice(c0 - sc0, c1 - sc0))
        if src.any():
            d = np.minimum(distance_transform_edt(~src, sampling=g.resolution_m)[inner], self.reach_m)
        else:
            d = np.full((r1 - r0, c1 - c0), self.reach_m)
        self.dist[r0:r1, c0:c1] = d
        self.field[r0:r1, c0:c1] = np.where(d < self.reach_m, np.exp(-0.5 * (d / self.sigma_m) ** 2), 0.0)
        self.cells_updated = (r1 - r0) * (c1 - c0)


@dataclass(frozen=True)
class Window:
    """Half-widths of the search: xy_m [m] in x and y, yaw_rad [rad]."""

    xy_m: float
    yaw_rad: float


@dataclass
class Match:
    """A scan's best fit: offset (dx [m], dy [m], dyaw [rad]) of the LiDAR's pose in the map from the
    pose the search started at, its 3x3 covariance (x, y, yaw), the confidence (mean likelihood of
    the scored returns at the fit, in [0, 1]), and how many returns were scored."""

    offset: tuple[float, float, float]
    cov: np.ndarray
    confidence: float
    returns: int


def _scored_returns(field: LikelihoodField, grid: GridSpec, p: MapperParams, base, angles, ranges,
                    window: Window):
    """(angles, ranges) of the returns to score: evenly picked up to match_max_returns, then those
    with an occupied cell within the window's reach of where they land from base. A return that
    lands past what is mapped so far would score more the further back the pose moved: scored, it
    would pull the fit back along uniform aisles."""
    pick = np.linspace(0, len(ranges) - 1, min(len(ranges), p.match_max_returns)).astype(np.int64)
    angles, ranges = np.asarray(angles)[pick], np.asarray(ranges)[pick]
    a = base[2] + angles
    c = np.floor(grid.to_cell_float(np.column_stack((base[0] + ranges * np.cos(a),
                                                      base[1] + ranges * np.sin(a))))).astype(np.int64)
    inside = grid.inside(c[:, 0], c[:, 1])
    d = np.full(len(ranges), np.inf)
    d[inside] = field.dist[c[inside, 1], c[inside, 0]]
    reach = np.minimum(window.xy_m + window.yaw_rad * ranges + grid.resolution_m, field.reach_m - 1e-6)
    keep = d <= reach
    return angles[keep], ranges[keep], len(pick)


def _cells(grid: GridSpec, base, ths: np.ndarray, angles: np.ndarray, ranges: np.ndarray):
    """(T, N) continuous cell coordinates (col, row) of each return seen from base turned by each ths."""
    a = base[2] + ths[:, None] + angles[None, :]
    cx = (base[0] + ranges * np.cos(a) - grid.origin_xy[0]) / grid.resolution_m
    cy = (base[1] + ranges * np.sin(a) - grid.origin_xy[1]) / grid.resolution_m
    return cx, cy


def _lookup(F: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    h, w = F.shape
    return F[np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)]


def _prior(p: MapperParams, window: Window, dx, dy, dth):
    """The prior's penalty of a move, in units of the mean likelihood: match_prior_weight at an x-y
    move of one window, match_prior_yaw_weight at a turn of one window."""
    return (p.match_prior_weight * (dx ** 2 + dy ** 2) / window.xy_m ** 2
            + p.match_prior_yaw_weight * (dth / window.yaw_rad) ** 2)


def _grid_scores(F, c0, r0, offs_c, offs_r):
    """(T, len(offs_r), len(offs_c)) mean of F over the returns (cells c0, r0 (T, N)) moved by
    whole-cell offsets."""
    rows = r0[:, None, None, :] + offs_r[None, :, None, None]
    cols = c0[:, None, None, :] + offs_c[None, None, :, None]
    return _lookup(F, rows, cols).mean(axis=3)


def _search(field: LikelihoodField, grid: GridSpec, p: MapperParams, window: Window, ths, cx, cy):
    """Branch and bound over whole-cell offsets within the window at each heading ths: the blocks of
    BLOCK x BLOCK offsets scored on the max-pooled field (an upper bound of each pose in the block)
    are opened best first until none left can beat the best pose. Returns (scores (T, K, K) of
    every offset, NaN where not opened; offsets in cells (K,); index of the best)."""
    res = grid.resolution_m
    n = int(math.ceil(window.xy_m / res))
    offs = np.arange(-n, n + 1)
    c0, r0 = np.floor(cx).astype(np.int64), np.floor(cy).astype(np.int64)
    # the max over cells [r, r + BLOCK) x [c, c + BLOCK) at (r, c), around the scan only
    lo_r, lo_c = max(int(r0.min()) - n, 0), max(int(c0.min()) - n, 0)
    hi_r, hi_c = min(int(r0.max()) + n + BLOCK, grid.height), min(int(c0.max()) + n + BLOCK, grid.width)
    crop = field.field[lo_r:hi_r, lo_c:hi_c]
    pooled = maximum_filter(crop, size=BLOCK, origin=-(BLOCK // 2), mode="constant", cval=0.0)
    starts = offs[::BLOCK]
    upper = _grid_scores(pooled, c0 - lo_c, r0 - lo_r, starts, starts)
    dth_pen = p.match_prior_yaw_weight * (ths / window.yaw_rad) ** 2
    upper -= dth_pen[:, None, None]
    scores = np.full((len(ths), len(offs), len(offs)), np.nan)
    best = -np.inf
    F = field.field
    for flat in np.argsort(-upper, axis=None):
        t, i, j = np.unravel_index(flat, upper.shape)
        if upper[t, i, j] <= best:
            break
        rs, cs = offs[i * BLOCK:(i + 1) * BLOCK], offs[j * BLOCK:(j + 1) * BLOCK]
        s = _grid_scores(F, c0[t:t + 1], r0[t:t + 1], cs, rs)[0]
        scores[t, i * BLOCK:i * BLOCK + len(rs), j * BLOCK:j * BLOCK + len(cs)] = s
        pen = _prior(p, window, cs[None, :] * res, rs[:, None] * res, ths[t])
        best = max(best, float(np.max(s - pen)))
    return scores, offs


def _covariance(scores: np.ndarray, ths: np.ndarray, offs_m: np.ndarray, p: MapperParams,
                res: float, dth: float) -> np.ndarray:
    """3x3 covariance (x, y, yaw) of the offsets weighted by exp((score - best) / temperature) over
    the opened candidates (the unopened scored at most their block's bound, below the best), plus
    the discretisation's own variance (a uniform over one step)."""
    ok = np.isfinite(scores)
    s = np.where(ok, scores, -np.inf)
    w = np.exp((s - s.max()) / p.match_cov_temperature)
    w /= w.sum()
    T, Y, X = np.meshgrid(ths, offs_m, offs_m, indexing="ij")
    pts = np.stack((X.ravel(), Y.ravel(), T.ravel()))
    mean = pts @ w.ravel()
    d = pts - mean[:, None]
    cov = (d * w.ravel()) @ d.T
    return cov + np.diag([res ** 2 / 12, res ** 2 / 12, dth ** 2 / 12])


def _bilinear(F: np.ndarray, px: np.ndarray, py: np.ndarray):
    """F read bilinearly over cell centres at continuous cell coordinates (px, py), and its
    gradient per cell (d/dpx, d/dpy)."""
    x, y = px - 0.5, py - 0.5
    c, r = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - c, y - r
    f00, f01 = _lookup(F, r, c), _lookup(F, r, c + 1)
    f10, f11 = _lookup(F, r + 1, c), _lookup(F, r + 1, c + 1)
    value = f00 * (1 - fx) * (1 - fy) + f01 * fx * (1 - fy) + f10 * (1 - fx) * fy + f11 * fx * fy
    gx = (f01 - f00) * (1 - fy) + (f11 - f10) * fy
    gy = (f10 - f00) * (1 - fx) + (f11 - f01) * fx
    return value, gx, gy


def _refine(F: np.ndarray, grid: GridSpec, p: MapperParams, window: Window, base, angles, ranges,
            centre, dth: float, iterations: int = 6):
    """Gauss-Newton from the search's best cell pose `centre` (dx, dy, dth): minimises the sum over
    the returns of (1 - likelihood)^2, the field read bilinearly over cell centres, each step kept
    within a cell and a heading step of the centre (the prior chose the centre; near the peak,
    where the field is flat, it would outweigh the data here). Returns ((dx, dy, dth), mean
    likelihood)."""
    res = grid.resolution_m
    x = np.array(centre, dtype=float)
    lo, hi = x - (res, res, dth), x + (res, res, dth)
    for _ in range(iterations):
        a = base[2] + x[2] + angles
        ex, ey = ranges * np.cos(a), ranges * np.sin(a)
        px = (base[0] + x[0] + ex - grid.origin_xy[0]) / res
        py = (base[1] + x[1] + ey - grid.origin_xy[1]) / res
        value, gx, gy = _bilinear(F, px, py)
        J = np.column_stack((gx / res, gy / res, (-gx * ey + gy * ex) / res))
        H = J.T @ J + 1e-9 * np.eye(3)
        g = J.T @ (1.0 - value)
        try:
            step = np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        x = np.clip(x + step, lo, hi)
        if np.all(np.abs(step) < (1e-4, 1e-4, 1e-5)):
            break
    a = base[2] + x[2] + angles
    like = _bilinear(F, (base[0] + x[0] + ranges * np.cos(a) - grid.origin_xy[0]) / res,
                     (base[1] + x[1] + ranges * np.sin(a) - grid.origin_xy[1]) / res)[0]
    return (float(x[0]), float(x[1]), float(x[2])), float(like.mean())


def correlative_match(field: LikelihoodField, grid: GridSpec, p: MapperParams, base, angles: np.ndarray,
                      ranges: np.ndarray, window: Window) -> Match | None:
    """The best fit of a scan's returns (angles [rad], ranges [m] from the LiDAR) to the map, moving
    `base` (the LiDAR's pose in the map by the estimate) within `window`; None when too few returns
    land near mapped obstacles to say (an empty map, or a scan of unmapped space)."""
    if len(ranges) < p.match_min_returns:
        return None
    angles, ranges, picked = _scored_returns(field, grid, p, base, angles, ranges, window)
    if len(ranges) < max(p.match_min_returns, p.match_min_support * picked):
        return None
    res = grid.resolution_m
    window = Window(max(window.xy_m, res), max(window.yaw_rad, 1e-3))  # never an empty search
    # a heading step that moves the farthest return by at most one cell
    dth = min(res / max(float(ranges.max()), res), window.yaw_rad)
    m = int(math.ceil(window.yaw_rad / dth))
    ths = np.arange(-m, m + 1) * dth
    cx, cy = _cells(grid, base, ths, angles, ranges)
    scores, offs = _search(field, grid, p, window, ths, cx, cy)
    offs_m = offs * res
    t, i, j = np.unravel_index(int(np.nanargmax(scores - _prior_grid(p, window, ths, offs_m))), scores.shape)
    centre = (float(offs_m[j]), float(offs_m[i]), float(ths[t]))
    offset, like = _refine(field.field, grid, p, window, base, angles, ranges, centre, dth)
    cov = _covariance(scores, ths, offs_m, p, res, dth)
    return Match(offset, cov, like, len(ranges))


def _prior_grid(p: MapperParams, window: Window, ths: np.ndarray, offs_m: np.ndarray) -> np.ndarray:
    T, Y, X = np.meshgrid(ths, offs_m, offs_m, indexing="ij")
    return _prior(p, window, X, Y, T)


def accepted_offset(match: Match, p: MapperParams):
    """(offset taken, constrained flags): the match's offset in the directions its covariance
    constrains (x-y eigen-directions with a standard deviation within match_max_sigma_m, yaw
    within match_max_sigma_rad), zero in the others. The flags are (the narrower x-y
    eigen-direction, the wider one, yaw); all False when the match is not confident (mean
    likelihood below match_min_score)."""
    none = (0.0, 0.0, 0.0), (False, False, False)
    if match.confidence < p.match_min_score:
        return none
    vals, vecs = np.linalg.eigh(match.cov[:2, :2])
    tight = np.sqrt(np.maximum(vals, 0.0)) <= p.match_max_sigma_m
    o = np.array(match.offset[:2])
    xy = sum((float(vecs[:, k] @ o) * vecs[:, k] for k in range(2) if tight[k]), np.zeros(2))
    yaw_ok = math.sqrt(max(float(match.cov[2, 2]), 0.0)) <= p.match_max_sigma_rad
    taken = (float(xy[0]), float(xy[1]), match.offset[2] if yaw_ok else 0.0)
    return taken, (bool(tight[0]), bool(tight[1]), yaw_ok)
