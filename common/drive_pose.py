"""The pose the planner and controller drive by: the drive estimate, blind or moved into the map frame.

The estimator's frame (odom) drifts with the wheels and the gyro; the mapper fits each scan to its
map and publishes `map_odom`, the SE2 transform map <- odom that takes the estimate to where the
scan says the robot is (Nav2: the map -> odom transform of AMCL or SLAM). In a "+map" drive mode
(`ekf+map`) the one of PIPELINE_LAG ticks ago, composed with this tick's estimate, is the drive
pose; both processes hold the same transform on the same ticks, so they agree on the pose when the
goal sequence moves. In a blind mode (`ekf`, `odom_only`, `dead_reckoning`, the study's) the drive
pose is the estimate itself and map_odom is not used.
"""

from __future__ import annotations

from zenav.common.geometry import compose
from zenav.common.goals import GoalSequence
from zenav.common.protocol.topics import drive_estimate, map_corrected


class MapFrame:
    def __init__(self):
        self.map_from_odom = (0.0, 0.0, 0.0)  # identity until the mapper has matched a scan

    def update(self, inputs: dict) -> None:
        """Take the tick's map_odom when it holds one (raises MessageRejected for a bad one)."""
        from zenav.common.protocol import messages

        msg = inputs.get("map_odom")
        if msg is not None:
            self.map_from_odom = messages.transform_xyyaw(msg)

    def pose(self, odom_pose) -> tuple[float, float, float]:
        """(x, y, yaw) in the map of the estimate's (x, y, yaw, ...)."""
        return compose(self.map_from_odom, tuple(float(v) for v in odom_pose[:3]))


class DriveInputs:
    """What the planner and controller both take from a tick's inputs, the same way: the pose to
    drive by (the --drive-with mode's estimate, in the map frame for a "+map" mode) and the goal to
    drive to (the scenario's goals in order; a goal_pose message not seen before is the supervisor
    re-sending the current goal to a restarted process, which resumes there)."""

    def __init__(self, scenario, drive_with: str):
        self.frame = MapFrame()
        self.goals = GoalSequence.of(scenario)
        self.estimate = f"estimate/{drive_estimate(drive_with)}"
        self.corrected = map_corrected(drive_with)
        self._goal_msg = None  # the goal_pose message last acted on

    def update(self, tick: int, inputs: dict):
        """((x, y, yaw) driven by, goal (x, y, yaw)); raises MessageRejected for a bad input."""
        from zenav.common.protocol import messages

        if self.corrected:
            self.frame.update(inputs)
        pose = self.frame.pose(messages.odometry_state(inputs[self.estimate]))
        msg = inputs.get("goal_pose")
        if msg is not None and msg is not self._goal_msg:
            self._goal_msg = msg
            self.goals.resume_at(messages.pose_xyyaw(msg.pose))
        return pose, self.goals.update(tick, pose)
