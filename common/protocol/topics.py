"""The one topic registry: key, ROS 2 type, publisher, rate, and the tick schedule built on it.

Rates are expressed in ticks of the 60 Hz clock (`period_ticks`), so what is due at tick k is a
function of k alone. A topic with `period_ticks=None` is published on change (events, goals) and is
never waited for tick by tick.
"""

from __future__ import annotations

from dataclasses import dataclass

from zenav.common.errors import ConfigError

CLOCK_HZ = 60
DEFAULT_NAMESPACE = "carter"
ESTIMATE_MODES = ("ekf", "odom_only", "dead_reckoning")  # the estimator's three estimates
# --drive-with: an estimate alone, driven by blind (the study's modes: no map correction), or
# "<estimate>+map", that estimate moved into the map frame by the mapper's scan matching (map_odom)
MAP_SUFFIX = "+map"
DRIVE_MODES = (*ESTIMATE_MODES, *(m + MAP_SUFFIX for m in ESTIMATE_MODES))
DEFAULT_DRIVE = "ekf" + MAP_SUFFIX
PROCESSES = ("sim", "estimator", "mapper", "planner", "controller")
SUPERVISOR = "supervisor"


@dataclass(frozen=True)
class Topic:
    name: str  # key relative to the robot namespace
    msgtype: str  # ROS 2 Jazzy type name
    publisher: str  # the process that publishes it
    period_ticks: int | None  # None: on change
    phase: int = 0

    @property
    def rate_hz(self) -> float | None:
        return None if self.period_ticks is None else CLOCK_HZ / self.period_ticks

    def due(self, tick: int) -> bool:
        """True when this topic is published at `tick` (never for on-change topics)."""
        if self.period_ticks is None or tick < 0:
            return False
        return (tick - self.phase) % self.period_ticks == 0

    def key(self, namespace: str = DEFAULT_NAMESPACE) -> str:
        return f"{namespace}/{self.name}"


SCAN_PERIOD = 6  # 10 Hz
# Streams that change every tick go to Rerun at 10 Hz (the robot's pose at 30 Hz): each log has a
# cost, more under load (docs/benchmarks.md), and every tick's values are in the MCAP and the
# summary anyway. They go out away from the busy ticks of the map period: phase 0 has the scan
# (the mapper's update, the controller's guard), phase 3 the planner's query; the 10 Hz logs at
# phase 2 and the pose at odd ticks (at phase 0 they lengthened the scan ticks' latency).
LIVE_EVERY_TICKS = SCAN_PERIOD
LIVE_PHASE = 2
POSE_EVERY_TICKS = 2
POSE_PHASE = 1


def live_log_due(tick: int) -> bool:
    """A 10 Hz Rerun log (trails, metrics) goes out at this tick."""
    return tick % LIVE_EVERY_TICKS == LIVE_PHASE


def pose_log_due(tick: int) -> bool:
    """The robot's pose goes to Rerun at this tick (30 Hz)."""
    return tick % POSE_EVERY_TICKS == POSE_PHASE


