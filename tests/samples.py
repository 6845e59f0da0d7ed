"""Well-formed messages of every topic's type, for tests that need one of each."""

from __future__ import annotations

import os

import numpy as np

from zenav.common.protocol import messages
from zenav.common.protocol.topics import TOPICS


def sample(topic_name: str, ns: int):
    """A well-formed message of the topic's type stamped `ns`."""
    t = TOPICS[topic_name].msgtype
    if t == "rosgraph_msgs/msg/Clock":
        return messages.clock(ns)
    if t == "nav_msgs/msg/Odometry":
        return messages.odometry(ns, 1.0, 2.0, 0.5, 0.3, 0.1, pose_cov=np.ones(6), twist_cov=np.ones(6))
    if t == "sensor_msgs/msg/Imu":
        return messages.imu(ns, [0.0, 0.0, 0.1], [0.1, 0.0, 9.8], 1e-4, 1e-3)
    if t == "sensor_msgs/msg/LaserScan":
        return messages.laser_scan(ns, -1.0, 0.01, 0.1, 20.0, np.full(201, 3.0))
    if t == "sensor_msgs/msg/PointCloud2":
        return messages.point_cloud(ns, np.ones((10, 3)))
    if t == "sensor_msgs/msg/Image":
        from zenav.common.protocol.codec import TYPES

        return TYPES[t](header=messages.header(ns), height=2, width=2, encoding="rgb8", is_bigendian=0,
                        step=6, data=np.zeros(12, np.uint8))
    if t == "std_msgs/msg/String":
        return TYPES_STRING(data="not json {")
    if t == "nav_msgs/msg/OccupancyGrid":
        return messages.occupancy_grid(ns, 0.05, (0.0, 0.0), np.zeros((4, 4), np.int8))
    if t == "geometry_msgs/msg/PoseStamped":
        return messages.pose_stamped(ns, 1.0, 1.0, 0.0)
    if t == "nav_msgs/msg/Path":
        return messages.path(ns, np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    if t == "geometry_msgs/msg/TwistStamped":
        return messages.twist_stamped(ns, 0.1, 0.0)
    if t == "geometry_msgs/msg/TransformStamped":
        return messages.transform_stamped(ns, 0.1, -0.1, 0.01)
    raise AssertionError(f"no sample for {t}")


def TYPES_STRING(**kw):
    from zenav.common.protocol.codec import TYPES

    return TYPES["std_msgs/msg/String"](**kw)


def rss_mib() -> float:
    """This process's resident memory [MiB]."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def native_threads() -> int:
    """This process's threads, the native ones (zenoh's, rerun's) included."""
    with open("/proc/self/status") as f:
        return int(next(ln for ln in f if ln.startswith("Threads:")).split()[1])


def feed(box, topic_name: str, tick: int) -> None:
    """A sample of `topic_name` stamped at `tick`, encoded, through `box`'s (an Inbox) real callback."""
    from zenav.common.protocol.clock import tick_to_ns
    from zenav.common.protocol.codec import encode

    box.callback(topic_name)(encode(sample(topic_name, tick_to_ns(tick)), TOPICS[topic_name].msgtype))
