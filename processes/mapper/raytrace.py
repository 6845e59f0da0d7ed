"""The exact grid walk of LiDAR beams and the log-odds update of the cells a scan traced.

Beams are walked cell by cell, all at once (no per-cell Python loop), in continuous cell units
(col, row). A scan's beams become two lists of flat cell indices, hit and passed through, that
`apply_log_odds` adds to a log-odds layer, saturating at l_min and l_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zenav.common.geometry import transform_points
from zenav.common.grid import GridSpec
from zenav.common.scenario.params import MapperParams

# [beams] a run of at most this many beams without a return, between two with returns, is taken for
# dropouts (insertion_ranges)
DROPOUT_RUN = 3


def beam_walk(origin: np.ndarray, ends: np.ndarray):
    """Every grid cell each segment origin -> ends[i] passes through, in order (exact grid walk).

    origin (2,) or (N, 2) and ends (N, 2) are in continuous cell units (col, row). The walk splits each segment
    at its crossings with the integer grid lines and takes the cell of each piece's midpoint, all
    beams at once (no per-cell Python loop). Returns, per visited cell: beam index, col, row, a mask
    that is True for the last cell of each beam (the one holding the end point), and the segment
    parameter t in [0, 1] of the piece's midpoint (so a 3D ray's height in that cell can be read).
    """
    ends = np.atleast_2d(ends).astype(float)
    n = len(ends)
    origin = np.broadcast_to(np.asarray(origin, dtype=float), ends.shape)  # one origin, or one per beam
    d = ends - origin
    start_cell = np.floor(origin)
    end_cell = np.floor(ends)
    counts = np.abs(end_cell - start_cell).astype(np.int64)  # (N, 2) lines crossed along x and y
    ts = []
    for axis in (0, 1):
        m = int(counts[:, axis].max(initial=0))
        if m == 0:
            continue
        k = np.arange(m)[None, :]
        step = np.sign(d[:, axis])[:, None]
        # first line crossed is start+1 going up, start going down
        lines = start_cell[:, axis][:, None] + np.where(step > 0, k + 1, -k)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (lines - origin[:, axis][:, None]) / d[:, axis][:, None]
        t[k >= counts[:, axis][:, None]] = 1.0
        ts.append(np.clip(t, 0.0, 1.0))
    t = np.sort(np.concatenate([np.zeros((n, 1))] + ts + [np.ones((n, 1))], axis=1), axis=1)
    t0, t1 = t[:, :-1], t[:, 1:]
    valid = t1 > t0
    # the last piece ends at t = 1: make sure the end cell is present even for zero-length beams
    last = np.zeros_like(valid)
    last_idx = np.where(valid.any(axis=1), valid.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1), 0)
    last[np.arange(n), last_idx] = True
    valid |= last
    mid = (t0 + t1) / 2
    beam = np.broadcast_to(np.arange(n)[:, None], mid.shape)[valid]
    mid = mid[valid]
    cells = np.floor(origin[beam] + mid[:, None] * d[beam])
    is_last = last[valid]
    cells[is_last] = end_cell[beam[is_last]]  # exact end cell despite round-off
    return beam, cells[:, 0].astype(np.int64), cells[:, 1].astype(np.int64), is_last, mid


def walk_by_length(starts: np.ndarray, ends: np.ndarray, groups: int = 4):
    """beam_walk of many segments of mixed lengths, in `groups` batches of similar length (the walk
    pads every segment of a batch to the longest), beams not in order. Same returns."""
    n = len(ends)
    if n < 64:
        return beam_walk(starts, ends)
    cells = np.abs(np.floor(ends) - np.floor(starts)).sum(axis=1)
    order = np.argsort(cells, kind="stable")
    parts = [beam_walk(starts[idx], ends[idx]) for idx in np.array_split(order, groups)]
    idxs = np.array_split(order, groups)
    beam = np.concatenate([idx[b] for idx, (b, *_) in zip(idxs, parts)])
    return (beam, *(np.concatenate([part[k] for part in parts]) for k in range(1, 5)))


def beam_cells(origin: np.ndarray, ends: np.ndarray):
    """beam_walk without the segment parameter: (beam index, col, row, last-cell mask)."""
    return beam_walk(origin, ends)[:4]


def log_odds(p: float) -> float:
    """The log-odds ln(p / (1 - p)) of a probability p in (0, 1)."""
    return math.log(p / (1 - p))


@dataclass
class Sweep:
    """A 2D scan ready to insert: its fitted pose in the map, whether that pose is trusted (an
    untrusted sweep is not inserted) and, per usable beam, angle [rad], range to insert to [m],
    whether it returned, and where along it the surface is (t in [0, 1])."""

    pose: tuple[float, float, float]
    angles: np.ndarray
    ranges: np.ndarray
    hit: np.ndarray
    surface_t: np.ndarray
    trusted: bool = True
    # [m] per beam: cells whose stretch of the beam has its middle within this of the surface are not cleared
    keep_m: np.ndarray | None = None


def grazing_margins(angles: np.ndarray, ranges: np.ndarray, hit: np.ndarray, margin_m: float,
                    max_m: float) -> np.ndarray:
    """[m] per beam, how far before its surface a beam clears nothing: margin_m / sin(incidence),
    capped at max_m, the incidence read off the surface through the neighbouring beams' returns
    (0 for beams without a return; margin_m where no neighbour returned).

    A beam that grazes a surface runs within margin_m of it for margin_m / sin(incidence) before
    it ends; with the pose a few mm off, that stretch lies in the surface's first row of cells
    (whose centres are inside the obstacle) and would clear them.
    """
    n = len(ranges)
    out = np.zeros(n)
    if n == 0:
        return out
    xy = np.column_stack((ranges * np.cos(angles), ranges * np.sin(angles)))
    prev_i, next_i = np.maximum(np.arange(n) - 1, 0), np.minimum(np.arange(n) + 1, n - 1)
    prev_i = np.where(hit[prev_i], prev_i, np.arange(n))
    next_i = np.where(hit[next_i], next_i, np.arange(n))
    tangent = xy[next_i] - xy[prev_i]
    length = np.hypot(tangent[:, 0], tangent[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        sin_inc = np.abs(np.cos(angles) * tangent[:, 1] - np.sin(angles) * tangent[:, 0]) / length
        m = np.minimum(margin_m / sin_inc, max_m)
    m = np.where(length > 1e-9, m, margin_m)
    out[hit] = np.nan_to_num(m, nan=margin_m, posinf=max_m)[hit]
    return out


def insertion_ranges(ranges: np.ndarray, range_max_m: float, hit_offset_m: float, resolution_m: float):
    """(usable, hit, r, surface_t) of a scan's ranges [m]: usable marks the beams that are not NaN;
    for those, whether each returned, the range to insert it to [m] and where along that the
    surface is (t in [0, 1]).

    A hit is inserted hit_offset_m past its return, so the cell behind the face is marked. A beam
    with no return clears to range_max_m, or, in a run of at most DROPOUT_RUN beams without a return
    between two beams with returns, only to the nearer of those two ranges less a cell (dropouts: at
    1 % a beam, two in a row come a few times a run, and cleared to range_max they cut a line
    through an obstacle whose face the map did not hold yet).
    """
    ranges = np.asarray(ranges, dtype=float)
    ok = ~np.isnan(ranges)
    hit = ok & np.isfinite(ranges) & (ranges < range_max_m)
    n = len(ranges)
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(hit, idx, -1))  # the last beam with a return at or before i
    nxt = np.minimum.accumulate(np.where(hit, idx, n)[::-1])[::-1]  # the first at or after i
    bracketed = ~hit & (prev >= 0) & (nxt < n) & (nxt - prev - 1 <= DROPOUT_RUN)
    rr = np.where(hit, ranges, np.inf)
    near = np.minimum(rr[np.clip(prev, 0, n - 1)], rr[np.clip(nxt, 0, n - 1)]) if n else rr
    clear_to = np.where(bracketed, np.maximum(near - resolution_m, 0.0), range_max_m)
    r = np.where(hit, ranges + hit_offset_m, clear_to)[ok]
    surface_t = np.where(hit, ranges, clear_to)[ok] / np.maximum(r, 1e-9)
    return ok, hit[ok], r, surface_t


@dataclass
class Walk:
    """A sweep's beams walked through the grid once, for any number of layers (walk_cells): per
    visited cell, its flat index, whether it is on the grid, its beam, whether it is its beam's
    last, whether that beam returned, and the beam's length left to its surface [share of the beam];
    per beam, the range it is inserted to [m]."""

    flat: np.ndarray
    inside: np.ndarray
    beam: np.ndarray
    last: np.ndarray
    returned: np.ndarray
    before: np.ndarray
    ranges: np.ndarray


def sweep_walk(grid: GridSpec, sweep: Sweep) -> Walk:
    """Walk a sweep's beams from its pose through `grid` (beam_walk)."""
    a, r = sweep.angles, sweep.ranges
    ends_base = np.column_stack((r * np.cos(a), r * np.sin(a)))
    ends = grid.to_cell_float(transform_points(sweep.pose, ends_base))
    origin = grid.to_cell_float(np.array(sweep.pose[:2]))
    beam, cols, rows, last, t = beam_walk(origin, ends)
    return Walk(rows * grid.width + cols, grid.inside(cols, rows), beam, last, sweep.hit[beam],
                sweep.surface_t[beam] - t, r)


