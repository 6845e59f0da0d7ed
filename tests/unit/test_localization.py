"""The map frame the planner and controller drive by: SE2 composition, and the mapper's scan-to-map
correction (map <- odom) on a corridor, the case that is hard for it."""

import math

import numpy as np
import pytest

from zenav.common.geometry import compose, invert, wrap_angle
from zenav.common.grid import GridSpec
from zenav.common.drive_pose import MapFrame
from zenav.common.scenario.params import MapperParams, RobotParams
from zenav.processes.mapper.core import MapperCore

ANGLES = np.linspace(-math.radians(135), math.radians(135), 271)
RANGE_MAX = 8.0


def test_compose_and_invert_are_the_se2_group():
    rng = np.random.default_rng(2)
    for _ in range(50):
        a, b, c = (tuple(rng.uniform(-5, 5, 2)) + (float(rng.uniform(-math.pi, math.pi)),) for _ in range(3))
        assert compose(invert(a), a) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
        assert compose(a, invert(a)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
        left, right = compose(compose(a, b), c), compose(a, compose(b, c))
        assert left[:2] == pytest.approx(right[:2], abs=1e-12)
        assert abs(wrap_angle(left[2] - right[2])) < 1e-12


def test_map_frame_moves_the_estimate_by_the_latest_correction():
    from zenav.common.protocol import messages

    frame = MapFrame()
    assert frame.pose((1.0, 2.0, 0.5, 0.3, 0.0)) == (1.0, 2.0, 0.5)  # identity before any
    frame.update({"map_odom": messages.transform_stamped(0, 0.5, -0.2, math.pi / 2)})
    x, y, yaw = frame.pose((1.0, 2.0, 0.5))
    assert (x, y, yaw) == pytest.approx((0.5 - 2.0, -0.2 + 1.0, 0.5 + math.pi / 2))
    frame.update({})  # a tick without one keeps it
    assert frame.pose((1.0, 2.0, 0.5)) == pytest.approx((x, y, yaw))


def corridor_ranges(pose, y_walls=(1.0, 4.0), x_span=(0.0, 60.0)) -> np.ndarray:
    """Ranges from pose to two long uniform walls y = y_walls[i] (no features along them)."""
    x, y, yaw = pose
    a = yaw + ANGLES
    out = np.full(len(a), np.inf)
    s = np.sin(a)
    for wall in y_walls:
        with np.errstate(divide="ignore"):
            t = (wall - y) / s
        hit_x = x + t * np.cos(a)
        ok = (t > 0) & (hit_x >= x_span[0]) & (hit_x <= x_span[1])
        out = np.where(ok, np.minimum(out, t), out)
    out[out > RANGE_MAX] = np.inf
    return out


def corridor_core(params=MapperParams()) -> MapperCore:
    grid = GridSpec(params.resolution_m, (0.0, 0.0), int(60 / params.resolution_m), int(5 / params.resolution_m))
    return MapperCore(params, grid, RobotParams().inscribed_radius_m)


def test_driving_down_a_uniform_corridor_the_correction_does_not_slide_along_it():
    """The scan says nothing about the position along the corridor, and the cells ahead are the
    newest (weakest) ones: a fit that scored them would pull the pose back scan after scan."""
    rng = np.random.default_rng(4)
    core = corridor_core()
    for k in range(300):  # 30 m at 1 m/s, a scan every 0.1 m
        truth = (2.0 + 0.1 * k, 2.5, 0.0)
        ranges = corridor_ranges(truth) + rng.normal(0, 0.01, len(ANGLES))
        fitted = core.update(truth, ANGLES, ranges, RANGE_MAX)
    assert abs(fitted[0] - truth[0]) < 0.1
    assert abs(fitted[1] - truth[1]) < 0.03
    assert abs(core.map_from_odom[0]) < 0.1


def test_an_estimate_that_drifts_across_the_corridor_is_held_on_the_map():
    rng = np.random.default_rng(5)
    core = corridor_core()
    for k in range(20):  # a map from the true poses first
        core.update((2.0 + 0.1 * k, 2.5, 0.0), ANGLES, corridor_ranges((2.0 + 0.1 * k, 2.5, 0.0)), RANGE_MAX)
    errors = []
    for k in range(100):
        truth = (4.0 + 0.1 * k, 2.5, 0.0)
        # the estimate drifts the way odometry does, a little every scan: 0.2 m and 0.03 rad by the end
        drifted = (truth[0], truth[1] + 0.002 * k, 0.0003 * k)
        base = compose(core.map_from_odom, drifted)  # where the search starts
        fitted = core.update(drifted, ANGLES, corridor_ranges(truth) + rng.normal(0, 0.01, len(ANGLES)), RANGE_MAX)
        errors.append((abs(fitted[1] - truth[1]), abs(wrap_angle(fitted[2] - truth[2]))))
    errors = np.array(errors)
    assert abs(drifted[1] - truth[1]) > 0.19
    assert errors[:, 0].max() < 0.02 and errors[:, 1].max() < 0.005
    # the scan goes in at the fit, and map <- odom takes the estimate match_gain of the way there
    # in x-y and match_yaw_gain in the heading
    gains = (core.params.match_gain,) * 2 + (core.params.match_yaw_gain,)
    assert compose(core.map_from_odom, drifted) == pytest.approx(
        tuple(b + k * (f - b) for b, f, k in zip(base, fitted, gains)), abs=1e-9)
