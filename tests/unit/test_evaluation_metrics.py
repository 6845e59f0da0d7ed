"""common/evaluation/metrics.py: the path figures, against the first plan to each goal (reference)
and against the plan in force (tracking), on synthetic runs."""

import numpy as np
import pytest

from zenav.common.evaluation.metrics import MOVING_SPEED_MPS, OFF_PLAN_REASON, UNKNOWN_REASON, path_metrics
from zenav.common.evaluation.summary import plan_reasons
from zenav.common.geometry import point_to_polyline_distance

REPLAN_OFF_PLAN_M = 0.3  # [m] the planner's default replan_off_plan_m, for the synthetic replans


def line(x0, y0, x1, y1, n=11, v=0.8):
    """(n, 4) poses x, y, yaw, v along a straight line."""
    t = np.linspace(0, 1, n)[:, None]
    xy = (1 - t) * np.array([x0, y0]) + t * np.array([x1, y1])
    return np.column_stack((xy, np.full(n, np.arctan2(y1 - y0, x1 - x0)), np.full(n, v)))


def drifting_run(n=1001):
    """Ground truth that drifts 1 m sideways over 10 m (y = 0.1 x) while the first plan runs
    straight along y = 0 to the goal (10, 0); each time the robot is more than REPLAN_OFF_PLAN_M off
    the plan in force, a new plan from where it is to the goal, as the planner makes them."""
    gt = line(0, 0, 10, 1, n)
    plans = [(0, line(0, 0, 10, 0))]
    for k, (x, y) in enumerate(gt[:, :2]):
        if point_to_polyline_distance(np.array([[x, y]]), plans[-1][1][:, :2])[0] > REPLAN_OFF_PLAN_M:
            plans.append((k, line(x, y, 10, 0)))
    return gt, np.arange(n), plans


def test_a_1_m_drift_over_10_m_is_at_least_0_9_m_off_the_first_plan_while_replans_keep_tracking_small():
    gt, ticks, plans = drifting_run()
    reasons = {t: OFF_PLAN_REASON for t, _ in plans[1:]}
    m = path_metrics(gt, ticks, plans, None, reasons)
    assert len(plans) > 2
    # the distance to y = 0 grows as 0.1 x: 1 m at the end, 0.5 m on average
    assert m["reference_dev_max_m"] >= 0.9
    assert m["reference_dev_mean_m"] == pytest.approx(0.5, abs=1e-3)
    assert m["reference_dev_p95_m"] == pytest.approx(0.95, abs=2e-3)
    # each replan starts where the robot is: it never gets farther than the replan threshold
    assert m["tracking_dev_max_m"] <= REPLAN_OFF_PLAN_M
    # within X of y = 0 while 0.1 x <= X: a share X / 1 m of the evenly spaced samples
    for key, x in (("reference_within_0_1_pct", 0.1), ("reference_within_0_2_pct", 0.2),
                   ("reference_within_0_5_pct", 0.5)):
        assert m[key] == pytest.approx(100 * x, abs=0.2), key
    assert m["replans"] == m["replans_off_plan"] == len(plans) - 1
    assert len(m["legs"]) == 1 and m["legs"][0]["reference_dev_max_m"] == m["reference_dev_max_m"]


def test_each_goal_is_a_leg_judged_against_its_own_first_plan():
    plans = [(0, line(0, 0, 10, 0)),  # leg 1: 10 m
             (50, line(5, 0.2, 10, 0.03)),  # a replan to the same goal (ending 3 cm away): not a new leg
             (100, line(10, 0, 10, 4))]  # leg 2: 4 m
    gt = np.vstack((line(0, 0, 10, 0, 100), line(10, 0, 10, 4, 50)))
    m = path_metrics(gt, np.arange(150), plans, 12.5, {50: "plan blocked"})
    assert [leg["goal_xy"] for leg in m["legs"]] == [[10.0, 0.0], [10.0, 4.0]]
    assert [leg["first_plan_tick"] for leg in m["legs"]] == [0, 100]
    assert [leg["samples"] for leg in m["legs"]] == [100, 50]
    assert [leg["replans"] for leg in m["legs"]] == [1, 0]
    assert m["legs"][0]["replan_reasons"] == {"plan blocked": 1} and m["replans_off_plan"] == 0
    assert m["planned_length_m"] == pytest.approx(14.0) and m["length_m"] == pytest.approx(14.0)
    # the robot stayed on the first plan: no reference deviation; ticks 50..99 are tracked against
    # the replan, whose start is 0.2 m off the straight line
    assert m["reference_dev_max_m"] == pytest.approx(0.0, abs=1e-12)
    assert 0.15 < m["legs"][0]["tracking_dev_max_m"] <= 0.2 + 1e-9
    assert m["legs"][1]["tracking_dev_max_m"] == pytest.approx(0.0, abs=1e-12)
    assert m["completion_time_s"] == 12.5


def test_within_shares_count_only_samples_while_moving():
    # standing 0.3 m beside the plan's start (turning on the spot, reversing slowly), then driving on it
    standing = np.column_stack((np.zeros(100), np.full(100, 0.3), np.zeros(100),
                                np.linspace(-MOVING_SPEED_MPS, MOVING_SPEED_MPS, 100)))
    gt = np.vstack((standing, line(0, 0, 5, 0, 100, v=-0.5)))  # reversing counts as moving
    m = path_metrics(gt, np.arange(200), [(0, line(0, 0, 5, 0))], None)
    assert m["samples"] == 200 and m["moving_samples"] == 100
    assert m["reference_within_0_1_pct"] == 100.0  # the 100 standing samples 0.3 m off left out
    assert m["reference_dev_mean_m"] == pytest.approx(0.15)  # the deviations count every sample
    assert m["reference_dev_max_m"] == pytest.approx(0.3)


def test_replans_are_counted_by_the_planners_reason():
    plans = [(0, line(0, 0, 10, 0)), (30, line(3, 0.4, 10, 0)), (60, line(6, 0.4, 10, 0)),
             (90, line(9, 0.1, 10, 0))]
    gt = line(0, 0, 10, 0, 120)
    m = path_metrics(gt, np.arange(120), plans, None, {0: "no plan", 30: OFF_PLAN_REASON, 60: "plan blocked"})
    assert m["replans"] == 3 and m["replans_off_plan"] == 1
    # the first plan to a goal is not a replan; a plan whose query the stats lack is unknown
    assert m["replan_reasons"] == {OFF_PLAN_REASON: 1, "plan blocked": 1, UNKNOWN_REASON: 1}


def test_plan_reasons_come_from_every_planner_instances_successful_queries():
    stats = {"planner": {"queries": [{"tick": 6, "status": "replanned", "reason": "no plan"},
                                     {"tick": 60, "status": "failed", "reason": "plan blocked"},
                                     {"tick": 66, "status": "replanned", "reason": OFF_PLAN_REASON}]},
             "planner.1": {"queries": [{"tick": 120, "status": "replanned", "reason": "no plan"}]},
             "mapper": {"queries": [{"tick": 7, "status": "replanned", "reason": "x"}]}}
    assert plan_reasons(stats) == {6: "no plan", 66: OFF_PLAN_REASON, 120: "no plan"}


def test_no_plan_gives_no_deviation_and_no_legs():
    m = path_metrics(line(0, 0, 1, 0, 10), np.arange(10), [], None)
    assert m["legs"] == [] and m["reference_dev_max_m"] is None and m["tracking_dev_mean_m"] is None
    assert m["reference_within_0_5_pct"] is None and m["replans"] == 0
