"""Where a restarted mapper resumes: the map it had built and the correction it had found.

A restarted mapper that started a new map would also start a new map_odom, and the drive pose
would fall back on the estimate's drift. The checkpoint holds the layers the others are computed
from (2D and 3D log-odds, the cells observed, and the matcher's own 2D layer when it keeps one),
map_odom, the scan counters and the motion since the last match (which sizes the next search);
`restore` rebuilds the occupied, surface, likelihood-field, lethal, map and costmap layers from
them. With a prior map the layers are not kept: the static layer is the prior, and the live
obstacle layer is rebuilt by the next scans.
"""

from __future__ import annotations

import numpy as np

from zenav.processes.mapper.core import MapperCore, MotionSince
from zenav.processes.mapper.prior import PriorMapperCore

COUNTS = ("scans", "matched", "rejected", "unmatched", "inserted", "untrusted")


def snapshot(core: MapperCore) -> dict[str, np.ndarray]:
    """The arrays a restarted mapper resumes from (for np.savez)."""
    out = {"map_from_odom": np.asarray(core.map_from_odom, dtype=float),
           "counts": np.array([core.counts[k] for k in COUNTS], dtype=np.int64),
           "updates": np.array(core.updates, dtype=np.int64), **_motion(core.motion)}
    if not isinstance(core, PriorMapperCore):
        out.update(_layers(core))
    return out


def _layers(core: MapperCore) -> dict[str, np.ndarray]:
    """The layers a mapping core is rebuilt from, by name; the matcher's only when it keeps its own."""
    layers = {"log_odds": core.log_odds, "voxels": core.voxels, "observed": core.observed}
    if core.keeps_match_layer:
        layers.update(match_log_odds=core.match_log_odds, match_observed=core.match_observed)
    return layers


def _motion(m: MotionSince) -> dict[str, np.ndarray]:
    return {"motion_last": np.full(3, np.nan) if m.last is None else np.asarray(m.last, dtype=float),
            "motion_since": np.array([m.dist_m, m.turn_rad]), "motion_cov0": np.asarray(m.cov0, dtype=float),
            "motion_started": np.array(m.started)}


def restore(core: MapperCore, saved) -> None:
    """Put a snapshot back into a fresh core of the same grid and parameters; ValueError when the
    snapshot does not fit it."""
    core.map_from_odom = tuple(float(v) for v in saved["map_from_odom"])
    counts = np.asarray(saved["counts"])
    if counts.shape != (len(COUNTS),):
        raise ValueError(f"counters {counts.shape}, expected {len(COUNTS)}")
    core.counts.update(zip(COUNTS, (int(c) for c in counts)))
    core.updates = int(saved["updates"])
    m = core.motion
    last = np.asarray(saved["motion_last"], dtype=float)
    m.last = None if np.isnan(last).any() else tuple(float(v) for v in last)
    m.dist_m, m.turn_rad = (float(v) for v in saved["motion_since"])
    m.cov0 = np.asarray(saved["motion_cov0"], dtype=float).reshape(3, 3)
    m.started = bool(saved["motion_started"])
    if isinstance(core, PriorMapperCore):
        return
    layers = _layers(core)
    for name, mine in layers.items():
        if name not in saved:
            raise ValueError(f"{name} missing (the checkpoint is of other mapper parameters)")
        if saved[name].shape != mine.shape:
            raise ValueError(f"{name} {saved[name].shape}, expected {mine.shape}")
    for name, mine in layers.items():
        mine[:] = saved[name]
    core.occupied2d[:] = core.match_log_odds > core.threshold
    if core.voxels.shape[0]:
        core.lethal3d[:] = (core.voxels > core.threshold).any(axis=0)
    every = np.arange(core.log_odds.size)
    core._update_surface(every)
    core._refresh(every)
