"""Occupancy maps on disk in the ROS map_server format: a YAML file of metadata and a PGM image,
what Nav2's map_saver writes and its map_server loads.

Saving follows map_saver's trinary mode: occupied cells 0 (black), free 254, unknown 205, and the
image's first row is the map's top row (the grid's row 0 is its lowest y, as in an OccupancyGrid).
Loading follows map_server's trinary rule: a pixel's occupancy is p = (255 - value) / 255 (value /
255 with negate), occupied when p > occupied_thresh, free when p < free_thresh, else unknown.

free_thresh is written as 0.196, the ROS 1 map_saver's value, not Nav2 map_saver's default 0.25: an
unknown pixel (205) has p = 50/255 = 0.19608, which a threshold of 0.25 loads back as free (the
slam_toolbox issue "Map free_thresh default value may cause problems").
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from zenav.common.errors import ConfigError
from zenav.common.grid import FREE, OCCUPIED, UNKNOWN, GridSpec

OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
# map_saver's trinary pixels
PIXEL_OCCUPIED, PIXEL_FREE, PIXEL_UNKNOWN = 0, 254, 205
REQUIRED = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")


@dataclass(frozen=True)
class MapFile:
    """A map read from disk: int8 (H, W) cells (100 occupied, 0 free, -1 unknown; row 0 lowest y),
    its grid and the map's yaw [rad] about the origin (the lower-left corner of cell (0, 0))."""

    path: Path
    image: Path
    occ: np.ndarray
    grid: GridSpec
    yaw_rad: float


def save_map(yaml_path: Path, occ: np.ndarray, grid: GridSpec) -> Path:
    """Write int8 (H, W) cells on `grid` as yaml_path and the PGM beside it (same stem); returns the
    PGM's path."""
    yaml_path = Path(yaml_path)
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    pgm = yaml_path.with_suffix(".pgm")
    free_int, occupied_int = round(FREE_THRESH * 100), round(OCCUPIED_THRESH * 100)
    cells = np.asarray(occ, dtype=np.int16)
    pixels = np.full(cells.shape, PIXEL_UNKNOWN, np.uint8)
    known = (cells >= 0) & (cells <= 100)
    pixels[known & (cells <= free_int)] = PIXEL_FREE
    pixels[known & (cells >= occupied_int)] = PIXEL_OCCUPIED
    h, w = cells.shape
    pgm.write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels[::-1].tobytes())
    ox, oy = grid.origin_xy
    # an OccupancyGrid's resolution is a float32: its shortest decimal (0.05, not 0.0500000007)
    yaml_path.write_text(f"image: {pgm.name}\nmode: trinary\nresolution: {str(np.float32(grid.resolution_m))}\n"
                         f"origin: [{float(ox)!r}, {float(oy)!r}, 0.0]\nnegate: 0\n"
                         f"occupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n")
    return pgm


def load_map(yaml_path: Path) -> MapFile:
    """A map_server YAML and its image; ConfigError naming the file and the problem when either is
    missing or malformed."""
    import yaml

    yaml_path = Path(yaml_path)
    try:
        meta = yaml.safe_load(yaml_path.read_text())
    except OSError as exc:
        raise ConfigError(f"{yaml_path}: cannot read the map: {exc.strerror or exc}") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{yaml_path}: not a map YAML: {str(exc).splitlines()[0]}") from None
    resolution, origin, negate, occupied, free = _check_meta(meta, yaml_path)
    image = yaml_path.parent / meta["image"]  # an absolute image path stays as it is
    pixels = read_pgm(image)
    p = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    occ = np.full(p.shape, UNKNOWN, np.int8)
    occ[p > occupied] = OCCUPIED
    occ[p < free] = FREE
    h, w = occ.shape
    return MapFile(yaml_path, image, occ[::-1].copy(), GridSpec(resolution, (origin[0], origin[1]), w, h),
                   origin[2])


def _number(meta: dict, key: str, where: Path) -> float:
    v = meta[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}: {key}: expected a number, got {v!r}")
    return float(v)


