"""ROS 2 on the wire: rmw_zenoh's key expressions, liveliness tokens and QoS field for zenav's topics.

Follows rmw_zenoh's design document (ros2/rmw_zenoh docs/design.md, "Topic and Service name mapping
to Zenoh key expressions" and "Graph Cache", as of Jazzy), so that a ROS 2 node on rmw_zenoh sees a
run's topics (`ros2 topic list/echo`) and its processes as nodes (`ros2 node list`), and zenav's
processes hear a ROS 2 node that publishes on the same names:

    data key:  <domain_id>/<fully qualified name, no leading />/<DDS type name>/<type hash>
    node:      @ros2_lv/<domain_id>/<zid>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node_name>
    endpoint:  @ros2_lv/<domain_id>/<zid>/<node_id>/<entity_id>/MP|MS/<enclave>/<namespace>/<node_name>/
               <qualified name>/<DDS type name>/<type hash>/<qos>

with every `/` inside a field mangled to `%` (an unset enclave or namespace is `%`). Type hashes are
REP-2016's RIHS01, computed by rosbags from the Jazzy message definitions zenav encodes with. Pure
string work; the attachment's bytes are made in codec.py and the tokens declared in runtime/bus.py.
"""

from __future__ import annotations

import hashlib
from functools import cache

from zenav.common.errors import ConfigError
from zenav.common.protocol.codec import TYPESTORE, msg_class

DEFAULT_DOMAIN_ID = 0  # ROS_DOMAIN_ID's default
MAX_DOMAIN_ID = 232  # ROS 2's limit for a domain id
DEFAULT_ROUTER = "tcp/localhost:7447"  # where rmw_zenoh's sessions look for their router
ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"
GID_BYTES = 16

# QoS enums of rmw/types.h; rmw_zenoh's defaults (rmw_zenoh_cpp qos.cpp) are elided in the token
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
_DEFAULT_QOS = (RELIABLE, VOLATILE, KEEP_LAST, 42)


def qos_keyexpr(reliability: int = RELIABLE, durability: int = VOLATILE, history: int = KEEP_ALL,
                depth: int = 42) -> str:
    """rmw_zenoh's compact QoS field (`qos_to_keyexpr`):
    `<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>`
    where a value equal to rmw_zenoh's default is left empty; deadline, lifespan and liveliness are
    always the defaults here. zenav's default is KEEP_ALL, reliable: its publishers block instead of
    dropping (Zenoh's CongestionControl.BLOCK, what rmw_zenoh sets for reliable KEEP_ALL)."""
    fields = []
    for value, default in zip((reliability, durability, history, depth), _DEFAULT_QOS):
        fields.append("" if value == default else str(value))
    rel, dur, hist, dep = fields
    return f"{rel}:{dur}:{hist},{dep}:,:,:,,"


ZENAV_QOS = qos_keyexpr()


def mangle(name: str) -> str:
    """A name as one key chunk: every `/` becomes `%` (so an empty namespace "/" is "%")."""
    return name.replace("/", "%")


def check_domain_id(domain_id: int) -> int:
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ConfigError(f"--domain-id {domain_id}: expected 0 to {MAX_DOMAIN_ID} (ROS_DOMAIN_ID)")
    return domain_id


def ros_namespace(namespace: str) -> str:
    """zenav's key namespace ("carter") as a ROS 2 namespace ("/carter"); "" is the root "/"."""
    return "/" + namespace.strip("/")


def qualified_name(namespace: str, topic_name: str) -> str:
    """The fully qualified ROS 2 name of a zenav topic: ("carter", "estimate/ekf") -> "/carter/estimate/ekf"."""
    return "/" + "/".join(p for p in (namespace.strip("/"), topic_name.strip("/")) if p)


def dds_type_name(msgtype: str) -> str:
    """The type's name as DDS declares it: "nav_msgs/msg/Odometry" -> "nav_msgs::msg::dds_::Odometry_"."""
    package, kind, name = msgtype.split("/")
    return f"{package}::{kind}::dds_::{name}_"


@cache
def type_hash(msgtype: str) -> str:
    """REP-2016's RIHS01 hash of a ROS 2 Jazzy type, from its definition (rosbags' hash_rihs01)."""
    msg_class(msgtype)  # an unknown type is a CodecError here
    return TYPESTORE.hash_rihs01(msgtype)


def topic_key(domain_id: int, namespace: str, topic_name: str, msgtype: str) -> str:
    """The data key of a topic: `0/carter/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_<hex>`."""
    return "/".join((str(domain_id), qualified_name(namespace, topic_name).lstrip("/"),
                     dds_type_name(msgtype), type_hash(msgtype)))


def node_token(domain_id: int, zid: str, node_id: int, namespace: str, node: str) -> str:
    """The liveliness token of a node (kind NN; the node id stands in the entity id's place)."""
    return "/".join((ADMIN_SPACE, str(domain_id), zid, str(node_id), str(node_id), NODE, mangle("/"),
                     mangle(ros_namespace(namespace)), mangle(node)))


def endpoint_token(domain_id: int, zid: str, node_id: int, entity_id: int, kind: str, namespace: str,
                   node: str, topic_name: str, msgtype: str, qos: str = ZENAV_QOS) -> str:
    """The liveliness token of a publisher (MP) or subscription (MS) of `node` on a zenav topic."""
    if kind not in (PUBLISHER, SUBSCRIPTION):
        raise ValueError(f"entity kind {kind!r}: expected {PUBLISHER} or {SUBSCRIPTION}")
    head = node_token(domain_id, zid, node_id, namespace, node).split("/")
    head[4], head[5] = str(entity_id), kind
    return "/".join((*head, mangle(qualified_name(namespace, topic_name)), mangle(dds_type_name(msgtype)),
                     mangle(type_hash(msgtype)), qos))


def gid(token: str) -> bytes:
    """A publisher's 16-byte GID, a hash of its liveliness token as rmw_zenoh derives it (there
    XXH3-128; any 16 bytes unique to the entity serve, the design document fixes only the size)."""
    return hashlib.blake2b(token.encode(), digest_size=GID_BYTES).digest()


def parse_token(token: str) -> dict | None:
    """The fields of an entity's liveliness token (names demangled), or None when it is not one."""
    parts = token.split("/")
    if len(parts) not in (9, 13) or parts[0] != ADMIN_SPACE or "" in parts:
        return None
    out = {"domain_id": parts[1], "zid": parts[2], "node_id": parts[3], "entity_id": parts[4],
           "kind": parts[5], "enclave": parts[6].replace("%", "/"),
           "namespace": parts[7].replace("%", "/"), "node": parts[8].replace("%", "/")}
    if len(parts) == 13:
        out.update(topic=parts[9].replace("%", "/"), type=parts[10], type_hash=parts[11], qos=parts[12])
    return out


def ros_msgtype(dds_name: str) -> str | None:
    """Back from a DDS type name: "nav_msgs::msg::dds_::Odometry_" -> "nav_msgs/msg/Odometry"."""
    parts = dds_name.split("::")
    if len(parts) != 4 or parts[2] != "dds_" or not parts[3].endswith("_"):
        return None
    return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
