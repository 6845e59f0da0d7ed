"""common/geometry.py: angle wrapping, yaw <-> quaternion, the LiDAR's pose, distance to a polyline."""

import math

import numpy as np
from scipy.spatial import cKDTree

from zenav.common.geometry import (
    compose,
    lidar_pose,
    point_to_polyline_distance,
    quat_from_yaw,
    transform_points,
    wrap_angle,
    yaw_from_quat,
)


def test_wrap_angle_maps_into_minus_pi_to_pi_and_keeps_the_direction():
    a = np.linspace(-10 * math.pi, 10 * math.pi, 100_001)
    w = wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    assert np.allclose(np.cos(w), np.cos(a), atol=1e-9)
    assert np.allclose(np.sin(w), np.sin(a), atol=1e-9)


def test_wrap_angle_across_plus_minus_pi():
    eps = 1e-9
    assert wrap_angle(math.pi - eps) == math.pi - eps
    assert abs(wrap_angle(math.pi + eps) - (-math.pi + eps)) < 1e-15
    assert abs(wrap_angle(-math.pi - eps) - (math.pi - eps)) < 1e-15
    assert wrap_angle(math.pi) == -math.pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(0.0) == 0.0
    assert abs(wrap_angle(3.1 - (-3.1)) - (6.2 - 2 * math.pi)) < 1e-15


def test_quaternion_yaw_round_trip():
    for yaw in np.linspace(-math.pi + 1e-9, math.pi - 1e-9, 2001):
        q = quat_from_yaw(yaw)
        assert q[0] == 0.0 and q[1] == 0.0
        assert abs(math.hypot(q[2], q[3]) - 1.0) < 1e-15
        assert abs(yaw_from_quat(*q) - yaw) < 1e-12


def test_yaw_from_quat_is_wrapped_for_any_yaw():
    for yaw in np.linspace(-20, 20, 401):
        back = yaw_from_quat(*quat_from_yaw(yaw))
        assert -math.pi <= back <= math.pi
        assert abs(wrap_angle(back - yaw)) < 1e-9


def test_transform_points_rotates_then_translates():
    pts = np.array([[1.0, 0.0], [0.0, 2.0]])
    out = transform_points((3.0, -1.0, math.pi / 2), pts)
    assert np.allclose(out, [[3.0, 0.0], [1.0, -1.0]], atol=1e-12)


def _dense(poly: np.ndarray, step: float) -> np.ndarray:
    pieces = []
    for a, b in zip(poly[:-1], poly[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        pieces.append(a + t * (b - a))
    return np.vstack(pieces)


def test_point_to_polyline_distance_matches_a_dense_sampling_of_the_polyline():
    rng = np.random.default_rng(3)
    step = 1e-3
    for _ in range(5):
        poly = rng.uniform(0, 10, (6, 2))
        poly[3] = poly[2]  # a zero-length segment
        pts = rng.uniform(-2, 12, (5000, 2))  # more than one 2048-point chunk
        d = point_to_polyline_distance(pts, poly)
        brute, _ = cKDTree(_dense(poly, step)).query(pts)
        assert d.shape == (5000,)
        assert np.all(d <= brute + 1e-12)
        assert np.all(brute - d <= step / 2 + 1e-12)


def test_point_to_polyline_distance_of_a_single_point_polyline_is_euclidean():
    d = point_to_polyline_distance(np.array([[3.0, 4.0], [0.0, 0.0]]), np.array([[0.0, 0.0]]))
    assert np.allclose(d, [5.0, 0.0])


def test_point_to_polyline_distance_is_zero_on_the_polyline():
    poly = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    d = point_to_polyline_distance(np.array([[1.0, 0.0], [2.0, 1.5], [2.0, 2.0], [1.0, 1.0]]), poly)
    assert np.allclose(d, [0.0, 0.0, 0.0, 1.0], atol=1e-15)


def test_lidar_pose_composes_the_mount_offset_in_the_base_frame():
    x, y, yaw = lidar_pose((1.0, 2.0, math.pi / 2), (0.3, 0.1, 0.2))
    assert np.allclose((x, y, yaw), (0.9, 2.3, math.pi / 2), atol=1e-12)


def test_lidar_pose_agrees_with_compose_and_passes_the_yaw_through():
    rng = np.random.default_rng(3)
    for base in rng.uniform((-5, -5, -7), (5, 5, 7), (20, 3)):
        mount = tuple(rng.uniform(-0.5, 0.5, 3))
        pose = lidar_pose(tuple(base), mount)
        assert np.allclose(pose[:2], compose(tuple(base), (mount[0], mount[1], 0.0))[:2], atol=1e-12)
        assert pose[2] == base[2]