def _check_meta(meta, where: Path):
    """(resolution, origin (x, y, yaw), negate, occupied_thresh, free_thresh) of a map YAML."""
    if not isinstance(meta, dict):
        raise ConfigError(f"{where}: not a map YAML: expected keys {', '.join(REQUIRED)}")
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise ConfigError(f"{where}: not a map YAML: missing {', '.join(missing)}")
    if not isinstance(meta["image"], str) or not meta["image"]:
        raise ConfigError(f"{where}: image: expected a file name, got {meta['image']!r}")
    mode = meta.get("mode", "trinary")
    if mode != "trinary":
        raise ConfigError(f"{where}: mode: {mode!r}; only trinary maps are read")
    resolution = _number(meta, "resolution", where)
    if resolution <= 0:
        raise ConfigError(f"{where}: resolution: expected a positive number of metres, got {resolution}")
    origin = meta["origin"]
    if (not isinstance(origin, list) or len(origin) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in origin)):
        raise ConfigError(f"{where}: origin: expected [x, y, yaw], got {origin!r}")
    negate = meta.get("negate", 0)
    if negate not in (0, 1):
        raise ConfigError(f"{where}: negate: expected 0 or 1, got {negate!r}")
    occupied, free = _number(meta, "occupied_thresh", where), _number(meta, "free_thresh", where)
    if not 0.0 <= free <= occupied <= 1.0:
        raise ConfigError(f"{where}: expected 0 <= free_thresh <= occupied_thresh <= 1, "
                          f"got {free} and {occupied}")
    return resolution, tuple(float(v) for v in origin), bool(negate), occupied, free


def read_pgm(path: Path) -> np.ndarray:
    """uint8-valued (H, W) float array of a binary (P5) PGM, top row first, scaled to 0..255."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the map image: {exc.strerror or exc}") from None
    fields, pos = [], 0
    while len(fields) < 4:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.find(b"\n", pos) + 1 or len(data)
            continue
        end = pos
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        if end == pos:
            break
        fields.append(data[pos:end])
        pos = end
    if len(fields) < 4 or fields[0] != b"P5" or not all(f.isdigit() for f in fields[1:]):
        raise ConfigError(f"{path}: not a binary PGM (P5) image")
    w, h, maxval = (int(f) for f in fields[1:])
    if not 0 < maxval < 256:
        raise ConfigError(f"{path}: maxval {maxval}: only 8-bit PGM images are read")
    body = data[pos + 1:pos + 1 + w * h]
    if w == 0 or h == 0 or len(body) != w * h:
        raise ConfigError(f"{path}: a {w} x {h} PGM holds {len(body)} bytes of pixels")
    return np.frombuffer(body, np.uint8).reshape(h, w) * (255.0 / maxval)


def digest(m: MapFile) -> str:
    """sha256 over a map's YAML and its image, "sha256:<hex>": the map a run used, by content."""
    h = hashlib.sha256(Path(m.path).read_bytes())
    h.update(Path(m.image).read_bytes())
    return f"sha256:{h.hexdigest()}"


def resample(m: MapFile, grid: GridSpec) -> np.ndarray:
    """int8 (H, W) cells of `grid` taken from the map's cell under each cell centre (nearest),
    unknown outside it; on the map's own grid, the map itself. ConfigError when the map covers
    none of the grid."""
    rows, cols = np.mgrid[0:grid.height, 0:grid.width]
    centres = grid.cell_center(cols.ravel(), rows.ravel()) - np.asarray(m.grid.origin_xy)
    c, s = math.cos(-m.yaw_rad), math.sin(-m.yaw_rad)
    local = centres @ np.array([[c, s], [-s, c]])  # rotated by -yaw into the map's axes
    src = np.floor(local / m.grid.resolution_m).astype(np.int64)
    inside = m.grid.inside(src[:, 0], src[:, 1])
    out = np.full(grid.width * grid.height, UNKNOWN, np.int8)
    out[inside] = m.occ[src[inside, 1], src[inside, 0]]
    if not (out != UNKNOWN).any():
        raise ConfigError(f"{m.path}: the map ({m.grid.width} x {m.grid.height} cells of "
                          f"{m.grid.resolution_m} m from {m.grid.origin_xy}) has no known cell on "
                          f"the scenario's grid; a map of another world?")
    return out.reshape(grid.shape)


def static_layer(yaml_path: Path, grid: GridSpec) -> np.ndarray:
    """The map at yaml_path on `grid` (load_map, then resample): a mapper's prior static layer."""
    return resample(load_map(yaml_path), grid)
