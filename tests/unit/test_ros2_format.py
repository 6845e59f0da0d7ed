"""rmw_zenoh's formats (ros2/rmw_zenoh docs/design.md) as common/protocol/ros2.py and codec.py make them.

The expected strings are copied from the design document's examples and from keys and tokens that
ROS 2 itself put on the wire (found in public repositories that talk to rmw_zenoh), not derived from
zenav's code: they are the test vectors the computed type hashes and tokens must equal.
"""

from __future__ import annotations

import re

import pytest
import zenoh.ext

from zenav.common.errors import CodecError, ConfigError
from zenav.common.protocol import ros2
from zenav.common.protocol.codec import ATTACHMENT_BYTES, attachment, read_attachment
from zenav.common.protocol.topics import TOPICS

# design.md, "Topic and Service name mapping to Zenoh key expressions" (demo_nodes_cpp's chatter)
CHATTER = "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
CHATTER_NS = "0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
# keys seen from ROS 2 Jazzy nodes (a robot's `ros2 topic info -v`, rmw_zenoh clients' fixtures)
SEEN_HASHES = {
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/TwistStamped": "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "sensor_msgs/msg/LaserScan": "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
}
# design.md, "Graph Cache": the listener node and the talker's publisher
LISTENER_NODE = "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
TALKER_PUB = ("@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::"
              "String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,")
HASH = re.compile(r"RIHS01_[0-9a-f]{64}")


def test_design_document_keys():
    assert ros2.topic_key(0, "", "chatter", "std_msgs/msg/String") == CHATTER
    assert ros2.topic_key(0, "robot1", "chatter", "std_msgs/msg/String") == CHATTER_NS


@pytest.mark.parametrize("msgtype", sorted(SEEN_HASHES))
def test_type_hash_equals_what_ros2_publishes(msgtype):
    assert ros2.type_hash(msgtype) == SEEN_HASHES[msgtype]


@pytest.mark.parametrize("name", sorted(TOPICS))
def test_every_topic_key(name):
    t = TOPICS[name]
    package, _, short = t.msgtype.split("/")
    key = ros2.topic_key(0, "carter", name, t.msgtype)
    domain, *path, dds, type_hash = key.split("/")
    assert domain == "0" and "/".join(path) == f"carter/{name}"
    assert dds == f"{package}::msg::dds_::{short}_"
    assert HASH.fullmatch(type_hash) and type_hash == ros2.type_hash(t.msgtype)
    assert ros2.ros_msgtype(dds) == t.msgtype
    assert ros2.topic_key(7, "robot2", name, t.msgtype).startswith(f"7/robot2/{name}/")


def test_design_document_tokens():
    assert ros2.node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "", "listener") == LISTENER_NODE
    qos = ros2.qos_keyexpr(history=ros2.KEEP_LAST, depth=7)
    assert ros2.endpoint_token(2, "8b20917502ee955ac4476e0266340d5c", 0, 10, ros2.PUBLISHER, "", "talker",
                               "chatter", "std_msgs/msg/String", qos) == TALKER_PUB


def test_qos_field():
    assert ros2.qos_keyexpr(history=ros2.KEEP_LAST, depth=10) == "::,10:,:,:,,"  # design.md's listener
    assert ros2.qos_keyexpr(ros2.BEST_EFFORT, history=ros2.KEEP_LAST, depth=1) == "2::,1:,:,:,,"  # ros2cli echo
    assert ros2.ZENAV_QOS == "::2,:,:,:,,"  # reliable, volatile, KEEP_ALL (a blocking publisher)
    assert ros2.qos_keyexpr(durability=ros2.TRANSIENT_LOCAL, history=ros2.KEEP_LAST, depth=1) == ":1:,1:,:,:,,"


@pytest.mark.parametrize("name", sorted(TOPICS))
def test_every_topic_endpoint_token(name):
    t = TOPICS[name]
    for kind in (ros2.PUBLISHER, ros2.SUBSCRIPTION):
        token = ros2.endpoint_token(0, "0123abcd", 0, 3, kind, "carter", t.publisher, name, t.msgtype)
        parts = token.split("/")
        assert len(parts) == 13 and "" not in parts and parts[:6] == ["@ros2_lv", "0", "0123abcd", "0", "3", kind]
        assert parts[6:9] == ["%", "%carter", t.publisher]
        assert parts[9] == "%carter%" + name.replace("/", "%")
        assert parts[10] == ros2.dds_type_name(t.msgtype) and parts[11] == ros2.type_hash(t.msgtype)
        fields = ros2.parse_token(token)
        assert fields["topic"] == f"/carter/{name}" and fields["namespace"] == "/carter" and fields["kind"] == kind


def test_bad_entity_and_domain():
    with pytest.raises(ValueError):
        ros2.endpoint_token(0, "z", 0, 1, "XX", "carter", "sim", "odom", "nav_msgs/msg/Odometry")
    with pytest.raises(ConfigError):
        ros2.check_domain_id(233)
    assert ros2.parse_token("carter/health/sim") is None and ros2.parse_token(LISTENER_NODE)["node"] == "listener"


def test_attachment_layout():
    gid = bytes(range(16))
    raw = attachment(5, 1_700_000_000_123_456_789, gid)
    assert len(raw) == ATTACHMENT_BYTES == 33
    assert raw[:8] == (5).to_bytes(8, "little") and raw[8:16] == (1_700_000_000_123_456_789).to_bytes(8, "little")
    assert raw[16] == 16 and raw[17:] == gid
    # the same bytes as zenoh's own serializer gives (int64, int64, bytes), which rmw_zenoh uses
    assert raw == zenoh.ext.z_serialize((zenoh.ext.Int64(5), zenoh.ext.Int64(1_700_000_000_123_456_789),
                                         gid)).to_bytes()
    assert read_attachment(raw) == (5, 1_700_000_000_123_456_789, gid)
    with pytest.raises(CodecError):
        read_attachment(raw[:-1])


def test_gid_is_16_bytes_and_per_entity():
    a, b = ros2.gid(TALKER_PUB), ros2.gid(TALKER_PUB.replace("/0/10/", "/0/11/"))
    assert len(a) == len(b) == ros2.GID_BYTES and a != b and a == ros2.gid(TALKER_PUB)
