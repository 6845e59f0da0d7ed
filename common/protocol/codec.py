"""The only place bytes are made: CDR over rosbags' ROS 2 Jazzy types, ros2msg schema text for MCAP,
and rmw_zenoh's sample attachment."""

from __future__ import annotations

import struct
from functools import cache

from rosbags.typesys import Stores, get_typestore

from zenav.common.errors import CodecError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = TYPESTORE.types


def msg_class(msgtype: str):
    try:
        return TYPES[msgtype]
    except KeyError:
        raise CodecError(f"unknown ROS 2 type {msgtype!r}") from None


def encode(msg, msgtype: str) -> bytes:
    """Serialise a rosbags message to CDR bytes (zenoh needs bytes, not the memoryview rosbags returns)."""
    try:
        return bytes(TYPESTORE.serialize_cdr(msg, msgtype))
    except Exception as exc:  # rosbags raises several unrelated types for a malformed message
        raise CodecError(f"cannot encode {msgtype}: {exc}") from exc


def decode(raw: bytes, msgtype: str):
    """Deserialise CDR bytes; any failure (garbage, truncation, wrong type) is a CodecError."""
    try:
        msg = TYPESTORE.deserialize_cdr(raw, msgtype)
    except Exception as exc:  # struct.error, IndexError, UnicodeDecodeError, ... from garbage bytes
        raise CodecError(f"{len(raw)} bytes do not decode as {msgtype}: {exc}") from exc
    return msg


_STAMP_LE, _STAMP_BE = struct.Struct("<iI"), struct.Struct(">iI")


def peek_stamp_ns(raw: bytes) -> int | None:
    """The stamp [ns] of a CDR message whose first field is a builtin_interfaces/Time (every
    header-first type, and Clock), read from bytes 4-12 without decoding; None when too short.
    Whether the rest decodes is decode's business."""
    if len(raw) < 12:
        return None
    sec, nanosec = (_STAMP_LE if raw[1] & 1 else _STAMP_BE).unpack_from(raw, 4)
    return sec * 1_000_000_000 + nanosec


@cache
def schema_text(msgtype: str) -> str:
    """ros2msg schema (the main .msg then '====' MSG: blocks), as MCAP's ros2 profile expects."""
    return TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0]


# rmw_zenoh's attachment on every sample (ros2/rmw_zenoh docs/design.md, "Publishers"): int64 LE
# sequence number, int64 LE source timestamp [ns since the Unix epoch], one byte for the GID's
# length (16), the publisher's 16-byte GID. A ROS 2 subscription drops a sample without it.
_ATTACHMENT = struct.Struct("<qqB16s")
ATTACHMENT_BYTES = _ATTACHMENT.size


def attachment(sequence: int, source_ns: int, gid: bytes) -> bytes:
    """The 33 attachment bytes of one sample."""
    return _ATTACHMENT.pack(sequence, source_ns, len(gid), gid)


def read_attachment(raw: bytes) -> tuple[int, int, bytes]:
    """(sequence, source timestamp [ns], GID) of an attachment; CodecError when malformed."""
    if len(raw) != ATTACHMENT_BYTES or raw[16] != 16:
        raise CodecError(f"{len(raw)}-byte attachment is not rmw_zenoh's 33-byte layout")
    sequence, source_ns, _, gid = _ATTACHMENT.unpack(raw)
    return sequence, source_ns, gid
