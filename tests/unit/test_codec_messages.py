"""common/protocol/codec.py + common/protocol/messages.py: every builder through CDR and back; bad payloads."""

import math
import zlib

import numpy as np
import pytest

from zenav.common.protocol import messages as m
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import decode, encode, msg_class, schema_text
from zenav.common.errors import CodecError, MessageRejected
from zenav.common.grid import GridSpec
from zenav.common.protocol.topics import TOPICS

NS = tick_to_ns(123_457)  # not a whole second: nanosec != 0
RNG = np.random.default_rng(7)


def round_trip(msg, msgtype):
    raw = encode(msg, msgtype)
    assert isinstance(raw, bytes) and len(raw) > 4
    out = decode(raw, msgtype)
    assert encode(out, msgtype) == raw  # decode loses nothing that encode wrote
    return out


def test_odometry_round_trip_keeps_state_stamp_frames_and_covariances():
    pose_cov = RNG.normal(size=36)
    msg = m.odometry(NS, 1.25, -3.5, 2.9, 0.7, -0.3, pose_cov=pose_cov, twist_cov=np.arange(6.0))
    out = round_trip(msg, "nav_msgs/msg/Odometry")
    assert np.allclose(m.odometry_state(out), [1.25, -3.5, 2.9, 0.7, -0.3], atol=1e-12)
    assert m.stamp_ns(out) == NS
    assert out.header.frame_id == m.WORLD_FRAME and out.child_frame_id == m.BASE_FRAME
    assert np.array_equal(out.pose.covariance, pose_cov)
    assert np.array_equal(out.twist.covariance, np.diag(np.arange(6.0)).ravel())


def test_imu_round_trip_keeps_gyro_accel_and_variances():
    msg = m.imu(NS, [0.01, -0.02, 0.5], [0.1, 0.2, 9.81], 1e-4, 2.5e-3)
    out = round_trip(msg, "sensor_msgs/msg/Imu")
    assert m.imu_gyro_z(out) == 0.5
    a = out.linear_acceleration
    assert (a.x, a.y, a.z) == (0.1, 0.2, 9.81)
    assert np.array_equal(out.angular_velocity_covariance, np.diag([1e-4] * 3).ravel())
    assert np.array_equal(out.linear_acceleration_covariance, np.diag([2.5e-3] * 3).ravel())
    assert out.orientation_covariance[0] == -1.0
    assert m.stamp_ns(out) == NS and out.header.frame_id == m.BASE_FRAME


def test_laser_scan_round_trip_keeps_ranges_including_no_return():
    ranges = RNG.uniform(0.1, 20.0, 271).astype(np.float32)
    ranges[[0, 10, 270]] = np.inf
    msg = m.laser_scan(NS, -math.radians(135), math.radians(1), 0.1, 20.0, ranges)
    out = round_trip(msg, "sensor_msgs/msg/LaserScan")
    assert np.array_equal(out.ranges, ranges)
    assert out.angle_max == pytest.approx(math.radians(135), abs=1e-6)  # float32 field
    assert (out.range_min, out.range_max) == (np.float32(0.1), 20.0)
    assert m.stamp_ns(out) == NS


def test_twist_stamped_round_trip():
    out = round_trip(m.twist_stamped(NS, 0.8, -1.2), "geometry_msgs/msg/TwistStamped")
    assert m.twist_vw(out) == (0.8, -1.2)
    assert m.stamp_ns(out) == NS


def test_pose_stamped_round_trip():
    out = round_trip(m.pose_stamped(NS, 2.0, 8.6, math.pi / 2), "geometry_msgs/msg/PoseStamped")
    assert np.allclose(m.pose_xyyaw(out.pose), [2.0, 8.6, math.pi / 2], atol=1e-12)
    assert m.stamp_ns(out) == NS


def test_path_round_trip_and_empty_path():
    poses = np.column_stack((RNG.uniform(0, 10, (40, 2)), RNG.uniform(-3.1, 3.1, 40)))
    out = round_trip(m.path(NS, poses), "nav_msgs/msg/Path")
    assert np.allclose(m.path_xyyaw(out), poses, atol=1e-12)
    assert m.stamp_ns(out) == NS
    empty = round_trip(m.path(NS, np.zeros((0, 3))), "nav_msgs/msg/Path")
    assert m.path_xyyaw(empty).shape == (0, 3)


def test_occupancy_grid_round_trip_keeps_cells_and_geometry():
    data = RNG.choice(np.array([-1, 0, 50, 99, 100], dtype=np.int8), size=(30, 50))
    out = round_trip(m.occupancy_grid(NS, 0.05, (-0.5, -0.25), data), "nav_msgs/msg/OccupancyGrid")
    assert np.array_equal(m.grid_array(out), data)
    spec = GridSpec.of_message(out)
    assert spec.resolution_m == pytest.approx(0.05, rel=1e-7)  # float32 field
    assert (spec.origin_xy, spec.width, spec.height) == ((-0.5, -0.25), 50, 30)


