"""processes/mapper/core.py: the map's layer and the scan matcher's. A beam that grazes a wall a few mm
inside its first row of cells (the pose a little off) does not clear that row in the map, and does
in the layer the matcher scores against; without a clearing margin the two are one layer."""

import dataclasses
import math

import numpy as np

from zenav.common.grid import OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.core import MapperCore

FACE_Y = 3.0  # [m] a wall's face on a cell edge: the first row of wall cells spans [3.00, 3.05)
PARAMS = MapperParams(match_window_m=0.0, clear_margin_m=0.02)  # the pose given is the pose used


def core_of(params: MapperParams) -> MapperCore:
    return MapperCore(params, GridSpec(params.resolution_m, (0.0, 0.0), 200, 200), RobotParams().inscribed_radius_m)


def fan_to(origin, xs: np.ndarray, y: float):
    """(angles, ranges) of beams from origin (x, y) [m] (the LiDAR facing +x) ending at (xs, y)."""
    dx, dy = xs - origin[0], y - origin[1]
    return np.arctan2(dy, dx), np.hypot(dx, dy)


def mapped_wall(params: MapperParams) -> MapperCore:
    """A core that has seen the wall face on, five times: its first row of cells held as occupied."""
    core = core_of(params)
    origin = (5.01, 1.01)
    angles, ranges = fan_to(origin, np.arange(3.5, 7.5, 0.01), FACE_Y)
    for _ in range(5):
        core.update((*origin, 0.0), angles, ranges, 20.0)
    return core


def graze(core: MapperCore, times: int) -> np.ndarray:
    """Beams from 0.19 m below the face, 5 m back, whose ends land 8 mm inside it: each crosses the
    first row of wall cells for its last ~0.2 m before its return. Returns the cells of that row
    the first beam crosses before its return and no beam ends in (flat indices)."""
    origin, inside_m = (1.01, FACE_Y - 0.19), 0.008
    xs = np.arange(5.8, 6.4, 0.01)
    angles, ranges = fan_to(origin, xs, FACE_Y + inside_m)
    for _ in range(times):
        core.update((*origin, 0.0), angles, ranges, 20.0)
    g = core.grid
    row = int(round(FACE_Y / g.resolution_m))
    # where the first beam enters the first row, to the cell before the first return
    x_in = origin[0] + (xs[0] - origin[0]) * 0.19 / (0.19 + inside_m)
    cols = np.arange(int(math.ceil(x_in / g.resolution_m)), int(round(xs[0] / g.resolution_m)))
    return row * g.width + cols


def test_a_grazing_beam_a_few_mm_off_clears_the_matchers_layer_not_the_map():
    core = mapped_wall(PARAMS)
    crossed = graze(core, 10)
    threshold = core.threshold
    assert len(crossed) >= 3
    assert np.all(core.log_odds.reshape(-1)[crossed] > threshold)
    assert np.all(core.occupancy().reshape(-1)[crossed] == OCCUPIED)
    assert np.all(core.match_log_odds.reshape(-1)[crossed] < threshold)
    assert not core.occupied2d.reshape(-1)[crossed].any()


def test_far_from_their_surface_beams_clear_both_layers_alike():
    core = mapped_wall(PARAMS)
    graze(core, 10)
    g = core.grid
    # the stretch 1-4 m along the grazing beams, well before their surface, lies in free space
    rows = slice(int(2.81 / g.resolution_m) + 1, int(2.95 / g.resolution_m))
    cols = slice(int(2.0 / g.resolution_m), int(4.0 / g.resolution_m))
    free_map, free_match = core.log_odds[rows, cols], core.match_log_odds[rows, cols]
    assert np.any(free_map < 0)
    assert np.array_equal(free_map < 0, free_match < 0)


def test_without_a_margin_the_map_and_the_matcher_share_one_layer_and_the_row_is_cleared():
    core = mapped_wall(dataclasses.replace(PARAMS, clear_margin_m=0.0))
    assert core.match_log_odds is core.log_odds and core.match_observed is core.observed
    crossed = graze(core, 10)
    assert np.all(core.log_odds.reshape(-1)[crossed] < core.threshold)
    assert not np.any(core.occupancy().reshape(-1)[crossed] == OCCUPIED)


def test_the_maps_unknown_cells_are_those_without_evidence_in_its_own_layer():
    core = mapped_wall(PARAMS)
    graze(core, 1)
    evidence = (core.log_odds != 0).reshape(-1)
    assert np.all(core.observed.reshape(-1)[evidence])
    # some cells the matcher's layer saw were left alone by the map's: unknown in the map
    kept = core.match_observed & ~core.observed
    assert np.any(kept)
    assert np.all(core.occupancy()[kept] == UNKNOWN)
    assert np.all(core.occupancy()[core.observed & (core.log_odds == 0)] != UNKNOWN)
