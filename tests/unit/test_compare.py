"""processes/tools/compare.py: ATE, RPE (evo's definitions), association."""

import math

import numpy as np
import pytest
from zenav.processes.tools.compare import associate, ate_m, rpe_m, rpe_pairs, se2


def straight(n: int, step: float) -> np.ndarray:
    return np.column_stack((np.arange(n) * step, np.zeros(n), np.zeros(n)))


def test_ate_is_the_rmse_of_position_without_alignment():
    gt = straight(4, 1.0)
    est = gt + np.array([[0.0, 0.0, 0], [0.3, 0.4, 0], [0.0, 0.0, 0], [0.0, 1.0, 0]])
    # errors 0, 0.5, 0, 1 -> sqrt((0.25 + 1) / 4)
    assert ate_m(gt, est) == pytest.approx(math.sqrt(1.25 / 4), abs=1e-15)
    # a constant offset is not aligned away: the start pose is known
    assert ate_m(gt, gt + [2.0, 0.0, 0.0]) == pytest.approx(2.0)


def test_rpe_pairs_are_1_m_of_ground_truth_path_apart():
    gt = straight(11, 0.25)  # 2.5 m in 0.25 m steps: from sample 0, 1 m reached at samples 4 and 8
    assert rpe_pairs(gt, 1.0) == [(0, 4), (4, 8)]


def test_rpe_sees_a_heading_error_but_not_a_constant_offset():
    gt = straight(41, 0.1)
    assert rpe_m(gt, gt + [5.0, -3.0, 0.0]) == pytest.approx(0.0, abs=1e-12)
    est = gt.copy()
    est[:, 2] = 0.1  # rotated by 0.1 rad: each 1 m segment ends sin(0.1) to the side, in its frame
    ref = se2(gt[[10]])[0]
    assert ref[0, 2] == pytest.approx(1.0)
    # relative motion 1 m along x in gt; the estimate's, seen from its own frame, is rotated by -0.1
    assert rpe_m(gt, est) == pytest.approx(math.hypot(1 - math.cos(0.1), math.sin(0.1)), rel=1e-9)


def test_associate_pairs_equal_stamps_only():
    i, j = associate(np.array([0.0, 1.0, 2.0, 3.0]), np.array([1.0, 2.0005, 3.5]))
    assert i.tolist() == [1, 2] and j.tolist() == [0, 1]