def walk_cells(walk: Walk, log_odds_layer: np.ndarray, threshold: float, keep_m: np.ndarray | None = None,
               also_blocking: np.ndarray | None = None):
    """(hits, passed) of one layer: flat indices (may repeat) of the grid cells the walked beams
    end in with a return, and of those they cross before their surface (less keep_m [m] per beam
    before it, when given); cells outside the grid are left out.

    A beam with no return that crosses a cell the layer (or `also_blocking`, another log-odds
    layer of the grid) holds as occupied (log-odds above threshold) was most likely a dropout too:
    it stops short of that cell, so dropouts do not eat holes through known walls. Beams with a
    return pass all the way to it.
    """
    flat, inside, beam, last, returned = walk.flat, walk.inside, walk.beam, walk.last, walk.returned
    at = np.where(inside, flat, 0)
    occupied = log_odds_layer.reshape(-1)[at] > threshold
    if also_blocking is not None:
        occupied |= also_blocking.reshape(-1)[at] > threshold
    blocked = ~returned & inside & occupied
    if blocked.any():
        inside = inside & before_first_block(beam, blocked)
    before = walk.before
    if keep_m is not None:
        before = before - keep_m[beam] / np.maximum(walk.ranges[beam], 1e-9)
    inside = inside & (last | (before > 0))
    is_hit = last & returned
    return flat[is_hit & inside], flat[~is_hit & inside]


