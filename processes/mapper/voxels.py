"""The 3D LiDAR's rays through the voxel layer: a (Z, H, W) log-odds grid of the heights the robot
can hit, band_m = (floor clearance, robot top) [m], in voxel_height_m slices.

Only the stretch of each ray inside the band matters: it is traced from where it enters the band to
where it leaves it (or ends), so a ray from a mast-mounted sensor costs the few cells near its end,
not its whole length. Returns on the floor or above the robot mark nothing.
"""

from __future__ import annotations

import math

import numpy as np

from zenav.common.geometry import transform_points
from zenav.common.grid import GridSpec
from zenav.common.scenario.params import MapperParams
from zenav.processes.mapper.raytrace import walk_by_length


def voxel_levels(band_m: tuple[float, float], voxel_height_m: float) -> int:
    """Number of voxel slices [voxel_height_m each] that cover the height band [m] (at least one)."""
    return max(1, math.ceil((band_m[1] - band_m[0]) / voxel_height_m))


def band_rays(points_base: np.ndarray, origin_base: tuple[float, float, float], band_m: tuple[float, float],
              p: MapperParams, resolution_m: float):
    """(origin, ends, t_in, t_out) of the rays to trace: origin (3,) [m] the sensor in base_link,
    ends (N, 3) [m] the returns in base_link pushed hit_offset_m further along their rays, and the
    segment parameters in [0, 1] where each ray enters and leaves the band.

    Rays that stay above the band and returns beyond points_max_range_m (horizontally) are dropped;
    of rays that end in the same voxel only one is kept, as rays from one origin to one voxel cross
    the same cells.
    """
    pts = np.asarray(points_base, dtype=float).reshape(-1, 3)
    o = np.asarray(origin_base, dtype=float)
    ray = pts - o
    length = np.linalg.norm(ray, axis=1)
    keep = length > 1e-6
    pts = pts[keep] + ray[keep] * (p.hit_offset_m / length[keep])[:, None]
    z0, z_lo, z_hi = o[2], band_m[0], band_m[1]
    ze = pts[:, 2]
    horizontal = np.hypot(pts[:, 0] - o[0], pts[:, 1] - o[1])
    dz = np.where(ze == z0, 1e-12, z0 - ze)
    t_in = np.where(z0 > z_hi, (z0 - z_hi) / dz, 0.0)
    t_out = np.where(ze < z_lo, (z0 - z_lo) / dz, 1.0)
    use = (t_in < t_out) & (t_in <= 1.0) & (horizontal <= p.points_max_range_m)
    if z0 > z_hi:
        use &= ze < z_hi
    pts, t_in, t_out = pts[use], np.clip(t_in[use], 0.0, 1.0), np.clip(t_out[use], 0.0, 1.0)
    key = np.floor(pts / (resolution_m, resolution_m, p.voxel_height_m)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return o, pts[first], t_in[first], t_out[first]


def ray_voxels(grid: GridSpec, world_from_base: tuple[float, float, float], rays, band_m: tuple[float, float],
               voxel_height_m: float, levels: int):
    """(hits, passed): flat indices (level, row, col) (may repeat) of the voxels the rays of
    `band_rays` end in and of those they cross inside the band before their end; world_from_base
    [m, m, rad] places base_link in the map. A ray's end voxel is a hit only when the ray gets
    there inside the band."""
    o, pts, t_in, t_out = rays
    g = grid
    z0, z_lo, z_hi = o[2], band_m[0], band_m[1]
    seg0 = o + t_in[:, None] * (pts - o)
    seg1 = o + t_out[:, None] * (pts - o)
    starts_w = transform_points(world_from_base, seg0[:, :2])
    ends_w = transform_points(world_from_base, seg1[:, :2])
    beam, cols, rows, last, t = walk_by_length(g.to_cell_float(starts_w), g.to_cell_float(ends_w))
    last &= t_out[beam] >= 1.0  # the end cell is the return's only when the ray gets there
    tt = t_in[beam] + t * (t_out[beam] - t_in[beam])
    z = np.where(last, pts[beam, 2], z0 + tt * (pts[beam, 2] - z0))
    in_band = (z >= z_lo) & (z <= z_hi) & g.inside(cols, rows)
    level = np.minimum(((z - z_lo) / voxel_height_m).astype(np.int64), levels - 1)
    flat = (level * g.height + rows) * g.width + cols
    return flat[in_band & last], flat[in_band & ~last]
