"""Builders and readers for the ROS 2 messages zenav sends. Stamps are integer nanoseconds of sim time."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from functools import cache
from operator import attrgetter

import numpy as np
from rosbags.typesys.base import Nodetype

from zenav.common.protocol.clock import ns_to_stamp, stamp_to_ns
from zenav.common.protocol.codec import TYPES
from zenav.common.errors import MessageRejected
from zenav.common.geometry import quat_from_yaw, yaw_from_quat, yaws_from_quats

Time = TYPES["builtin_interfaces/msg/Time"]
Header = TYPES["std_msgs/msg/Header"]
Point = TYPES["geometry_msgs/msg/Point"]
Quaternion = TYPES["geometry_msgs/msg/Quaternion"]
Pose = TYPES["geometry_msgs/msg/Pose"]
Vector3 = TYPES["geometry_msgs/msg/Vector3"]
Twist = TYPES["geometry_msgs/msg/Twist"]

WORLD_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"


def time_msg(ns: int):
    sec, nanosec = ns_to_stamp(ns)
    return Time(sec=sec, nanosec=nanosec)


def header(ns: int, frame_id: str = WORLD_FRAME):
    return Header(stamp=time_msg(ns), frame_id=frame_id)


def restamped(msg, ns: int):
    """A copy of a header-first message with header.stamp set to ns (the rest shared, not copied)."""
    return replace(msg, header=replace(msg.header, stamp=time_msg(ns)))


def stamp_ns(msg) -> int:
    """Sim-time stamp of any message zenav schedules (Clock carries it in `clock`)."""
    t = msg.clock if hasattr(msg, "clock") else msg.header.stamp
    return stamp_to_ns(t.sec, t.nanosec)


def pose(x: float, y: float, yaw: float, z: float = 0.0):
    qx, qy, qz, qw = quat_from_yaw(yaw)
    return Pose(position=Point(x=float(x), y=float(y), z=float(z)),
                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def clock(ns: int):
    return TYPES["rosgraph_msgs/msg/Clock"](clock=time_msg(ns))


def _cov6(diag_or_matrix) -> np.ndarray:
    a = np.zeros(36) if diag_or_matrix is None else np.asarray(diag_or_matrix, dtype=np.float64)
    if a.shape == (6,):
        a = np.diag(a).ravel()
    return np.ascontiguousarray(a.reshape(36), dtype=np.float64)


def odometry(ns: int, x: float, y: float, yaw: float, v: float, w: float,
             pose_cov=None, twist_cov=None, child_frame: str = BASE_FRAME):
    """nav_msgs/Odometry of a planar pose (x, y [m], yaw [rad]) and body twist (v [m/s], w [rad/s]).

    Covariances are 6x6 over (x, y, z, roll, pitch, yaw) / (vx, vy, vz, wx, wy, wz), row-major.
    """
    Odometry = TYPES["nav_msgs/msg/Odometry"]
    PoseWC = TYPES["geometry_msgs/msg/PoseWithCovariance"]
    TwistWC = TYPES["geometry_msgs/msg/TwistWithCovariance"]
    twist = Twist(linear=Vector3(x=float(v), y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=float(w)))
    return Odometry(header=header(ns), child_frame_id=child_frame,
                    pose=PoseWC(pose=pose(x, y, yaw), covariance=_cov6(pose_cov)),
                    twist=TwistWC(twist=twist, covariance=_cov6(twist_cov)))


def odometry_state(msg) -> np.ndarray:
    """(x, y, yaw, v, w) of an Odometry message; MessageRejected if any is not finite."""
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    s = np.array([p.x, p.y, yaw_from_quat(q.x, q.y, q.z, q.w), tw.linear.x, tw.angular.z])
    return require_finite(s, "odometry")


def imu(ns: int, gyro, accel, gyro_var: float, accel_var: float):
    Imu = TYPES["sensor_msgs/msg/Imu"]
    orient_cov = np.zeros(9)
    orient_cov[0] = -1.0  # REP 145: no orientation estimate in this message
    return Imu(header=header(ns, BASE_FRAME), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
               orientation_covariance=orient_cov,
               angular_velocity=Vector3(x=float(gyro[0]), y=float(gyro[1]), z=float(gyro[2])),
               angular_velocity_covariance=np.diag([gyro_var] * 3).ravel(),
               linear_acceleration=Vector3(x=float(accel[0]), y=float(accel[1]), z=float(accel[2])),
               linear_acceleration_covariance=np.diag([accel_var] * 3).ravel())


def imu_gyro_z(msg) -> float:
    return float(require_finite(np.array([msg.angular_velocity.z]), "imu")[0])


def laser_scan(ns: int, angle_min: float, angle_increment: float, range_min: float,
               range_max: float, ranges: np.ndarray, frame_id: str = "lidar", scan_time: float = 0.1):
    n = len(ranges)
    return TYPES["sensor_msgs/msg/LaserScan"](
        header=header(ns, frame_id), angle_min=float(angle_min),
        angle_max=float(angle_min + angle_increment * (n - 1)), angle_increment=float(angle_increment),
        time_increment=0.0, scan_time=float(scan_time), range_min=float(range_min),
        range_max=float(range_max), ranges=np.ascontiguousarray(ranges, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32))


def point_cloud(ns: int, xyz: np.ndarray, frame_id: str = BASE_FRAME):
    """sensor_msgs/PointCloud2 of (N, 3) points [m] in `frame_id` (base_link by default): fields
    x, y, z as float32, point_step 12, one row (height 1), dense."""
    PointField = TYPES["sensor_msgs/msg/PointField"]
    pts = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1, 3)
    fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
              for i, n in enumerate("xyz")]
    return TYPES["sensor_msgs/msg/PointCloud2"](
        header=header(ns, frame_id), height=1, width=len(pts), fields=fields, is_bigendian=False,
        point_step=12, row_step=12 * len(pts), data=pts.view(np.uint8).ravel(), is_dense=True)


def point_cloud_xyz(msg) -> np.ndarray:
    """(N, 3) float64 points of a PointCloud2 written by `point_cloud` (x, y, z float32 first)."""
    names = [f.name for f in msg.fields[:3]]
    if names != ["x", "y", "z"] or msg.point_step < 12 or msg.is_bigendian:
        raise MessageRejected(f"point cloud layout {names}/{msg.point_step} is not x, y, z float32")
    n = int(msg.width) * int(msg.height)
    raw = np.asarray(msg.data, dtype=np.uint8)
    if len(raw) != n * msg.point_step:
        raise MessageRejected(f"point cloud of {n} points carries {len(raw)} bytes")
    rows = raw.reshape(n, msg.point_step)[:, :12].copy()
    return require_finite(rows.view(np.float32).reshape(n, 3).astype(np.float64), "point cloud")


def twist_stamped(ns: int, v: float, w: float):
    twist = Twist(linear=Vector3(x=float(v), y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=float(w)))
    return TYPES["geometry_msgs/msg/TwistStamped"](header=header(ns, BASE_FRAME), twist=twist)


def twist_vw(msg) -> tuple[float, float]:
    v, w = require_finite(np.array([msg.twist.linear.x, msg.twist.angular.z]), "cmd_vel")
    return float(v), float(w)


def pose_stamped(ns: int, x: float, y: float, yaw: float):
    return TYPES["geometry_msgs/msg/PoseStamped"](header=header(ns), pose=pose(x, y, yaw))


def pose_xyyaw(p) -> np.ndarray:
    q = p.orientation
    return require_finite(np.array([p.position.x, p.position.y, yaw_from_quat(q.x, q.y, q.z, q.w)]),
                          "pose")


def transform_stamped(ns: int, x: float, y: float, yaw: float, frame_id: str = WORLD_FRAME,
                      child_frame_id: str = ODOM_FRAME):
    """geometry_msgs/TransformStamped of the SE2 transform frame_id <- child_frame_id."""
    qx, qy, qz, qw = quat_from_yaw(yaw)
    return TYPES["geometry_msgs/msg/TransformStamped"](
        header=header(ns, frame_id), child_frame_id=child_frame_id,
        transform=TYPES["geometry_msgs/msg/Transform"](
            translation=Vector3(x=float(x), y=float(y), z=0.0), rotation=Quaternion(x=qx, y=qy, z=qz, w=qw)))


def transform_xyyaw(msg) -> tuple[float, float, float]:
    t, q = msg.transform.translation, msg.transform.rotation
    x, y, yaw = require_finite(np.array([t.x, t.y, yaw_from_quat(q.x, q.y, q.z, q.w)]), "transform")
    return float(x), float(y), float(yaw)


def path(ns: int, poses_xyyaw: np.ndarray):
    """nav_msgs/Path through the (N, 3) array of (x [m], y [m], yaw [rad])."""
    PoseStamped = TYPES["geometry_msgs/msg/PoseStamped"]
    h = header(ns)
    return TYPES["nav_msgs/msg/Path"](
        header=h, poses=[PoseStamped(header=h, pose=pose(x, y, yaw)) for x, y, yaw in poses_xyyaw])


def path_xyyaw(msg) -> np.ndarray:
    """(N, 3) x, y, yaw of a Path's poses; MessageRejected if any is not finite."""
    if not msg.poses:
        return np.zeros((0, 3))
    xyq = require_finite(np.array([(p.x, p.y, q.x, q.y, q.z, q.w) for p, q in
                                   ((ps.pose.position, ps.pose.orientation) for ps in msg.poses)]), "pose")
    return np.column_stack((xyq[:, :2], yaws_from_quats(xyq[:, 2:])))


