"""zenav's exception hierarchy: start-up problems exit with one line, per-message problems are dropped."""


class ZenavError(Exception):
    """Base of every error zenav raises on purpose."""


class ConfigError(ZenavError):
    """A bad scenario, flag or parameter; the message names the file/key and what was expected."""


class CodecError(ZenavError):
    """A payload that does not decode as its topic's ROS 2 type, or a message that cannot be encoded."""


class BusError(ZenavError):
    """The zenoh session could not be opened (endpoint unreachable, port in use)."""


class MessageRejected(ZenavError):
    """A decoded message with unusable content (NaN, stamp off schedule); logged and dropped."""