def sweep_cells(grid: GridSpec, log_odds_layer: np.ndarray, threshold: float, sweep: Sweep):
    """walk_cells of one layer for a sweep (its keep_m applied): (hits, passed)."""
    return walk_cells(sweep_walk(grid, sweep), log_odds_layer, threshold, sweep.keep_m)


def before_first_block(beam: np.ndarray, blocked: np.ndarray) -> np.ndarray:
    """Mask of the walked cells (beam index per cell, beams contiguous) that come before their
    beam's first blocked cell."""
    seen_block = np.cumsum(blocked)
    first = np.flatnonzero(np.r_[True, beam[1:] != beam[:-1]])  # each beam's first cell
    before = (seen_block - blocked)[first]
    return seen_block - np.repeat(before, np.diff(np.r_[first, len(beam)])) == 0


def split_hits(hits: np.ndarray, passed: np.ndarray, scratch: np.ndarray):
    """(hits, free): the cells crossed but not hit this sweep. Indices may repeat: a fancy-indexed
    update with repeats writes the same value once, so no sort-unique over the beams is needed;
    the flat scratch mask (all False) is set and reset at the hit cells only (no whole-map pass)."""
    scratch[hits] = True
    free = passed[~scratch[passed]]
    scratch[hits] = False
    return hits, free


def apply_log_odds(layer: np.ndarray, hits: np.ndarray, free: np.ndarray, p: MapperParams) -> None:
    """Add l_miss at the flat indices `free` and l_hit at `hits` of a flat log-odds layer, in place,
    saturating at l_min and l_max."""
    layer[free] = np.maximum(layer[free] + p.l_miss, p.l_min)
    layer[hits] = np.minimum(layer[hits] + p.l_hit, p.l_max)