def path_with_z(ns: int, poses_xyyawz: np.ndarray):
    """nav_msgs/Path through (N, 4) (x [m], y [m], yaw [rad], z): the planner's z is the clearance [m]."""
    return path_message(ns, path_poses(ns, poses_xyyawz))


def path_message(ns: int, poses: list):
    """nav_msgs/Path stamped ns of PoseStamped already built (a plan sent again: only the Path's own
    stamp is new)."""
    return TYPES["nav_msgs/msg/Path"](header=header(ns), poses=poses)


def path_poses(ns: int, poses_xyyawz: np.ndarray) -> list:
    """The PoseStamped list of path_with_z, every pose stamped ns."""
    PoseStamped = TYPES["geometry_msgs/msg/PoseStamped"]
    h = header(ns)
    return [PoseStamped(header=h, pose=pose(x, y, yaw, z)) for x, y, yaw, z in poses_xyyawz.tolist()]


def path_z(msg) -> np.ndarray:
    """(N,) z of each pose of a Path (the planner's clearance along the plan [m])."""
    return np.array([ps.pose.position.z for ps in msg.poses], dtype=float)


def occupancy_grid(ns: int, resolution_m: float, origin_xy, data: np.ndarray):
    """nav_msgs/OccupancyGrid of an int8 (H, W) array, row 0 at origin_y (ROS convention)."""
    height, width = data.shape
    info = TYPES["nav_msgs/msg/MapMetaData"](
        map_load_time=time_msg(ns), resolution=float(resolution_m), width=int(width),
        height=int(height), origin=pose(origin_xy[0], origin_xy[1], 0.0))
    return TYPES["nav_msgs/msg/OccupancyGrid"](
        header=header(ns), info=info, data=np.ascontiguousarray(data, dtype=np.int8).ravel())


