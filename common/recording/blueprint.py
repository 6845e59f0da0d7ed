"""The viewer layout every Rerun recording of a run carries, and the entity paths it arranges.

One large top-down view of the world frame, as RViz shows a robot: the mapper's map (the costmap a
second layer, hidden until switched on in the blueprint panel), the true obstacles as outlines, the
robot's footprint, the scan, the plan, the goals, and the trails of the ground truth, each estimate
and the drive pose over the run so far. Beside it one plot per quantity, every estimator in the
same plot and in the same colour as its trail: position error, heading error, the command, the
planner's figures; the log, NEES and gyro bias share a tabbed pane.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from zenav.common.protocol.topics import ESTIMATE_MODES

# one colour per pose source, in the top-down view and the error plots alike
# (the ground truth dark and wider than the others: the drive pose's trail lies on top of it)
COLORS = {
    "ground_truth": (20, 20, 20),
    "ekf": (40, 200, 40),
    "odom_only": (40, 120, 255),
    "dead_reckoning": (220, 60, 220),
    "drive": (0, 215, 215),
}
TRAIL = "world/trail"  # world/trail/<source>: one segment per log, all shown up to the time cursor
MAP, COSTMAP = "world/map", "world/costmap"
CMD_VEL_NAMES = ["v [m/s]", "w [rad/s]"]
VIEW_HEIGHT_M = 1.1  # [m] above the floor per metre of the world's larger side: the whole floor in view


def trail_entity(source: str) -> str:
    return f"{TRAIL}/{source}"


def _history() -> rrb.VisibleTimeRanges:
    """Everything from the start up to the time cursor, on both timelines."""
    return rrb.VisibleTimeRanges([
        rrb.VisibleTimeRange(timeline, start=rrb.TimeRangeBoundary.infinite(),
                             end=rrb.TimeRangeBoundary.cursor_relative())
        for timeline in ("tick", "sim_time")])


def top_down(world_size_m: tuple[float, float]) -> rrb.Spatial3DView:
    """The world from above, north (+y) up, the floor [0, sx] x [0, sy] filling the view."""
    sx, sy = world_size_m
    cx, cy, h = sx / 2, sy / 2, VIEW_HEIGHT_M * max(sx, sy)
    overrides = {trail_entity(s): _history() for s in COLORS}
    overrides[COSTMAP] = rrb.EntityBehavior(visible=False)
    overrides["world/obstacles"] = rr.Boxes3D.from_fields(fill_mode="MajorWireframe")
    return rrb.Spatial3DView(
        origin="/world", name="world, top-down: map, scan (red), plan (yellow), goals (green); trails: "
                               "truth black, EKF green, odometry blue, dead reckoning magenta, drive cyan",
        # looking straight down from slightly south: +y is up on the screen, +x right
        eye_controls=rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[cx, cy - 0.01 * h, h],
                                       look_target=[cx, cy, 0.0], eye_up=[0.0, 0.0, 1.0]),
        line_grid=rrb.LineGrid3D(visible=False), overrides=overrides)


def _per_estimator(quantity: str, title: str) -> rrb.TimeSeriesView:
    sources = [*ESTIMATE_MODES, "drive"]
    return rrb.TimeSeriesView(
        origin=f"/metrics/{quantity}", name=title,
        overrides={f"metrics/{quantity}/{s}": rr.SeriesLines.from_fields(colors=[COLORS[s]], names=[s])
                   for s in sources})


def layout(world_size_m: tuple[float, float]) -> rrb.Blueprint:
    """The run's layout for a world whose floor spans [0, sx] x [0, sy] m."""
    plots = rrb.Vertical(
        _per_estimator("position_error", "position error [m]"),
        _per_estimator("heading_error", "heading error [rad]"),
        rrb.TimeSeriesView(origin="/metrics/cmd_vel", name="command: v [m/s], w [rad/s]",
                           overrides={"metrics/cmd_vel": rr.SeriesLines.from_fields(names=CMD_VEL_NAMES)}),
        rrb.TimeSeriesView(origin="/metrics/planner", name="planner: query time [s], plan clearance [m]"),
        rrb.Tabs(rrb.TextLogView(origin="/logs", name="log"),
                 rrb.TimeSeriesView(origin="/metrics/nees", name="EKF NEES"),
                 rrb.TimeSeriesView(origin="/metrics/ekf", name="EKF gyro bias [rad/s]")),
    )
    # panels folded away (the blueprint panel's eye icons switch layers such as the costmap);
    # the time cursor follows the newest data: live, the run as it goes, opened later, its end
    return rrb.Blueprint(rrb.Horizontal(top_down(world_size_m), plots, column_shares=[5, 2]),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="following"))
