"""processes/mapper/checkpoint.py: a fresh core restored from a snapshot holds the map, costmap,
likelihood field and map_odom of the core the snapshot was taken of, and fits the next scan as it
would; a snapshot of another grid is refused."""

import io

import numpy as np
import pytest

from tests.unit.test_mapper_scan_match import ANGLES, RANGE_MAX, RES, ROOM, ranges_in, room_core, room_mask
from zenav.common.grid import GridSpec
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper import checkpoint
from zenav.processes.mapper.core import MapperCore


def saved(core: MapperCore):
    """A snapshot through np.savez and back, as the shell writes and reads it."""
    buf = io.BytesIO()
    np.savez(buf, **checkpoint.snapshot(core))
    buf.seek(0)
    return dict(np.load(buf))


def test_a_restored_core_holds_the_map_and_correction_and_fits_the_next_scan_alike():
    grid = GridSpec(RES, (0.0, 0.0), 200, 200)
    mask = room_mask(grid, ROOM)
    core = room_core(grid, mask)
    core.map_from_odom = (0.03, -0.02, 0.01)
    fresh = MapperCore(MapperParams(), grid, RobotParams().inscribed_radius_m)
    checkpoint.restore(fresh, saved(core))
    # the default clearing margin: the matcher's own layer, which by now differs from the map's
    assert core.match_log_odds is not core.log_odds and not np.array_equal(core.match_log_odds, core.log_odds)
    for name in ("log_odds", "observed", "match_log_odds", "match_observed", "occupied2d", "surface", "lethal",
                 "occ", "cost"):
        assert np.array_equal(getattr(fresh, name), getattr(core, name)), name
    assert np.allclose(fresh.field.field, core.field.field)
    assert fresh.map_from_odom == core.map_from_odom and fresh.counts == core.counts
    pose, truth = (6.05, 5.02, 0.62), (6.0, 5.0, 0.6)
    a = core.fit(pose, ANGLES, ranges_in(mask, grid, truth), RANGE_MAX)
    b = fresh.fit(pose, ANGLES, ranges_in(mask, grid, truth), RANGE_MAX)
    assert a.trusted and b.trusted
    assert np.allclose(a.pose, b.pose, atol=1e-9)


def test_a_snapshot_of_another_grid_is_refused():
    core = room_core(GridSpec(RES, (0.0, 0.0), 200, 200), room_mask(GridSpec(RES, (0.0, 0.0), 200, 200), ROOM))
    other = MapperCore(MapperParams(), GridSpec(RES, (0.0, 0.0), 100, 200), RobotParams().inscribed_radius_m)
    with pytest.raises(ValueError, match="log_odds"):
        checkpoint.restore(other, saved(core))


def test_a_snapshot_without_the_matchers_layer_is_refused_by_a_core_that_keeps_one():
    grid = GridSpec(RES, (0.0, 0.0), 200, 200)
    one_layer = MapperCore(MapperParams(clear_margin_m=0.0), grid, RobotParams().inscribed_radius_m)
    two_layers = MapperCore(MapperParams(), grid, RobotParams().inscribed_radius_m)
    with pytest.raises(ValueError, match="match_log_odds missing"):
        checkpoint.restore(two_layers, saved(one_layer))