def test_grid_array_rejects_a_size_mismatch():
    msg = m.occupancy_grid(NS, 0.05, (0.0, 0.0), np.zeros((3, 4), np.int8))
    msg.info.width = 5
    with pytest.raises(MessageRejected, match="5x3 carries 12"):
        m.grid_array(msg)


def test_event_round_trip_keeps_kind_and_fields():
    out = round_trip(m.event("collision", NS, "sim", body="shelf_0"), "std_msgs/msg/String")
    assert m.event_fields(out) == {"kind": "collision", "t_ns": NS, "source": "sim", "body": "shelf_0"}


def test_event_fields_rejects_non_json_and_kindless_events():
    String = m.TYPES["std_msgs/msg/String"]
    with pytest.raises(MessageRejected):
        m.event_fields(String(data="not json"))
    with pytest.raises(MessageRejected):
        m.event_fields(String(data='{"t_ns": 1}'))


def test_clock_round_trip():
    out = round_trip(m.clock(NS), "rosgraph_msgs/msg/Clock")
    assert m.stamp_ns(out) == NS


def test_every_registered_topic_type_has_a_message_class():
    for t in TOPICS.values():
        assert t.msgtype in m.TYPES


PAYLOAD_TYPES = sorted({t.msgtype for t in TOPICS.values()})


@pytest.mark.parametrize("msgtype", PAYLOAD_TYPES)
def test_empty_payload_raises_codec_error(msgtype):
    with pytest.raises(CodecError):
        decode(b"", msgtype)


@pytest.mark.parametrize("msgtype", PAYLOAD_TYPES)
def test_garbage_bytes_raise_codec_error(msgtype):
    rng = np.random.default_rng(zlib.crc32(msgtype.encode()))
    for n in (1, 3, 7, 64):
        with pytest.raises(CodecError):
            decode(bytes(rng.integers(0, 256, n, dtype=np.uint8)), msgtype)


def test_truncated_cdr_raises_codec_error():
    samples = [
        (m.odometry(NS, 1, 2, 0.3, 0.4, 0.5), "nav_msgs/msg/Odometry"),
        (m.imu(NS, [0, 0, 1], [0, 0, 9.8], 1e-4, 1e-3), "sensor_msgs/msg/Imu"),
        (m.laser_scan(NS, -1.0, 0.01, 0.1, 20.0, np.ones(201)), "sensor_msgs/msg/LaserScan"),
        (m.twist_stamped(NS, 1.0, 0.5), "geometry_msgs/msg/TwistStamped"),
        (m.path(NS, np.ones((5, 3))), "nav_msgs/msg/Path"),
        (m.occupancy_grid(NS, 0.05, (0, 0), np.zeros((10, 10), np.int8)),
         "nav_msgs/msg/OccupancyGrid"),
        (m.clock(NS), "rosgraph_msgs/msg/Clock"),
    ]
    for msg, msgtype in samples:
        raw = encode(msg, msgtype)
        for cut in sorted({4, len(raw) // 2, len(raw) - 8}):
            with pytest.raises(CodecError, match=f"{cut} bytes do not decode as {msgtype}"):
                decode(raw[:cut], msgtype)


def test_unknown_type_raises_codec_error():
    with pytest.raises(CodecError, match="unknown ROS 2 type"):
        msg_class("nav_msgs/msg/Nope")


def test_encoding_a_message_of_the_wrong_type_raises_codec_error():
    with pytest.raises(CodecError, match="cannot encode"):
        encode(m.clock(NS), "nav_msgs/msg/Odometry")


@pytest.mark.parametrize("field", range(5))
def test_nan_in_an_odometry_raises_message_rejected(field):
    values = [1.0, 2.0, 0.3, 0.4, 0.5]
    values[field] = math.nan
    raw = encode(m.odometry(NS, *values), "nav_msgs/msg/Odometry")
    with pytest.raises(MessageRejected, match="odometry"):
        m.odometry_state(decode(raw, "nav_msgs/msg/Odometry"))


def test_infinite_cmd_vel_raises_message_rejected():
    with pytest.raises(MessageRejected, match="cmd_vel"):
        m.twist_vw(m.twist_stamped(NS, math.inf, 0.0))


def test_schema_text_is_ros2_msg_style_with_dependency_blocks():
    text = schema_text("nav_msgs/msg/Odometry")
    assert text.startswith("std_msgs/Header header\n")
    assert "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec" in text
    assert "builtin_interfaces/Time stamp" in text
    assert "time stamp" not in text
    assert "MSG: geometry_msgs/PoseWithCovariance" in text
    assert "=" * 80 + "\nMSG: std_msgs/Header" in text


@pytest.mark.parametrize("msgtype", PAYLOAD_TYPES)
def test_schema_text_of_every_stamped_type_uses_builtin_interfaces_time(msgtype):
    text = schema_text(msgtype)
    assert "time stamp" not in text
    if "Header" in text or msgtype == "rosgraph_msgs/msg/Clock":
        assert "MSG: builtin_interfaces/Time" in text
