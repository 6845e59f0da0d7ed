"""common/evaluation/metrics.py: the path figures against the plan in effect."""

import numpy as np
import pytest

from zenav.common.evaluation.metrics import path_metrics


def line(x0, y0, x1, y1, n=11):
    t = np.linspace(0, 1, n)[:, None]
    xy = (1 - t) * np.array([x0, y0]) + t * np.array([x1, y1])
    return np.column_stack((xy, np.zeros(n)))


def test_planned_length_sums_the_first_plan_to_each_goal_and_skips_replans():
    plans = [(0, line(0, 0, 10, 0)),  # leg 1: 10 m
             (50, line(5, 0.2, 10, 0)),  # a replan to the same goal: not a new leg
             (100, line(10, 0, 10, 4))]  # leg 2: 4 m
    gt = np.vstack((line(0, 0, 10, 0, 100), line(10, 0, 10, 4, 50)))
    m = path_metrics(gt, np.arange(150), plans, None)
    assert m["planned_length_m"] == pytest.approx(14.0)
    assert m["length_m"] == pytest.approx(14.0)
    # ticks 50..99 are judged against the replan, whose start is 0.2 m off the straight line
    assert 0.15 < m["max_dev_m"] <= 0.2 + 1e-9
