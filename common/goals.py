"""Goals in order: which of a scenario's goals the robot is driving to, decided the same way, on
the same ticks, in every process that needs it (planner, controller).

The protocol: every process loads the scenario, so each holds the goal list; the supervisor's
goal_pose (goals[0]) only starts the run. A `GoalSequence` moves on from goal i (not the last) to
goal i+1 at the first tick k where `plan` is due and the drive estimate stamped t_k is within
`waypoint_radius_m` of goal i. The planner handles exactly those ticks and the controller every
tick, both with the same estimate of tick k, so both switch at the same k, in lockstep and on
replay; nothing new travels on the bus. Intermediate goals are passed through (their yaw is not
aligned to); the last one is arrived at as before (the controller's `arrived` event).
The controller announces each move on with a `waypoint` event (index of the new goal); a restarted
planner or controller gets the current goal on goal_pose from the supervisor and resumes there
(`resume_at`), instead of starting over at goal 0.
"""

from __future__ import annotations

import math

import numpy as np

from zenav.common.protocol.topics import TOPICS


class GoalSequence:
    def __init__(self, goal_poses: list[tuple[float, float, float]], waypoint_radius_m: float):
        """goal_poses: (x [m], y [m], yaw [rad]) in order; at least one."""
        self.goals = [tuple(float(v) for v in g) for g in goal_poses]
        self.radius = waypoint_radius_m
        self.index = 0

    @classmethod
    def of(cls, scenario) -> GoalSequence:
        return cls(scenario.goal_poses, scenario.waypoint_radius_m)

    @property
    def current(self) -> tuple[float, float, float]:
        return self.goals[self.index]

    def resume_at(self, goal_xy) -> None:
        """A process that joined mid-run (restarted) resumes at the goal the supervisor re-sent on
        goal_pose (the current one, from the `waypoint` events): the sequence only moves forward, to
        the first later goal at that position (a route that comes back to a goal resumes at the
        next visit of it)."""
        for i in range(self.index + 1, len(self.goals)):
            if math.hypot(goal_xy[0] - self.goals[i][0], goal_xy[1] - self.goals[i][1]) < 1e-6:
                self.index = i
                return

    def update(self, tick: int, pose) -> tuple[float, float, float]:
        """The goal to drive to at `tick`, given the drive estimate's pose (x, y, ...) of that tick."""
        if TOPICS["plan"].due(tick):
            while self.index < len(self.goals) - 1 and \
                    math.hypot(pose[0] - self.goals[self.index][0], pose[1] - self.goals[self.index][1]) < self.radius:
                self.index += 1
        return self.current


def goals_visited(goal_poses, xy: np.ndarray, radius_m: float) -> int:
    """How many goals, in order, an (N, 2) trajectory [m] came within radius_m of."""
    i = 0
    for p in xy:
        if i < len(goal_poses) and math.hypot(p[0] - goal_poses[i][0], p[1] - goal_poses[i][1]) <= radius_m:
            i += 1
    return i
