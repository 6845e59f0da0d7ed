"""The correlative scan matcher: its likelihood field kept up to date in place, a pose recovered from
an offset larger than the old fixed window, a corridor's covariance wide along it, the correction
taken only across it, and trusted insertion (an untrusted scan changes nothing and is counted).

Thresholds were written down before the tests were first run."""

import math

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from zenav.common.grid import GridSpec
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.core import MapperCore, MotionSince
from zenav.processes.mapper.scan_match import LikelihoodField, Window, accepted_offset, correlative_match

ANGLES = np.linspace(-math.radians(135), math.radians(135), 271)
RANGE_MAX = 8.0
RES = 0.05


def room_mask(grid: GridSpec, boxes) -> np.ndarray:
    """bool (H, W): cells whose centre lies in any box (x0, y0, x1, y1) [m]."""
    cols, rows = np.meshgrid(np.arange(grid.width), np.arange(grid.height))
    xy = grid.cell_center(cols.ravel(), rows.ravel())
    inside = np.zeros(len(xy), bool)
    for x0, y0, x1, y1 in boxes:
        inside |= (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    return inside.reshape(grid.shape)


ROOM = [(0, 0, 10, 0.2), (0, 9.8, 10, 10), (0, 0, 0.2, 10), (9.8, 0, 10, 10),  # walls
        (3, 3, 3.6, 3.4), (6, 6.5, 7.2, 7.0), (2, 7, 2.3, 8.5), (7.5, 2, 8.0, 2.4)]  # boxes


def ranges_in(mask: np.ndarray, grid: GridSpec, pose, step=0.005) -> np.ndarray:
    """Ranges [m] of ANGLES from pose to the first occupied cell of mask (inf past RANGE_MAX)."""
    t = np.arange(step, RANGE_MAX, step)
    a = pose[2] + ANGLES
    x = pose[0] + t[None, :] * np.cos(a)[:, None]
    y = pose[1] + t[None, :] * np.sin(a)[:, None]
    c = np.floor(grid.to_cell_float(np.column_stack((x.ravel(), y.ravel())))).astype(np.int64)
    ok = grid.inside(c[:, 0], c[:, 1])
    hit = np.zeros(len(c), bool)
    hit[ok] = mask[c[ok, 1], c[ok, 0]]
    hit = hit.reshape(x.shape)
    return np.where(hit.any(axis=1), t[np.argmax(hit, axis=1)], np.inf)


def field_of(mask: np.ndarray, grid: GridSpec, p: MapperParams) -> LikelihoodField:
    field = LikelihoodField(grid, p.match_field_sigma_m, p.match_field_reach_m)
    field.update(mask, np.flatnonzero(mask))
    return field


def test_the_field_kept_in_place_equals_one_transform_of_the_whole_map():
    grid = GridSpec(RES, (0.0, 0.0), 200, 200)
    p = MapperParams()
    rng = np.random.default_rng(3)
    mask = np.zeros(grid.shape, bool)
    field = LikelihoodField(grid, p.match_field_sigma_m, p.match_field_reach_m)
    for _ in range(30):  # clusters of flips, on and off
        r, c = rng.integers(0, 190, 2)
        block = (slice(r, r + rng.integers(1, 10)), slice(c, c + rng.integers(1, 10)))
        before = mask.copy()
        mask[block] = rng.random() < 0.7
        field.update(mask, np.flatnonzero(before != mask))
    d = np.minimum(distance_transform_edt(~mask, sampling=RES), field.reach_m)
    whole = np.where(d < field.reach_m, np.exp(-0.5 * (d / p.match_field_sigma_m) ** 2), 0.0)
    assert np.allclose(field.field, whole, atol=1e-6)


@pytest.mark.parametrize("error", [(0.12, -0.09, 0.07), (-0.2, 0.15, -0.1), (0.0, 0.0, 0.0)])
def test_a_pose_off_by_more_than_the_base_window_is_recovered(error):
    grid = GridSpec(RES, (0.0, 0.0), 200, 200)
    p = MapperParams()
    mask = room_mask(grid, ROOM)
    truth = (4.6, 5.1, 0.3)
    ranges = ranges_in(mask, grid, truth)
    hit = np.isfinite(ranges)
    base = (truth[0] + error[0], truth[1] + error[1], truth[2] + error[2])
    match = correlative_match(field_of(mask, grid, p), grid, p, base, ANGLES[hit], ranges[hit] + p.hit_offset_m,
                              Window(0.25, 0.12))
    assert match is not None
    fitted = np.add(base, match.offset)
    assert np.hypot(*(fitted[:2] - truth[:2])) < 0.02
    assert abs(fitted[2] - truth[2]) < 0.005
    assert match.confidence > 0.6
    taken, constrained = accepted_offset(match, p)
    assert all(constrained)
    assert taken == pytest.approx(match.offset)


def test_a_corridor_constrains_the_pose_across_it_only_and_says_so_in_the_covariance():
    grid = GridSpec(RES, (0.0, 0.0), int(60 / RES), int(5 / RES))
    p = MapperParams()
    mask = room_mask(grid, [(0, 0.8, 60, 1.0), (0, 4.0, 60, 4.2)])
    truth = (20.0, 2.5, 0.0)
    ranges = ranges_in(mask, grid, truth)
    hit = np.isfinite(ranges)
    base = (truth[0] + 0.1, truth[1] + 0.06, 0.0)
    match = correlative_match(field_of(mask, grid, p), grid, p, base, ANGLES[hit], ranges[hit] + p.hit_offset_m,
                              Window(0.2, 0.05))
    sd = np.sqrt(np.diag(match.cov))
    assert sd[0] > 0.05  # along: the window's spread
    assert sd[1] < 0.02 and sd[2] < 0.01
    taken, constrained = accepted_offset(match, p)
    assert sum(constrained[:2]) == 1 and constrained[2]
    assert abs(taken[0]) < 0.01  # nothing taken along the corridor
    assert taken[1] == pytest.approx(-0.06, abs=0.015)


def room_core(grid: GridSpec, mask: np.ndarray, p=MapperParams()) -> MapperCore:
    core = MapperCore(p, grid, RobotParams().inscribed_radius_m)
    for x in np.arange(3.0, 6.0, 0.25):  # a map from true poses
        pose = (x, 5.0, 0.1 * x)
        core.update(pose, ANGLES, ranges_in(mask, grid, pose), RANGE_MAX)
    return core


def test_a_scan_at_a_pose_the_map_cannot_confirm_is_not_inserted_and_is_counted():
    grid = GridSpec(RES, (0.0, 0.0), 200, 200)
    mask = room_mask(grid, ROOM)
    core = room_core(grid, mask)
    assert core.counts["inserted"] == 12 and core.counts["untrusted"] == 0
    before = core.log_odds.copy(), core.field.field.copy(), core.map_from_odom, core.match_log_odds.copy()
    refused = core.counts["rejected"] + core.counts["unmatched"]
    truth = (5.0, 4.0, 0.6)
    # an estimate 0.6 m and 0.4 rad off: outside the largest window
    sweep = core.fit((5.6, 4.0, 1.0), ANGLES, ranges_in(mask, grid, truth), RANGE_MAX)
    core.insert(sweep)
    assert not sweep.trusted
    assert np.array_equal(core.log_odds, before[0]) and np.array_equal(core.field.field, before[1])
    assert core.map_from_odom == before[2] and np.array_equal(core.match_log_odds, before[3])
    assert core.counts["untrusted"] == 1
    assert core.counts["rejected"] + core.counts["unmatched"] == refused + 1


def test_the_first_scans_go_in_at_the_estimate_and_later_ones_at_the_match():
    grid = GridSpec(RES, (0.0, 0.0), 200, 200)
    mask = room_mask(grid, ROOM)
    core = MapperCore(MapperParams(), grid, RobotParams().inscribed_radius_m)
    pose = (4.0, 5.0, 0.0)
    sweep = core.fit(pose, ANGLES, ranges_in(mask, grid, pose), RANGE_MAX)
    assert sweep.trusted and sweep.pose == pose  # an empty map: the start pose is known
    core.insert(sweep)
    assert core.counts == {"scans": 1, "matched": 0, "rejected": 0, "unmatched": 1, "inserted": 1,
                           "untrusted": 0}
    truth = (4.2, 5.0, 0.05)
    # off by 0.058 m and 0.02 rad: inside the window (0.02 rad, grown by the 0.25 m and 0.07 rad moved)
    sweep = core.fit((4.25, 5.03, 0.07), ANGLES, ranges_in(mask, grid, truth), RANGE_MAX)
    assert sweep.trusted and core.counts["matched"] == 1
    assert np.hypot(sweep.pose[0] - truth[0], sweep.pose[1] - truth[1]) < 0.02


def test_a_turn_on_the_spot_widens_the_heading_window():
    p = MapperParams()
    motion = MotionSince()
    motion.restart(None)
    w0 = motion.window(p, (0.0, 0.0, 0.0), None)
    assert w0 == Window(p.match_window_m, p.match_window_rad)
    for k in range(1, 16):  # 1.5 rad on the spot, a scan every 0.1 rad
        w = motion.window(p, (0.0, 0.0, 0.1 * k), None)
    assert w.yaw_rad == pytest.approx(p.match_window_rad + 1.5 * p.match_drift_rad_per_rad)
    assert w.xy_m == p.match_window_m
    cov = np.diag([0.01, 0.01, 0.0004])  # the estimator's covariance grown by (0.1 m)^2, (0.02 rad)^2
    motion.restart(np.zeros((3, 3)))
    w = motion.window(p, (0.0, 0.0, 1.5), cov)
    assert w.xy_m == pytest.approx(min(p.match_window_m + 0.3, p.match_max_window_m))
    assert w.yaw_rad == pytest.approx(p.match_window_rad + 0.06)