def grid_array(msg) -> np.ndarray:
    """(H, W) int8 view of an OccupancyGrid; MessageRejected when the sizes disagree."""
    w, h = int(msg.info.width), int(msg.info.height)
    if w * h != len(msg.data) or w == 0 or h == 0:
        raise MessageRejected(f"occupancy grid {w}x{h} carries {len(msg.data)} cells")
    return np.asarray(msg.data, dtype=np.int8).reshape(h, w)


def event(kind: str, ns: int, source: str, **fields):
    """An event as JSON in std_msgs/String: {"kind", "t_ns", "source", ...}."""
    body = {"kind": kind, "t_ns": int(ns), "source": source, **fields}
    return TYPES["std_msgs/msg/String"](data=json.dumps(body, sort_keys=True))


def event_fields(msg) -> dict:
    try:
        body = json.loads(msg.data)
    except json.JSONDecodeError as exc:
        raise MessageRejected(f"event is not JSON: {exc}") from exc
    if not isinstance(body, dict) or "kind" not in body:
        raise MessageRejected("event has no 'kind'")
    return body


FLOAT_TYPES = ("float32", "float64")
# LaserScan: +-inf and NaN in ranges are legal (REP 117: no return / invalid measurement)
NON_FINITE_ALLOWED = {("sensor_msgs/msg/LaserScan", "ranges"), ("sensor_msgs/msg/LaserScan", "intensities")}


