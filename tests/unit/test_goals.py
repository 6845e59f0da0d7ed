"""common/goals.py: goals advance in order, alike in the planner and the controller; a restarted
sequence resumes at the re-sent goal."""

from __future__ import annotations

import math

import numpy as np

from zenav.common.goals import GoalSequence, goals_visited
from zenav.common.protocol.topics import TOPICS


def test_goals_advance_in_order_on_plan_ticks_alike_in_planner_and_controller():
    goals = [(2.0, 0.0, 0.0), (2.0, 2.0, 0.0), (0.0, 2.0, 0.0)]
    planner, controller = GoalSequence(goals, 0.3), GoalSequence(goals, 0.3)
    # an estimate that drives through the goals, one tick at a time
    path = np.vstack([np.column_stack((np.linspace(0, 2, 200), np.zeros(200))),
                      np.column_stack((np.full(200, 2.0), np.linspace(0, 2, 200))),
                      np.column_stack((np.linspace(2, 0, 200), np.full(200, 2.0)))])
    switches_p, switches_c = [], []
    for tick, (x, y) in enumerate(path):
        if TOPICS["plan"].due(tick):  # the planner runs only then
            before = planner.index
            planner.update(tick, (x, y, 0.0))
            if planner.index != before:
                switches_p.append(tick)
        before = controller.index
        g = controller.update(tick, (x, y, 0.0))
        if controller.index != before:
            switches_c.append(tick)
            assert math.hypot(x - goals[before][0], y - goals[before][1]) < 0.3
        assert g == goals[controller.index] == goals[planner.index]
    assert switches_p == switches_c and len(switches_c) == 2
    assert all(TOPICS["plan"].due(k) for k in switches_c)
    assert controller.index == 2  # the last goal is kept, never passed
    assert goals_visited(goals, path, 0.05) == 3
    assert goals_visited(goals, path[::-1], 0.05) == 1  # out of order: only the first counts


def test_a_restarted_sequence_resumes_at_the_re_sent_goal_and_never_goes_back():
    goals = [(2.0, 0.0, 0.0), (2.0, 2.0, 0.0), (0.0, 2.0, 0.0), (2.0, 2.0, 1.0)]
    seq = GoalSequence(goals, 0.3)
    seq.resume_at((0.0, 2.0))
    assert seq.index == 2 and seq.current == goals[2]
    seq.resume_at((2.0, 0.0))  # an earlier goal: ignored
    assert seq.index == 2
    seq.resume_at((2.0, 2.0))  # a goal the route comes back to: its next visit
    assert seq.index == 3
    seq.resume_at((5.0, 5.0))  # not a goal at all
    assert seq.index == 3