# The map and costmap images (whole-grid, the dearest logs; docs/benchmarks.md) go to Rerun at
# 2 Hz, with the scan drawn over them; every map is in the mapper's MCAP.
MAP_IMAGE_EVERY_TICKS = 5 * SCAN_PERIOD
_TOPICS = [
    Topic("clock", "rosgraph_msgs/msg/Clock", "sim", 1),
    Topic("ground_truth/odom", "nav_msgs/msg/Odometry", "sim", 1),
    Topic("odom", "nav_msgs/msg/Odometry", "sim", 1),
    Topic("imu", "sensor_msgs/msg/Imu", "sim", 1),
    Topic("scan", "sensor_msgs/msg/LaserScan", "sim", SCAN_PERIOD),
    Topic("points", "sensor_msgs/msg/PointCloud2", "sim", SCAN_PERIOD),
    Topic("camera/image", "sensor_msgs/msg/Image", "sim", SCAN_PERIOD),
    # JSON in a std_msgs/String: any ROS 2 tool reads it, and new event kinds need no schema change.
    Topic("events", "std_msgs/msg/String", "sim", None),
    *(Topic(f"estimate/{m}", "nav_msgs/msg/Odometry", "estimator", 1) for m in ESTIMATE_MODES),
    Topic("map", "nav_msgs/msg/OccupancyGrid", "mapper", SCAN_PERIOD),
    Topic("costmap", "nav_msgs/msg/OccupancyGrid", "mapper", SCAN_PERIOD),
    # map <- odom (the scan-to-map correction of the estimates; Nav2's map -> odom transform): in a
    # "+map" drive mode the planner and controller drive by this composed with the estimate
    Topic("map_odom", "geometry_msgs/msg/TransformStamped", "mapper", SCAN_PERIOD),
    Topic("goal_pose", "geometry_msgs/msg/PoseStamped", SUPERVISOR, None),
    # `plan` changes only on a replan, but lockstep needs to know when to wait for it, so the planner
    # publishes its current plan at the map rate (the same path until it replans), half a period
    # after each costmap (see PIPELINE_LAG and PLAN_LAG).
    Topic("plan", "nav_msgs/msg/Path", "planner", SCAN_PERIOD, phase=SCAN_PERIOD // 2),
    Topic("cmd_vel", "geometry_msgs/msg/TwistStamped", "controller", 1),
]
TOPICS: dict[str, Topic] = {t.name: t for t in _TOPICS}


def topic(name: str) -> Topic:
    try:
        return TOPICS[name]
    except KeyError:
        raise ConfigError(f"unknown topic {name!r}; known: {', '.join(TOPICS)}") from None


def published_by(process: str) -> list[Topic]:
    return [t for t in _TOPICS if t.publisher == process]


# The planner uses the costmap of 3 ticks ago (50 ms), and the controller the plan of PLAN_LAG ticks
# ago (100 ms, 150 ms after the costmap it was made on: what a real robot's planning stack adds):
# the mapper and planner then work beside the sim -> estimator -> controller loop instead of inside
# it, and the schedule stays static. The plan's lag is sized to the planner's budget: an OMPL query
# takes 20-60 ms, which three lockstep ticks (~2-4 ms each) did not cover, so the controller (and the
# sim behind it) waited on OMPL; six ticks leave it twice that.
PIPELINE_LAG = SCAN_PERIOD // 2
PLAN_LAG = SCAN_PERIOD


@dataclass(frozen=True)
class Input:
    """One input of a process: `topic` stamped at tick k - lag is due when the topic is due then."""

    topic: str
    lag: int = 0
    latched: bool = False  # on-change input needed once before the first tick, then kept
    # realtime: taken at the stamp of this other input's newest message (the mapper's estimate at
    # its scan's stamp, as tf looks a transform up), not the newest; lockstep takes every input at
    # its tick anyway
    at_stamp_of: str = ""


def drive_estimate(drive_with: str) -> str:
    """The estimator mode a --drive-with mode drives by ("ekf+map" -> "ekf"); ConfigError when unknown."""
    if drive_with not in DRIVE_MODES:
        raise ConfigError(f"--drive-with {drive_with!r}: expected one of {', '.join(DRIVE_MODES)}")
    return drive_with.removesuffix(MAP_SUFFIX)


def map_corrected(drive_with: str) -> bool:
    """True when the planner and controller drive by the estimate moved by map_odom, False when blind."""
    drive_estimate(drive_with)
    return drive_with.endswith(MAP_SUFFIX)


def inputs_of(process: str, drive_with: str = DEFAULT_DRIVE, points: bool = False) -> list[Input]:
    """The static schedule: what `process` must hold before it handles a tick. `points`: a 3D
    LiDAR is fitted (the sim publishes `points`), so the mapper waits for it too. The planner and
    controller wait for map_odom only when they drive by it (a "+map" mode)."""
    estimate = f"estimate/{drive_estimate(drive_with)}"
    lag = PIPELINE_LAG
    corr = [Input("map_odom", lag=lag)] if map_corrected(drive_with) else []
    table = {
        "sim": [Input("cmd_vel")],
        # cmd_vel of tick k-1 is what the robot executed between k-1 and k (dead reckoning).
        "estimator": [Input("clock"), Input("odom"), Input("imu"), Input("cmd_vel", lag=1)],
        "mapper": [Input("clock"), Input("scan"), Input(estimate, at_stamp_of="scan")]
        + ([Input("points", at_stamp_of="scan")] if points else []),
        "planner": [Input("clock"), Input("costmap", lag=lag), *corr, Input(estimate),
                    Input("goal_pose", latched=True)],
        # scan (and points): the controller's collision guard
        "controller": [Input("clock"), Input(estimate), Input("plan", lag=PLAN_LAG), *corr,
                       Input("goal_pose", latched=True), Input("scan")]
        + ([Input("points")] if points else []),
    }
    if process not in table:
        raise ConfigError(f"unknown process {process!r}; known: {', '.join(table)}")
    return table[process]


def due_inputs(inputs: list[Input], tick: int, since: int = 0) -> list[str]:
    """Names of the scheduled (non-latched) inputs that must be held before handling `tick`, for a
    process that joined at tick `since` (inputs stamped before it joined cannot be waited for)."""
    return [i.topic for i in inputs
            if not i.latched and tick - i.lag >= since and TOPICS[i.topic].due(tick - i.lag)]


def runs_at(process: str, tick: int) -> bool:
    """A process handles tick k when one of its scheduled outputs is due at k."""
    return any(t.due(tick) for t in published_by(process))


# Sub-streams: a process that consumes a topic at fewer ticks than it is published subscribes to a
# copy of it on an internal key (the topic's data key plus one chunk) that carries only the ticks
# it consumes, plus every message sent again (a re-sent tick must reach everyone). They are never
# recorded and declare no ROS 2 graph tokens: ROS 2 tools see the topics as before (a raw zenoh
# subscriber to `0/carter/**` hears the sub-streams too; zenoh's access control does not admit a
# verbatim `@` chunk, which no wildcard would match).
RESENT = "zenav_resent"  # a sub-stream of the re-sent messages alone


@dataclass(frozen=True)
class Substream:
    """The ticks `(k - phase) % period == 0` of a topic (period 0: none, re-sent messages only)."""

    period: int
    phase: int = 0

    @property
    def chunk(self) -> str:
        return RESENT if self.period == 0 else f"zenav_every{self.period}at{self.phase}"

    def carries(self, tick: int) -> bool:
        return self.period > 0 and (tick - self.phase) % self.period == 0


def cadence(process: str) -> Substream | None:
    """The ticks a process runs at, when all its scheduled outputs share one period and phase."""
    outs = {(t.period_ticks, t.phase % t.period_ticks) for t in published_by(process) if t.period_ticks}
    return Substream(*outs.pop()) if len(outs) == 1 else None


def marks_ticks(process: str, inputs: list[Input]) -> bool:
    """Lockstep: an unlagged scheduled input is due at every tick the process runs, so the clock
    adds nothing to tell a tick's start (the clock is then taken only when sent again)."""
    runs = cadence(process)
    return runs is not None and any(
        i.lag == 0 and not i.latched and i.topic != "clock" and TOPICS[i.topic].period_ticks
        and runs.period % TOPICS[i.topic].period_ticks == 0
        and (runs.phase - TOPICS[i.topic].phase) % TOPICS[i.topic].period_ticks == 0 for i in inputs)


def subscription(process: str, inputs: list[Input], topic_name: str, realtime: bool,
                 external: tuple[str, ...] = ()) -> Substream | None:
    """What `process` subscribes to for an input topic: the topic itself (None), or the sub-stream
    of the ticks it consumes. Realtime takes the newest of everything, and a topic published by
    an `external` process (a ROS 2 node in its place, which puts no sub-streams): the topic itself."""
    t, runs = TOPICS[topic_name], cadence(process)
    if realtime or runs is None or not t.period_ticks or t.publisher in external:
        return None
    if topic_name == "clock" and marks_ticks(process, inputs):
        return Substream(0)
    lags = {i.lag for i in inputs if i.topic == topic_name and not i.latched}
    if len(lags) != 1 or runs.period <= t.period_ticks or runs.period % t.period_ticks:
        return None
    return Substream(runs.period, (runs.phase - lags.pop()) % runs.period)


def substreams(topic_name: str) -> list[Substream]:
    """Every sub-stream of a topic that some process may subscribe to (all drive modes, with and
    without a 3D LiDAR): what its publisher puts besides the topic itself."""
    found = {subscription(p, ins, topic_name, False)
             for p in PROCESSES for d in DRIVE_MODES for pts in (False, True)
             for ins in [inputs_of(p, d, pts)] if any(i.topic == topic_name for i in ins)}
    return sorted(found - {None}, key=lambda s: (s.period, s.phase))