@cache
def _float_fields(msgtype: str) -> tuple:
    """(name, kind, sub) for every float-bearing field: kind 'scalar', 'array', 'msg' (sub = its
    type) or 'msgs' (a sequence of messages of type sub). Built once per type from the typestore."""
    from zenav.common.protocol.codec import TYPESTORE

    out = []
    for name, (node, spec) in TYPESTORE.fielddefs[msgtype][1]:
        if (msgtype, name) in NON_FINITE_ALLOWED:
            continue
        if node == Nodetype.BASE and spec[0] in FLOAT_TYPES:
            out.append((name, "scalar", None))
        elif node == Nodetype.NAME:
            if _float_fields(spec):
                out.append((name, "msg", spec))
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            inner_node, inner_spec = spec[0]
            if inner_node == Nodetype.BASE and inner_spec[0] in FLOAT_TYPES:
                out.append((name, "array", None))
            elif inner_node == Nodetype.NAME and _float_fields(inner_spec):
                out.append((name, "msgs", inner_spec))
    return tuple(out)


@cache
def _finite_check(msgtype: str):
    """check(msg) -> True when every float field is finite: the dotted paths of the type's float
    fields flattened once into one attrgetter (scalars), the float arrays, and a checker per
    sequence of messages; a few us for an Odometry where the walk below takes tens."""
    scalars, arrays, seqs = [], [], []

    def flatten(mt: str, prefix: str) -> None:
        for name, kind, sub in _float_fields(mt):
            path = prefix + name
            if kind == "scalar":
                scalars.append(path)
            elif kind == "array":
                arrays.append(attrgetter(path))
            elif kind == "msg":
                flatten(sub, path + ".")
            else:
                seqs.append((attrgetter(path), _finite_check(sub)))

    flatten(msgtype, "")
    get = attrgetter(*scalars) if len(scalars) > 1 else None
    one = attrgetter(scalars[0]) if len(scalars) == 1 else None
    isfinite = math.isfinite

    def check(msg) -> bool:
        if get is not None and not all(map(isfinite, get(msg))):
            return False
        if one is not None and not isfinite(one(msg)):
            return False
        for a in arrays:
            if not np.isfinite(a(msg)).all():
                return False
        for items, ok in seqs:
            if not all(map(ok, items(msg))):
                return False
        return True

    return check


def non_finite_field(msg, msgtype: str, prefix: str = "") -> str | None:
    """Dotted name of the first float field holding NaN or +-inf, or None when all are finite."""
    if not prefix and _finite_check(msgtype)(msg):
        return None  # the common case, checked fast; the walk below names the culprit
    for name, kind, sub in _float_fields(msgtype):
        value = getattr(msg, name)
        if kind == "scalar":
            if not math.isfinite(value):
                return prefix + name
        elif kind == "array":
            if not np.all(np.isfinite(value)):
                return prefix + name
        elif kind == "msg":
            bad = non_finite_field(value, sub, f"{prefix}{name}.")
            if bad:
                return bad
        else:
            for i, item in enumerate(value):
                bad = non_finite_field(item, sub, f"{prefix}{name}[{i}].")
                if bad:
                    return bad
    return None


def require_finite(a: np.ndarray, what: str) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise MessageRejected(f"{what} has non-finite values")
    return a


def finite(value: float) -> bool:
    return math.isfinite(value)
