"""processes/planner/paths.py: resampling keeps every vertex at even spacing; headings follow the
segments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zenav.processes.planner.paths import resample, tangent_yaws


def test_resample_spaces_points_evenly_and_keeps_every_vertex():
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.55], [1.0, 0.55], [3.0, 2.0]])
    xy = resample(poly, 0.2)
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert np.all(steps <= 0.2 + 1e-12)
    for vertex in poly:
        assert np.min(np.linalg.norm(xy - vertex, axis=1)) < 1e-12
    assert np.array_equal(xy[0], poly[0]) and np.array_equal(xy[-1], poly[-1])
    assert len(xy) == 1 + 5 + 3 + 1 + int(math.ceil(math.hypot(2, 1.45) / 0.2))


def test_tangent_yaws_point_along_each_segment_and_hold_the_last():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
    yaw = tangent_yaws(xy, 2.0)
    assert yaw == pytest.approx([0.0, math.pi / 2, 3 * math.pi / 4, 3 * math.pi / 4])
    assert tangent_yaws(xy[:1], 2.0) == pytest.approx([2.0])
