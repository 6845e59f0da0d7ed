"""processes/controller/path.py: travel directions, stop points, the progress point, the lookahead
point and the length left."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zenav.processes.controller.path import (
    lookahead_point,
    nearest_index,
    piece_end,
    remaining_length,
    stop_points,
    travel_directions,
)


def out_and_back() -> np.ndarray:
    """Out to x = 2 facing +x, then back to x = 1 still facing +x: a Reeds-Shepp cusp at pose 20."""
    xs = np.arange(0.0, 2.01, 0.1)
    fwd = np.column_stack((xs, np.zeros_like(xs), np.zeros_like(xs)))
    return np.vstack((fwd, fwd[::-1][1:11]))


def test_a_reverse_piece_is_marked_backwards_and_its_cusp_is_a_stop_point():
    plan = out_and_back()
    d = travel_directions(plan)
    assert set(d) == {1.0, -1.0}
    assert np.all(d[:20] == 1.0) and np.all(d[20:] == -1.0)
    assert list(stop_points(plan, d, 0.3)) == [20]
    assert piece_end(stop_points(plan, d, 0.3), 0, len(plan)) == 20
    assert piece_end(stop_points(plan, d, 0.3), 20, len(plan)) == len(plan) - 1


def test_the_pose_a_heading_jump_sharper_than_the_threshold_leads_to_is_a_stop_point_the_goal_yaw_not():
    plan = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, math.pi / 2], [1.0, 2.0, math.pi / 2],
                     [1.0, 3.0, math.pi]])
    d = travel_directions(plan)
    assert list(stop_points(plan, d, 0.3)) == [2]  # the turn between poses 1 and 2; not the last one's
    assert list(stop_points(plan, d, 2.0)) == []


def test_the_progress_point_moves_to_the_nearest_pose_ahead_and_never_back():
    xy = np.column_stack((np.arange(0.0, 10.0, 0.1), np.zeros(100)))
    assert nearest_index(xy, 0, 99, (1.02, 0.3)) == 10
    assert nearest_index(xy, 30, 99, (1.02, 0.3)) == 30
    assert nearest_index(xy, 0, 5, (1.02, 0.3)) == 5  # not beyond the piece's end


def test_lookahead_point_walks_arc_length_along_the_path():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    assert lookahead_point(xy, 0, 0.5) == pytest.approx([0.5, 0.0])
    assert lookahead_point(xy, 0, 1.5) == pytest.approx([1.0, 0.5])
    assert lookahead_point(xy, 1, 0.25) == pytest.approx([1.0, 0.25])
    assert lookahead_point(xy, 0, 9.0) == pytest.approx([1.0, 1.0])


def test_the_length_left_runs_from_the_position_to_the_progress_point_then_along_the_piece():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    assert remaining_length(xy, 1, (1.0, -0.5)) == pytest.approx(1.5, abs=1e-15)
    assert remaining_length(xy, 0, (0.0, 0.0)) == pytest.approx(2.0, abs=1e-15)
